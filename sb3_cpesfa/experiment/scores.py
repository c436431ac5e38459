"""Scores of continual-transfer runs, on plain arrays: per task the end score, the AUC, the jumpstart and
the dip, the normalised training episodes; over runs the mean with a bootstrap confidence interval and the
interquartile mean, as rliable (Agarwal et al., 2021) defines them — computed with scipy, because
rliable itself fails to import with current pandas."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import stats

#: Share of a task whose evaluations make its jumpstart.
JUMPSTART_FRACTION = 0.1
#: Confidence level of the bootstrap intervals.
CONFIDENCE = 0.95
#: Bootstrap resamples (scipy's default).
BOOTSTRAP_RESAMPLES = 9999
#: Seed of the bootstrap, so that a report is reproducible.
BOOTSTRAP_SEED = 0
#: Share of the scores cut from each end for the interquartile mean.
IQM_TRIM = 0.25
#: Decimals of the numbers in the report.
DECIMALS = 3


def _task_scores(
    eval_steps: np.ndarray, scores: np.ndarray, eval_tasks: np.ndarray, position: int
) -> np.ndarray:
    """
    :return: The scores of the evaluations of the task at ``position``, in the order of their steps.
    :raises ValueError: if the task has no evaluation.
    """
    index = np.flatnonzero(eval_tasks == position)
    if len(index) == 0:
        raise ValueError(f"task {position + 1} of the schedule has no evaluation")
    return scores[index[np.argsort(eval_steps[index], kind="stable")]]


def end_scores(
    eval_steps: np.ndarray, scores: np.ndarray, eval_tasks: np.ndarray, n_tasks: int
) -> np.ndarray:
    """
    The score of each task's last evaluation (its task-end evaluation).

    :param eval_steps: Env step of each evaluation.
    :param scores: Normalised score of each evaluation.
    :param eval_tasks: Schedule position (0-based) of each evaluation.
    :param n_tasks: Number of tasks of the schedule.
    :return: One score per schedule position.
    :raises ValueError: if a task has no evaluation.
    """
    return np.array([_task_scores(eval_steps, scores, eval_tasks, p)[-1] for p in range(n_tasks)])


def auc_scores(scores: np.ndarray, eval_tasks: np.ndarray, n_tasks: int) -> np.ndarray:
    """
    The mean score of each task's evaluations: the normalised area under its learning curve (with
    evaluations at even intervals), higher when a task is learned sooner.

    :param scores: Normalised score of each evaluation.
    :param eval_tasks: Schedule position (0-based) of each evaluation.
    :param n_tasks: Number of tasks of the schedule.
    :return: One mean per schedule position.
    :raises ValueError: if a task has no evaluation.
    """
    out = np.empty(n_tasks)
    for position in range(n_tasks):
        mask = eval_tasks == position
        if not mask.any():
            raise ValueError(f"task {position + 1} of the schedule has no evaluation")
        out[position] = scores[mask].mean()
    return out


def dip_scores(
    eval_steps: np.ndarray, scores: np.ndarray, eval_tasks: np.ndarray, n_tasks: int
) -> np.ndarray:
    """
    The dip of each task: how far its evaluations fell below its first one, ``max(0, first - min(later))``
    (0 for a task that never scored below its start, or has one evaluation). It measures forgetting
    and collapses *within* a task, after the transfer from the previous one.

    :param eval_steps: Env step of each evaluation.
    :param scores: Normalised score of each evaluation.
    :param eval_tasks: Schedule position (0-based) of each evaluation.
    :param n_tasks: Number of tasks of the schedule.
    :return: One dip per schedule position.
    :raises ValueError: if a task has no evaluation.
    """
    out = np.empty(n_tasks)
    for position in range(n_tasks):
        ordered = _task_scores(eval_steps, scores, eval_tasks, position)
        out[position] = max(0.0, float(ordered[0] - ordered.min()))
    return out


def jumpstart_scores(
    eval_steps: np.ndarray,
    scores: np.ndarray,
    eval_tasks: np.ndarray,
    steps_per_task: int,
    n_tasks: int,
    fraction: float = JUMPSTART_FRACTION,
) -> tuple[np.ndarray, bool]:
    """
    The jumpstart of each task after a switch: the mean score of its evaluations at steps up to
    ``p * S + fraction * S``, or its first evaluation where there is none in that window.

    :param eval_steps: Env step of each evaluation.
    :param scores: Normalised score of each evaluation.
    :param eval_tasks: Schedule position (0-based) of each evaluation.
    :param steps_per_task: Env steps per task ``S``.
    :param n_tasks: Number of tasks of the schedule.
    :param fraction: Share of a task that counts as its start.
    :return: One jumpstart per position ``1 .. n_tasks - 1`` (empty for a single task), and whether a
        task had to fall back to its first evaluation.
    :raises ValueError: if a task after the first has no evaluation.
    """
    values = []
    fallback = False
    for position in range(1, n_tasks):
        mine = eval_tasks == position
        window = mine & (eval_steps <= position * steps_per_task + fraction * steps_per_task)
        if window.any():
            values.append(float(scores[window].mean()))
            continue
        values.append(float(_task_scores(eval_steps, scores, eval_tasks, position)[0]))
        fallback = True
    return np.array(values, dtype=np.float64), fallback


def episode_tasks(episode_lengths: np.ndarray, steps_per_task: int, n_tasks: int) -> np.ndarray:
    """
    The schedule position of the task each training episode ended in.

    :param episode_lengths: Length of each episode, in the order they ended.
    :param steps_per_task: Env steps per task.
    :param n_tasks: Number of tasks of the schedule.
    :return: ``min((cumsum(lengths) - 1) // steps_per_task, n_tasks - 1)``.
    """
    ends = np.cumsum(np.asarray(episode_lengths, dtype=np.int64))
    return np.minimum((ends - 1) // steps_per_task, n_tasks - 1)


def normalised_episode_rewards(
    episode_lengths: np.ndarray, episode_rewards: np.ndarray, bounds: Sequence[float], steps_per_task: int
) -> np.ndarray:
    """
    :param episode_lengths: Length of each training episode, in the order they ended.
    :param episode_rewards: Return of each episode.
    :param bounds: The upper bound of each task of the schedule.
    :param steps_per_task: Env steps per task.
    :return: Each episode's return divided by the bound of the task it ended in.
    """
    tasks = episode_tasks(episode_lengths, steps_per_task, len(bounds))
    return np.asarray(episode_rewards, dtype=np.float64) / np.asarray(bounds, dtype=np.float64)[tasks]


def running_average(episode_lengths: np.ndarray, episode_scores: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """
    :param episode_lengths: Length of each training episode, in the order they ended.
    :param episode_scores: Normalised return of each episode.
    :return: The env step at which each episode ended, and the mean score of the episodes up to it.
    """
    ends = np.cumsum(np.asarray(episode_lengths, dtype=np.int64))
    means = np.cumsum(episode_scores) / np.arange(1, len(episode_scores) + 1)
    return ends, means


def interquartile_mean(scores: np.ndarray) -> float:
    """
    rliable's IQM: the mean of the middle 50% of all scores (runs x tasks, flattened).

    :param scores: The scores.
    :return: ``scipy.stats.trim_mean(scores, 0.25)``.
    """
    return float(stats.trim_mean(np.asarray(scores, dtype=np.float64).ravel(), IQM_TRIM))


def bootstrap_ci(
    values: np.ndarray,
    confidence: float = CONFIDENCE,
    n_resamples: int = BOOTSTRAP_RESAMPLES,
    seed: int = BOOTSTRAP_SEED,
) -> tuple[float, float] | None:
    """
    Percentile-bootstrap confidence interval of the mean.

    :param values: One value per run.
    :param confidence: The confidence level.
    :param n_resamples: Bootstrap resamples.
    :param seed: Seed of the resampling (the same values always give the same interval).
    :return: ``(low, high)``, or ``None`` for fewer than two values.
    """
    data = np.asarray(values, dtype=np.float64)
    if len(data) < 2:
        return None
    result = stats.bootstrap(
        (data,),
        np.mean,
        n_resamples=n_resamples,
        confidence_level=confidence,
        method="percentile",
        vectorized=True,
        random_state=np.random.default_rng(seed),
    )
    return float(result.confidence_interval.low), float(result.confidence_interval.high)


@dataclass(frozen=True)
class Statistic:
    """
    One metric over the runs of an algorithm.

    :param mean: Mean over runs of each run's mean over tasks (``None`` if undefined).
    :param ci: Its bootstrap confidence interval (``None`` for a single run).
    :param iqm: Interquartile mean of the runs x tasks scores.
    :param runs: Number of runs it is over.
    """

    mean: float | None
    ci: tuple[float, float] | None
    iqm: float | None
    runs: int

    def to_dict(self) -> dict[str, Any]:
        """:return: The statistic as JSON-ready data."""
        return {"mean": self.mean, "ci": None if self.ci is None else list(self.ci), "iqm": self.iqm}


def summarise(scores: np.ndarray) -> Statistic:
    """
    :param scores: A runs x tasks matrix of scores; rows with a non-finite score are left out.
    :return: Mean, confidence interval and IQM over the runs.
    """
    matrix = np.asarray(scores, dtype=np.float64)
    matrix = matrix[np.isfinite(matrix).all(axis=1)]
    if matrix.size == 0:
        return Statistic(None, None, None, 0)
    per_run = matrix.mean(axis=1)
    return Statistic(float(per_run.mean()), bootstrap_ci(per_run), interquartile_mean(matrix), len(per_run))
