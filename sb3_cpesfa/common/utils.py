"""Small numeric helpers."""

from __future__ import annotations

import warnings
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from typing import Any

import numpy as np
import torch as th


def check_flag(name: str, value: object) -> bool:
    """
    :param name: The option's name, for the message.
    :param value: Its value.
    :return: The value as a ``bool``.
    :raises ValueError: if it is not ``True`` or ``False`` (a NumPy bool counts).
    """
    if not isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{name} must be True or False, got {value!r}.")
    return bool(value)


def polyak_update(params: Sequence[th.Tensor], target_params: Sequence[th.Tensor], tau: float) -> None:
    """
    Polyak averaging ``target <- tau * param + (1 - tau) * target``, as SB3's ``polyak_update`` but
    over all tensors in one fused ``foreach`` operation (it runs every gradient step).

    :param params: The online parameters.
    :param target_params: The target parameters, same order and shapes.
    :param tau: The soft update coefficient in [0, 1].
    """
    if len(params) != len(target_params):
        raise ValueError(f"{len(params)} parameters but {len(target_params)} target parameters.")
    if not params:
        return
    with th.no_grad():
        th._foreach_lerp_(list(target_params), list(params), tau)


@contextmanager
def frozen(params: Sequence[th.Tensor]) -> Iterator[None]:
    """
    Within the block, ``params`` record no gradient (``requires_grad`` off, restored on exit):
    gradients still flow *through* them to other tensors, but none is computed *for* them. The actor
    update uses it for the critic, whose parameter gradients SB3's SAC computes there and discards
    (Spinning Up's SAC freezes its Q-networks the same way).

    :param params: The tensors to freeze.
    """
    states = [p.requires_grad for p in params]
    for p in params:
        p.requires_grad_(False)
    try:
        yield
    finally:
        for p, state in zip(params, states, strict=True):
            p.requires_grad_(state)


def warn_renamed(old: str, new: str, stacklevel: int = 3) -> None:
    """
    Warn that a name of the package's API was renamed (``DeprecationWarning``; the old name still works).

    :param old: The old name.
    :param new: The name to use.
    :param stacklevel: Which caller the warning points at (as ``warnings.warn``'s).
    """
    warnings.warn(f"`{old}` is deprecated: it is now `{new}`.", DeprecationWarning, stacklevel=stacklevel)


def read_phi_dim(get: Callable[[str], Any]) -> Any:
    """
    The SF dimension d of an env through an attribute getter (``get(name)``: a Gymnasium env's
    ``get_wrapper_attr``, a VecEnv's ``get_attr``): ``phi_dim``, else the former ``feature_dim`` with a
    ``DeprecationWarning``.

    :raises AttributeError: if the env has neither.
    """
    try:
        return get("phi_dim")
    except AttributeError:
        value = get("feature_dim")
        warn_renamed("feature_dim", "phi_dim", stacklevel=4)
        return value
