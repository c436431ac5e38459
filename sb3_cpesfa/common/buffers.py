"""A replay buffer that stores the features φ and relabels rewards for the current task."""

from __future__ import annotations

import contextlib
import warnings
from collections.abc import Iterator
from typing import Any, NamedTuple

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.buffers import NStepReplayBuffer, ReplayBuffer
from stable_baselines3.common.vec_env import VecNormalize

from sb3_cpesfa.common.utils import warn_renamed
from sb3_cpesfa.tasks import format_task, validate_task


class EnvContractError(ValueError):
    """An env broke the SF task contract while training: no ``info["phi"]``, one of the wrong shape or
    not finite, or a reward that is not ``φᵀw`` at the first step its buffer stored."""


class EnvContractWarning(UserWarning):
    """An env's reward was not ``φᵀw`` at a step after its first ones matched (the run goes on)."""


#: How far a reward may be from ``φᵀw``, relative to ``1 + Σ|φ_i w_i|``: the rounding of float32 φ and
#: rewards, not another reward.
REWARD_TOLERANCE = 1e-4


def reward_mismatch(
    rewards: np.ndarray, phi: np.ndarray, task: np.ndarray, previous: np.ndarray | None = None
) -> tuple[int, float, float] | None:
    """
    The first env whose reward is not ``φᵀw`` (beyond :data:`REWARD_TOLERANCE`).

    :param rewards: The rewards of one step, shape (n_envs,).
    :param phi: Their features, shape (n_envs, phi_dim).
    :param task: The task w.
    :param previous: The task before a switch made at this step (its reward is the task's before the
        switch): a reward that is ``φᵀw`` of either task matches.
    :return: ``(env index, reward, φᵀw)`` of the first env whose reward matches neither, ``None`` if
        every one matches.
    """
    features = phi.astype(np.float64)
    expected = np.full(len(features), np.nan)
    bad = np.ones(len(features), dtype=bool)
    for w in (task, previous):
        if w is None:
            continue
        weights = np.asarray(w, dtype=np.float64)
        value = features @ weights
        matches = np.abs(rewards - value) <= REWARD_TOLERANCE * (1.0 + np.abs(features) @ np.abs(weights))
        expected = np.where(np.isnan(expected), value, expected)
        bad &= ~matches
    if not bad.any():
        return None
    k = int(np.flatnonzero(bad)[0])
    return k, float(rewards[k]), float(expected[k])


class PhiReplayBufferSamples(NamedTuple):
    """SB3's replay samples plus the features: ``rewards == phis @ w`` for the buffer's current task."""

    observations: th.Tensor
    actions: th.Tensor
    next_observations: th.Tensor
    dones: th.Tensor
    rewards: th.Tensor  # (batch, 1)
    phis: th.Tensor  # (batch, phi_dim)
    discounts: th.Tensor | None = None


class PhiReplayBuffer(ReplayBuffer):
    """
    SB3's :class:`~stable_baselines3.common.buffers.ReplayBuffer` that also stores ``info["phi"]`` of
    every transition and, at sampling time, recomputes the rewards as ``phi @ w`` for its *current*
    task ``w``: after a task switch all old data serves the new task (docs/algorithm.md).

    Rewards are not normalised by a ``VecNormalize`` env (they are recomputed from φ; the package's
    algorithms refuse a ``VecNormalize`` with ``norm_reward=True``). A non-finite φ is refused when it
    is added (``ValueError``), before anything of that step is stored.

    With :attr:`check_rewards` (set by :func:`~sb3_cpesfa.common.task_models.broadcast_task`, which
    gives the envs the buffer's task) each added reward must be ``φᵀw``, the SF task contract, since
    the algorithms learn from ``φᵀw`` alone: a reward that is not, at the first step the buffer stores,
    is an :class:`EnvContractError` (nothing of that step is stored); at a later step it is an
    :class:`EnvContractWarning`, once. At the step of a task switch (``set_task`` between the env's
    step and ``add``) the reward may be ``φᵀw`` of the task before.

    :param buffer_size: Max number of transitions.
    :param observation_space: Observation space.
    :param action_space: Action space.
    :param phi_dim: Length d of φ and of the task weights.
    :param task: Initial task weights (default: zeros, set later with :meth:`set_task`).
    :param device: PyTorch device of the sampled tensors.
    :param n_envs: Number of parallel envs.
    :param kwargs: Passed to :class:`~stable_baselines3.common.buffers.ReplayBuffer`.
    """

    def __init__(
        self,
        buffer_size: int,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        phi_dim: int | None = None,
        task: object | None = None,
        device: th.device | str = "auto",
        n_envs: int = 1,
        **kwargs: Any,
    ) -> None:
        if "feature_dim" in kwargs:  # its former name
            warn_renamed("feature_dim", "phi_dim")
            phi_dim = kwargs.pop("feature_dim") if phi_dim is None else phi_dim
        super().__init__(buffer_size, observation_space, action_space, device=device, n_envs=n_envs, **kwargs)
        if not isinstance(phi_dim, int) or phi_dim < 1:
            raise ValueError(f"phi_dim must be a positive int, got {phi_dim!r}.")
        self.phi_dim = phi_dim
        self.phis = np.zeros((self.buffer_size, self.n_envs, phi_dim), dtype=np.float32)
        self.phi_low = np.full(phi_dim, np.inf, dtype=np.float32)
        self.phi_high = np.full(phi_dim, -np.inf, dtype=np.float32)
        self.phi_range_version = 0
        self.task = np.zeros(phi_dim, dtype=np.float32)
        #: Whether :meth:`add` checks the rewards against ``φᵀw`` (the envs are on this buffer's task).
        self.check_rewards = False
        self._task_at_last_add: np.ndarray | None = None
        self._rewards_matched = False  # a step whose rewards matched was stored
        self._reward_warned = False
        if task is not None:
            self.set_task(task)

    def __setstate__(self, state: dict[str, Any]) -> None:
        # A buffer pickled while d was named ``feature_dim`` loads with today's name.
        if "feature_dim" in state and "phi_dim" not in state:
            state["phi_dim"] = state.pop("feature_dim")
        self.__dict__.update(state)

    def set_task(self, w: object) -> None:
        """
        Set the task used to relabel sampled rewards.

        :param w: Task weights, shape (phi_dim,).
        """
        self.task = validate_task(w, self.phi_dim).astype(np.float32)

    def add(
        self,
        obs: np.ndarray,
        next_obs: np.ndarray,
        action: np.ndarray,
        reward: np.ndarray,
        done: np.ndarray,
        infos: list[dict[str, Any]],
    ) -> None:
        try:
            phi = np.stack([np.asarray(info["phi"], dtype=np.float32) for info in infos])
        except KeyError as err:
            raise EnvContractError(
                "The env reports no info['phi']: PhiReplayBuffer needs a successor-feature task env "
                "(see sb3_cpesfa.envs.core), or wrap an MO-Gymnasium env with MOTaskWrapper."
            ) from err
        if phi.shape != (self.n_envs, self.phi_dim):
            raise EnvContractError(f"info['phi'] must have shape ({self.phi_dim},), got {phi.shape[1:]}.")
        if not np.isfinite(phi).all():  # (once per env step: the env index only when it fails)
            k = int(np.flatnonzero(~np.isfinite(phi).all(axis=1))[0])
            raise EnvContractError(
                f"The env reported a non-finite info['phi'] (env {k}: {phi[k].tolist()}): successor "
                "features must be finite numbers; check how the env computes them."
            )
        if getattr(self, "check_rewards", False):
            self._check_rewards(np.asarray(reward, dtype=np.float64).reshape(-1), phi)
        self.phis[self.pos] = phi  # written before super().add() advances self.pos
        low, high = self.phi_range()
        phi_low, phi_high = phi.min(axis=0), phi.max(axis=0)
        if (phi_low < low).any() or (phi_high > high).any():
            np.minimum(low, phi_low, out=low)
            np.maximum(high, phi_high, out=high)
            self.phi_range_version += 1
        super().add(obs, next_obs, action, reward, done, infos)

    def _check_rewards(self, rewards: np.ndarray, phi: np.ndarray) -> None:
        """
        Check one step's rewards against ``φᵀw`` (:func:`reward_mismatch`).

        :param rewards: The rewards, shape (n_envs,).
        :param phi: The features, shape (n_envs, phi_dim).
        :raises EnvContractError: for a mismatch before any step matched.
        """
        previous = getattr(self, "_task_at_last_add", None)
        self._task_at_last_add = self.task
        if rewards.shape != (self.n_envs,):
            return
        found = reward_mismatch(rewards, phi, self.task, None if previous is self.task else previous)
        if found is None:
            self._rewards_matched = True
            return
        k, reward, expected = found
        what = (
            f"env {k} returned {reward:.6g} where φᵀw = {expected:.6g} (off by {reward - expected:+.6g}; "
            f"w = {format_task(self.task)})"
        )
        if not getattr(self, "_rewards_matched", False):
            raise EnvContractError(
                f"The env's reward is not φᵀw (the SF task contract of sb3_cpesfa.envs.core): {what}. The "
                "successor-feature algorithms learn from φᵀw alone, so they would train for another reward "
                "than the env's: make the reward float(info['phi'] @ w) (SFTaskMixin.sf_reward), or put "
                "what it adds into φ."
            )
        if not getattr(self, "_reward_warned", False):
            self._reward_warned = True
            warnings.warn(
                EnvContractWarning(
                    f"The env's reward is not φᵀw any more (it was at first): {what}. The "
                    "successor-feature algorithms learn from φᵀw alone, so what the reward adds is not "
                    "learnt. Reported once."
                ),
                stacklevel=3,
            )

    def phi_range(self) -> tuple[np.ndarray, np.ndarray]:
        """
        The smallest and the largest value of each φ component added so far (``inf`` and ``-inf``
        before the first transition); overwritten transitions still count.

        :return: ``(low, high)``, each of shape (phi_dim,), updated in place by :meth:`add`, which
            counts the changes in ``phi_range_version``.
        """
        if not hasattr(self, "phi_low"):  # a buffer saved before the range was kept: from what it holds
            filled = self.phis[: self.buffer_size if self.full else self.pos].reshape(-1, self.phi_dim)
            empty = len(filled) == 0
            self.phi_low = np.full(self.phi_dim, np.inf, np.float32) if empty else filled.min(axis=0)
            self.phi_high = np.full(self.phi_dim, -np.inf, np.float32) if empty else filled.max(axis=0)
            self.phi_range_version = 0
        return self.phi_low, self.phi_high

    def _sample_phis(
        self, batch_inds: np.ndarray, env_indices: np.ndarray | int, discounts: th.Tensor | None
    ) -> np.ndarray:
        """
        The features of the sampled transitions.

        :param batch_inds: The sampled buffer positions.
        :param env_indices: Their env indices.
        :param discounts: The bootstrap discounts of SB3's sample (``None`` for one-step samples).
        :return: φ, shape (batch, phi_dim).
        """
        return self.phis[batch_inds, env_indices]

    def _get_samples(self, batch_inds: np.ndarray, env: VecNormalize | None = None) -> PhiReplayBufferSamples:  # type: ignore[override]
        if self.n_envs == 1:
            samples = super()._get_samples(batch_inds, env)
            env_indices: np.ndarray | int = 0
        else:
            # SB3 draws the env index of each sample from the global numpy RNG as its first random
            # call; replaying that draw from the state before it gives the same indices, so φ lines up
            # with the rest of the sample without copying SB3's sampling code (tests check it).
            before = np.random.get_state()
            samples = super()._get_samples(batch_inds, env)
            after = np.random.get_state()
            np.random.set_state(before)
            env_indices = np.random.randint(0, high=self.n_envs, size=(len(batch_inds),))
            np.random.set_state(after)
        phis = self._sample_phis(batch_inds, env_indices, samples.discounts)
        rewards = (phis @ self.task).reshape(-1, 1)
        return PhiReplayBufferSamples(
            observations=samples.observations,
            actions=samples.actions,
            next_observations=samples.next_observations,
            dones=samples.dones,
            rewards=self.to_torch(rewards),
            phis=self.to_torch(phis),
            discounts=samples.discounts,
        )


class NStepPhiReplayBuffer(PhiReplayBuffer, NStepReplayBuffer):  # type: ignore[misc]  # PhiReplayBufferSamples
    """
    The :class:`PhiReplayBuffer` with n-step returns, on SB3's
    :class:`~stable_baselines3.common.buffers.NStepReplayBuffer`: a sample's φ is the discounted sum
    ``sum_{k<m} gamma^k phi_{t+k}`` over the ``m <= n_steps`` transitions up to the episode's end (SB3
    stops a sum at a termination, a time-limit truncation and the newest transition), its reward that
    sum's ``@ w`` for the current task, its next observation and ``done`` those of transition
    ``t + m - 1``, and ``discounts`` the bootstrap factor ``gamma^m``. The successor-feature TD target
    is then ``phi_n + discounts (1 - done) psi(s_{t+m}, a')`` (uncorrected n-step, as SB3's SAC with
    ``n_steps``). ``m`` is read back from SB3's ``discounts``, so ``gamma`` must be in (0, 1).

    :param args: As :class:`PhiReplayBuffer`.
    :param n_steps: The most transitions a return sums.
    :param gamma: The discount factor (the algorithm's).
    :param kwargs: As :class:`PhiReplayBuffer`.
    """

    def __init__(self, *args: Any, n_steps: int = 3, gamma: float = 0.99, **kwargs: Any) -> None:
        if isinstance(n_steps, bool) or not isinstance(n_steps, int) or n_steps < 1:
            raise ValueError(f"n_steps must be a positive int, got {n_steps!r}.")
        if not 0.0 < gamma < 1.0:
            raise ValueError(f"n-step φ sums need a discount factor gamma in (0, 1), got {gamma!r}.")
        super().__init__(*args, n_steps=n_steps, gamma=gamma, **kwargs)

    def _sample_phis(
        self, batch_inds: np.ndarray, env_indices: np.ndarray | int, discounts: th.Tensor | None
    ) -> np.ndarray:
        if discounts is None:
            raise RuntimeError("SB3's n-step sample carries no discounts.")
        factors = discounts.detach().cpu().numpy().reshape(-1).astype(np.float64)
        lengths = np.rint(np.log(factors) / np.log(self.gamma)).astype(np.int64)  # m of each sample
        lengths = np.clip(lengths, 1, self.n_steps)
        steps = np.arange(self.n_steps)
        positions = (batch_inds[:, None] + steps) % self.buffer_size  # (batch, n_steps)
        envs = env_indices if isinstance(env_indices, int) else env_indices[:, None]
        weights = (self.gamma**steps)[None, :] * (steps[None, :] < lengths[:, None])
        phis = self.phis[positions, envs]  # (batch, n_steps, phi_dim)
        return np.einsum("bk,bkd->bd", weights, phis).astype(np.float32)


def phi_buffer_setup(
    buffer_class: type[ReplayBuffer] | None, buffer_kwargs: dict[str, Any], n_steps: int, gamma: float
) -> tuple[type[ReplayBuffer] | None, dict[str, Any]]:
    """
    The φ buffer class and arguments for ``n_steps``: with ``n_steps > 1`` a :class:`PhiReplayBuffer`
    becomes an :class:`NStepPhiReplayBuffer` of that ``n_steps`` and ``gamma`` (SB3 sets up n-step
    returns itself only when no buffer class is given).

    :param buffer_class: The configured buffer class.
    :param buffer_kwargs: Its arguments (not changed).
    :param n_steps: The algorithm's ``n_steps``.
    :param gamma: The algorithm's discount factor.
    :return: The class and the arguments to use.
    :raises ValueError: for ``n_steps > 1`` with a φ buffer class that is not an n-step one.
    """
    if n_steps == 1 or buffer_class is None or not issubclass(buffer_class, PhiReplayBuffer):
        return buffer_class, buffer_kwargs
    if buffer_class is PhiReplayBuffer:
        buffer_class = NStepPhiReplayBuffer
    if not issubclass(buffer_class, NStepPhiReplayBuffer):
        raise ValueError(
            f"n_steps={n_steps} needs an NStepPhiReplayBuffer; {buffer_class.__name__} is a one-step buffer."
        )
    return buffer_class, {**buffer_kwargs, "n_steps": n_steps, "gamma": gamma}


@contextlib.contextmanager
def n_step_buffer_set_up() -> Iterator[None]:
    """
    Silence SB3's warning that ``n_steps`` is ignored with a custom buffer class, where
    :func:`phi_buffer_setup` has set that buffer up for it.
    """
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=r"`n_steps=\d+` is ignored because a custom")
        yield
