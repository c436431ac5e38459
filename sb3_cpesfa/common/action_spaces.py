"""The action spaces an algorithm of the package acts in, checked when it is given an env."""

from __future__ import annotations

import numpy as np
from gymnasium import spaces

#: The package's algorithms for each kind of action space, named in the message for the other kind.
ALGORITHMS_FOR: dict[type[spaces.Space], str] = {
    spaces.Box: "CPeSFASAC (or SFGPISAC, SACRelabel)",
    spaces.Discrete: "CPeSFADiscreteSAC (or SFDQN, PeSFA)",
}


def check_action_space(
    algorithm: str, action_space: spaces.Space, supported: tuple[type[spaces.Space], ...]
) -> None:
    """
    :param algorithm: The algorithm's class name, for the message.
    :param action_space: An env's action space.
    :param supported: The action space types the algorithm acts in.
    :raises TypeError: if the space is none of them (naming the package's algorithm for it).
    :raises ValueError: for a ``Box`` with an infinite bound (SAC squashes its actions into the bounds).
    """
    if not isinstance(action_space, supported):
        names = ", ".join(t.__name__ for t in supported)
        others = [
            f": for {k.__name__} actions use {use}"
            for k, use in ALGORITHMS_FOR.items()
            if isinstance(action_space, k)
        ]
        hint = others[0] if others else ""
        raise TypeError(f"{algorithm} acts in {names} action spaces, but the env's is {action_space}{hint}.")
    if isinstance(action_space, spaces.Box) and not (
        np.all(np.isfinite(action_space.low)) and np.all(np.isfinite(action_space.high))
    ):
        raise ValueError(
            f"{algorithm} needs finite action bounds (its actions are squashed into them), but the env's "
            f"action space is {action_space}: give the env a Box with finite low and high."
        )
