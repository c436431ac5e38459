"""The successor-feature task contract shared by every environment of the package.

An SF task env is a :class:`gymnasium.Env` that also

* has ``phi_dim`` (d) and ``task`` (w, shape (d,));
* has ``set_task(w)``, which validates w and changes nothing but the reward;
* returns ``info["phi"]`` (shape (d,)) on every step and the reward ``float(phi @ w)``;
* keeps all its randomness in ``self.np_random``.

Optionally it has ``upper_bound(w=None)``, an upper bound on the return of one episode under a task,
used to normalise scores. An env that still names d ``feature_dim`` (the contract's former name) is
read with a ``DeprecationWarning``.
"""

from __future__ import annotations

import numpy as np

from sb3_cpesfa.common.utils import warn_renamed
from sb3_cpesfa.tasks import validate_task

#: The 9 discrete actions {-1, 0, 1}^2 of the discretised envs (paper appendix A), index -> the two
#: components of the continuous action it applies.
NINE_ACTIONS = np.array([(a, b) for a in (-1.0, 0.0, 1.0) for b in (-1.0, 0.0, 1.0)], dtype=np.float32)


class SFTaskMixin:
    """
    Mixin adding the task part of the SF contract (``phi_dim``, ``task``, ``set_task``, the reward).

    A subclass sets :attr:`phi_dim` and calls :meth:`_init_task` in its constructor, then computes
    its reward with :meth:`sf_reward`. :meth:`_on_task_changed` is a hook (for example to recolour the
    targets of a rendering); it must not touch dynamics, spaces or state.
    """

    phi_dim: int
    _task: np.ndarray

    @property
    def feature_dim(self) -> int:
        """Deprecated name of :attr:`phi_dim`."""
        warn_renamed("feature_dim", "phi_dim")
        return self.phi_dim

    @feature_dim.setter
    def feature_dim(self, value: int) -> None:
        warn_renamed("feature_dim", "phi_dim")
        self.phi_dim = value

    def _init_task(self, task: object | None, default: np.ndarray) -> None:
        """
        Set the first task.

        :param task: The task given by the user, or ``None`` for ``default``.
        :param default: The default task weights.
        """
        self.set_task(default if task is None else task)

    @property
    def task(self) -> np.ndarray:
        """The current task weights w (a copy), shape (phi_dim,)."""
        return self._task.copy()

    def set_task(self, w: object) -> None:
        """
        Change the task: from now on the reward is ``phi @ w``.

        :param w: The new weights, shape (phi_dim,), finite numbers.
        :raises ValueError: if ``w`` has the wrong shape or holds a non-number or non-finite value.
        """
        self._task = validate_task(w, self.phi_dim)
        self._on_task_changed()

    def _on_task_changed(self) -> None:
        """Hook called after every :meth:`set_task`; the default does nothing."""

    def sf_reward(self, phi: np.ndarray) -> float:
        """
        Reward of features ``phi`` under the current task.

        :param phi: The features of one transition, shape (phi_dim,).
        :return: ``float(phi @ w)``.
        """
        return float(phi @ self._task)
