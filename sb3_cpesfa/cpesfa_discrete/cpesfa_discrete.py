"""CPeSFA-Discrete: discrete-action SAC whose critic is ψ(s, ·, χπ)ᵀ[w, 1] (paper §5, Reacher)."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any, ClassVar

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.base_class import BasePolicy
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.type_aliases import GymEnv, PyTorchObs

from sb3_cpesfa.common.buffers import PhiReplayBufferSamples
from sb3_cpesfa.common.discrete_queries import discrete_successor_features
from sb3_cpesfa.common.encoders import linear_layers
from sb3_cpesfa.common.gradient_step import Steps
from sb3_cpesfa.common.sf_losses import (
    SFLoss,
    clip_phi_part,
    expected_next,
    min_head,
    min_head_per_policy,
    soft_sf_target,
    soft_sf_targets,
)
from sb3_cpesfa.common.soft_sf import LibraryBatch, critic_step, entropy_step, library_outputs
from sb3_cpesfa.common.value_ranges import Check, fraction
from sb3_cpesfa.cpesfa_discrete.policies import (
    CPeSFADiscretePolicy,
    DiscreteActor,
    DiscreteSFCritic,
    taken_actions_psi,
)
from sb3_cpesfa.cpesfa_sac.cpesfa_sac import CPeSFASAC, StepLosses


def _policy(actor: DiscreteActor, critic: DiscreteSFCritic, obs: th.Tensor) -> Any:
    return actor.action_probs(obs)


def _pairs_psi(
    critic: DiscreteSFCritic, obs: th.Tensor, actions: th.Tensor, chi: th.Tensor | None
) -> th.Tensor:
    if chi is None or chi.dim() == 1:
        return critic(obs, actions, chi)
    return taken_actions_psi(critic.all_actions(obs, chi), actions)


def _actor_loss(
    actor: DiscreteActor,
    critic: DiscreteSFCritic,
    obs: th.Tensor,
    policy: tuple[th.Tensor, th.Tensor] | None,
    chi: th.Tensor | None,
    ent_coef: th.Tensor,
    task_bar: th.Tensor,
    chi_grad: bool,
) -> tuple[th.Tensor, None]:
    """
    Discrete SAC's actor loss ``Σ_a π(a|s)(α log π(a|s) - min_heads Q(s, a))``; Q is a constant
    except through χπ with ``chi_grad``.

    :param policy: ``π(·|s)`` and ``log π(·|s)`` already computed with their graph (the eager step's
        one pass), or ``None`` to compute them here.
    """
    probs, log_probs = actor.action_probs(obs) if policy is None else policy
    if chi_grad:
        chi = critic.represent(linear_layers(actor), detach_actor=False)
        q = critic.all_actions(obs, chi) @ task_bar
    else:
        with th.no_grad():
            q = critic.all_actions(obs, chi) @ task_bar
    min_q = q.min(dim=1).values  # (batch, |A|): clipped double Q per action
    return (probs * (ent_coef * log_probs - min_q)).sum(dim=1).mean(), None


def discrete_sf_target(
    model: CPeSFADiscreteSAC,
    data: PhiReplayBufferSamples,
    next_policy: tuple[th.Tensor, th.Tensor],
    ent_coef: th.Tensor,
    task_bar: th.Tensor,
    bounds: th.Tensor | None,
    rows: th.Tensor | None,
) -> th.Tensor:
    """
    The TD target of ψ with exact expectations over the next action: per next action the target head
    with the smallest ψ'ᵀw̄, then the ``π(·|s')``-weighted sums of ψ' and log π (Christodoulou 2019), so
    that ``yᵀw̄`` is discrete SAC's soft TD target.

    :param next_policy: ``π(·|s')`` and ``log π(·|s')``, shape ``(batch, |A|)`` each.
    :return: y, shape (batch, d+1).
    """
    next_probs, next_log_probs = next_policy
    critic_target = model.critic_target
    chi_target = critic_target.represent([], rows=rows)
    next_psi = min_head(
        critic_target.all_actions(data.next_observations, chi_target), task_bar
    )  # (batch, |A|, d+1)
    expected_psi, expected_log_prob = expected_next(next_probs, next_log_probs, next_psi)
    target = soft_sf_target(data.phis, data.dones, model.gamma, expected_psi, expected_log_prob, ent_coef)
    return clip_phi_part(target, bounds)


def discrete_library_sf_targets(
    steps: Steps,
    model: CPeSFADiscreteSAC,
    data: PhiReplayBufferSamples,
    library: LibraryBatch,
    ent_coef: th.Tensor,
    bounds: th.Tensor | None,
) -> th.Tensor:
    """The library policies' targets: :func:`discrete_sf_target` under each policy's own ``π_i(·|s')``
    and task. Shape (k, batch, d+1)."""
    critic_target, next_obs = model.critic_target, data.next_observations
    assert critic_target.encoder is not None  # only a critic with χ fits library policies
    drawn = library_outputs(steps, _policy, library, next_obs)
    psi = min_head_per_policy(
        critic_target.all_actions(next_obs, critic_target.encoder.encode_many(library.rows)),
        library.tasks_bar,
    )  # (k, batch, |A|, d+1)
    expected = [
        expected_next(policy_probs, policy_log_probs, policy_psi)
        for (policy_probs, policy_log_probs), policy_psi in zip(drawn, psi, strict=True)
    ]
    targets = soft_sf_targets(
        data.phis, data.dones, model.gamma, th.stack([psi for psi, _ in expected]),
        [log_prob for _, log_prob in expected], ent_coef,
    )  # fmt: skip
    return clip_phi_part(targets, bounds)


def discrete_soft_sf_step(
    steps: Steps,
    model: CPeSFADiscreteSAC,
    data: PhiReplayBufferSamples,
    noise: th.Tensor | None,
    task_bar: th.Tensor,
    metric: th.Tensor,
    bounds: th.Tensor | None,
    library: LibraryBatch | None,
) -> StepLosses:
    """
    One gradient step of CPeSFA-Discrete, eager or compiled, with the exact expectations over actions
    that the full distribution ``π(·|s)`` allows (nothing is drawn; ``noise`` is unused):

    1. ``π(·|s)`` and ``π(·|s')``; α's update from ``E_π[log π(·|s)]`` (minus the entropy);
    2. the TD targets (:func:`discrete_sf_target`, :func:`discrete_library_sf_targets`);
    3. the critic's and its policy encoder's update;
    4. the actor's update with the updated ψ heads.
    """
    obs = data.observations
    # Eagerly the pass on s keeps its graph and the actor's loss below reuses it; a compiled step
    # computes it again there, inside the function it differentiates.
    with th.set_grad_enabled(not steps.functional):
        policy = model.actor.action_probs(obs)
    with th.no_grad():
        next_policy = model.actor.action_probs(data.next_observations)
    probs, log_probs = (x.detach() for x in policy)
    ent_coef, ent_loss = entropy_step(steps, model, (probs * log_probs).sum(dim=1, keepdim=True))
    with th.no_grad():
        rows = model.critic.actor_rows(model._actor_layers)
        target = discrete_sf_target(model, data, next_policy, ent_coef, task_bar, bounds, rows)
        library_targets = (
            None
            if library is None
            else discrete_library_sf_targets(steps, model, data, library, ent_coef, bounds)
        )
    critic_loss, chi, library_loss = critic_step(
        steps, model, _pairs_psi, rows, target, metric, library, library_targets, data
    )

    def actor_objective(params: dict[str, th.Tensor] | None) -> tuple[th.Tensor, None]:
        drawn = policy if params is None else None
        return steps.call(params, _actor_loss, obs, drawn, chi, ent_coef, task_bar, model.actor_chi_grad)

    actor_loss, _ = steps.minimize(
        model.actor.optimizer, model._actor_trained, actor_objective, through=model._critic_trained
    )
    return ent_coef, critic_loss, actor_loss, ent_loss, library_loss


class CPeSFADiscreteSAC(CPeSFASAC):
    """
    CPeSFA on discrete-action SAC (paper §5, "CPeSFA-Discrete"; discrete SAC after Christodoulou 2019,
    "Soft Actor-Critic for Discrete Action Settings").

    The actor is categorical; the critic is the successor-feature network ``ψ(s, ·, χπ) ∈ R^(|A| x (d+1))``
    of :class:`~sb3_cpesfa.cpesfa_discrete.policies.DiscreteSFCritic`, χπ the OPR encoding of the
    actor's linear layers, Q(s, a) = ψ(s, a, χπ)ᵀ[w, 1]. With the full distribution ``π(·|s)`` at hand,
    the expectations over actions are exact sums:

    * target: per next action the target head with the smallest Q (clipped double Q), then
      ``y = [φ + γ(1-done) Σ_a' π(a'|s') ψ'_{1..d}, γ(1-done) Σ_a' π(a'|s')(ψ'_{d+1} - α log π(a'|s'))]``;
    * actor: ``Σ_a π(a|s) (α log π(a|s) - min_heads Q(s, a))``;
    * temperature: SAC's loss with the expected log-probability, towards the target entropy
      ``target_entropy_ratio · log|A|``.

    It is :class:`~sb3_cpesfa.cpesfa_sac.CPeSFASAC` (the training loop, the options, the policy
    library, the task handling) with discrete SAC's gradient step (:func:`discrete_soft_sf_step`);
    SAC's constructor is bypassed only because it fixes the action space to ``Box``.

    :param policy: ``"MlpPolicy"`` or a :class:`CPeSFADiscretePolicy` subclass.
    :param env: An SF task env with a ``Discrete`` action space, or its id.
    :param task: First task weights (default: the env's current task).
    :param sf_loss: ``"vector"``, ``"scalar"`` or ``"both"``, as :class:`~sb3_cpesfa.cpesfa_sac.CPeSFASAC`.
    :param actor_chi_grad: Let the actor loss's gradient flow through χπ into the actor's parameters.
    :param target_entropy_ratio: With ``target_entropy="auto"``, the target entropy as a fraction of
        the maximum entropy log|A| (Christodoulou 2019: 0.98). Lower it where the reward comes with the
        end of an episode (Grid World's goal): a large entropy bonus for staying alive outweighs it.
    :param library_size: Most actor snapshots the policy library keeps (as :class:`CPeSFASAC`).
    :param library_snapshot_freq: Also snapshot the actor every this many env steps (0: task ends only).
    :param library_training: Also fit ψ(s, ·, χ_i) of library policies, in one gradient step of every
        ``library_train_freq``.
    :param library_batch: Library policies fitted per fitting gradient step.
    :param library_train_freq: Fit library policies in every this many gradient steps (1: every step).
    :param gpi_collect_steps: Collect the first this many env steps of every new task by GPI.
    :param compile_update: Run each gradient step as ``torch.compile`` programs, ``True``, ``False``
        or ``"auto"`` (as CPeSFA-SAC's option). ``True`` needs Adam optimizers and no ``actor_chi_grad``.
    :param learning_rate: Learning rate of every optimizer.
    :param batch_size: Minibatch size.
    :param ent_coef: Entropy coefficient α, or ``"auto"`` / ``"auto_<init>"`` to learn it (as SAC).
    :param target_entropy: Target entropy of the learned α, or ``"auto"`` (see ``target_entropy_ratio``).
    :param target_update_interval: Gradient steps between two target updates (as SAC).
    :param kwargs: Passed to :class:`~stable_baselines3.common.off_policy_algorithm.OffPolicyAlgorithm`
        (``buffer_size``, ``gamma``, ``tau``, ``learning_starts``, ``train_freq``, ``policy_kwargs``, ...).
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {"MlpPolicy": CPeSFADiscretePolicy}
    action_space_types: ClassVar[tuple[type[spaces.Space], ...]] = (spaces.Discrete,)
    supports_n_steps: ClassVar[bool] = False
    policy: CPeSFADiscretePolicy
    actor: DiscreteActor  # type: ignore[assignment]
    critic: DiscreteSFCritic
    critic_target: DiscreteSFCritic
    action_space: spaces.Discrete
    hyperparameter_checks: ClassVar[Mapping[str, Check]] = {
        **CPeSFASAC.hyperparameter_checks,
        "target_entropy_ratio": fraction(),
    }
    step_function: ClassVar[Callable[..., StepLosses]] = staticmethod(discrete_soft_sf_step)
    target_function: ClassVar[Callable[..., th.Tensor]] = staticmethod(discrete_sf_target)
    library_target_function: ClassVar[Callable[..., th.Tensor]] = staticmethod(discrete_library_sf_targets)
    pairs_psi: ClassVar[Callable[..., th.Tensor]] = staticmethod(_pairs_psi)

    def __init__(
        self,
        policy: str | type[CPeSFADiscretePolicy],
        env: GymEnv | str | None,
        task: object | None = None,
        sf_loss: SFLoss = "both",
        actor_chi_grad: bool = False,
        target_entropy_ratio: float = 0.98,
        library_size: int = 16,
        library_snapshot_freq: int = 0,
        library_training: bool = True,
        library_batch: int = 1,
        library_train_freq: int = 1,
        gpi_collect_steps: int = 0,
        compile_update: bool | str = "auto",
        learning_rate: float = 1e-3,
        batch_size: int = 128,
        ent_coef: str | float = "auto",
        target_entropy: str | float = "auto",
        target_update_interval: int = 1,
        _init_setup_model: bool = True,
        **kwargs: Any,
    ) -> None:
        # Not SAC.__init__: it passes supported_action_spaces=(spaces.Box,) to OffPolicyAlgorithm,
        # which then refuses a Discrete action space, and it only adds the attributes set below.
        OffPolicyAlgorithm.__init__(
            self,
            policy,
            env,  # type: ignore[arg-type]
            learning_rate,
            batch_size=batch_size,
            sde_support=False,
            supported_action_spaces=(spaces.Discrete,),
            support_multi_env=True,
            **self._sb3_kwargs(kwargs),
        )
        self.target_entropy = target_entropy
        self.log_ent_coef = None
        self.ent_coef = ent_coef
        self.target_update_interval = target_update_interval
        self.ent_coef_optimizer = None
        self.target_entropy_ratio = target_entropy_ratio
        self._init_options(
            sf_loss, actor_chi_grad, False, compile_update,
            library_size, library_snapshot_freq, library_training, library_batch, library_train_freq,
            gpi_collect_steps,
        )  # fmt: skip
        self._finish_init(task, _init_setup_model)

    def _resolve_hyperparameters(self) -> None:
        if self.target_entropy == "auto":
            # A fraction of the maximum entropy log|A| (SAC's "auto" is -dim(A), for Box actions).
            self.target_entropy = float(self.target_entropy_ratio) * float(np.log(self.action_space.n))

    def _compile_refusal(self) -> str | None:
        if self.actor_chi_grad:
            return "actor_chi_grad differentiates the actor through its own representation"
        return super()._compile_refusal()  # the optimizers

    def _policy_noise(self, rows: int) -> th.Tensor | None:
        return None  # the expectations over actions are exact: nothing is drawn

    def _next_policy(self, obs: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        return self.actor.action_probs(obs)

    # --- the policy library ----------------------------------------------------------------------

    def _policies_psi(self, obs: PyTorchObs, actions: th.Tensor | None, current: bool) -> th.Tensor:
        """ψ of every library policy (and the current one), all actions: (P, batch, heads, |A|, d+1)."""
        return self.critic.all_actions(obs, self.library.chis(self.critic, current=current))

    def _gpi_actions(
        self, obs: th.Tensor, w_bar: th.Tensor, deterministic: bool, spread: float = 0.0
    ) -> th.Tensor:
        # ``spread`` is 0 here (PolicyLibrary.gpi_predict refuses it for discrete actions).
        if deterministic:  # every action is a candidate: argmax_a max_j Q_j(s, a)
            q = self._policies_psi(obs, None, current=True) @ w_bar  # (J, n, heads, |A|)
            return q.min(dim=2).values.max(dim=0).values.argmax(dim=1)
        return self.library.gpi_choose(obs, self.library.candidates(obs, deterministic=False), w_bar)

    # --- diagnostics ----------------------------------------------------------------------------

    def _psi_all_actions(self, obs: PyTorchObs) -> th.Tensor:
        return self.critic.all_actions(obs, self.critic.represent(self._actor_layers))  # (n, heads, |A|, d+1)

    def successor_features(self, obs: np.ndarray, actions: np.ndarray | None = None) -> np.ndarray:
        """
        ψ of the model at the given states, for all actions or the given ones.

        :param obs: Observations, shape ``(n, *obs_shape)`` (or one observation).
        :param actions: Action indices, shape (n,) (or ``None`` for all actions).
        :return: ψ, shape (n, n_critics, n_actions, d+1), or (n, n_critics, d+1) at ``actions``.
        """
        return discrete_successor_features(self, self._psi_all_actions, obs, actions)

    def q_values(
        self, obs: np.ndarray, actions: np.ndarray | None = None, w: object | None = None
    ) -> np.ndarray:
        """
        Soft Q-values ψᵀ[w, 1] of every head.

        :param obs: Observations, shape ``(n, *obs_shape)``.
        :param actions: Action indices, shape (n,), or ``None`` for all actions.
        :param w: Task weights (default: the current task).
        :return: Q, shape (n, n_critics, n_actions), or (n, n_critics) at ``actions``.
        """
        return self.successor_features(obs, actions) @ self._q_weights(w)

    def action_probabilities(self, obs: np.ndarray) -> np.ndarray:
        """
        ``π(·|s)`` of the actor.

        :param obs: Observations, shape ``(n, *obs_shape)`` (or one observation).
        :return: Probabilities, shape (n, n_actions).
        """
        obs_tensor, _ = self.policy.obs_to_tensor(obs)
        with th.no_grad():
            probs, _ = self.actor.action_probs(obs_tensor)
        return probs.cpu().numpy()
