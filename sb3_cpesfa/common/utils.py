"""Small numeric helpers."""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from contextlib import contextmanager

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
