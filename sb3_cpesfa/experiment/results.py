"""What a training run returns: :class:`RunResult`, with the final evaluation of each task of its
schedule (:class:`TaskResult`, built by :func:`final_results`)."""

from __future__ import annotations

import signal
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from sb3_cpesfa.experiment.env_specs import normalised_score, upper_bound
from sb3_cpesfa.experiment.errors import EXIT_INTERRUPTED, EXIT_TERMINATED

if TYPE_CHECKING:
    from sb3_cpesfa.common.callbacks import TaskScheduleCallback
    from sb3_cpesfa.experiment.prepared import Experiment


@dataclass(frozen=True)
class TaskResult:
    """
    The final evaluation of one task of the schedule.

    :param position: 0-based position in the schedule.
    :param task_id: Id in the env's task table (``None`` for a literal task).
    :param w: The task weights.
    :param mean: Mean evaluation return (``None`` without evaluation).
    :param std: Its standard deviation over episodes.
    :param upper_bound: The env's bound on the return (``None`` if it has none).
    :param score: ``mean / upper_bound`` (``None`` if not defined).
    :param wall_time_s: Seconds the task took in this process, training and evaluations (``None`` for a
        task that ended in an earlier process, before a resume).
    """

    position: int
    task_id: int | None
    w: list[float]
    mean: float | None
    std: float | None
    upper_bound: float | None
    score: float | None
    wall_time_s: float | None = None


@dataclass(frozen=True)
class RunResult:
    """
    What a training run produced.

    :param run_folder: The run folder.
    :param model_path: The final model.
    :param tasks: The final evaluation of each task.
    :param timesteps: Env steps trained by this call (a resumed run counts from its checkpoint).
    :param wall_time_s: Seconds spent in ``learn``.
    :param interrupted: Whether training was stopped by SIGINT/SIGTERM before the end of the schedule
        (``model_path`` is then the checkpoint saved at that step).
    :param signal: The signal that came during training (``None`` if none); with ``interrupted`` false
        it came after the last step (during the final evaluation): the run is complete.
    """

    run_folder: Path
    model_path: Path
    tasks: list[TaskResult]
    timesteps: int
    wall_time_s: float
    interrupted: bool = False
    signal: int | None = None

    @property
    def exit_status(self) -> int:
        """The exit status of a process that ran it: 0, or after a signal 130 (SIGINT) or 143 (SIGTERM)."""
        if self.signal is None:
            return 0
        return EXIT_TERMINATED if self.signal == signal.SIGTERM else EXIT_INTERRUPTED

    @property
    def steps_per_second(self) -> float:
        """Training speed in env steps per second."""
        return self.timesteps / self.wall_time_s if self.wall_time_s > 0 else float("nan")


def final_results(exp: Experiment, schedule: TaskScheduleCallback) -> list[TaskResult]:
    """
    :param exp: The experiment that trained.
    :param schedule: Its task-schedule callback, which holds its evaluations.
    :return: The last evaluation of each task of the schedule, with the env's bound and the score.
    """
    bound_env = exp.eval_env.envs[0]
    results = []
    for position, (task_id, w) in enumerate(zip(exp.tasks.ids, exp.tasks.weights, strict=True)):
        returns = [
            r
            for r, k in zip(schedule.evaluations_results, schedule.evaluations_tasks, strict=True)
            if k == position
        ]
        bound = upper_bound(bound_env, w)
        mean = float(np.mean(returns[-1])) if returns else None
        std = float(np.std(returns[-1])) if returns else None
        score = None if mean is None else normalised_score(mean, bound)
        seconds = schedule.task_wall_times_s.get(position)
        results.append(TaskResult(position, task_id, w.tolist(), mean, std, bound, score, seconds))
    return results
