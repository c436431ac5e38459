"""Adapter turning any MO-Gymnasium environment (vector reward) into an SF task env."""

from __future__ import annotations

from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np

from sb3_cpesfa.envs.core import SFTaskMixin


class MOTaskWrapper(gym.Wrapper, SFTaskMixin):
    """
    Wrap a multi-objective env so that its vector reward becomes the features ``phi`` and the reward
    becomes the scalar ``phi @ w`` (the SF contract of :mod:`sb3_cpesfa.envs.core`).

    Note: MO-Gymnasium measures some vector rewards before the step (for example ``mo-reacher``), our
    own envs after it; the wrapper passes the env's vector on unchanged.

    :param env: An env whose ``step`` returns a 1-D reward vector and that has ``reward_space``
        (every MO-Gymnasium env).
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
        self.feature_dim = int(shape[0])
        self._init_task(task, np.full(self.feature_dim, 1.0 / self.feature_dim))

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        obs, vector_reward, terminated, truncated, info = self.env.step(action)
        phi = np.asarray(vector_reward, dtype=np.float64).reshape(self.feature_dim)
        info = dict(info)
        info["phi"] = phi
        return obs, self.sf_reward(phi), terminated, truncated, info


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
