"""Setting the task of an SB3 model: the model, its replay buffer and its training envs together."""

from __future__ import annotations

import numpy as np
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.vec_env import VecEnv

from sb3_cpesfa.common.buffers import PhiReplayBuffer
from sb3_cpesfa.common.utils import read_phi_dim
from sb3_cpesfa.tasks import validate_task


def env_phi_dim(env: VecEnv) -> int:
    """
    The number of successor features d of a vectorised SF task env.

    :param env: The env.
    :return: Its ``phi_dim``.
    :raises ValueError: if the env is not an SF task env or its sub-envs disagree.
    """
    try:
        dims = set(read_phi_dim(env.get_attr))
    except AttributeError as err:
        raise ValueError(
            "The env has no `phi_dim`: successor-feature algorithms need an SF task env "
            "(e.g. gym.make('cpesfa/Reacher-v0'), or an MO-Gymnasium env wrapped in MOTaskWrapper)."
        ) from err
    if len(dims) != 1:
        raise ValueError(f"The sub-envs disagree on phi_dim: {sorted(dims)}.")
    return int(dims.pop())


def apply_task(model: BaseAlgorithm, w: object) -> np.ndarray:
    """
    Switch any SB3 model to task ``w``: ``model.set_task`` where the model has it (the package's
    algorithms), else the training envs, and a :class:`PhiReplayBuffer` if the model has one (this is
    how plain SB3 SAC becomes the ``sac_relabel`` baseline).

    :param model: The model.
    :param w: The task weights.
    :return: The validated weights.
    """
    set_task = getattr(model, "set_task", None)
    if callable(set_task):
        set_task(w)
        return np.asarray(model.task, dtype=np.float64)  # type: ignore[attr-defined]
    env = model.get_env()
    if env is None:
        raise ValueError("The model has no env to set the task of; pass one with model.set_env(env).")
    weights = validate_task(w, env_phi_dim(env))
    broadcast_task(weights, getattr(model, "replay_buffer", None), env)
    return weights


def broadcast_task(weights: np.ndarray, buffer: object, env: VecEnv | None) -> None:
    """
    Give validated task weights to a φ replay buffer (if that is what ``buffer``
    is) and to the envs, and check that the envs took them. The buffer then checks the envs' rewards
    against ``φᵀw`` (:attr:`~sb3_cpesfa.common.buffers.PhiReplayBuffer.check_rewards`): they are on
    its task.
    """
    if isinstance(buffer, PhiReplayBuffer):
        buffer.set_task(weights)
        buffer.check_rewards = env is not None
    if env is not None:
        env.env_method("set_task", weights)
        check_env_task(env, weights)


def check_env_task(env: VecEnv, weights: np.ndarray) -> None:
    """
    Check that every env took the task its ``set_task`` was given (read back from its ``task``).

    :param env: The envs.
    :param weights: The task they were given.
    :raises ValueError: naming the first env whose ``task`` is another one.
    """
    try:
        tasks = env.get_attr("task")
    except AttributeError:
        return  # an env without `task` to read back
    for k, task in enumerate(tasks):
        task = np.asarray(task, dtype=np.float64)
        if task.shape != weights.shape or not np.allclose(task, weights):
            raise ValueError(
                f"env {k} did not take the task its set_task was given: its task is "
                f"{np.asarray(task).tolist()}, not {weights.tolist()}. An SF task env's set_task(w) must "
                "set its task (and so its reward φᵀw) to w."
            )
