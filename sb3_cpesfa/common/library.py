"""A library of past actors and GPI over it: what the policy-conditioned critic ψ(s, a, χ) is for.

A CPeSFA critic is given χπ, an encoding of an actor's parameters, so it can value *any* actor whose
parameters it sees, not only the current one. A model's :class:`PolicyLibrary` (``model.library``)
keeps snapshots of the actor (parameters only) with the task weights each was trained for, values
state-action pairs under each of them (:meth:`~PolicyLibrary.q_values`), and acts by generalised
policy improvement (GPI; Barreto et al. 2017) over the library and the current actor
(:meth:`~PolicyLibrary.gpi_predict`), or by policy switching (Chang et al. 2004: the action of the
policy whose value of its own action is highest, ``gpi_predict(..., switching=True)``). The model supplies
how a set of policies is valued (``_policies_psi``) and which actions GPI considers (``_gpi_actions``).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.type_aliases import PyTorchObs
from torch import nn

__all__ = ["LibraryPolicy", "PolicyLibrary", "module_arrays"]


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


def _pick(candidates: th.Tensor, values: th.Tensor) -> th.Tensor:
    """The candidate of highest value at each observation: candidates (C, n, ...), values (C, n)."""
    return candidates[values.argmax(dim=0), th.arange(candidates.shape[1], device=candidates.device)]


def switching_share(switching: object) -> float:
    """
    The share of a candidate's value that is its own policy's, from ``gpi_predict``'s ``switching``.

    :param switching: ``True`` (1: policy switching), ``False`` (0: GPI) or a number in [0, 1].
    :return: The share, a float in [0, 1].
    :raises TypeError, ValueError: for anything but a bool or a number in [0, 1].
    """
    if isinstance(switching, bool):
        return float(switching)
    if not isinstance(switching, (int, float, np.integer, np.floating)):
        raise TypeError(f"switching must be True, False or a number in [0, 1], got {switching!r}")
    if not 0.0 <= float(switching) <= 1.0:
        raise ValueError(f"switching must be a number in [0, 1], got {switching!r}")
    return float(switching)


def module_arrays(module: nn.Module) -> dict[str, np.ndarray]:
    """A module's state_dict as NumPy copies (what a library snapshot stores)."""
    return {name: t.detach().cpu().numpy().copy() for name, t in module.state_dict().items()}


class PolicyLibrary:
    """
    The policy library of a model and GPI over it.

    **Snapshots.** :meth:`snapshot` stores the actor's parameters (no optimizer state) with the
    current task weights (and the critic's with ``stores_critics``).
    :class:`~sb3_cpesfa.common.callbacks.TaskScheduleCallback` takes one at the end of every task of a
    schedule; the model's ``library_snapshot_freq = N > 0`` adds one every N env steps.

    **Eviction** (at most the model's ``library_size`` snapshots): the oldest snapshot whose task has
    a newer snapshot in the library goes; if every task has only one, the oldest goes.

    **GPI.** :meth:`gpi_predict` takes the candidate actions of every library actor and of the current
    actor at s and acts with the candidate of highest ``max_j Q_j(s, a)``, ``Q_j = ψ(s, a, χ_j)ᵀ[w, 1]``
    (min over critic heads), j over the library and the current actor. With ``switching`` it acts by
    policy switching instead: each candidate is valued only under the policy it came from, and the
    candidate of highest ``Q_j(s, a_j)`` is taken (:meth:`switching_q_values`).

    The records live in the model's ``_library_records`` (a list the model saves in its zip); this
    object reads and changes that list and caches tensors built from it.

    :param model: The model (its actor, critic, policy, task and library options).
    :param stores_critics: Store the critic with each snapshot (one critic per policy).
    """

    def __init__(self, model: Any, stores_critics: bool = False) -> None:
        self.model = model
        self.stores_critics = stores_critics
        self._cache: dict[str, Any] = {}
        self.trim()

    @property
    def records(self) -> list[dict[str, Any]]:
        """The snapshots as stored (dicts of ``task``, ``timestep``, ``actor``, ``critic``), oldest first."""
        return self.model._library_records

    def __len__(self) -> int:
        return len(self.records)

    @property
    def policies(self) -> tuple[LibraryPolicy, ...]:
        """The library's snapshots, oldest first (read-only views)."""
        return tuple(
            LibraryPolicy(
                task=_read_only(r["task"]),
                timestep=int(r["timestep"]),
                actor={k: _read_only(v) for k, v in r["actor"].items()},
                critic=None
                if r.get("critic") is None
                else {k: _read_only(v) for k, v in r["critic"].items()},
            )
            for r in self.records
        )

    @property
    def usable(self) -> bool:
        """Whether the model can value library policies (a critic without χ cannot tell them apart)."""
        return self.stores_critics or getattr(self.model.critic, "encoder", None) is not None

    def snapshot(self) -> bool:
        """
        Store the current actor's parameters and task weights (see the class docstring for eviction).
        A second snapshot at the same step and task is skipped.

        :return: Whether a snapshot was added.
        """
        model = self.model
        if not self.usable or model.library_size == 0:
            return False
        records = self.records
        task = np.asarray(model.task, dtype=np.float64).copy()
        if (
            records
            and records[-1]["timestep"] == model.num_timesteps
            and np.array_equal(records[-1]["task"], task)
        ):
            return False
        records.append(
            {
                "task": task,
                "timestep": int(model.num_timesteps),
                "actor": module_arrays(model.actor),
                "critic": module_arrays(model.critic) if self.stores_critics else None,
            }
        )
        self.trim()
        return True

    def trim(self) -> None:
        """Evict snapshots until at most the model's ``library_size`` remain."""
        records = self.records
        while len(records) > self.model.library_size:
            records.pop(self._eviction_index())
        self._cache = {}

    def _eviction_index(self) -> int:
        records = self.records
        for i, record in enumerate(records):
            if any(np.array_equal(record["task"], later["task"]) for later in records[i + 1 :]):
                return i
        return 0

    # --- tensors of the library, cached until it changes ---------------------------------------------

    def _cached(self, key: str, build: Any) -> Any:
        cache_key = f"{key}@{self.model.device}"
        if cache_key not in self._cache:
            self._cache[cache_key] = build()
        return self._cache[cache_key]

    def tensors(self, key: str) -> list[dict[str, th.Tensor]]:
        """Each record's ``actor`` or ``critic`` parameters as tensors on the model's device."""
        device = self.model.device
        return self._cached(
            key,
            lambda: [{k: th.as_tensor(v, device=device) for k, v in r[key].items()} for r in self.records],
        )

    def actor_params(self) -> list[dict[str, th.Tensor]]:
        """Each record's actor parameters named as in ``SoftSFNetworks`` (``actor.<name>``)."""
        return self._cached(
            "actor_params", lambda: [{f"actor.{k}": t for k, t in p.items()} for p in self.tensors("actor")]
        )

    def tasks_bar(self) -> th.Tensor:
        """w̄_i = [w_i, 1] of every record, shape (n_policies, d+1)."""

        def build() -> th.Tensor:
            tasks = np.array([np.append(r["task"], 1.0) for r in self.records], dtype=np.float32)
            return th.as_tensor(tasks.reshape(-1, self.model.phi_dim + 1), device=self.model.device)

        return self._cached("tasks", build)

    def rows(self) -> th.Tensor:
        """The critic encoder's input of every library actor, shape (n_policies, n_layers, rows, width)."""

        def build() -> th.Tensor:
            actor, encoder = self.model.actor, self.model.critic.encoder
            names = [name for name, m in actor.named_modules() if isinstance(m, nn.Linear)]
            return th.stack(
                [
                    encoder.rows_from_parameters(
                        [p[f"{n}.{part}"] for n in names for part in ("weight", "bias")]
                    )
                    for p in self.tensors("actor")
                ]
            )

        return self._cached("rows", build)

    def actors(self) -> list[nn.Module]:
        """A copy of the actor per record (the policy's ``make_actor``), without gradient, for acting."""

        def build() -> list[nn.Module]:
            model = self.model
            built = []
            # Building an actor initialises its weights (overwritten at once) from the global RNG; keep
            # that out of the training's random stream, so that the library changes no other draw.
            cuda = [model.device.index or 0] if model.device.type == "cuda" else []
            with th.random.fork_rng(devices=cuda):
                for tensors in self.tensors("actor"):
                    actor = model.policy.make_actor()
                    actor.load_state_dict(tensors)
                    actor.requires_grad_(False)
                    built.append(actor)
            return built

        return self._cached("actors", build)

    def chis(self, critic: Any, index: th.Tensor | None = None, current: bool = False) -> th.Tensor:
        """
        χ of library policies through ``critic``'s encoder (the online or the target one).

        :param critic: The critic whose encoder to use.
        :param index: Which library policies (default: all).
        :param current: Append the current actor's χ.
        :return: Shape (n_policies, repr_dim).
        """
        parts = []
        if self.records:
            rows = self.rows() if index is None else self.rows()[index]
            parts.append(critic.encoder.encode_many(rows))
        if current:
            parts.append(critic.represent(self.model._actor_layers).unsqueeze(0))
        return th.cat(parts)

    def sample(self, k: int) -> th.Tensor | None:
        """``min(k, len)`` distinct positions drawn at random, or ``None`` for an empty library."""
        n = len(self.records)
        return th.randperm(n, device=self.model.device)[: min(k, n)] if n else None

    # --- values and actions -----------------------------------------------------------------------------

    def _require(self, what: str) -> None:
        if not self.usable:
            raise ValueError(
                f"{type(self.model).__name__} without a policy representation (repr_dim 0) cannot tell "
                f"policies apart, so it has no {what}; use cpesfa_sac (repr_dim > 0) or SFGPISAC (a critic "
                "each)."
            )

    def _weights_bar(self, w: object | None) -> th.Tensor:
        return th.as_tensor(self.model._q_weights(w), dtype=th.float32, device=self.model.device)

    def _prepare_actions(self, actions: np.ndarray, n_obs: int) -> th.Tensor:
        """User actions as the critic takes them: scaled to [-1, 1] (Box) or indices (Discrete)."""
        model = self.model
        if isinstance(model.action_space, spaces.Box):
            action_dim = int(np.prod(model.action_space.shape))
            acts = np.asarray(actions, dtype=np.float32)
            if acts.size != n_obs * action_dim:
                raise ValueError(
                    f"Got {acts.size} action values for {n_obs} observations; "
                    f"expected shape (n, {action_dim})."
                )
            return th.as_tensor(model.policy.scale_action(acts.reshape(-1, action_dim)), device=model.device)
        n_actions = int(model.action_space.n)
        acts = np.asarray(actions)
        if acts.size != n_obs or not np.issubdtype(acts.dtype, np.integer):
            raise ValueError(f"Expected {n_obs} integer actions (shape ({n_obs},)), got {acts!r}.")
        if acts.min() < 0 or acts.max() >= n_actions:
            raise ValueError(f"Actions must lie in 0..{n_actions - 1}, got {acts.tolist()}.")
        return th.as_tensor(acts.reshape(-1), device=model.device, dtype=th.long)

    def psi_at(self, obs: PyTorchObs, actions: th.Tensor, current: bool) -> th.Tensor:
        """ψ of the policies (the current one last, with ``current``) at given actions, shape
        (n_policies, batch, n_heads, d+1)."""
        model = self.model
        if isinstance(model.action_space, spaces.Box):
            return model._policies_psi(obs, actions, current)
        psi = model._policies_psi(obs, None, current)  # (P, batch, heads, |A|, d+1)
        index = actions.reshape(1, -1, 1, 1, 1).expand(psi.shape[0], -1, psi.shape[2], 1, psi.shape[4])
        return psi.gather(3, index).squeeze(3)

    def _psi(self, obs: np.ndarray, actions: np.ndarray) -> th.Tensor:
        obs_tensor, _ = self.model.policy.obs_to_tensor(obs)
        acts = self._prepare_actions(actions, len(obs_tensor))
        if not self.records:  # no policy: the current one's pass gives the other dimensions
            return self.psi_at(obs_tensor, acts, current=True)[:0]
        return self.psi_at(obs_tensor, acts, current=False)

    def q_values(self, obs: np.ndarray, actions: np.ndarray, w: object | None = None) -> np.ndarray:
        """
        Q-values ``ψ(s, a, χ_i)ᵀ[w, 1]`` of every library policy i (min over critic heads).

        :param obs: Observations, shape ``(n, *obs_shape)`` (or one observation).
        :param actions: Actions in the env's units, shape (n, action_dim), or indices (n,) for Discrete.
        :param w: Task weights (default: the current task).
        :return: Q, shape (n, n_policies), columns in library order.
        :raises ValueError: for a model that cannot value library policies, or bad shapes.
        """
        self._require("library values")
        with th.no_grad():
            q = (self._psi(obs, actions) @ self._weights_bar(w)).min(dim=2).values  # (P, n)
        return q.t().cpu().numpy()

    def successor_features(self, obs: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """
        ``ψ(s, a, χ_i)`` of every library policy i and critic head (``ψ[..., :d] @ w`` is the policy's
        expected discounted return on w; the last component the discounted entropy bonus).

        :param obs: Observations, shape ``(n, *obs_shape)`` (or one observation).
        :param actions: Actions in the env's units, shape (n, action_dim), or indices (n,) for Discrete.
        :return: ψ, shape (n, n_policies, n_heads, d+1), policies in library order.
        """
        self._require("library successor features")
        with th.no_grad():
            return self._psi(obs, actions).transpose(0, 1).cpu().numpy()

    def gpi_q_values(self, obs: np.ndarray, actions: np.ndarray, w: object | None = None) -> np.ndarray:
        """
        The GPI value ``max_j Q_j(s, a)`` over the library and the current policy (min over heads).

        :param obs: Observations, shape ``(n, *obs_shape)`` (or one observation).
        :param actions: Actions in the env's units (Box) or indices (Discrete), one per observation.
        :param w: Task weights (default: the current task).
        :return: Shape (n,).
        """
        self._require("GPI values")
        obs_tensor, _ = self.model.policy.obs_to_tensor(obs)
        acts = self._prepare_actions(actions, len(obs_tensor))
        with th.no_grad():
            psi = self.psi_at(obs_tensor, acts, current=True)
            q = (psi @ self._weights_bar(w)).min(dim=2).values.max(dim=0).values
        return q.cpu().numpy()

    def gpi_predict(
        self,
        observation: np.ndarray,
        w: object | None = None,
        deterministic: bool = True,
        *,
        spread: float = 0.0,
        switching: bool | float = False,
        state: tuple[np.ndarray, ...] | None = None,
        episode_start: np.ndarray | None = None,
    ) -> tuple[np.ndarray, None]:
        """
        Act by GPI over the library and the current actor. Returns what SB3's ``predict`` returns and
        takes its keywords (so that it drops into evaluation code such as SB3's ``evaluate_policy``);
        unlike ``predict``, its second positional parameter is ``w`` and ``deterministic`` defaults to
        ``True``.

        Box actions: the candidates are each actor's action at s (its mean with ``deterministic``,
        else a sample), and with ``spread`` also its sigma points. Discrete actions: with
        ``deterministic`` every action is a candidate (GPI as Barreto et al.), else each actor's
        sampled action.

        With ``switching``, it acts by policy switching (Chang et al. 2004): the candidates are each
        actor's own actions (as above; Discrete too), each valued only under the actor it came from, and
        the candidate of highest ``Q_j(s, a_j)`` is taken. It compares one value per candidate where GPI
        compares every policy's value of every candidate. A ``switching`` strictly between 0 and 1 acts
        between the two: the same candidates, each valued as
        ``switching·Q_j(s, a_j) + (1 - switching)·max_k Q_k(s, a_j)``, its own policy's value mixed
        with the best of every policy's value of it: near 0 it acts as GPI with Box actions, while
        deterministic Discrete GPI compares every action, not only the policies' own.

        :param observation: One observation or a batch.
        :param w: Task weights (default: the current task).
        :param deterministic: See above.
        :param spread: With ``deterministic`` and Box actions, also take as candidates each actor's
            ``tanh(μ ± spread·σ_i e_i)`` for every action dimension i (μ, σ its Gaussian before the
            squashing): 2·dim(A) more per actor (0: the means only).
        :param switching: Act by policy switching instead of GPI (``True``), or a number in [0, 1]: the
            share of each candidate's value that is its own policy's (``False`` or 0: GPI, ``True`` or
            1: policy switching).
        :param state: SB3's recurrent state: ignored (the policies have none).
        :param episode_start: SB3's episode starts: ignored.
        :return: The actions in the env's units, and ``None``.
        """
        self._require("GPI")
        self._check_spread(spread, deterministic)
        share = switching_share(switching)
        obs_tensor, vectorized = self.model.policy.obs_to_tensor(observation)
        if not isinstance(obs_tensor, th.Tensor):
            raise TypeError("GPI supports array observations, not dict observations.")
        w_bar = self._weights_bar(w)
        with th.no_grad():
            if share:
                candidates, values = self._switching(obs_tensor, w_bar, deterministic, float(spread), share)
                chosen = _pick(candidates, values)
            else:
                chosen = self.model._gpi_actions(obs_tensor, w_bar, deterministic, float(spread))
        return self._env_actions(chosen, vectorized), None

    def _env_actions(self, actions: th.Tensor, vectorized: bool) -> np.ndarray:
        """Actions of the networks in the env's units (as SB3's ``predict`` returns them)."""
        model = self.model
        out = actions.cpu().numpy()
        if isinstance(model.action_space, spaces.Box):
            out = model.policy.unscale_action(out.reshape(-1, *model.action_space.shape))
        else:
            out = out.reshape(-1)
        return out if vectorized else out[0]

    def gpi_choose(self, obs: th.Tensor, candidates: th.Tensor, w_bar: th.Tensor) -> th.Tensor:
        """
        The candidate with the highest GPI value at each observation.

        :param obs: Observations, batch first (n of them).
        :param candidates: Candidate actions, shape (C, n, ...) (scaled Box actions or indices).
        :param w_bar: [w, 1].
        :return: The chosen actions, shape (n, ...).
        """
        return _pick(candidates, self._candidate_values(obs, candidates, w_bar).max(dim=0).values)

    def _candidate_values(self, obs: th.Tensor, candidates: th.Tensor, w_bar: th.Tensor) -> th.Tensor:
        """``Q_j(s, a_c)`` of every policy j (the library's, then the current one) at every candidate c,
        min over critic heads: shape (J, C, n)."""
        n_candidates, n_obs = candidates.shape[:2]
        repeated = obs.repeat(n_candidates, *([1] * (obs.dim() - 1)))  # candidate-major: (C * n, ...)
        flat = candidates.reshape(n_candidates * n_obs, *candidates.shape[2:])
        psi = self.psi_at(repeated, flat, current=True)  # (J, C * n, heads, d+1)
        return (psi @ w_bar).min(dim=2).values.view(-1, n_candidates, n_obs)

    def _switching(
        self, obs: th.Tensor, w_bar: th.Tensor, deterministic: bool, spread: float, share: float = 1.0
    ) -> tuple[th.Tensor, th.Tensor]:
        """The candidates (C, n, ...) and each one's value under the policy it came from, (C, n); with
        ``share`` below 1, that value times ``share`` plus ``1 - share`` times the best policy's value
        of the candidate."""
        candidates = self.candidates(obs, deterministic, spread)
        values = self._candidate_values(obs, candidates, w_bar)
        n_policies = values.shape[0]
        owners = th.arange(n_policies, device=values.device)
        if spread:  # each actor's sigma points follow the actors' actions, 2·dim(A) per actor
            owners = th.cat([owners, owners.repeat_interleave(2 * candidates.shape[-1])])
        own = values[owners, th.arange(len(owners), device=values.device)]
        if share == 1.0:
            return candidates, own
        return candidates, share * own + (1.0 - share) * values.max(dim=0).values

    def switching_q_values(
        self,
        observation: np.ndarray,
        w: object | None = None,
        deterministic: bool = True,
        *,
        spread: float = 0.0,
        share: float = 1.0,
    ) -> np.ndarray:
        """
        What policy switching compares: each candidate's value under the policy it came from,
        ``Q_j(s, a_j)`` (min over critic heads); with ``share`` below 1, what ``gpi_predict(...,
        switching=share)`` compares, ``share·Q_j(s, a_j) + (1 - share)·max_k Q_k(s, a_j)``.

        :param observation: Observations, shape ``(n, *obs_shape)`` (or one observation).
        :param w: Task weights (default: the current task).
        :param deterministic: The candidates as in :meth:`gpi_predict`: each actor's mean (Box) or most
            likely action (Discrete), else a sample.
        :param spread: Add each actor's sigma points, as in :meth:`gpi_predict`.
        :param share: The share of each candidate's value that is its own policy's, in (0, 1].
        :return: Shape (n, n_candidates): the library's policies in order, the current actor, then with
            ``spread`` each actor's sigma points.
        """
        self._require("policy switching")
        self._check_spread(spread, deterministic)
        own = switching_share(share)
        if not own:
            raise ValueError("share must be above 0 (at 0 GPI compares every policy's value: gpi_q_values)")
        obs_tensor, _ = self.model.policy.obs_to_tensor(observation)
        with th.no_grad():
            values = self._switching(obs_tensor, self._weights_bar(w), deterministic, float(spread), own)[1]
        return values.t().cpu().numpy()

    def _check_spread(self, spread: object, deterministic: bool) -> None:
        """:raises TypeError, ValueError: for a ``spread`` GPI cannot take (see :meth:`gpi_predict`)."""
        if isinstance(spread, bool) or not isinstance(spread, (int, float)):
            raise TypeError(f"spread must be a number >= 0, got {spread!r}")
        if not np.isfinite(spread) or spread < 0:
            raise ValueError(f"spread must be a finite number >= 0, got {spread!r}")
        if spread and not (
            deterministic and isinstance(self.model.action_space, spaces.Box) and not self.model.use_sde
        ):
            raise ValueError(
                "spread adds sigma points to deterministic GPI over Gaussian actors (Box actions, no "
                "gSDE); give deterministic=True, or leave spread at 0 (discrete GPI already compares "
                "every action)."
            )

    def candidates(self, obs: th.Tensor, deterministic: bool, spread: float = 0.0) -> th.Tensor:
        """
        Every library actor's and the current actor's action at ``obs`` and, with ``spread``, each one's
        sigma points ``tanh(μ ± spread·σ_i e_i)`` (see :meth:`gpi_predict`).

        :return: Shape (n_candidates, n, ...): the actors' actions first, in library order, the current
            actor last.
        """
        actors: list[Any] = [*self.actors(), self.model.actor]
        actions = [actor(obs, deterministic=deterministic) for actor in actors]
        for actor in actors if spread else []:
            mean, log_std, _ = actor.get_action_dist_params(obs)  # SB3's SAC actor
            shifts = th.diag_embed(spread * log_std.exp())  # (n, dim, dim): row i shifts dimension i
            for sign in (1.0, -1.0):
                actions.extend(th.tanh(mean + sign * shifts[:, i]) for i in range(mean.shape[-1]))
        return th.stack(actions)

    def predict(
        self, observation: np.ndarray, index: int, deterministic: bool = True
    ) -> tuple[np.ndarray, None]:
        """
        Act with library actor ``index`` (as SB3's ``predict`` of that actor).

        :param observation: One observation or a batch.
        :param index: Position in :attr:`policies`.
        :param deterministic: Take the actor's mean (Box) / most likely action (Discrete).
        :return: Actions in the env's units, and ``None``.
        """
        n = len(self.records)
        if isinstance(index, bool) or not isinstance(index, (int, np.integer)) or not -n <= index < n:
            raise ValueError(
                f"index must be an integer in 0..{n - 1}, or -{n}..-1 counting from the end (the library "
                f"has {n} policies), got {index!r}."
            )
        obs_tensor, vectorized = self.model.policy.obs_to_tensor(observation)
        with th.no_grad():
            actions = self.actors()[int(index) % n](obs_tensor, deterministic=deterministic)
        return self._env_actions(actions, vectorized), None
