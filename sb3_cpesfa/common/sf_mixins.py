"""Mixins shared by the package's SB3 algorithms: φ-buffer setup, the soft SF critic, discrete queries."""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any, ClassVar, TypeVar

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import MaybeCallback, PyTorchObs
from stable_baselines3.common.vec_env import VecNormalize

from sb3_cpesfa.common.buffers import (
    PhiReplayBuffer,
    PhiReplayBufferSamples,
    n_step_buffer_set_up,
    phi_buffer_setup,
)
from sb3_cpesfa.common.encoders import linear_layers
from sb3_cpesfa.common.safety import check_finite
from sb3_cpesfa.common.sf_losses import (
    SFLoss,
    clip_phi_part,
    entropy_coef_loss,
    library_td_loss,
    sf_loss_metric,
    sf_td_loss,
)
from sb3_cpesfa.common.signatures import check_keywords
from sb3_cpesfa.common.task_models import SFTaskModelMixin
from sb3_cpesfa.common.utils import polyak_update
from sb3_cpesfa.common.value_ranges import check_value_ranges
from sb3_cpesfa.tasks import validate_task

if TYPE_CHECKING:
    from sb3_cpesfa.cpesfa_sac.policies import SFCritic

SelfSFModel = TypeVar("SelfSFModel", bound="SFOffPolicyMixin")


class SFOffPolicyMixin(SFTaskModelMixin):
    """
    Set-up shared by the package's off-policy algorithms (put it before the SB3 algorithm in the
    bases): ``feature_dim`` is read from the env and given to the policy and the
    :class:`~sb3_cpesfa.common.buffers.PhiReplayBuffer`; the first task (``self._initial_task``,
    set by ``__init__``) is applied once the policy exists; a loaded replay buffer is relabelled.
    """

    policy_kwargs: dict[str, Any]
    replay_buffer_kwargs: dict[str, Any]
    replay_buffer_class: type[ReplayBuffer] | None
    gamma: float
    _initial_task: object | None
    #: Whether the algorithm's TD targets take n-step samples (SB3's ``n_steps`` > 1: the φ buffer
    #: becomes an :class:`~sb3_cpesfa.common.buffers.NStepPhiReplayBuffer`, the targets bootstrap with
    #: each sample's ``discounts``).
    supports_n_steps: ClassVar[bool] = False

    def _sb3_kwargs(self, kwargs: dict[str, Any]) -> dict[str, Any]:
        """
        The SB3 constructor's arguments of a package algorithm: the caller's, with a
        :class:`~sb3_cpesfa.common.buffers.PhiReplayBuffer` unless another buffer class is given
        (then :meth:`_setup_model` checks that it is one). The model is set up by
        :meth:`_finish_init` once the subclass's attributes exist (pass SB3 ``_init_setup_model=False``).

        :param kwargs: The caller's keyword arguments for the SB3 algorithm. Its ``policy_kwargs`` is
            copied: SB3's SAC writes ``use_sde`` into the dict it is given, which would then reach
            another model built from the same dict.
        :raises TypeError: for a keyword that neither the algorithm nor SB3's takes (naming the
            algorithm, not SB3's class).
        """
        check_keywords(type(self), kwargs)
        policy_kwargs = kwargs.get("policy_kwargs")
        copied = {} if policy_kwargs is None else {"policy_kwargs": dict(policy_kwargs)}
        return {"replay_buffer_class": PhiReplayBuffer, **kwargs, **copied}

    def _finish_init(self, task: object | None, init_setup_model: bool) -> None:
        """
        The end of a package algorithm's constructor: remember the first task and set up the model.

        :param task: First task weights (default: the env's current task).
        :param init_setup_model: Whether to build the networks now (SB3's ``_init_setup_model``).
        """
        self._initial_task = task
        if init_setup_model:
            self._setup_model()

    def _setup_model(self) -> None:
        check_value_ranges(self)
        n_steps = getattr(self, "n_steps", 1)
        if n_steps != 1 and not self.supports_n_steps:
            raise ValueError(f"{type(self).__name__} does not support n-step returns (n_steps must be 1).")
        initial_task = getattr(self, "_initial_task", None)
        self._setup_feature_dim()
        buffer_class = self.replay_buffer_class
        if buffer_class is None or not issubclass(buffer_class, PhiReplayBuffer):
            raise ValueError(
                f"{type(self).__name__} needs a PhiReplayBuffer as replay_buffer_class, got {buffer_class}."
            )
        # Copies: SB3 keeps the caller's dicts by reference, and we must not write into them.
        self.policy_kwargs = {**self.policy_kwargs, "feature_dim": self.feature_dim}
        self.replay_buffer_class, self.replay_buffer_kwargs = phi_buffer_setup(
            buffer_class, {**self.replay_buffer_kwargs, "feature_dim": self.feature_dim}, n_steps, self.gamma
        )
        with n_step_buffer_set_up():
            super()._setup_model()  # type: ignore[misc]
        self._setup_task(initial_task)
        self._initial_task = None
        self._record_algorithm_class()

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "_initial_task"]  # type: ignore[misc]

    def _bootstrap_discount(self, data: PhiReplayBufferSamples) -> th.Tensor | float:
        """
        The factor of the bootstrapped term of a sample's TD target: ``gamma``, or ``gamma^m`` of each
        n-step sample (its ``discounts``, shape (batch, 1)).

        :param data: A replay sample.
        """
        return self.gamma if data.discounts is None else data.discounts

    def load_replay_buffer(self, path: Any, truncate_last_traj: bool = True) -> None:
        """
        Load a replay buffer (see SB3) and relabel it for the model's current task.

        :param path: Path of the pickled buffer.
        :param truncate_last_traj: See SB3's ``OffPolicyAlgorithm.load_replay_buffer``.
        """
        super().load_replay_buffer(path, truncate_last_traj)  # type: ignore[misc]
        if not isinstance(self.replay_buffer, PhiReplayBuffer):
            raise ValueError(f"{path} holds a {type(self.replay_buffer).__name__}, not a PhiReplayBuffer.")
        self.replay_buffer.set_task(self.task)

    def learn(
        self: SelfSFModel,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int = 4,
        tb_log_name: str | None = None,
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfSFModel:
        """
        SB3's ``learn``; the TensorBoard run is named after the class unless ``tb_log_name`` is given.

        :param total_timesteps: Env steps to train for.
        :param callback: Callback(s) called at every step.
        :param log_interval: Episodes between two logs.
        :param tb_log_name: Name of the TensorBoard run (default: the class name).
        :param reset_num_timesteps: Whether to reset the step counter.
        :param progress_bar: Show a progress bar.
        :return: The trained model.
        """
        return super().learn(  # type: ignore[misc]
            total_timesteps=total_timesteps,
            callback=callback,
            log_interval=log_interval,
            tb_log_name=type(self).__name__ if tb_log_name is None else tb_log_name,
            reset_num_timesteps=reset_num_timesteps,
            progress_bar=progress_bar,
        )

    def _q_weights(self, w: object | None) -> np.ndarray:
        """
        The vector that ψ is dotted with to give Q under a task.

        :param w: Task weights (default: the current task).
        :return: w, shape (feature_dim,).
        """
        return self.task if w is None else validate_task(w, self.feature_dim)


class SoftSFMixin(SFOffPolicyMixin):
    """
    The soft successor-feature critic shared by CPeSFA-SAC and CPeSFA-Discrete (docs/algorithm.md):
    ψ ∈ R^(d+1) whose last component is the discounted entropy bonus, so the soft Q-value is ψᵀw̄ with
    w̄ = [w, 1] (cached as ``_task_bar``); SAC's entropy-coefficient step; the loss selected by
    ``sf_loss``; the targets clipped with ``clip_psi_targets``; the training loop around
    :meth:`_gradient_step`. The host is an SB3 ``SAC``.

    The critic and entropy-coefficient losses are checked before their backward pass, the actor loss
    right after its gradient step (:func:`~sb3_cpesfa.common.safety.check_finite`): a NaN or infinity
    raises :class:`~sb3_cpesfa.common.safety.NonFiniteError` naming it and the env step, before the
    next sampling from the actor could fail on it.
    """

    sf_loss: SFLoss
    #: Clip ψ's TD targets to the range of discounted sums of the φ seen (see :meth:`_clip_psi_target`);
    #: an option of CPeSFA-SAC (on there by default), off for a host that does not set it.
    clip_psi_targets: bool = False
    gamma: float
    device: th.device
    tau: float
    target_update_interval: int
    actor: Any  # SB3's SAC actor, or a discrete actor
    critic: SFCritic
    critic_target: SFCritic
    policy: Any
    replay_buffer: PhiReplayBuffer
    ent_coef_optimizer: th.optim.Adam | None
    log_ent_coef: th.Tensor | None
    ent_coef_tensor: th.Tensor
    target_entropy: float | str
    batch_norm_stats: list[th.Tensor]
    batch_norm_stats_target: list[th.Tensor]
    _vec_normalize_env: VecNormalize | None
    _n_updates: int
    logger: Any
    _task_bar: th.Tensor
    _loss_metrics: dict[str, th.Tensor]
    _critic_trained_params: list[th.Tensor]

    def _create_aliases(self) -> None:
        super()._create_aliases()  # type: ignore[misc]
        # The layers χπ encodes, looked up once: the encoder reads their current parameters each call.
        self._actor_layers = linear_layers(self.actor)
        self._critic_params = list(self.critic.parameters())
        self._critic_target_params = list(self.critic_target.parameters())
        # What the critic's optimizer trains (not a features extractor shared with the actor).
        groups = self.critic.optimizer.param_groups
        self._critic_trained_params = [p for group in groups for p in group["params"]]

    def _on_task_changed(self) -> None:
        # w̄ = [w, 1]: the last ψ component is the discounted entropy bonus.
        self._task_bar = th.as_tensor(np.append(self.task, 1.0), dtype=th.float32, device=self.device)
        self._loss_metrics = {}  # M of each sf_loss for this task, built when first used

    def _excluded_save_params(self) -> list[str]:
        return [
            *super()._excluded_save_params(),
            "_task_bar",
            "_loss_metrics",
            "_actor_layers",
            "_critic_params",
            "_critic_target_params",
            "_critic_trained_params",
            "_psi_target_bounds",
        ]

    def _q_weights(self, w: object | None) -> np.ndarray:
        return np.append(super()._q_weights(w), 1.0)  # w̄ = [w, 1]

    def _entropy_coef(self, log_prob: th.Tensor, ent_coef_losses: list[float]) -> th.Tensor:
        """
        SAC's entropy coefficient for this gradient step, optimised first when it is learned.

        :param log_prob: log π(a|s) of the sampled states, shape (batch, 1) (discrete SAC: its
            expectation under π, i.e. minus the entropy).
        :param ent_coef_losses: Where the entropy-coefficient loss is logged.
        :return: α.
        """
        if self.ent_coef_optimizer is None or self.log_ent_coef is None:
            return self.ent_coef_tensor
        ent_coef = th.exp(self.log_ent_coef.detach())
        assert isinstance(self.target_entropy, float)
        ent_coef_loss = entropy_coef_loss(self.log_ent_coef, log_prob, self.target_entropy)
        value = ent_coef_loss.item()
        check_finite(value, "entropy coefficient loss", int(getattr(self, "num_timesteps", 0)))
        ent_coef_losses.append(value)
        self.ent_coef_optimizer.zero_grad()
        ent_coef_loss.backward()
        self.ent_coef_optimizer.step()
        return ent_coef

    def _clip_psi_target(self, target: th.Tensor) -> th.Tensor:
        """
        With ``clip_psi_targets``, the TD target's φ part clipped to what a discounted sum of the φ
        seen so far can reach: component i to ``[min(m_i, m_i / (1 - γ)), max(M_i, M_i / (1 - γ))]``,
        m_i and M_i the smallest and largest φ_i in the replay buffer (a sum that ends after one step
        is φ itself). The entropy part is left as it is. Without the option, or before any
        transition, the target unchanged.

        :param target: y, shape (..., d+1).
        :return: The clipped y.
        """
        return clip_phi_part(target, self._psi_target_bounds_now(target.device, target.dtype))

    def _psi_target_bounds_now(self, device: th.device, dtype: th.dtype) -> th.Tensor | None:
        """
        The bounds :meth:`_clip_psi_target` clips the φ part to, shape (2, d): lows, highs; ``None``
        without ``clip_psi_targets`` or before any transition. Cached until the buffer's φ range changes.

        :param device: The targets' device.
        :param dtype: The targets' dtype.
        """
        if not self.clip_psi_targets:
            return None
        buffer = self.replay_buffer
        low, high = buffer.phi_range()
        key = (buffer, buffer.phi_range_version, self.gamma, device, dtype)  # the buffer held, not its id:
        cached = getattr(self, "_psi_target_bounds", None)  # a replaced one never matches
        if cached is None or cached[0] != key:  # the range changes rarely once the data has spread
            if not np.isfinite(low).all():
                return None
            scale = 1.0 / (1.0 - self.gamma)
            limits = np.stack([np.minimum(low, low * scale), np.maximum(high, high * scale)])
            cached = (key, th.as_tensor(limits, device=device, dtype=dtype))
            self._psi_target_bounds = cached
        return cached[1]

    def _loss_metric(self) -> th.Tensor:
        """M of ``sf_loss`` for the current task (:func:`sf_loss_metric`), built once per task."""
        metric = self._loss_metrics.get(self.sf_loss)
        if metric is None:
            metric = self._loss_metrics[self.sf_loss] = sf_loss_metric(self.sf_loss, self._task_bar)
        return metric

    def sf_critic_loss(self, psi: th.Tensor, target: th.Tensor) -> th.Tensor:
        """
        The critic loss selected by ``sf_loss``, summed over heads (as SAC's critic loss).

        :param psi: ψ of the sampled pairs, shape (batch, n_critics, d+1).
        :param target: y, shape (batch, d+1).
        :return: The scalar loss.
        :raises NonFiniteError: if it is not finite.
        """
        loss = sf_td_loss(psi, target, self._loss_metric())
        check_finite(loss.item(), "critic loss", int(getattr(self, "num_timesteps", 0)))
        return loss

    def _library_fit(
        self, data: PhiReplayBufferSamples, ent_coef: th.Tensor, rows: th.Tensor | None
    ) -> tuple[th.Tensor, th.Tensor] | None:
        """
        What keeps ψ right for the policy library's χ this gradient step (``None``: nothing). A model
        with a policy library overrides it.

        :param data: A replay sample.
        :param ent_coef: The entropy coefficient α.
        :param rows: The current actor's encoder input (:meth:`SFCritic.actor_rows`).
        :return: χ of the k library policies to fit and, last, of the current actor, shape
            (k + 1, repr_dim), with the library policies' TD targets, shape (k, batch, d+1).
        """
        return None

    def _pairs_psi(self, data: PhiReplayBufferSamples, chi: th.Tensor | None) -> th.Tensor:
        """
        ψ of the sampled state-action pairs under one policy's χ, shape (batch, n_critics, d+1), or
        under P policies' χ (shape (P, repr_dim)), shape (P, batch, n_critics, d+1).

        :param data: A replay sample.
        :param chi: χ of the policy or policies.
        """
        return self.critic(data.observations, data.actions, chi)

    def _critic_step(
        self,
        data: PhiReplayBufferSamples,
        ent_coef: th.Tensor,
        target_of: Callable[[th.Tensor | None], th.Tensor],
    ) -> tuple[th.Tensor, th.Tensor | None]:
        """
        One update of the critic and its policy encoder (paper eq. 10: the encoder learns end to end
        through the critic loss), with the library's loss when there is one: then the current actor
        and the library policies go through the encoder and the critic in one batched pass, and the
        loss is the current actor's plus the library's (:func:`library_td_loss`).

        :param data: A replay sample.
        :param ent_coef: The entropy coefficient α.
        :param target_of: The TD target y given the actor's encoder input (built once here: the
            target and the online encoder read the same actor).
        :return: The critic loss and this step's χπ (before the encoder's update; ``None`` without a
            policy representation).
        """
        rows = self.critic.actor_rows(self._actor_layers)
        target = target_of(rows)
        library = self._library_fit(data, ent_coef, rows)
        if library is None:
            chi = self.critic.represent(self._actor_layers, rows=rows)
            critic_loss = self.sf_critic_loss(self._pairs_psi(data, chi), target)
        else:
            chis, library_targets = library
            psi = self._pairs_psi(data, chis)  # (k + 1, batch, n_critics, d+1)
            chi = chis[-1]
            critic_loss = self.sf_critic_loss(psi[-1], target) + library_td_loss(psi[:-1], library_targets)
        self.critic.optimizer.zero_grad()
        critic_loss.backward()
        self.critic.optimizer.step()
        return critic_loss, chi

    def _gradient_step(
        self, data: PhiReplayBufferSamples, ent_coef_losses: list[float]
    ) -> tuple[float, float, float]:
        """
        One update of the entropy coefficient, the critic (with its policy encoder) and the actor.

        :param data: A replay sample.
        :param ent_coef_losses: Where :meth:`_entropy_coef` logs its loss.
        :return: α, the critic loss and the actor loss.
        """
        raise NotImplementedError

    def train(self, gradient_steps: int, batch_size: int = 64) -> None:
        self.policy.set_training_mode(True)
        optimizers = [self.actor.optimizer, self.critic.optimizer]
        if self.ent_coef_optimizer is not None:
            optimizers.append(self.ent_coef_optimizer)
        self._update_learning_rate(optimizers)  # type: ignore[attr-defined]

        ent_coef_losses: list[float] = []
        ent_coefs: list[float] = []
        actor_losses: list[float] = []
        critic_losses: list[float] = []
        for gradient_step in range(gradient_steps):
            data = self.replay_buffer.sample(batch_size, env=self._vec_normalize_env)
            assert isinstance(data, PhiReplayBufferSamples)
            ent_coef, critic_loss, actor_loss = self._gradient_step(data, ent_coef_losses)
            check_finite(actor_loss, "actor loss", int(getattr(self, "num_timesteps", 0)))
            ent_coefs.append(ent_coef)
            critic_losses.append(critic_loss)
            actor_losses.append(actor_loss)
            if gradient_step % self.target_update_interval == 0:
                # The target critic holds the target encoder, so this is also θp⁻ ← τθp + (1-τ)θp⁻.
                polyak_update(self._critic_params, self._critic_target_params, self.tau)
                polyak_update(self.batch_norm_stats, self.batch_norm_stats_target, 1.0)

        self._n_updates += gradient_steps
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self.logger.record("train/ent_coef", np.mean(ent_coefs))
        self.logger.record("train/actor_loss", np.mean(actor_losses))
        self.logger.record("train/critic_loss", np.mean(critic_losses))
        if ent_coef_losses:
            self.logger.record("train/ent_coef_loss", np.mean(ent_coef_losses))


class DiscreteSFMixin(SFOffPolicyMixin):
    """
    ``successor_features`` and ``q_values`` of a model with a ``Discrete`` action space, from
    :meth:`_psi_all_actions` (ψ of every head and action). Every discrete model answers the same way:
    Q of all actions per head, shape (n, n_heads, n_actions), or per head at given actions, (n, n_heads).
    """

    action_space_types = (spaces.Discrete,)
    policy: BasePolicy
    action_space: spaces.Space

    def _psi_all_actions(self, obs: PyTorchObs) -> th.Tensor:
        """
        :param obs: Observations as a tensor, batch first.
        :return: ψ of every head and action, shape (n, n_heads, n_actions, dim).
        """
        raise NotImplementedError

    def successor_features(self, obs: np.ndarray, actions: np.ndarray | None = None) -> np.ndarray:
        """
        ψ of the model at the given states, for all actions or the given ones.

        :param obs: Observations, shape (n, *obs_shape) (or one observation).
        :param actions: Action indices, shape (n,) (or ``None`` for all actions).
        :return: ψ, shape (n, n_heads, n_actions, dim), or (n, n_heads, dim) at ``actions``.
        """
        obs_tensor, _ = self.policy.obs_to_tensor(obs)
        with th.no_grad():
            psi = self._psi_all_actions(obs_tensor).cpu().numpy()
        if actions is None:
            return psi
        assert isinstance(self.action_space, spaces.Discrete)
        n_actions = int(self.action_space.n)
        acts = np.asarray(actions)
        if acts.size != len(psi) or not np.issubdtype(acts.dtype, np.integer):
            raise ValueError(f"Expected {len(psi)} integer actions (shape ({len(psi)},)), got {acts!r}.")
        acts = acts.reshape(-1)
        if acts.min() < 0 or acts.max() >= n_actions:
            raise ValueError(f"Actions must lie in 0..{n_actions - 1}, got {acts.tolist()}.")
        return psi[np.arange(len(psi)), :, acts]

    def q_values(
        self, obs: np.ndarray, actions: np.ndarray | None = None, w: object | None = None
    ) -> np.ndarray:
        """
        Q-values ψᵀw (soft Q ψᵀ[w, 1] for discrete SAC) of every head.

        :param obs: Observations, shape (n, *obs_shape).
        :param actions: Action indices, shape (n,), or ``None`` for all actions.
        :param w: Task weights (default: the current task).
        :return: Q, shape (n, n_heads, n_actions), or (n, n_heads) at ``actions``.
        """
        return self.successor_features(obs, actions) @ self._q_weights(w)
