"""Setting the task of an SB3 model: the model, its replay buffer and its training envs together."""

from __future__ import annotations

from typing import Any, TypeVar

import numpy as np
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.type_aliases import GymEnv
from stable_baselines3.common.vec_env import VecEnv

from sb3_cpesfa.common.action_spaces import ActionSpaceCheckMixin
from sb3_cpesfa.common.buffers import PhiReplayBuffer
from sb3_cpesfa.common.saved_class import check_saved_class, class_path
from sb3_cpesfa.tasks import validate_task


def env_feature_dim(env: VecEnv) -> int:
    """
    The number of successor features d of a vectorised SF task env.

    :param env: The env.
    :return: Its ``feature_dim``.
    :raises ValueError: if the env is not an SF task env or its sub-envs disagree.
    """
    try:
        dims = set(env.get_attr("feature_dim"))
    except AttributeError as err:
        raise ValueError(
            "The env has no `feature_dim`: successor-feature algorithms need an SF task env "
            "(e.g. gym.make('cpesfa/Reacher-v0'), or an MO-Gymnasium env wrapped in MOTaskWrapper)."
        ) from err
    if len(dims) != 1:
        raise ValueError(f"The sub-envs disagree on feature_dim: {sorted(dims)}.")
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
    weights = validate_task(w, env_feature_dim(env))
    _broadcast_task(weights, getattr(model, "replay_buffer", None), env)
    return weights


def _broadcast_task(weights: np.ndarray, buffer: object, env: VecEnv | None) -> None:
    """Give validated task weights to a φ replay buffer (if that is what ``buffer`` is) and to the envs."""
    if isinstance(buffer, PhiReplayBuffer):
        buffer.set_task(weights)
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


SelfTaskModel = TypeVar("SelfTaskModel", bound="SFTaskModelMixin")


class SFTaskModelMixin(ActionSpaceCheckMixin):
    """
    Task handling for the package's algorithms: ``model.task``, ``model.feature_dim`` and
    :meth:`set_task`, which updates the model, its φ replay buffer and every training env.
    ``model.task_start_timestep`` is the env step at which the current task began (set when
    :meth:`set_task` gives a task other than the current one; saved with the model, so a reload or a
    resumed run keeps it): per-task schedules (ε restarts, GPI collection) count from it.

    The host class is an SB3 algorithm; it calls :meth:`_setup_task` from ``_setup_model``. Its envs'
    action spaces are checked (:class:`~sb3_cpesfa.common.action_spaces.ActionSpaceCheckMixin`), an
    env given by ``set_env`` gets the model's task, and ``load`` refuses a zip saved by another
    algorithm (:func:`~sb3_cpesfa.common.saved_class.check_saved_class`).
    """

    feature_dim: int
    task: np.ndarray
    task_start_timestep: int
    env: VecEnv | None
    replay_buffer: Any

    def _setup_feature_dim(self) -> None:
        """Work out ``feature_dim`` from the env, or keep the loaded one (checked against the env)."""
        if self.env is not None:
            dim = env_feature_dim(self.env)
            if getattr(self, "feature_dim", dim) != dim:
                raise ValueError(
                    f"The env has {dim} successor features but the model was built for {self.feature_dim}."
                )
            self.feature_dim = dim
        if not hasattr(self, "feature_dim"):
            raise ValueError("The model needs an SF task env to work out feature_dim: give one (env=...).")

    def _setup_task(self, task: object | None) -> None:
        """
        Set the first task, after :meth:`_setup_feature_dim`.

        :param task: Task weights given by the user; ``None`` keeps a loaded task or takes the env's.
        """
        if task is None:
            task = getattr(self, "task", None)
        if task is None and self.env is not None:
            task = self.env.get_attr("task", indices=0)[0]
        if task is None:
            raise ValueError("No task given and the env has none: pass task=[...] to the model.")
        self._check_reward_normalization()
        self.set_task(task)

    def set_task(self, w: object) -> None:
        """
        Switch to task ``w``: the model's value estimates, the replay buffer's rewards and every
        training env's reward all use ``w`` from now on.

        :param w: Task weights, shape (feature_dim,), finite.
        :raises ValueError: for a wrong shape, a non-number or a non-finite value.
        """
        self.task = validate_task(w, self.feature_dim)
        _broadcast_task(self.task, self.replay_buffer, self.env)
        started = getattr(self, "_started_task", None)
        if started is None or not np.array_equal(started, self.task):  # a new task, not a reload
            self.task_start_timestep = int(getattr(self, "num_timesteps", 0))
            self._started_task = self.task.copy()
        self._on_task_changed()

    def set_env(self, env: GymEnv, force_reset: bool = True) -> None:
        """
        SB3's ``set_env``, and the new env takes on the model's task (as at construction and ``load``).

        :param env: The new environment.
        :param force_reset: See SB3's ``set_env``.
        """
        super().set_env(env, force_reset)  # type: ignore[misc]
        self._check_reward_normalization()
        task = getattr(self, "task", None)
        if task is not None:
            _broadcast_task(task, None, self.env)

    def _check_reward_normalization(self) -> None:
        """:raises ValueError: for a ``VecNormalize`` env that normalises rewards (they would be ignored)."""
        normalize = self.get_vec_normalize_env()  # type: ignore[attr-defined]  # the host's (SB3's)
        if normalize is not None and normalize.norm_reward:
            raise ValueError(
                f"VecNormalize(norm_reward=True) cannot normalise the rewards of {type(self).__name__}: its "
                "replay buffer computes every reward from φ for the current task (and an SF critic learns "
                "from φ itself). Use VecNormalize(norm_reward=False); observations may still be normalised."
            )

    @classmethod
    def load(cls: type[SelfTaskModel], path: Any, *args: Any, **kwargs: Any) -> SelfTaskModel:
        """
        SB3's ``load`` (same arguments), after checking that ``path`` holds a model of this class.

        :param path: The saved model (a path, with or without ``.zip``, or a file object).
        :param args: SB3's ``load`` arguments (``env``, ``device``, ...).
        :param kwargs: SB3's ``load`` keyword arguments (attributes to set on the model).
        :return: The loaded model.
        :raises ValueError: if the zip was saved by another algorithm (naming it).
        """
        check_saved_class(cls, path)
        return super().load(path, *args, **kwargs)  # type: ignore[misc]

    def _record_algorithm_class(self) -> None:
        """Record the class in the zip's data (``algorithm_class``), so that a reader (``load``'s check,
        ``cpesfa eval``) tells the algorithm without unpickling."""
        self.algorithm_class = class_path(type(self))

    def _on_task_changed(self) -> None:
        """Hook called after every :meth:`set_task` (e.g. to refresh cached tensors)."""
