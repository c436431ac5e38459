"""ψ and Q of a model with a ``Discrete`` action space, for every action or at given ones."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces


def discrete_successor_features(
    model: Any, psi_all_actions: Callable[[Any], th.Tensor], obs: np.ndarray, actions: np.ndarray | None
) -> np.ndarray:
    """
    ψ of a discrete-action model at the given states, for all actions or the given ones.

    :param model: The model (its ``policy`` and ``action_space``).
    :param psi_all_actions: ψ of every head and action at observations as a tensor, shape
        (n, n_heads, n_actions, dim).
    :param obs: Observations, shape ``(n, *obs_shape)`` (or one observation).
    :param actions: Action indices, shape (n,) (or ``None`` for all actions).
    :return: ψ, shape (n, n_heads, n_actions, dim), or (n, n_heads, dim) at ``actions``.
    :raises ValueError: for actions of the wrong number, type or range.
    """
    obs_tensor, _ = model.policy.obs_to_tensor(obs)
    with th.no_grad():
        psi = psi_all_actions(obs_tensor).cpu().numpy()
    if actions is None:
        return psi
    assert isinstance(model.action_space, spaces.Discrete)
    n_actions = int(model.action_space.n)
    acts = np.asarray(actions)
    if acts.size != len(psi) or not np.issubdtype(acts.dtype, np.integer):
        raise ValueError(f"Expected {len(psi)} integer actions (shape ({len(psi)},)), got {acts!r}.")
    acts = acts.reshape(-1)
    if acts.min() < 0 or acts.max() >= n_actions:
        raise ValueError(f"Actions must lie in 0..{n_actions - 1}, got {acts.tolist()}.")
    return psi[np.arange(len(psi)), :, acts]
