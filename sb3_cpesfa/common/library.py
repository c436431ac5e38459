"""A library of past actors and GPI over it: what the policy-conditioned critic ψ(s, a, χ) is for.

A CPeSFA critic is given χπ, an encoding of an actor's parameters, so it can value *any* actor whose
parameters it sees, not only the current one. :class:`PolicyLibraryMixin` keeps snapshots of the
actor (parameters only) with the task weights each was trained for, values state-action pairs under
each of them (:meth:`~PolicyLibraryMixin.library_q_values`), and acts by generalised policy
improvement (GPI; Barreto et al. 2017) over the library and the current actor
(:meth:`~PolicyLibraryMixin.gpi_predict`). The algorithm class supplies how a set of policies is
valued (``_policies_psi``) and which actions GPI considers (``_gpi_actions``).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.noise import ActionNoise
from stable_baselines3.common.type_aliases import PyTorchObs
from torch import nn

from sb3_cpesfa.common.buffers import PhiReplayBufferSamples
from sb3_cpesfa.common.sf_losses import library_td_loss, min_head_per_policy
from sb3_cpesfa.common.utils import check_flag

__all__ = ["ChiLibraryMixin", "LibraryPolicy", "PolicyLibraryMixin", "module_arrays"]


@dataclass(frozen=True)
class LibraryPolicy:
    """
    One snapshot in a model's policy library (read-only: its arrays cannot be written).

    :param task: The task weights w the actor was trained for when the snapshot was taken.
    :param timestep: The model's ``num_timesteps`` at the snapshot.
    :param actor: The actor's parameters (its ``state_dict``), as arrays.
    :param critic: The critic's parameters, for algorithms that keep one critic per policy
        (``SFGPISAC``); ``None`` where the one χ-conditioned critic values every policy.
    """

    task: np.ndarray
    timestep: int
    actor: Mapping[str, np.ndarray]
    critic: Mapping[str, np.ndarray] | None = None


def _read_only(array: np.ndarray) -> np.ndarray:
    view = array.view()
    view.flags.writeable = False
    return view


def module_arrays(module: nn.Module) -> dict[str, np.ndarray]:
    """A module's state_dict as NumPy copies (what a library snapshot stores)."""
    return {name: t.detach().cpu().numpy().copy() for name, t in module.state_dict().items()}


class PolicyLibraryMixin:
    """
    The policy library and GPI of the package's actor-critic algorithms (put it first in the bases).

    **Snapshots.** :meth:`snapshot_policy` stores the actor's parameters (no optimizer state) with the
    current task weights. :class:`~sb3_cpesfa.common.callbacks.TaskScheduleCallback` takes one at the
    end of every task of a schedule; ``library_snapshot_freq = N > 0`` adds one every N env steps.

    **Eviction** (at most ``library_size`` snapshots): when a snapshot would exceed the size, the
    oldest snapshot whose task has a newer snapshot in the library goes; if every task has only one,
    the oldest goes. So repeated or periodic snapshots of a task give way before the last snapshot of
    any task does.

    **GPI.** :meth:`gpi_predict` takes the candidate actions of every library actor and of the current
    actor at s and acts with the candidate of highest ``max_j Q_j(s, a)``, ``Q_j = ψ(s, a, χ_j)ᵀ[w, 1]``
    (min over critic heads), j over the library and the current actor. ``gpi_collect_steps = N``
    collects the first N env steps of every new task with GPI (stochastic candidates) instead of the
    current actor.

    **Library training.** With ``library_training`` (CPeSFA-SAC's default), every gradient step also
    fits ψ(s, a, χ_i) of ``library_batch`` library policies drawn at random, with TD targets from their
    own next actions a' ~ π_i(s') and the per-component (vector) loss, a valid TD problem for every w.

    The library is saved in the model zip; a zip saved before libraries existed loads with an empty one.
    """

    # Set by the host (an SB3 algorithm).
    actor: Any
    device: th.device
    num_timesteps: int
    task: np.ndarray
    feature_dim: int
    observation_space: spaces.Space
    action_space: spaces.Space
    policy: Any
    learning_starts: int

    library_size: int
    library_snapshot_freq: int
    library_training: bool
    library_batch: int
    gpi_collect_steps: int
    _library_records: list[dict[str, Any]]
    _library_cache: dict[str, Any]
    task_start_timestep: int
    _acting_by_gpi: bool

    def _init_library(
        self,
        library_size: int,
        library_snapshot_freq: int,
        library_training: bool,
        library_batch: int,
        gpi_collect_steps: int,
    ) -> None:
        """
        Validate and set the library options (called by the host's ``__init__``).

        :raises ValueError: for an option of the wrong type or out of range, naming it.
        """
        for name, value, minimum in (
            ("library_size", library_size, 0),
            ("library_snapshot_freq", library_snapshot_freq, 0),
            ("library_batch", library_batch, 1),
            ("gpi_collect_steps", gpi_collect_steps, 0),
        ):
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
                raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}.")
        self.library_size = int(library_size)
        self.library_snapshot_freq = int(library_snapshot_freq)
        self.library_training = check_flag("library_training", library_training)
        self.library_batch = int(library_batch)
        self.gpi_collect_steps = int(gpi_collect_steps)
        self._library_records = []
        self._library_cache = {}
        self._acting_by_gpi = False

    # --- what the host algorithm provides -------------------------------------------------------

    @property
    def keeps_library(self) -> bool:
        """Whether this model can value library policies (a CPeSFA critic without χ cannot)."""
        return True

    def _policies_psi(self, obs: PyTorchObs, actions: th.Tensor | None, current: bool) -> th.Tensor:
        """
        ψ of every library policy (and the current one last, with ``current``) at the given pairs.

        :param obs: Observations as a tensor, batch first.
        :param actions: Scaled actions (Box), shape (batch, action_dim); ``None``: all actions (Discrete).
        :param current: Append the current policy.
        :return: ψ, shape (n_policies, batch, n_heads, d+1) (Discrete, all actions: (n_policies, batch,
            n_heads, n_actions, d+1)).
        """
        raise NotImplementedError

    def _gpi_actions(self, obs: th.Tensor, w_bar: th.Tensor, deterministic: bool) -> th.Tensor:
        """The GPI action at each observation (scaled for Box, indices for Discrete)."""
        raise NotImplementedError

    # --- the library -------------------------------------------------------------------------------

    @property
    def policy_library(self) -> tuple[LibraryPolicy, ...]:
        """The library's snapshots, oldest first (read-only views; change it with :meth:`snapshot_policy`)."""
        records = getattr(self, "_library_records", [])
        return tuple(
            LibraryPolicy(
                task=_read_only(r["task"]),
                timestep=int(r["timestep"]),
                actor={k: _read_only(v) for k, v in r["actor"].items()},
                critic=None
                if r.get("critic") is None
                else {k: _read_only(v) for k, v in r["critic"].items()},
            )
            for r in records
        )

    def _snapshot_critic(self) -> dict[str, np.ndarray] | None:
        """The critic's parameters to store with a snapshot (``None``: the one χ-critic serves all)."""
        return None

    def snapshot_policy(self) -> bool:
        """
        Store the current actor's parameters and task weights in the library (see the class docstring
        for the eviction rule). A second snapshot at the same step and task is skipped.

        :return: Whether a snapshot was added.
        """
        if not self.keeps_library or self.library_size == 0:
            return False
        records = self._library_records
        task = np.asarray(self.task, dtype=np.float64).copy()
        if (
            records
            and records[-1]["timestep"] == self.num_timesteps
            and np.array_equal(records[-1]["task"], task)
        ):
            return False
        records.append(
            {
                "task": task,
                "timestep": int(self.num_timesteps),
                "actor": module_arrays(self.actor),
                "critic": self._snapshot_critic(),
            }
        )
        while len(records) > self.library_size:
            records.pop(self._eviction_index())
        self._library_cache = {}
        return True

    def _eviction_index(self) -> int:
        records = self._library_records
        for i, record in enumerate(records):
            if any(np.array_equal(record["task"], later["task"]) for later in records[i + 1 :]):
                return i
        return 0

    def _library_tensors(self, key: str) -> list[dict[str, th.Tensor]]:
        """Each library record's ``actor`` or ``critic`` parameters as tensors on the device (cached)."""
        cache_key = f"{key}@{self.device}"
        cached = self._library_cache.get(cache_key)
        if cached is None:
            cached = [
                {k: th.as_tensor(v, device=self.device) for k, v in r[key].items()}
                for r in self._library_records
            ]
            self._library_cache[cache_key] = cached
        return cached

    def _library_tasks_bar(self) -> th.Tensor:
        """w̄_i = [w_i, 1] of every library record, shape (n_policies, d+1)."""
        cache_key = f"tasks@{self.device}"
        cached = self._library_cache.get(cache_key)
        if cached is None:
            tasks = np.array([np.append(r["task"], 1.0) for r in self._library_records], dtype=np.float32)
            cached = th.as_tensor(tasks.reshape(-1, self.feature_dim + 1), device=self.device)
            self._library_cache[cache_key] = cached
        return cached

    def _library_actor_call(self, index: int, method: str, *args: Any, **kwargs: Any) -> Any:
        """Run ``actor.<method>(*args)`` with library actor ``index``'s parameters."""
        return getattr(self._library_actors()[index], method)(*args, **kwargs)

    def _library_actors(self) -> list[nn.Module]:
        """
        A copy of the actor per library record, built by the policy's ``make_actor`` and holding the
        record's parameters without gradient (cached until the library changes): library training
        and GPI call them as plain modules.
        """
        cache_key = f"actors@{self.device}"
        cached = self._library_cache.get(cache_key)
        if cached is None:
            cached = []
            # Building an actor initialises its weights (overwritten at once) from the global RNG; keep
            # that out of the training's random stream, so that the library changes no other draw.
            cuda = [self.device.index or 0] if self.device.type == "cuda" else []
            with th.random.fork_rng(devices=cuda):
                for tensors in self._library_tensors("actor"):
                    actor = self.policy.make_actor()  # the policy's actor class with its arguments
                    actor.load_state_dict(tensors)
                    actor.requires_grad_(False)
                    cached.append(actor)
            self._library_cache[cache_key] = cached
        return cached

    def _require_library(self, what: str) -> None:
        if not self.keeps_library:
            raise ValueError(
                f"{type(self).__name__} without a policy representation (repr_dim 0) cannot tell policies "
                f"apart, so it has no {what}; use cpesfa_sac (repr_dim > 0) or SFGPISAC (a critic each)."
            )

    # --- values and actions ------------------------------------------------------------------------

    def _weights_bar(self, w: object | None) -> th.Tensor:
        return th.as_tensor(self._q_weights(w), dtype=th.float32, device=self.device)  # type: ignore[attr-defined]

    def _prepare_actions(self, actions: np.ndarray, n_obs: int) -> th.Tensor:
        """
        User actions as the critic takes them: scaled to [-1, 1] (Box) or indices (Discrete).

        :raises ValueError: for a wrong number, type or range of actions.
        """
        if isinstance(self.action_space, spaces.Box):
            action_dim = int(np.prod(self.action_space.shape))
            acts = np.asarray(actions, dtype=np.float32)
            if acts.size != n_obs * action_dim:
                raise ValueError(
                    f"Got {acts.size} action values for {n_obs} observations; "
                    f"expected shape (n, {action_dim})."
                )
            scaled = self.policy.scale_action(acts.reshape(-1, action_dim))
            return th.as_tensor(scaled, device=self.device)
        assert isinstance(self.action_space, spaces.Discrete)
        acts = np.asarray(actions)
        if acts.size != n_obs or not np.issubdtype(acts.dtype, np.integer):
            raise ValueError(f"Expected {n_obs} integer actions (shape ({n_obs},)), got {acts!r}.")
        if acts.min() < 0 or acts.max() >= int(self.action_space.n):
            raise ValueError(f"Actions must lie in 0..{int(self.action_space.n) - 1}, got {acts.tolist()}.")
        return th.as_tensor(acts.reshape(-1), device=self.device, dtype=th.long)

    def _psi_at(self, obs: PyTorchObs, actions: th.Tensor, current: bool) -> th.Tensor:
        """ψ of the policies at given actions, shape (n_policies, batch, n_heads, d+1)."""
        if isinstance(self.action_space, spaces.Box):
            return self._policies_psi(obs, actions, current)
        psi = self._policies_psi(obs, None, current)  # (P, batch, heads, |A|, d+1)
        index = actions.reshape(1, -1, 1, 1, 1).expand(psi.shape[0], -1, psi.shape[2], 1, psi.shape[4])
        return psi.gather(3, index).squeeze(3)

    def library_q_values(self, obs: np.ndarray, actions: np.ndarray, w: object | None = None) -> np.ndarray:
        """
        Q-values ``ψ(s, a, χ_i)ᵀ[w, 1]`` of every library policy i (min over critic heads), from one
        batched pass of the critic per policy set (not a loop over samples).

        :param obs: Observations, shape (n, *obs_shape) (or one observation).
        :param actions: Actions in the env's units, shape (n, action_dim), or indices (n,) for Discrete.
        :param w: Task weights (default: the current task).
        :return: Q, shape (n, n_policies), columns in library order.
        :raises ValueError: for a model that cannot value library policies, or bad shapes.
        """
        self._require_library("library values")
        with th.no_grad():
            psi = self._library_psi(obs, actions)  # (P, n, heads, d+1)
            q = (psi @ self._weights_bar(w)).min(dim=2).values  # (P, n)
        return q.t().cpu().numpy()

    def library_psi(self, obs: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """
        Successor features ``ψ(s, a, χ_i)`` of every library policy i and every critic head, from the
        same batched pass as :meth:`library_q_values` (which is their product with ``[w, 1]``, min over
        heads). The first d components are the discounted features, so ``ψ[..., :d] @ w`` is the
        policy's plain expected discounted return on w; the last is the discounted entropy bonus.

        :param obs: Observations, shape (n, *obs_shape) (or one observation).
        :param actions: Actions in the env's units, shape (n, action_dim), or indices (n,) for Discrete.
        :return: ψ, shape (n, n_policies, n_heads, d+1), policies in library order.
        :raises ValueError: for a model that cannot value library policies, or bad shapes.
        """
        self._require_library("library successor features")
        with th.no_grad():
            psi = self._library_psi(obs, actions)
        return psi.transpose(0, 1).cpu().numpy()

    def _library_psi(self, obs: np.ndarray, actions: np.ndarray) -> th.Tensor:
        """ψ of the library policies at user observations and actions, shape (P, n, heads, d+1)."""
        obs_tensor, _ = self.policy.obs_to_tensor(obs)
        acts = self._prepare_actions(actions, len(obs_tensor))
        if not self._library_records:  # no policy: the current one's pass gives the other dimensions
            return self._psi_at(obs_tensor, acts, current=True)[:0]
        return self._psi_at(obs_tensor, acts, current=False)

    def gpi_q_values(self, obs: np.ndarray, actions: np.ndarray, w: object | None = None) -> np.ndarray:
        """
        The GPI value ``max_j Q_j(s, a)`` over the library and the current policy (min over heads).

        :param obs: Observations, shape (n, *obs_shape) (or one observation).
        :param actions: Actions in the env's units (Box) or indices (Discrete), one per observation.
        :param w: Task weights (default: the current task).
        :return: Shape (n,).
        """
        self._require_library("GPI values")
        obs_tensor, _ = self.policy.obs_to_tensor(obs)
        acts = self._prepare_actions(actions, len(obs_tensor))
        with th.no_grad():
            psi = self._psi_at(obs_tensor, acts, current=True)
            q = (psi @ self._weights_bar(w)).min(dim=2).values.max(dim=0).values
        return q.cpu().numpy()

    def gpi_predict(
        self,
        observation: np.ndarray,
        w: object | None = None,
        deterministic: bool = True,
        *,
        state: tuple[np.ndarray, ...] | None = None,
        episode_start: np.ndarray | None = None,
    ) -> tuple[np.ndarray, None]:
        """
        Act by GPI over the library and the current actor (see the class docstring). It returns what
        SB3's ``predict`` returns and takes its keywords, so that a ``predict`` that forwards its
        arguments by keyword (``state=``, ``episode_start=``, ``deterministic=``) drops it into
        evaluation code such as SB3's ``evaluate_policy``. Unlike ``predict``, its second positional
        parameter is ``w`` and ``deterministic`` defaults to ``True``.

        Box actions: the candidates are each actor's action at s (its mean with ``deterministic``,
        else a sample). Discrete actions: with ``deterministic`` every action is a candidate (GPI as
        Barreto et al.), else each actor's sampled action.

        :param observation: One observation or a batch.
        :param w: Task weights (default: the current task).
        :param deterministic: See above.
        :param state: SB3's recurrent state: ignored (the policies have none).
        :param episode_start: SB3's episode starts: ignored (no recurrent state to reset).
        :return: The actions in the env's units, and ``None`` (no recurrent state).
        """
        self._require_library("GPI")
        obs_tensor, vectorized = self.policy.obs_to_tensor(observation)
        if not isinstance(obs_tensor, th.Tensor):
            raise TypeError("GPI supports array observations, not dict observations.")
        with th.no_grad():
            chosen = self._gpi_actions(obs_tensor, self._weights_bar(w), deterministic)
        return self._env_actions(chosen, vectorized), None

    def _env_actions(self, actions: th.Tensor, vectorized: bool) -> np.ndarray:
        """Actions of the networks in the env's units (as SB3's ``predict`` returns them)."""
        out = actions.cpu().numpy()
        if isinstance(self.action_space, spaces.Box):
            out = self.policy.unscale_action(out.reshape(-1, *self.action_space.shape))
        else:
            out = out.reshape(-1)
        return out if vectorized else out[0]

    def _gpi_choose(self, obs: th.Tensor, candidates: th.Tensor, w_bar: th.Tensor) -> th.Tensor:
        """
        The candidate with the highest GPI value at each observation.

        :param obs: Observations, batch first (n of them).
        :param candidates: Candidate actions, shape (C, n, ...) (scaled Box actions or indices).
        :param w_bar: [w, 1].
        :return: The chosen actions, shape (n, ...).
        """
        n_candidates, n_obs = candidates.shape[:2]
        repeated = obs.repeat(n_candidates, *([1] * (obs.dim() - 1)))  # candidate-major: (C * n, ...)
        flat = candidates.reshape(n_candidates * n_obs, *candidates.shape[2:])
        psi = self._psi_at(repeated, flat, current=True)  # (J, C * n, heads, d+1)
        values = (psi @ w_bar).min(dim=2).values.max(dim=0).values.view(n_candidates, n_obs)
        best = values.argmax(dim=0)  # (n,)
        return candidates[best, th.arange(n_obs, device=candidates.device)]

    def library_predict(
        self, observation: np.ndarray, index: int, deterministic: bool = True
    ) -> tuple[np.ndarray, None]:
        """
        Act with library actor ``index`` (as SB3's ``predict`` of that actor).

        :param observation: One observation or a batch.
        :param index: Position in :attr:`policy_library`.
        :param deterministic: Take the actor's mean (Box) / most likely action (Discrete).
        :return: Actions in the env's units, and ``None``.
        """
        n = len(self._library_records)
        if isinstance(index, bool) or not isinstance(index, (int, np.integer)) or not -n <= index < n:
            raise ValueError(
                f"index must be an integer in 0..{n - 1}, or -{n}..-1 counting from the end (the library "
                f"has {n} policies), got {index!r}."
            )
        obs_tensor, vectorized = self.policy.obs_to_tensor(observation)
        with th.no_grad():
            actions = self._library_actor_call(
                int(index) % n, "forward", obs_tensor, deterministic=deterministic
            )
        return self._env_actions(actions, vectorized), None

    # --- hooks into SB3's training loop ----------------------------------------------------------

    def _on_step(self) -> None:
        super()._on_step()  # type: ignore[misc]
        freq = getattr(self, "library_snapshot_freq", 0)
        if freq > 0 and self.num_timesteps % freq == 0:
            self.snapshot_policy()

    def _collects_by_gpi(self) -> bool:
        return (
            self.gpi_collect_steps > 0
            and self.keeps_library
            and bool(self._library_records)
            and self.num_timesteps >= self.learning_starts
            and self.num_timesteps - self.task_start_timestep < self.gpi_collect_steps
        )

    def _sample_action(
        self, learning_starts: int, action_noise: ActionNoise | None = None, n_envs: int = 1
    ) -> tuple[np.ndarray, np.ndarray]:
        self._acting_by_gpi = self._collects_by_gpi()
        try:
            return super()._sample_action(learning_starts, action_noise, n_envs)  # type: ignore[misc]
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
        return super().predict(observation, state, episode_start, deterministic)  # type: ignore[misc]

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "_library_cache", "_acting_by_gpi"]  # type: ignore[misc]

    def _setup_model(self) -> None:
        # Loading builds the model with __init__'s defaults, then takes the zip's attributes: a zip
        # saved before libraries existed keeps the empty library. Tensors are rebuilt on demand.
        self._library_cache = {}
        self._acting_by_gpi = False
        super()._setup_model()  # type: ignore[misc]
        # A model loaded with a smaller library_size keeps at most that many (by the eviction rule).
        records = getattr(self, "_library_records", [])
        while len(records) > self.library_size:
            records.pop(self._eviction_index())


class ChiLibraryMixin(PolicyLibraryMixin):
    """
    The library of an algorithm with one χ-conditioned critic: library policy i is valued as
    ψ(s, a, χ_i) with χ_i the critic's encoder applied to the snapshot's parameters (as for the live
    actor), all policies in one batched pass of each critic head.
    """

    critic: Any
    critic_target: Any
    _actor_layers: list[nn.Linear]
    _pairs_psi: Callable[[PhiReplayBufferSamples, th.Tensor | None], th.Tensor]  # the host's (SoftSFMixin)

    @property
    def keeps_library(self) -> bool:
        return getattr(self.critic, "encoder", None) is not None

    def _library_rows(self) -> th.Tensor:
        """The encoder input of every library actor, shape (n_policies, n_layers, rows, width) (cached)."""
        cache_key = f"rows@{self.device}"
        cached = self._library_cache.get(cache_key)
        if cached is None:
            names = [name for name, m in self.actor.named_modules() if isinstance(m, nn.Linear)]
            encoder = self.critic.encoder
            cached = th.stack(
                [
                    encoder.rows_from_parameters(
                        [p[f"{n}.{part}"] for n in names for part in ("weight", "bias")]
                    )
                    for p in self._library_tensors("actor")
                ]
            )
            self._library_cache[cache_key] = cached
        return cached

    def _policy_chis(
        self,
        critic: Any,
        index: th.Tensor | None = None,
        current: bool = False,
        current_rows: th.Tensor | None = None,
    ) -> th.Tensor:
        """
        χ of library policies through ``critic``'s encoder (the online or the target one).

        :param critic: The critic whose encoder to use.
        :param index: Which library policies (default: all).
        :param current: Append the current actor's χ.
        :param current_rows: The current actor's encoder input, when already built: it is then
            encoded in the same batched pass as the library's.
        :return: Shape (n_policies, repr_dim).
        """
        rows = None
        if self._library_records:
            rows = self._library_rows()
            rows = rows if index is None else rows[index]
        if current and current_rows is not None:
            stacked = current_rows.unsqueeze(0) if rows is None else th.cat([rows, current_rows.unsqueeze(0)])
            return critic.encoder.encode_many(stacked)
        parts = [] if rows is None else [critic.encoder.encode_many(rows)]
        if current:
            parts.append(critic.represent(self._actor_layers).unsqueeze(0))
        return th.cat(parts)

    def library_targets(
        self, data: PhiReplayBufferSamples, ent_coef: th.Tensor, index: th.Tensor
    ) -> th.Tensor:
        """
        The TD targets of the library policies at ``index`` for the vector SF loss (each algorithm
        defines its own), without gradient.

        :param data: A replay sample.
        :param ent_coef: The entropy coefficient α.
        :param index: The library positions to fit (k of them).
        :return: Shape (k, batch, d+1).
        """
        raise NotImplementedError

    def library_loss(self, data: PhiReplayBufferSamples, ent_coef: th.Tensor, index: th.Tensor) -> th.Tensor:
        """
        The vector SF loss of the library policies at ``index``: ψ(s, a, χ_i) against
        :meth:`library_targets`, averaged over the policies. Training computes it in one pass with the
        current actor's loss (:meth:`_critic_step`); this is the same loss alone.

        :param data: A replay sample.
        :param ent_coef: The entropy coefficient α.
        :param index: The library positions to fit (k of them).
        :return: The scalar loss.
        """
        targets = self.library_targets(data, ent_coef, index)
        return library_td_loss(self._pairs_psi(data, self._policy_chis(self.critic, index)), targets)

    def _library_fit(
        self, data: PhiReplayBufferSamples, ent_coef: th.Tensor, rows: th.Tensor | None
    ) -> tuple[th.Tensor, th.Tensor] | None:
        """``library_batch`` random library policies' χ (and the current actor's) and targets, with
        ``library_training``."""
        index = self._sample_library()
        if index is None:
            return None
        targets = self.library_targets(data, ent_coef, index)
        return self._policy_chis(self.critic, index, current=True, current_rows=rows), targets

    def _sample_library(self) -> th.Tensor | None:
        """``library_batch`` distinct library positions drawn at random, or ``None`` (no library training)."""
        if not self._fits_library():
            return None
        n = len(self._library_records)
        return th.randperm(n, device=self.device)[: min(self.library_batch, n)]

    def _fits_library(self) -> bool:
        """Whether a gradient step fits library policies now (``library_training`` and a library)."""
        return bool(self.library_training and self._library_records)

    def _selected_target(self, next_psi: th.Tensor, index: th.Tensor) -> th.Tensor:
        """
        Clipped double Q per library policy (:func:`~sb3_cpesfa.common.sf_losses.min_head_per_policy`):
        the target head with the smallest ψ'ᵀw̄_i, w̄_i the policy's own task.

        :param next_psi: Shape (k, batch, n_heads, ..., d+1).
        :param index: The k library positions.
        :return: Shape (k, batch, ..., d+1).
        """
        return min_head_per_policy(next_psi, self._library_tasks_bar()[index])
