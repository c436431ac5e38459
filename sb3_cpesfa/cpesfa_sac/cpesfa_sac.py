"""CPeSFA-SAC: SAC whose critic is ψ(s, a, χπ)ᵀw (paper §4.2-4.4, Algorithm 1)."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any, ClassVar

import numpy as np
import torch as th
from stable_baselines3 import SAC
from stable_baselines3.common.base_class import BasePolicy
from stable_baselines3.common.distributions import SquashedDiagGaussianDistribution
from stable_baselines3.common.noise import ActionNoise
from stable_baselines3.common.type_aliases import GymEnv, PyTorchObs
from stable_baselines3.sac.policies import Actor

from sb3_cpesfa.common.buffers import PhiReplayBuffer, PhiReplayBufferSamples
from sb3_cpesfa.common.encoders import linear_layers
from sb3_cpesfa.common.gradient_step import GradientStep, Steps
from sb3_cpesfa.common.library import LibraryPolicy, PolicyLibrary
from sb3_cpesfa.common.safety import check_finite
from sb3_cpesfa.common.sf_losses import (
    SF_LOSSES,
    SFLoss,
    clip_phi_part,
    library_td_loss,
    min_head,
    min_head_per_policy,
    sf_loss_metric,
    sf_td_loss,
    soft_sf_target,
    soft_sf_targets,
)
from sb3_cpesfa.common.sf_model import SFModel
from sb3_cpesfa.common.soft_sf import (
    LibraryBatch,
    SoftSFNetworks,
    TargetClip,
    critic_step,
    entropy_step,
    library_outputs,
    trained_parameters,
)
from sb3_cpesfa.common.utils import polyak_update
from sb3_cpesfa.common.value_ranges import COMPILE_SETTING, FLAG, LIBRARY_CHECKS, SAC_CHECKS, Check, one_of
from sb3_cpesfa.cpesfa_sac.policies import CPeSFAPolicy, SFCritic

__all__ = ["SF_LOSSES", "CPeSFASAC", "SFLoss", "soft_sf_step"]

#: The values :meth:`CPeSFASAC.train` logs, by logger key: SAC's (``train/``), the critic's ψ TD loss
#: on the current task (``sf/psi_loss_task``: the critic's loss less the library's part) and the
#: library policies' vector ψ TD loss (``library/fit_loss``, at steps that fit library policies); each
#: the mean over the call's gradient steps.
TRAIN_LOGS = (
    "train/ent_coef", "train/critic_loss", "train/actor_loss", "train/ent_coef_loss",
    "sf/psi_loss_task", "library/fit_loss",
)  # fmt: skip

#: The losses of one gradient step: α, the critic's, the actor's, α's (0 when α is fixed) and the
#: library policies' part of the critic's (``None`` when the step fits none).
StepLosses = tuple[th.Tensor, th.Tensor, th.Tensor, th.Tensor, th.Tensor | None]


def squashed_gaussian(actor: Actor, obs: th.Tensor, noise: th.Tensor | None) -> tuple[th.Tensor, th.Tensor]:
    """
    SB3's ``actor.action_log_prob(obs)`` with the standard normal draws given: ``tanh(μ + σ·noise)``
    and its log-probability, computed by the actor's distribution class. ``noise=None`` (gSDE): the
    actor's own ``action_log_prob``.

    :return: Actions in [-1, 1] and log π, shapes (batch, action_dim) and (batch,).
    """
    if noise is None:
        return actor.action_log_prob(obs)
    mean, log_std, _ = actor.get_action_dist_params(obs)
    shared = actor.action_dist
    assert isinstance(shared, SquashedDiagGaussianDistribution)
    # A distribution of its own: the actor's keeps its last tensors, which must not be a program's.
    dist = SquashedDiagGaussianDistribution(shared.action_dim, shared.epsilon).proba_distribution(
        mean, log_std
    )
    gaussian = dist.distribution.loc + noise * dist.distribution.scale  # Normal.rsample
    actions = th.tanh(gaussian)
    return actions, dist.log_prob(actions, gaussian)


def _policy(actor: Actor, critic: SFCritic, obs: th.Tensor, noise: th.Tensor | None = None) -> Any:
    return squashed_gaussian(actor, obs, noise)


def _pairs_psi(critic: SFCritic, obs: th.Tensor, actions: th.Tensor, chi: th.Tensor | None) -> th.Tensor:
    return critic(obs, actions, chi)


def _actor_loss(
    actor: Actor,
    critic: SFCritic,
    obs: th.Tensor,
    policy: tuple[th.Tensor, th.Tensor] | th.Tensor | None,
    chi: th.Tensor | None,
    ent_coef: th.Tensor,
    task_bar: th.Tensor,
    chi_grad: bool,
) -> tuple[th.Tensor, None]:
    """
    SAC's actor loss (paper eq. 8) through the ψ heads: ``α log π(a|s) - min_heads ψ(s, a, χπ)ᵀw̄``.

    :param policy: ``a ~ π(s)`` and ``log π(a|s)`` already drawn with their graph (the eager step's
        one pass), or the noise to draw them with here (``None`` with gSDE).
    """
    if isinstance(policy, tuple):
        actions, log_prob = policy
    else:
        actions, log_prob = squashed_gaussian(actor, obs, policy)
    if chi_grad:  # the actor's gradient also flows through its own representation
        chi = critic.represent(linear_layers(actor), detach_actor=False)
    min_q = (critic(obs, actions, chi) @ task_bar).min(dim=1, keepdim=True).values
    return (ent_coef * log_prob.reshape(-1, 1) - min_q).mean(), None


def sf_target(
    model: CPeSFASAC,
    data: PhiReplayBufferSamples,
    next_policy: tuple[th.Tensor, th.Tensor],
    ent_coef: th.Tensor,
    task_bar: th.Tensor,
    bounds: th.Tensor | None,
    rows: th.Tensor | None,
) -> th.Tensor:
    """
    The TD target of ψ (docs/algorithm.md): per sample the target head with the smallest ψ'ᵀw̄
    (clipped double Q), ``y = [φ + γ(1-done)ψ'_{1..d}, γ(1-done)(ψ'_{d+1} - α log π(a'|s'))]``, so
    that ``yᵀw̄`` is SAC's soft TD target; its φ part clipped to ``bounds``.

    :param next_policy: ``a' ~ π(s')`` and ``log π(a'|s')``.
    :param rows: The actor's encoder input (``SFCritic.actor_rows``).
    :return: y, shape (batch, d+1).
    """
    next_actions, next_log_prob = next_policy
    critic_target = model.critic_target
    chi_target = critic_target.represent([], rows=rows)
    next_psi = min_head(critic_target(data.next_observations, next_actions, chi_target), task_bar)
    discount = model._bootstrap_discount(data)
    return clip_phi_part(
        soft_sf_target(data.phis, data.dones, discount, next_psi, next_log_prob, ent_coef), bounds
    )


def library_sf_targets(
    steps: Steps,
    model: CPeSFASAC,
    data: PhiReplayBufferSamples,
    library: LibraryBatch,
    ent_coef: th.Tensor,
    bounds: th.Tensor | None,
) -> th.Tensor:
    """
    The targets of the library policies' vector SF loss: as :func:`sf_target` with ``a'_i ~ π_i(s')``
    (each policy's own next action) and the target head chosen by ψ'ᵀw̄_i.

    :return: Shape (k, batch, d+1).
    """
    critic_target = model.critic_target
    assert critic_target.encoder is not None  # only a critic with χ fits library policies
    drawn = library_outputs(steps, _policy, library, data.next_observations)
    next_actions = th.stack([actions for actions, _ in drawn])  # (k, batch, action_dim)
    psi = critic_target(data.next_observations, next_actions, critic_target.encoder.encode_many(library.rows))
    targets = soft_sf_targets(
        data.phis, data.dones, model._bootstrap_discount(data), min_head_per_policy(psi, library.tasks_bar),
        [log_prob for _, log_prob in drawn], ent_coef,
    )  # fmt: skip
    return clip_phi_part(targets, bounds)


def soft_sf_step(
    steps: Steps,
    model: CPeSFASAC,
    data: PhiReplayBufferSamples,
    noise: th.Tensor | None,
    task_bar: th.Tensor,
    metric: th.Tensor,
    bounds: th.Tensor | None,
    library: LibraryBatch | None,
) -> StepLosses:
    """
    One gradient step of CPeSFA-SAC, eager or compiled:

    1. a ~ π(s) and a' ~ π(s') in one pass of the actor on ``noise`` (the same draws as SAC's two calls);
    2. α's update from log π(a|s);
    3. the TD targets of ψ (:func:`sf_target`) and of the fitted library policies
       (:func:`library_sf_targets`);
    4. the critic's and its policy encoder's update (``sf_loss``, plus the library's vector loss);
    5. the actor's update with the updated ψ heads and this step's χπ as a constant.
    """
    obs, batch = data.observations, len(data.observations)
    # Eagerly the pass keeps its graph and the actor's loss below reuses a ~ π(s); a compiled step
    # draws it again there, from the same noise, inside the function it differentiates.
    with th.set_grad_enabled(not steps.functional):
        both_actions, both_log_prob = squashed_gaussian(
            model.actor, th.cat([obs, data.next_observations]), noise
        )
    ent_coef, ent_loss = entropy_step(steps, model, both_log_prob[:batch].detach().reshape(-1, 1))
    with th.no_grad():
        rows = model.critic.actor_rows(model._actor_layers)  # the online and target encoders read these
        next_policy = (both_actions[batch:].detach(), both_log_prob[batch:].detach())
        target = sf_target(model, data, next_policy, ent_coef, task_bar, bounds, rows)
        library_targets = (
            None if library is None else library_sf_targets(steps, model, data, library, ent_coef, bounds)
        )
    critic_loss, chi, library_loss = critic_step(
        steps, model, _pairs_psi, rows, target, metric, library, library_targets, data
    )
    drawn = (both_actions[:batch], both_log_prob[:batch])
    actor_noise = None if noise is None else noise[:batch]

    def actor_objective(params: dict[str, th.Tensor] | None) -> tuple[th.Tensor, None]:
        policy = drawn if params is None else actor_noise
        args = (obs, policy, chi, ent_coef, task_bar, model.actor_chi_grad)
        return steps.call(params, _actor_loss, *args)

    actor_loss, _ = steps.minimize(
        model.actor.optimizer, model._actor_trained, actor_objective, through=model._critic_trained
    )
    return ent_coef, critic_loss, actor_loss, ent_loss, library_loss


def _describe_key(key: object) -> str:
    """What the program of a key (the number of library policies a step fits) computes."""
    return f"fitting {key} library polic{'y' if key == 1 else 'ies'}" if key else "without library policies"


class CPeSFASAC(SFModel, SAC):
    """
    Continuous Policy-extended Successor Feature Approximator on SAC (Li et al., paper §4.4).

    The critic is a successor-feature network ψ(s, a, χπ) ∈ R^(d+1), where χπ is an OPR encoding of
    the actor's own parameters; the soft Q-value of task w is ψᵀ[w, 1]. The actor is SB3's SAC actor.
    The replay buffer stores φ, so after :meth:`set_task` every stored transition serves the new task.
    The model holds a policy library (:attr:`library`, a
    :class:`~sb3_cpesfa.common.library.PolicyLibrary`) and acts by GPI over it on request.
    Everything else is SB3's SAC, whose arguments pass through ``kwargs``. What the options buy is
    measured in docs/benchmarks.md.

    :param policy: ``"MlpPolicy"`` or a :class:`CPeSFAPolicy` subclass.
    :param env: An SF task env (``phi_dim``, ``task``, ``set_task``, ``info["phi"]``) or its id.
    :param task: First task weights (default: the env's current task).
    :param sf_loss: ``"vector"``: per-component TD loss on ψ (valid for every w, what transfer needs);
        ``"scalar"``: the paper's eq. 10, (ψᵀw̄ - yᵀw̄)²; ``"both"``: their sum.
    :param actor_chi_grad: Let the actor loss's gradient flow through χπ into the actor's parameters
        (off: the actor sees its own representation as a constant).
    :param clip_psi_targets: Clip the φ part of every TD target of ψ to what a discounted sum of the
        φ seen so far can reach (:class:`~sb3_cpesfa.common.soft_sf.TargetClip`).
    :param library_size: Most actor snapshots the policy library keeps (0: none).
    :param library_snapshot_freq: Also snapshot the actor every this many env steps (0: only at the
        end of each task of a :class:`~sb3_cpesfa.common.callbacks.TaskScheduleCallback` schedule).
    :param library_training: Gradient steps also fit ψ(s, a, χ_i) of library policies (in one step of
        every ``library_train_freq``), with targets from their own next actions (keeps ψ right for
        past policies' χ).
    :param library_batch: Library policies fitted per fitting gradient step with ``library_training``.
    :param library_train_freq: Fit library policies in every this many gradient steps (2, the default:
        every second step; 1: every step).
    :param gpi_collect_steps: Collect the first this many env steps of every new task by GPI over the
        library and the current actor (0: always the current actor).
    :param compile_update: Run each gradient step as ``torch.compile`` programs
        (:mod:`sb3_cpesfa.common.gradient_step`): the same step up to float rounding; the first step
        of each program compiles it (tens of seconds, seconds from PyTorch's cache). ``True`` needs
        Adam optimizers, no gSDE and no ``actor_chi_grad``; ``"auto"`` compiles where that holds, on
        the CPU, for a ``learn`` of at least
        :data:`~sb3_cpesfa.common.gradient_step.AUTO_COMPILE_STEPS` gradient steps (else eager).
    :param learning_rate: Learning rate of every optimizer.
    :param batch_size: Minibatch size.
    :param kwargs: Passed to :class:`stable_baselines3.SAC`; its ``n_steps`` > 1 gives n-step TD
        targets of ψ (an :class:`~sb3_cpesfa.common.buffers.NStepPhiReplayBuffer`).
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {"MlpPolicy": CPeSFAPolicy}
    supports_n_steps: ClassVar[bool] = True
    #: Whether the library stores a critic with each actor (one critic per policy).
    library_stores_critics: ClassVar[bool] = False
    policy: CPeSFAPolicy
    critic: SFCritic  # type: ignore[assignment]
    critic_target: SFCritic  # type: ignore[assignment]
    replay_buffer: PhiReplayBuffer
    library: PolicyLibrary
    #: Fit library policies in every this many gradient steps (the attribute of zips saved without it).
    library_train_freq: int = 1
    #: Gradient steps since library policies were last fitted, modulo ``library_train_freq``.
    _library_turn: int = 0
    #: What each hyperparameter must be (checked once, at set-up: :mod:`sb3_cpesfa.common.value_ranges`).
    hyperparameter_checks: ClassVar[Mapping[str, Check]] = {
        **SAC_CHECKS,
        **LIBRARY_CHECKS,
        "sf_loss": one_of(SF_LOSSES),
        "actor_chi_grad": FLAG,
        "clip_psi_targets": FLAG,
        "compile_update": COMPILE_SETTING,
    }

    def __init__(
        self,
        policy: str | type[CPeSFAPolicy],
        env: GymEnv | str | None,
        task: object | None = None,
        sf_loss: SFLoss = "both",
        actor_chi_grad: bool = False,
        clip_psi_targets: bool = True,
        library_size: int = 16,
        library_snapshot_freq: int = 0,
        library_training: bool = True,
        library_batch: int = 1,
        library_train_freq: int = 2,
        gpi_collect_steps: int = 0,
        compile_update: bool | str = "auto",
        learning_rate: float = 3e-4,
        batch_size: int = 256,
        _init_setup_model: bool = True,
        **kwargs: Any,
    ) -> None:
        super().__init__(
            policy,
            env,  # type: ignore[arg-type]
            learning_rate=learning_rate,
            batch_size=batch_size,
            _init_setup_model=False,
            **self._sb3_kwargs(kwargs),
        )
        self._init_options(
            sf_loss, actor_chi_grad, clip_psi_targets, compile_update,
            library_size, library_snapshot_freq, library_training, library_batch, library_train_freq,
            gpi_collect_steps,
        )  # fmt: skip
        self._finish_init(task, _init_setup_model)

    def _init_options(
        self,
        sf_loss: SFLoss,
        actor_chi_grad: bool,
        clip_psi_targets: bool,
        compile_update: bool | str,
        library_size: int,
        library_snapshot_freq: int,
        library_training: bool,
        library_batch: int,
        library_train_freq: int,
        gpi_collect_steps: int,
    ) -> None:
        """Set the options of the soft SF critic and of the policy library (checked at set-up)."""
        self.sf_loss = sf_loss
        self.actor_chi_grad = actor_chi_grad
        self.clip_psi_targets = clip_psi_targets
        self.compile_update = compile_update
        self.library_training = library_training
        self.library_size = library_size
        self.library_snapshot_freq = library_snapshot_freq
        self.library_batch = library_batch
        self.library_train_freq = library_train_freq
        self.gpi_collect_steps = gpi_collect_steps
        self._library_records: list[dict[str, Any]] = []
        self._acting_by_gpi = False

    def _setup_model(self) -> None:
        super()._setup_model()
        # After SAC's set-up, which makes the entropy coefficient's optimizer after the aliases.
        optimizers = (self.actor.optimizer, self.critic.optimizer, self.ent_coef_optimizer)
        name = f"{type(self).__name__}'s gradient step"
        self._step = GradientStep(
            type(self).step_function, self._networks, optimizers, self.compiled_step, name, _describe_key
        )

    def _compile_refusal(self) -> str | None:
        """Why ``compile_update`` cannot compute this model's step, or ``None``."""
        if self.use_sde:
            return "gSDE (use_sde) draws its noise inside the actor"
        if self.actor_chi_grad:
            return "actor_chi_grad differentiates the actor through its own representation"
        return super()._compile_refusal()  # the optimizers

    def _create_aliases(self) -> None:
        super()._create_aliases()
        # The layers χπ encodes, looked up once: the encoder reads their current parameters each call.
        self._actor_layers = linear_layers(self.actor)
        self._critic_params = list(self.critic.parameters())
        self._critic_target_params = list(self.critic_target.parameters())
        networks = SoftSFNetworks(self.actor, self.critic)
        self._actor_trained = trained_parameters(networks, self.actor.optimizer)
        self._critic_trained = trained_parameters(networks, self.critic.optimizer)
        self._networks = networks
        self._target_clip = TargetClip()
        if not hasattr(self, "_library_records"):  # a zip saved before libraries existed
            self._library_records = []
        self.library = PolicyLibrary(self, stores_critics=self.library_stores_critics)

    def _on_task_changed(self) -> None:
        # w̄ = [w, 1]: the last ψ component is the discounted entropy bonus.
        self._task_bar = th.as_tensor(np.append(self.task, 1.0), dtype=th.float32, device=self.device)
        self._loss_metrics: dict[str, th.Tensor] = {}  # M of each sf_loss for this task, built when used

    @property
    def _loss_metric(self) -> th.Tensor:
        """M of ``sf_loss`` for the current task (:func:`~sb3_cpesfa.common.sf_losses.sf_loss_metric`)."""
        metric = self._loss_metrics.get(self.sf_loss)
        if metric is None:
            metric = self._loss_metrics[self.sf_loss] = sf_loss_metric(self.sf_loss, self._task_bar)
        return metric

    def _excluded_save_params(self) -> list[str]:
        return [
            *super()._excluded_save_params(),
            "library", "_step", "_networks", "_target_clip", "_task_bar", "_loss_metrics",
            "_actor_layers", "_critic_params", "_critic_target_params", "_actor_trained", "_critic_trained",
            "_acting_by_gpi",
        ]  # fmt: skip

    def _q_weights(self, w: object | None) -> np.ndarray:
        return np.append(super()._q_weights(w), 1.0)  # w̄ = [w, 1]

    # --- training ---------------------------------------------------------------------------------

    #: The algorithm's gradient step, run eagerly or compiled
    #: (:class:`~sb3_cpesfa.common.gradient_step.GradientStep`).
    step_function: ClassVar[Callable[..., StepLosses]] = staticmethod(soft_sf_step)
    #: Its TD target of ψ and of the library policies, and ψ of the sampled pairs under χ.
    target_function: ClassVar[Callable[..., th.Tensor]] = staticmethod(sf_target)
    library_target_function: ClassVar[Callable[..., th.Tensor]] = staticmethod(library_sf_targets)
    pairs_psi: ClassVar[Callable[..., th.Tensor]] = staticmethod(_pairs_psi)

    def train(self, gradient_steps: int, batch_size: int = 64) -> None:
        """
        SAC's training loop over this model's gradient step; it logs :data:`TRAIN_LOGS` and, for a
        model that keeps a policy library, the library's size (``library/size``).

        :param gradient_steps: Gradient steps to take.
        :param batch_size: Minibatch size.
        """
        self.policy.set_training_mode(True)
        optimizers = [self.actor.optimizer, self.critic.optimizer]
        if self.ent_coef_optimizer is not None:
            optimizers.append(self.ent_coef_optimizer)
        self._update_learning_rate(optimizers)

        logs: dict[str, list[float]] = {key: [] for key in TRAIN_LOGS}
        for gradient_step in range(gradient_steps):
            data = self.replay_buffer.sample(batch_size, env=self._vec_normalize_env)
            assert isinstance(data, PhiReplayBufferSamples)
            self._train_step(data, logs)
            if gradient_step % self.target_update_interval == 0:
                # The target critic holds the target encoder, so this is also θp⁻ ← τθp + (1-τ)θp⁻.
                polyak_update(self._critic_params, self._critic_target_params, self.tau)
                polyak_update(self.batch_norm_stats, self.batch_norm_stats_target, 1.0)

        self._n_updates += gradient_steps
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        for key, values in logs.items():
            if values:
                self.logger.record(key, sum(values) / len(values))
        if self.library.usable:
            self.logger.record("library/size", len(self.library))

    def _target_bounds(self) -> th.Tensor | None:
        """What the φ part of ψ's TD targets is clipped to (``clip_psi_targets``), or ``None``."""
        if not self.clip_psi_targets:
            return None
        return self._target_clip.bounds(self.replay_buffer, self.gamma, self.device)

    def sf_target(self, data: PhiReplayBufferSamples, ent_coef: th.Tensor) -> th.Tensor:
        """
        The TD target of ψ on a replay sample, with ``a' ~ π(s')`` drawn here, as the gradient step
        computes it.

        :param data: A replay sample.
        :param ent_coef: The entropy coefficient α.
        :return: y, shape (batch, phi_dim + 1).
        """
        with th.no_grad():
            next_policy = self._next_policy(data.next_observations)
            rows = self.critic.actor_rows(self._actor_layers)
            return type(self).target_function(
                self, data, next_policy, ent_coef, self._task_bar, self._target_bounds(), rows
            )

    def _next_policy(self, obs: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        """The current policy at ``obs`` as the targets take it: ``a ~ π(s)`` and ``log π(a|s)``."""
        return self.actor.action_log_prob(obs)

    def library_targets(
        self, data: PhiReplayBufferSamples, ent_coef: th.Tensor, index: th.Tensor
    ) -> th.Tensor:
        """
        The TD targets of the library policies at ``index`` for their vector SF loss, without gradient.

        :param data: A replay sample.
        :param ent_coef: The entropy coefficient α.
        :param index: The library positions to fit (k of them).
        :return: Shape (k, batch, d+1).
        """
        library = self._library_batch_at(index, len(data.observations))
        steps = Steps(self._step.module, functional=False)
        with th.no_grad():
            return type(self).library_target_function(
                steps, self, data, library, ent_coef, self._target_bounds()
            )

    def sf_critic_loss(self, psi: th.Tensor, target: th.Tensor) -> th.Tensor:
        """
        The critic loss selected by ``sf_loss``, summed over heads (as SAC's critic loss).

        :param psi: ψ of the sampled pairs, shape (batch, n_critics, d+1).
        :param target: y, shape (batch, d+1).
        """
        return sf_td_loss(psi, target, self._loss_metric)

    def library_loss(self, data: PhiReplayBufferSamples, ent_coef: th.Tensor, index: th.Tensor) -> th.Tensor:
        """
        The vector SF loss of the library policies at ``index``: ψ(s, a, χ_i) against
        :meth:`library_targets`. Training computes it in one pass with the current actor's loss.

        :return: The scalar loss.
        """
        targets = self.library_targets(data, ent_coef, index)
        chis = self.library.chis(self.critic, index)
        return library_td_loss(
            type(self).pairs_psi(self.critic, data.observations, data.actions, chis), targets
        )

    def _train_step(
        self, data: PhiReplayBufferSamples, logs: dict[str, list[float]] | None = None
    ) -> tuple[float, float, float]:
        """
        One gradient step on a replay sample (:attr:`step_function`, eager or compiled); its losses
        are checked (a NaN or infinity raises :class:`~sb3_cpesfa.common.safety.NonFiniteError`
        naming it and the env step) and recorded in ``logs`` (by their logger keys, :data:`TRAIN_LOGS`).

        :return: α, the critic loss and the actor loss.
        """
        self._step.compiled = self.compiled_step
        noise = self._policy_noise(2 * len(data.observations))  # a ~ π(s), a' ~ π(s')
        library = self._library_batch(len(data.observations))
        losses = self._step(
            0 if library is None else len(library.params),
            self, data, noise, self._task_bar, self._loss_metric, self._target_bounds(), library,
        )  # fmt: skip
        ent_coef, critic_loss, actor_loss, ent_loss = (float(x) for x in losses[:4])
        library_loss = None if losses[4] is None else float(losses[4])
        step = int(self.num_timesteps)
        if self.ent_coef_optimizer is not None:
            check_finite(ent_loss, "entropy coefficient loss", step)
        check_finite(critic_loss, "critic loss", step)
        check_finite(actor_loss, "actor loss", step)
        if logs is not None:
            if self.ent_coef_optimizer is not None:
                logs["train/ent_coef_loss"].append(ent_loss)
            logs["train/ent_coef"].append(ent_coef)
            logs["train/critic_loss"].append(critic_loss)
            logs["train/actor_loss"].append(actor_loss)
            logs["sf/psi_loss_task"].append(critic_loss - (library_loss or 0.0))
            if library_loss is not None:
                logs["library/fit_loss"].append(library_loss)
        return ent_coef, critic_loss, actor_loss

    def _policy_noise(self, rows: int) -> th.Tensor | None:
        """The standard normal draws of ``rows`` actions, as ``Normal.rsample`` draws them; ``None`` with
        gSDE (the actor draws them)."""
        if self.use_sde:
            self.actor.reset_noise()
            return None
        return th.empty(rows, self.actor.action_dist.action_dim, device=self.device).normal_()

    def _library_batch(self, batch: int) -> LibraryBatch | None:
        """The library policies this step fits (``library_batch`` drawn at random, in one gradient step
        of every ``library_train_freq``), or ``None``."""
        if not (self.library_training and len(self.library) and self.library.usable):
            return None
        self._library_turn = (self._library_turn + 1) % self.library_train_freq
        if self._library_turn:
            return None
        index = self.library.sample(self.library_batch)
        assert index is not None
        return self._library_batch_at(index, batch)

    def _library_batch_at(self, index: th.Tensor, batch: int) -> LibraryBatch:
        """The library policies at ``index`` as a step fits them, their next-action noise drawn here."""
        params = self.library.actor_params()
        positions = index.tolist()
        noise = [self._policy_noise(batch) for _ in positions]
        return LibraryBatch(
            [params[i] for i in positions], noise, self.library.rows()[index], self.library.tasks_bar()[index]
        )

    # --- the policy library: values, GPI, and SB3's hooks --------------------------------------------------

    def _policies_psi(self, obs: PyTorchObs, actions: th.Tensor | None, current: bool) -> th.Tensor:
        """ψ of every library policy (and the current one last, with ``current``), shape
        (P, batch, heads, d+1)."""
        return self.critic(obs, actions, self.library.chis(self.critic, current=current))

    def _gpi_actions(
        self, obs: th.Tensor, w_bar: th.Tensor, deterministic: bool, spread: float = 0.0
    ) -> th.Tensor:
        """The GPI action at each observation, among every actor's action there (and, with ``spread``,
        their sigma points: :meth:`PolicyLibrary.candidates`)."""
        return self.library.gpi_choose(obs, self.library.candidates(obs, deterministic, spread), w_bar)

    @property
    def keeps_library(self) -> bool:
        """Whether the model can value library policies (a critic without χ cannot)."""
        return self.library.usable

    @property
    def policy_library(self) -> tuple[LibraryPolicy, ...]:
        """The library's snapshots, oldest first (:attr:`PolicyLibrary.policies`)."""
        return self.library.policies

    def snapshot_policy(self) -> bool:
        """Store the current actor in the library (:meth:`PolicyLibrary.snapshot`); whether it was added."""
        return self.library.snapshot()

    def gpi_predict(
        self, observation: np.ndarray, w: object | None = None, deterministic: bool = True, **kwargs: Any
    ) -> tuple[np.ndarray, None]:
        """Act by GPI over the library and the current actor, by policy switching (``switching=True``) or
        between the two (``switching`` a number in (0, 1)): :meth:`PolicyLibrary.gpi_predict`."""
        return self.library.gpi_predict(observation, w, deterministic, **kwargs)

    def library_q_values(self, obs: np.ndarray, actions: np.ndarray, w: object | None = None) -> np.ndarray:
        """Q of every library policy, shape (n, n_policies) (:meth:`PolicyLibrary.q_values`)."""
        return self.library.q_values(obs, actions, w)

    def library_psi(self, obs: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """ψ of every library policy, shape (n, n_policies, n_heads, d+1)
        (:meth:`PolicyLibrary.successor_features`)."""
        return self.library.successor_features(obs, actions)

    def gpi_q_values(self, obs: np.ndarray, actions: np.ndarray, w: object | None = None) -> np.ndarray:
        """The GPI value ``max_j Q_j(s, a)``, shape (n,) (:meth:`PolicyLibrary.gpi_q_values`)."""
        return self.library.gpi_q_values(obs, actions, w)

    def library_predict(
        self, observation: np.ndarray, index: int, deterministic: bool = True
    ) -> tuple[np.ndarray, None]:
        """Act with library actor ``index`` (:meth:`PolicyLibrary.predict`)."""
        return self.library.predict(observation, index, deterministic)

    def _on_step(self) -> None:
        super()._on_step()
        if self.library_snapshot_freq > 0 and self.num_timesteps % self.library_snapshot_freq == 0:
            self.library.snapshot()

    def _collects_by_gpi(self) -> bool:
        return (
            self.gpi_collect_steps > 0
            and self.library.usable
            and len(self.library) > 0
            and self.num_timesteps >= self.learning_starts
            and self.num_timesteps - self.task_start_timestep < self.gpi_collect_steps
        )

    def _sample_action(
        self, learning_starts: int, action_noise: ActionNoise | None = None, n_envs: int = 1
    ) -> tuple[np.ndarray, np.ndarray]:
        self._acting_by_gpi = self._collects_by_gpi()
        try:
            return super()._sample_action(learning_starts, action_noise, n_envs)
        finally:
            self._acting_by_gpi = False

    def predict(
        self,
        observation: np.ndarray | dict[str, np.ndarray],
        state: tuple[np.ndarray, ...] | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = False,
    ) -> tuple[np.ndarray, tuple[np.ndarray, ...] | None]:
        """
        SB3's ``predict``; while the first ``gpi_collect_steps`` of a task are collected, GPI's action.

        :param observation: The observation(s).
        :param state: Recurrent state (unused).
        :param episode_start: Episode starts (unused).
        :param deterministic: Deterministic actions.
        :return: The actions and the state.
        """
        if getattr(self, "_acting_by_gpi", False):
            return self.gpi_predict(observation, deterministic=deterministic)  # type: ignore[arg-type]
        return super().predict(observation, state, episode_start, deterministic)

    # --- diagnostics ----------------------------------------------------------------------------

    def successor_features(self, obs: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """
        ψ of the current policy at state-action pairs.

        :param obs: Observations, shape ``(n, *obs_shape)`` (or one observation).
        :param actions: Actions in the env's units, shape (n, action_dim) (or one action).
        :return: ψ, shape (n, n_critics, phi_dim + 1); the last component is the entropy part.
        """
        obs_tensor, _ = self.policy.obs_to_tensor(obs)
        scaled = self.library._prepare_actions(actions, len(obs_tensor))
        with th.no_grad():
            psi = self.critic(obs_tensor, scaled, self.critic.represent(self._actor_layers))
        return psi.cpu().numpy()

    def q_values(self, obs: np.ndarray, actions: np.ndarray, w: object | None = None) -> np.ndarray:
        """
        Soft Q-values ψᵀ[w, 1] of every critic head.

        :param obs: Observations, shape ``(n, *obs_shape)``.
        :param actions: Actions in the env's units, shape (n, action_dim).
        :param w: Task weights (default: the current task).
        :return: Q, shape (n, n_critics).
        """
        return self.successor_features(obs, actions) @ self._q_weights(w)
