"""A model's own estimate of the value of an episode's start, ``Q(s0, a0)``, and the measured discounted
returns to compare it with.

``a0`` is the action the evaluated policy took at the episode's first state ``s0``. For models with
``q_values`` (CPeSFA-SAC, SF-SAC: ``ψ(s0, a0, χπ)ᵀ[w, 1]``) the estimate is the minimum over the critic
heads (the clipped double Q the model trains with; SF-DQN, whose heads are its stored policies and
which acts by GPI over them: the maximum), for SB3 SAC the minimum of its critic's heads. It is
compared with the measured discounted return ``Σ_t γ^t r_t`` of the same episode (γ of the model).
Both critics estimate SAC's *soft* value, which includes the discounted entropy bonus of the stochastic
policy, so even a perfect critic sits a little above the measured return of the deterministic policy.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import torch as th
from stable_baselines3 import SAC
from stable_baselines3.common.base_class import BaseAlgorithm


def value_estimate(model: BaseAlgorithm, obs: np.ndarray, action: np.ndarray, w: np.ndarray) -> float | None:
    """
    The model's estimate of the value of taking ``action`` in ``obs`` under task ``w`` (see the module
    docstring).

    :param model: The model.
    :param obs: One observation.
    :param action: One action, in the env's units.
    :param w: The task weights.
    :return: The minimum over critic heads, or ``None`` for a model without a critic.
    """
    from sb3_cpesfa.sfdqn import SFDQN  # the algorithms import this package's common modules

    q_values = getattr(model, "q_values", None)
    if callable(q_values):
        heads = q_values(np.asarray(obs)[None], np.asarray(action)[None], w=w)
        # SF-DQN's heads are the stored policies and it acts by GPI: its value is the max over them.
        # Every other model's heads are an ensemble of critics of one policy: clipped double Q, the min.
        return float(np.max(heads) if isinstance(model, SFDQN) else np.min(heads))
    if isinstance(model, SAC):
        obs_tensor, _ = model.policy.obs_to_tensor(obs)
        scaled = model.policy.scale_action(np.asarray(action, dtype=np.float32).reshape(1, -1))
        with th.no_grad():
            heads = model.critic(obs_tensor, th.as_tensor(scaled, device=model.device))
        return float(th.cat(heads, dim=1).min())
    return None


def gpi_value_estimate(model: BaseAlgorithm, obs: np.ndarray, action: np.ndarray, w: np.ndarray) -> float:
    """
    The GPI value of taking ``action`` in ``obs``: ``max_j Q_j(s, a)`` over the model's library and
    current policy (each the min over critic heads), what GPI acts on.

    :param model: A model with a policy library.
    :param obs: One observation.
    :param action: One action, in the env's units.
    :param w: The task weights.
    :return: The value.
    """
    return float(model.gpi_q_values(np.asarray(obs)[None], np.asarray(action)[None], w=w)[0])  # type: ignore[attr-defined]


class EpisodeStarts:
    """
    The callback of SB3's :func:`~stable_baselines3.common.evaluation.evaluate_policy` that keeps, for
    each episode it counts, the episode's first observation and action and its discounted return
    ``Σ_t γ^t r_t``, in the order of the returns ``evaluate_policy`` gives (an episode of a
    ``Monitor``-wrapped env ends where ``evaluate_policy`` counts one: where ``Monitor`` reports it).

    :param n_envs: The eval env's number of envs.
    :param gamma: The discount factor.
    """

    def __init__(self, n_envs: int, gamma: float) -> None:
        self.gamma = float(gamma)
        self._steps = np.zeros(n_envs, dtype=np.int64)
        self._returns = np.zeros(n_envs)
        self._first: list[tuple[Any, np.ndarray] | None] = [None] * n_envs
        #: Each finished episode's first observation and action.
        self.starts: list[tuple[Any, np.ndarray]] = []
        #: Each finished episode's discounted return.
        self.discounted_returns: list[float] = []

    def __call__(self, local_vars: dict[str, Any], global_vars: dict[str, Any]) -> None:
        """
        Take one env's step of ``evaluate_policy`` (called with its ``locals()`` and ``globals()``).

        :param local_vars: ``evaluate_policy``'s local variables (``i``, ``observations``, ``actions``,
            ``reward``, ``done``, ``info``, ``is_monitor_wrapped``).
        :param global_vars: Its global variables (unused).
        """
        i = int(local_vars["i"])
        if self._steps[i] == 0:
            observations = local_vars["observations"]
            obs = (
                {key: value[i] for key, value in observations.items()}
                if isinstance(observations, dict)
                else observations[i]
            )
            self._first[i] = (obs, np.asarray(local_vars["actions"][i]))
        self._returns[i] += self.gamma ** int(self._steps[i]) * float(local_vars["reward"])
        self._steps[i] += 1
        counted = not local_vars["is_monitor_wrapped"] or "episode" in local_vars["info"]
        if local_vars["done"] and counted:
            first = self._first[i]
            assert first is not None
            self.starts.append(first)
            self.discounted_returns.append(float(self._returns[i]))
            self._steps[i], self._returns[i], self._first[i] = 0, 0.0, None

    def value_estimates(self, model: BaseAlgorithm, w: np.ndarray, gpi: bool = False) -> list[float] | None:
        """
        The model's ``Q(s0, a0)`` of each finished episode (:func:`value_estimate`, or with ``gpi``
        :func:`gpi_value_estimate`).

        :param model: The evaluated model.
        :param w: The task weights.
        :param gpi: The GPI value instead of the model's own.
        :return: One estimate per episode, or ``None`` for a model without a critic or observations
            that are not arrays.
        """
        if any(isinstance(obs, dict) for obs, _ in self.starts):
            return None
        estimate: Callable[[BaseAlgorithm, np.ndarray, np.ndarray, np.ndarray], float | None] = (
            gpi_value_estimate if gpi else value_estimate
        )
        values = [estimate(model, obs, action, w) for obs, action in self.starts]
        kept = [float(value) for value in values if value is not None]
        return kept if len(kept) == len(values) and kept else None
