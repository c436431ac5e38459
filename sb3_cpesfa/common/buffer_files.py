"""Replay-buffer files that hold only the filled part of the buffer.

SB3's ``save_replay_buffer`` pickles the whole preallocated buffer (``buffer_size`` transitions, even
when 600 of 10⁶ are used). :func:`save_compact_buffer` writes a standard pickle whose arrays are cut to
the transitions stored (all of them once the buffer is full), in their own dtypes (the observations in
the observation space's); unpickling — SB3's ``load_replay_buffer`` does it — rebuilds the buffer at its
full size, equal array by array to the one saved. Works for any SB3 ``ReplayBuffer`` subclass (also
with dict observations).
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


def restore_buffer(cls: type[ReplayBuffer], state: dict[str, Any], cut: list[str]) -> ReplayBuffer:
    """
    Rebuild a buffer saved by :func:`save_compact_buffer` (called by ``pickle``).

    :param cls: The buffer class.
    :param state: Its attributes, the arrays named in ``cut`` holding only their filled rows.
    :param cut: The attributes to pad back to ``buffer_size`` rows (with zeros, as a new buffer).
    :return: The buffer.
    """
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
        return restore_buffer, (type(obj), state, cut)


def save_compact_buffer(buffer: ReplayBuffer, file: io.BufferedIOBase | Any) -> None:
    """
    Pickle a replay buffer with only its filled rows.

    :param buffer: The buffer.
    :param file: A binary file open for writing.
    """
    _CompactPickler(file, protocol=pickle.HIGHEST_PROTOCOL).dump(buffer)
