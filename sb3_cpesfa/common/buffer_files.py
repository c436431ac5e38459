"""Replay-buffer files that hold only the filled part of the buffer.

SB3's ``save_replay_buffer`` pickles the whole preallocated buffer (``buffer_size`` transitions, even
when 600 of 10⁶ are used). :func:`save_compact_buffer` writes a standard pickle whose arrays are cut to
the transitions stored (all of them once the buffer is full), in their own dtypes (the observations in
the observation space's); unpickling — SB3's ``load_replay_buffer`` does it — rebuilds the buffer at its
full size, equal array by array to the one saved. Next observations are stored only where they differ
from the following row's observation (once per episode, not once per transition). Works for any SB3
``ReplayBuffer`` subclass (also with dict observations).
"""

from __future__ import annotations

import io
import pickle
from typing import Any

import numpy as np
from stable_baselines3.common.buffers import ReplayBuffer


def filled_size(buffer: ReplayBuffer) -> int:
    """
    :param buffer: A replay buffer.
    :return: The number of leading rows (per env) that hold data: every row once it is full; with
        ``optimize_memory_usage`` one more (the last next-observation lies at ``pos``).
    """
    if buffer.full:
        return buffer.buffer_size
    rows = buffer.pos + (1 if getattr(buffer, "optimize_memory_usage", False) else 0)
    return min(rows, buffer.buffer_size)


def _cut(value: Any, size: int, rows: int) -> tuple[Any, bool]:
    if isinstance(value, np.ndarray) and value.ndim >= 1 and value.shape[0] == size:
        return np.ascontiguousarray(value[:rows]), True
    if (
        isinstance(value, dict)
        and value
        and all(isinstance(v, np.ndarray) and v.ndim >= 1 and v.shape[0] == size for v in value.values())
    ):
        return {k: np.ascontiguousarray(v[:rows]) for k, v in value.items()}, True
    return value, False


def _pad(value: Any, size: int) -> Any:
    if isinstance(value, dict):
        return {k: _pad(v, size) for k, v in value.items()}
    full = np.zeros((size, *value.shape[1:]), dtype=value.dtype)
    full[: len(value)] = value
    return full


def _differs(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Per (row, env): whether two arrays of shape (rows, n_envs, ...) differ in any byte."""
    rows, n_envs = a.shape[:2]
    return np.any(
        a.view(np.uint8).reshape(rows, n_envs, -1) != b.view(np.uint8).reshape(rows, n_envs, -1), axis=-1
    )


def _successor_form(observations: np.ndarray, next_observations: np.ndarray) -> dict[str, np.ndarray]:
    """
    ``next_observations`` (filled rows) as the entries that differ from the following row's
    observation: within an episode the next observation *is* the next row's observation, so this
    stores about one observation per episode instead of one per transition. Exact, byte for byte.
    """
    shifted = np.zeros_like(next_observations)
    shifted[:-1] = observations[1 : len(next_observations)]
    mask = _differs(next_observations, shifted)
    mask[-1] = True  # the last row has no following row
    return {"mask": mask, "values": next_observations[mask]}


def _from_successor_form(observations: np.ndarray, form: dict[str, np.ndarray]) -> np.ndarray:
    mask = form["mask"]
    next_observations = np.zeros((len(mask), *observations.shape[1:]), dtype=form["values"].dtype)
    next_observations[:-1] = observations[1 : len(mask)]
    next_observations[mask] = form["values"]
    return next_observations


def restore_buffer(
    cls: type[ReplayBuffer],
    state: dict[str, Any],
    cut: list[str],
    successor: dict[str, np.ndarray] | None = None,
) -> ReplayBuffer:
    """
    Rebuild a buffer saved by :func:`save_compact_buffer` (called by ``pickle``).

    :param cls: The buffer class.
    :param state: Its attributes, the arrays named in ``cut`` holding only their filled rows.
    :param cut: The attributes to pad back to ``buffer_size`` rows (with zeros, as a new buffer).
    :param successor: ``next_observations`` in the form of :func:`_successor_form` (``None``: in
        ``state``).
    :return: The buffer.
    """
    if successor is not None:
        state = {**state, "next_observations": _from_successor_form(state["observations"], successor)}
    buffer = cls.__new__(cls)
    size = int(state["buffer_size"])
    buffer.__dict__.update({k: _pad(v, size) if k in cut else v for k, v in state.items()})
    return buffer


class _CompactPickler(pickle.Pickler):
    """Pickles replay buffers through :func:`restore_buffer`, everything else as ``pickle`` does."""

    def reducer_override(self, obj: Any) -> Any:
        if not isinstance(obj, ReplayBuffer):
            return NotImplemented
        size, rows = obj.buffer_size, filled_size(obj)
        state, cut = {}, []
        for key, value in vars(obj).items():
            state[key], was_cut = _cut(value, size, rows)
            if was_cut:
                cut.append(key)
        observations, next_observations = state.get("observations"), state.get("next_observations")
        if (
            rows > 0
            and "observations" in cut
            and "next_observations" in cut
            and isinstance(observations, np.ndarray)
            and isinstance(next_observations, np.ndarray)
            and observations.dtype == next_observations.dtype
        ):
            successor = _successor_form(observations, next_observations)
            del state["next_observations"]
            return restore_buffer, (type(obj), state, cut, successor)
        return restore_buffer, (type(obj), state, cut)


def save_compact_buffer(buffer: ReplayBuffer, file: io.BufferedIOBase | Any) -> None:
    """
    Pickle a replay buffer with only its filled rows.

    :param buffer: The buffer.
    :param file: A binary file open for writing.
    """
    _CompactPickler(file, protocol=pickle.HIGHEST_PROTOCOL).dump(buffer)
