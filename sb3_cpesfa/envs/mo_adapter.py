"""Adapter turning any MO-Gymnasium environment (vector reward) into an SF task env."""

from __future__ import annotations

from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np
from stable_baselines3.common.monitor import Monitor

from sb3_cpesfa.envs.core import SFTaskMixin


class MOTaskWrapper(gym.Wrapper, SFTaskMixin):
    """
    Wrap a multi-objective env so that its vector reward becomes the features ``phi`` and the reward
    becomes the scalar ``phi @ w`` (the SF contract of :mod:`sb3_cpesfa.envs.core`).

    It works as SB3's ``make_vec_env(mo_id, wrapper_class=MOTaskWrapper)`` and rl-zoo3's
    ``env_wrapper: sb3_cpesfa.envs.MOTaskWrapper`` use it, where SB3's
    :class:`~stable_baselines3.common.monitor.Monitor` is already around the env: it then puts the
    conversion beneath the (innermost) Monitor, so that the Monitor logs the scalar reward, and this
    wrapper passes steps through and keeps the task of the one beneath.

    Note: MO-Gymnasium measures some vector rewards before the step (for example ``mo-reacher``), our
    own envs after it; the wrapper passes the env's vector on unchanged.

    :param env: An env whose ``step`` returns a 1-D reward vector and that has ``reward_space``
        (every MO-Gymnasium env), possibly inside SB3's ``Monitor``.
    :param task: Initial task weights (default: equal weights ``1/d``).
    """

    def __init__(self, env: gym.Env, task: object | None = None) -> None:
        super().__init__(env)
        reward_space = getattr(env.unwrapped, "reward_space", None)
        shape = getattr(reward_space, "shape", None)
        if not shape or len(shape) != 1:
            raise TypeError(
                "MOTaskWrapper needs a multi-objective env with a 1-D `reward_space`; "
                f"{env} has {reward_space!r}."
            )
        self.phi_dim = int(shape[0])
        #: The wrapper beneath a Monitor that converts the reward (``None``: this one does).
        self._inner: MOTaskWrapper | None = None
        monitor = _innermost_monitor(env)
        if monitor is not None:
            self._inner = MOTaskWrapper(monitor.env, task)
            monitor.env = self._inner
        self._init_task(task, np.full(self.phi_dim, 1.0 / self.phi_dim))

    def set_task(self, w: object) -> None:
        """
        Change the task: from now on the reward is ``phi @ w``.

        :param w: The new weights, shape (phi_dim,), finite numbers.
        :raises ValueError: if ``w`` has the wrong shape or holds a non-number or non-finite value.
        """
        super().set_task(w)
        if self._inner is not None:
            self._inner.set_task(self._task)

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        if self._inner is not None:
            return self.env.step(action)  # converted beneath the Monitor
        obs, vector_reward, terminated, truncated, info = self.env.step(action)
        phi = np.asarray(vector_reward, dtype=np.float64).reshape(self.phi_dim)
        info = dict(info)
        info["phi"] = phi
        return obs, self.sf_reward(phi), terminated, truncated, info


def _innermost_monitor(env: gym.Env) -> Monitor | None:
    """The SB3 Monitor nearest to the base env in a wrapper chain, if any."""
    found = None
    while isinstance(env, gym.Wrapper):
        if isinstance(env, Monitor):
            found = env
        env = env.env
    return found


def make_mo_env(env_id: str, task: object | None = None, **kwargs: Any) -> MOTaskWrapper:
    """
    ``mo_gymnasium.make(env_id)`` wrapped in :class:`MOTaskWrapper`.

    :param env_id: An MO-Gymnasium id such as ``"mo-reacher-v5"``.
    :param task: Initial task weights.
    :param kwargs: Passed to ``mo_gymnasium.make``.
    :return: The SF task env.
    :raises ImportError: if the ``mo`` extra (mo-gymnasium) is not installed.
    """
    try:
        import mo_gymnasium
    except ImportError as err:  # pragma: no cover - depends on the installed extras
        raise ImportError("MO-Gymnasium envs need the `mo` extra: pip install 'sb3-cpesfa[mo]'.") from err
    return MOTaskWrapper(mo_gymnasium.make(env_id, **kwargs), task=task)
