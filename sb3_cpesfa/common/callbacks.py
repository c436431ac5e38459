"""The task schedule of paper Algorithm 1 as an SB3 callback: tasks 1, 2, ... in sequence in one learn()."""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Iterator, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv, sync_envs_normalization

from sb3_cpesfa.common.io import atomic_savez
from sb3_cpesfa.common.task_models import apply_task, check_env_task, env_phi_dim
from sb3_cpesfa.common.value_estimates import EpisodeStarts
from sb3_cpesfa.tasks import format_task, validate_task

#: Name of the evaluation log inside ``log_path`` (rl-zoo3's).
EVALUATIONS_FILE = "evaluations.npz"


class TaskScheduleCallback(BaseCallback):
    """
    Train on a sequence of tasks within one ``learn()`` call (paper Algorithm 1): task ``k`` runs for
    exactly ``steps_per_task`` env steps, then the model, its φ replay buffer, the training envs and
    the eval env switch to task ``k + 1``; training stops after the last task.

    Every ``eval_freq`` steps (and so at the end of each task, before the switch, when ``eval_freq``
    divides ``steps_per_task``) the model is evaluated on the current task with SB3's
    :func:`~stable_baselines3.common.evaluation.evaluate_policy`. Evaluations are written to
    ``log_path/evaluations.npz`` in rl-zoo3's format (``timesteps``, ``results``, ``ep_lengths``)
    plus ``tasks`` (the schedule position of each evaluation, 0-based) and ``task_weights``.

    With ``eval_gpi``, every evaluation also acts by GPI over the model's policy library
    (``gpi_predict``) for as many episodes, right after the actor's, on the same eval env (so the
    actor's later episodes start from other initial states than without it; training is the same).
    They are written as ``results_gpi`` and ``ep_lengths_gpi``.

    At the end of each task a model with a policy library (``snapshot_policy``) stores its actor there,
    before ``on_task_end`` runs. ``task_wall_times_s`` holds the seconds each task of this ``learn``
    took, training and evaluations (a task that started in an earlier ``learn``, e.g. before a resume,
    counts from this one's start).

    Every evaluation is written to SB3's logger (``self.logger.record``) and dumped at its own step, as
    SB3's :class:`~stable_baselines3.common.callbacks.EvalCallback` does, so TensorBoard (``-tb``) shows
    each one: ``eval/mean_reward``, ``eval/mean_ep_length``, ``eval/score`` (the mean return over the
    task's upper bound, where there is one) and ``eval/score_task_<k>`` (the same, one curve per
    schedule position k = 1, 2, ...), ``eval/discounted_return`` (the mean measured ``Σ_t γ^t r_t``),
    ``eval/q_s0_a0`` (the model's mean ``Q(s0, a0)`` of the same episodes,
    :mod:`sb3_cpesfa.common.value_estimates`) and ``eval/q_s0_a0_error`` (the two's difference); with
    ``eval_gpi`` the same of the GPI episodes with the suffix ``_gpi``. ``task/index`` is the schedule
    position of each step.

    Any other callback of the same ``learn()`` that holds an ``eval_env`` of SF task envs (SB3's
    :class:`~stable_baselines3.common.callbacks.EvalCallback`, rl-zoo3's, ...) follows the schedule too:
    its eval env is switched with the task, and its ``best_mean_reward`` starts again at ``-inf``, so
    its scores and its ``best_model.zip`` are for the task being trained (the best model of the latest
    task). Such a callback evaluates when its own ``eval_freq`` says so; where that is a task's last
    step (its ``eval_freq`` divides ``steps_per_task``), it evaluates the task that ends, before the
    switch, whichever side of this callback it is in the callback list: one placed after it is
    switched only once the step's callbacks have run.

    The schedule position is stored on the model (``model.task_schedule``), so a saved model that is
    loaded and given the same schedule continues where it stopped (with ``reset_num_timesteps=False``;
    ``learn()``'s default resets the step count and so starts the schedule again). A model that has
    finished the schedule is refused (``ValueError``) by a ``learn()`` that would train on: nothing is
    left to train (``learn(0, ...)`` still runs its callbacks' start and end).

    :param tasks: Task weights, shape (n_tasks, phi_dim), in schedule order.
    :param steps_per_task: Env steps per task (a multiple of the number of training envs).
    :param eval_env: Env to evaluate on (kept on the current task), or ``None`` for no evaluation.
    :param eval_freq: Evaluate every this many env steps (0: never).
    :param n_eval_episodes: Episodes per evaluation.
    :param log_path: Folder for ``evaluations.npz`` (``None``: keep the results in memory only).
    :param deterministic: Evaluate the deterministic policy.
    :param eval_gpi: Evaluate by GPI over the model's policy library too (the model needs
        ``gpi_predict``).
    :param on_task_end: Called with the finished task's schedule position just before a switch and
        after the last task (e.g. to save a model at each task boundary).
    :param verbose: 1 prints each switch and evaluation.
    :param upper_bounds: Each task's bound on an episode's return, for ``eval/score`` (``None`` entries:
        no bound); by default the eval env's own ``upper_bound(w)``, where it has one.
    """

    def __init__(
        self,
        tasks: Sequence[Sequence[float]] | np.ndarray,
        steps_per_task: int,
        eval_env: gym.Env | VecEnv | None = None,
        eval_freq: int = 0,
        n_eval_episodes: int = 5,
        log_path: str | os.PathLike[str] | None = None,
        deterministic: bool = True,
        on_task_end: Callable[[int], None] | None = None,
        verbose: int = 0,
        eval_gpi: bool = False,
        upper_bounds: Sequence[float | None] | None = None,
    ) -> None:
        super().__init__(verbose)
        for name, value, minimum in (("eval_freq", eval_freq, 0), ("n_eval_episodes", n_eval_episodes, 1)):
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
                raise ValueError(f"{name} must be an int >= {minimum}, got {value!r}.")
        self._set_schedule(tasks, steps_per_task)
        self.upper_bounds = _check_bounds(upper_bounds, self.n_tasks)
        self.eval_freq = int(eval_freq)
        self.n_eval_episodes = int(n_eval_episodes)
        self.eval_env: VecEnv | None = None
        if eval_env is not None:
            self.eval_env = eval_env if isinstance(eval_env, VecEnv) else DummyVecEnv([lambda: eval_env])
        self.log_path = None if log_path is None else os.fspath(log_path)
        self.deterministic = deterministic
        self.eval_gpi = bool(eval_gpi)
        self.on_task_end = on_task_end
        self.task_index = 0
        self.start_timestep = 0
        self.last_mean_reward: float | None = None
        self.evaluations_timesteps: list[int] = []
        self.evaluations_results: list[list[float]] = []
        self.evaluations_length: list[list[int]] = []
        self.evaluations_tasks: list[int] = []
        #: With ``eval_gpi``: the GPI episodes of each evaluation.
        self.evaluations_results_gpi: list[list[float]] = []
        self.evaluations_length_gpi: list[list[int]] = []
        #: Other callbacks holding an eval env that follow the schedule: (callback, runs before this one).
        self.followers: list[tuple[BaseCallback, bool]] = []
        self._pending_followers: np.ndarray | None = None
        #: Seconds each finished task took in this ``learn``, by schedule position.
        self.task_wall_times_s: dict[int, float] = {}
        self._task_started = time.perf_counter()

    def _set_schedule(self, tasks: Sequence[Sequence[float]] | np.ndarray, steps_per_task: int) -> None:
        """Validate and set the task weights and the steps per task."""
        weights = (
            np.asarray(tasks, dtype=np.float64)
            if not isinstance(tasks, np.ndarray)
            else tasks.astype(np.float64)
        )
        if weights.ndim != 2 or len(weights) == 0:
            raise ValueError(
                f"tasks must have shape (n_tasks, phi_dim) with n_tasks >= 1, got {weights.shape}."
            )
        if (
            isinstance(steps_per_task, bool)
            or not isinstance(steps_per_task, (int, np.integer))
            or steps_per_task < 1
        ):
            raise ValueError(f"steps_per_task must be an int >= 1, got {steps_per_task!r}.")
        self.tasks = np.stack([validate_task(w, weights.shape[1]) for w in weights])
        self.steps_per_task = int(steps_per_task)

    @property
    def n_tasks(self) -> int:
        """Number of tasks in the schedule."""
        return len(self.tasks)

    @property
    def total_timesteps(self) -> int:
        """Env steps of the whole schedule: pass it to ``learn``."""
        return self.n_tasks * self.steps_per_task

    @property
    def current_task(self) -> np.ndarray:
        """Weights of the task being trained now."""
        return self.tasks[self.task_index].copy()

    def _schedule_state(self) -> dict[str, Any]:
        return {
            "tasks": self.tasks.tolist(),
            "steps_per_task": self.steps_per_task,
            "start": self.start_timestep,
        }

    def _init_callback(self) -> None:
        n_envs = self.training_env.num_envs
        for name, value in (("steps_per_task", self.steps_per_task), ("eval_freq", self.eval_freq)):
            if value % n_envs != 0:
                raise ValueError(
                    f"{name}={value} must be a multiple of the number of training envs ({n_envs})."
                )
        if self.eval_gpi and not callable(getattr(self.model, "gpi_predict", None)):
            raise ValueError(
                f"eval_gpi needs a model that acts by GPI (gpi_predict); "
                f"{type(self.model).__name__} has none."
            )
        phi_dim = env_phi_dim(self.training_env)
        if self.tasks.shape[1] != phi_dim:
            raise ValueError(
                f"The tasks have {self.tasks.shape[1]} weights but the env has {phi_dim} features."
            )
        if self.eval_env is not None and not _is_task_env(self.eval_env):
            raise ValueError(
                "eval_env is not an SF task env (it has no `set_task`), so it cannot follow the "
                "schedule: give one of the training env's kind (e.g. gym.make('cpesfa/Reacher-v0'))."
            )
        saved = getattr(self.model, "task_schedule", None)
        if (
            isinstance(saved, dict)
            and saved.get("tasks") == self.tasks.tolist()
            and saved.get("steps_per_task") == self.steps_per_task
            and self.model.num_timesteps >= int(saved["start"])  # not after learn() reset the count
        ):
            self.start_timestep = int(saved["start"])  # continue a loaded model's schedule
        else:
            self.start_timestep = self.model.num_timesteps
        elapsed = self.model.num_timesteps - self.start_timestep
        # (learn() set the step count it trains to before it set up its callbacks)
        if elapsed >= self.total_timesteps and self.model._total_timesteps > self.model.num_timesteps:
            raise ValueError(
                f"The model has finished this schedule ({self.n_tasks} tasks x {self.steps_per_task} "
                f"steps from step {self.start_timestep}; it is at step {self.model.num_timesteps}): "
                "nothing is left to train. Give another schedule, or learn() with "
                "reset_num_timesteps=True to train it again."
            )
        self.task_index = min(elapsed // self.steps_per_task, self.n_tasks - 1)
        self.model.task_schedule = self._schedule_state()  # type: ignore[attr-defined]
        self._switch_to(self.task_index)
        if self.log_path is not None:
            os.makedirs(self.log_path, exist_ok=True)  # (here, not at each save: see evaluate)
            self._load_previous_evaluations()

    def _load_previous_evaluations(self) -> None:
        # A resumed run appends to the evaluations already on disk, dropping any made after the resume point.
        path = os.path.join(self.log_path or "", EVALUATIONS_FILE)
        if not os.path.exists(path):
            return
        with np.load(path) as data:
            keep = data["timesteps"] <= self.model.num_timesteps
            self.evaluations_timesteps = data["timesteps"][keep].tolist()
            self.evaluations_results = data["results"][keep].tolist()
            self.evaluations_length = data["ep_lengths"][keep].tolist()
            self.evaluations_tasks = data["tasks"][keep].tolist()
            if self.eval_gpi and "results_gpi" in data:
                self.evaluations_results_gpi = data["results_gpi"][keep].tolist()
                self.evaluations_length_gpi = data["ep_lengths_gpi"][keep].tolist()

    def _on_training_start(self) -> None:
        self._task_started = time.perf_counter()
        # learn()'s locals hold the callback list this callback is part of: find the eval envs in it.
        self.followers = []
        before = True
        for callback in _walk_callbacks(self.locals.get("callback")):
            if callback is self:
                before = False
            elif _follows_tasks(callback):
                self.followers.append((callback, before))
        self._set_followers(self.current_task, [callback for callback, _ in self.followers], reset_best=False)

    @staticmethod
    def _set_followers(
        weights: np.ndarray, callbacks: Sequence[BaseCallback], reset_best: bool = True
    ) -> None:
        for callback in callbacks:
            callback.eval_env.env_method("set_task", weights)  # type: ignore[attr-defined]
            if reset_best and hasattr(callback, "best_mean_reward"):
                callback.best_mean_reward = -np.inf

    def _apply_pending_followers(self) -> None:
        if self._pending_followers is not None:
            after = [callback for callback, before in self.followers if not before]
            self._set_followers(self._pending_followers, after)
            self._pending_followers = None

    def _switch_to(self, index: int) -> None:
        self.task_index = index
        weights = apply_task(self.model, self.tasks[index])
        if self.eval_env is not None:
            self.eval_env.env_method("set_task", weights)
            check_env_task(self.eval_env, weights)
        # Callbacks before this one have run for this step; those after it still evaluate the task that
        # ends here, and switch when the step's callbacks are done.
        self._set_followers(weights, [callback for callback, before in self.followers if before])
        self._pending_followers = weights if any(not before for _, before in self.followers) else None
        if self.verbose >= 1:
            step = self.model.num_timesteps  # (the callback's own count is set from the first step on)
            print(f"Task {index + 1}/{self.n_tasks}: w = {format_task(weights)} at step {step}")

    def _on_rollout_end(self) -> None:
        self._apply_pending_followers()

    def _on_step(self) -> bool:
        self._apply_pending_followers()
        elapsed = self.num_timesteps - self.start_timestep
        self.logger.record("task/index", self.task_index)
        if self.eval_freq > 0 and self.eval_env is not None and elapsed % self.eval_freq == 0:
            self.evaluate()
        if elapsed % self.steps_per_task != 0:
            return True
        snapshot = getattr(self.model, "snapshot_policy", None)
        if callable(snapshot):  # the actor trained for this task joins the model's policy library
            snapshot()
        if self.on_task_end is not None:
            self.on_task_end(self.task_index)
        now = time.perf_counter()
        self.task_wall_times_s[self.task_index] = now - self._task_started
        self._task_started = now
        if self.task_index + 1 >= self.n_tasks:
            return False  # the schedule is done
        self._switch_to(self.task_index + 1)
        return True

    def evaluate(self) -> tuple[list[float], list[int]]:
        """
        Evaluate the model on the current task now, record the result and dump the logger's values at
        this step (so TensorBoard gets every evaluation at its own step).

        :return: The episode returns and lengths.
        """
        assert self.eval_env is not None, "evaluate() needs an eval_env"
        if self.model.get_vec_normalize_env() is not None:
            sync_envs_normalization(self.training_env, self.eval_env)
        returns, lengths, starts = self._episodes(self.model)
        self.evaluations_timesteps.append(self.num_timesteps)
        self.evaluations_results.append(returns)
        self.evaluations_length.append(lengths)
        self.evaluations_tasks.append(self.task_index)
        self.last_mean_reward = float(np.mean(returns))
        self.logger.record("eval/mean_ep_length", float(np.mean(lengths)))
        self._record_episodes("", returns, starts)
        if self.eval_gpi:
            gpi_returns, gpi_lengths, gpi_starts = self._episodes(_GPIActing(self.model))
            self.evaluations_results_gpi.append(gpi_returns)
            self.evaluations_length_gpi.append(gpi_lengths)
            self._record_episodes("_gpi", gpi_returns, gpi_starts)
        if self.log_path is not None:  # a log folder gone since the start is an error, not made again
            self.save_evaluations(os.path.join(self.log_path, EVALUATIONS_FILE), make_parents=False)
        self.logger.record("time/total_timesteps", self.num_timesteps, exclude="tensorboard")
        self.logger.dump(self.num_timesteps)
        if self.verbose >= 1:
            step, task = self.num_timesteps, self.task_index + 1
            print(f"Eval at step {step}, task {task}: return {self.last_mean_reward:.2f}")
        return returns, lengths

    def _episodes(self, model: Any) -> tuple[list[float], list[int], EpisodeStarts]:
        """The returns and lengths of ``n_eval_episodes`` episodes acted by ``model.predict``, and
        their first observations and actions and discounted returns."""
        assert self.eval_env is not None
        starts = EpisodeStarts(self.eval_env.num_envs, float(getattr(self.model, "gamma", 1.0)))
        returns, lengths = evaluate_policy(
            model,
            self.eval_env,
            n_eval_episodes=self.n_eval_episodes,
            deterministic=self.deterministic,
            return_episode_rewards=True,
            warn=False,
            callback=starts,
        )
        assert isinstance(returns, list) and isinstance(lengths, list)
        return [float(r) for r in returns], [int(n) for n in lengths], starts

    def _record_episodes(self, suffix: str, returns: list[float], starts: EpisodeStarts) -> None:
        """
        Record an evaluation's ``eval/`` values: its mean return and score, its mean discounted return
        and the model's mean ``Q(s0, a0)`` of the same episodes (with ``suffix``: of the GPI episodes).
        """
        mean = float(np.mean(returns))
        self.logger.record(f"eval/mean_reward{suffix}", mean)
        bound = self._upper_bound(self.task_index)
        if bound is not None and bound > 0:
            self.logger.record(f"eval/score{suffix}", mean / bound)
            self.logger.record(f"eval/score_task_{self.task_index + 1}{suffix}", mean / bound)
        measured = float(np.mean(starts.discounted_returns))
        self.logger.record(f"eval/discounted_return{suffix}", measured)
        values = starts.value_estimates(self.model, self.tasks[self.task_index], gpi=bool(suffix))
        if values is not None:
            estimate = float(np.mean(values))
            self.logger.record(f"eval/q_s0_a0{suffix}", estimate)
            self.logger.record(f"eval/q_s0_a0_error{suffix}", estimate - measured)

    def _upper_bound(self, position: int) -> float | None:
        """The bound on a return of the task at ``position``: given, or the eval env's own, or ``None``."""
        if self.upper_bounds is not None:
            return self.upper_bounds[position]
        assert self.eval_env is not None
        try:
            return float(self.eval_env.env_method("upper_bound", self.tasks[position], indices=0)[0])
        except AttributeError:
            return None

    def save_evaluations(self, path: str | os.PathLike[str], make_parents: bool = True) -> None:
        """
        Write the evaluations so far (atomically) in rl-zoo3's format plus ``tasks``/``task_weights``.

        :param path: The ``.npz`` file.
        :param make_parents: Create the missing folders above ``path``.
        """
        tasks = np.asarray(self.evaluations_tasks, dtype=np.int64)
        gpi = {}
        if self.eval_gpi:
            gpi = {
                "results_gpi": np.asarray(self.evaluations_results_gpi, dtype=np.float64),
                "ep_lengths_gpi": np.asarray(self.evaluations_length_gpi, dtype=np.int64),
            }
        atomic_savez(
            path,
            make_parents=make_parents,
            timesteps=np.asarray(self.evaluations_timesteps, dtype=np.int64),
            results=np.asarray(self.evaluations_results, dtype=np.float64),
            ep_lengths=np.asarray(self.evaluations_length, dtype=np.int64),
            tasks=tasks,
            task_weights=self.tasks[tasks] if len(tasks) else np.zeros((0, self.tasks.shape[1])),
            **gpi,
        )


class _GPIActing:
    """A model seen through SB3's ``predict`` interface, acting by GPI (``gpi_predict``)."""

    def __init__(self, model: Any) -> None:
        self.model = model

    def predict(
        self,
        observation: np.ndarray,
        state: tuple[np.ndarray, ...] | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = False,
    ) -> tuple[np.ndarray, tuple[np.ndarray, ...] | None]:
        actions, _ = self.model.gpi_predict(observation, deterministic=deterministic)
        return actions, None


def _check_bounds(bounds: Sequence[float | None] | None, n_tasks: int) -> list[float | None] | None:
    """:raises ValueError: unless ``bounds`` is ``None`` or one number (or ``None``) per task."""
    if bounds is None:
        return None
    kept = list(bounds)
    if len(kept) != n_tasks or not all(b is None or isinstance(b, (int, float, np.number)) for b in kept):
        raise ValueError(f"upper_bounds must be one number (or None) per task ({n_tasks}), got {bounds!r}.")
    return [None if b is None else float(b) for b in kept]


def _walk_callbacks(callback: object) -> Iterator[BaseCallback]:
    """A callback and the callbacks inside it (list members, event callbacks' children), in call order."""
    if not isinstance(callback, BaseCallback):
        return
    yield callback
    if isinstance(callback, CallbackList):
        for child in callback.callbacks:
            yield from _walk_callbacks(child)
    for name in ("callback", "callback_on_new_best"):
        yield from _walk_callbacks(getattr(callback, name, None))


def _follows_tasks(callback: BaseCallback) -> bool:
    """Whether a callback holds an eval env of SF task envs (it has ``set_task``)."""
    env = getattr(callback, "eval_env", None)
    return isinstance(env, VecEnv) and _is_task_env(env)


def _is_task_env(env: VecEnv) -> bool:
    """Whether a vectorised env's envs are SF task envs (they have ``set_task``)."""
    try:
        env.get_attr("set_task")
    except AttributeError:
        return False
    return True
