"""The scores of finished runs: each run's normalised scores (:class:`RunScores`), and the runs grouped
by env and task schedule (:class:`GroupResult`), then by algorithm (:class:`AlgoResult`), with the
statistics over seeds of :mod:`~sb3_cpesfa.experiment.scores`.

Every score is normalised: a mean return divided by the env's upper bound of the task
(:func:`~sb3_cpesfa.experiment.env_specs.upper_bound`). Per run:

* **end score** of task ``p``: the score of its last evaluation (made at the task's end, before the
  switch);
* **jumpstart** of task ``p >= 1``: the mean score of its evaluations in the first
  :data:`~sb3_cpesfa.experiment.scores.JUMPSTART_FRACTION` of the task (the first evaluation after the
  switch where there is none);
* **dip** of task ``p``: how far its evaluations fell below its first one (0 if never); a run's
  *largest dip* is the largest over its tasks, its *largest dip after a switch* the largest over the
  tasks after the first;
* **cumulative average**: the mean score of all training episodes, each normalised by the bound of the
  task it ended in.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from sb3_cpesfa.experiment.config import EVALUATION_SETTINGS
from sb3_cpesfa.experiment.env_specs import (
    env_name,
    normalised_score,
    resolve_env,
    resolve_run_env,
    upper_bound,
)
from sb3_cpesfa.experiment.errors import ConfigError
from sb3_cpesfa.experiment.folders import (
    final_model_path,
    find_run_folders,
    flow_text,
    plain_config,
)
from sb3_cpesfa.experiment.run_data import BenchmarkRecord, RunData, load_run
from sb3_cpesfa.experiment.scores import (
    Statistic,
    auc_scores,
    dip_scores,
    end_scores,
    jumpstart_scores,
    normalised_episode_rewards,
    summarise,
)
from sb3_cpesfa.tasks import format_task

# -------------------------------------------------------------------------------------------- runs


@dataclass(frozen=True)
class RunScores:
    """
    The normalised scores of one finished run.

    :param data: The run's data.
    :param bounds: The upper bound of each task of its schedule.
    :param eval_scores: Normalised score of each evaluation.
    :param end_scores: End score of each task.
    :param auc_scores: Mean evaluation score of each task (:func:`auc_scores`).
    :param jumpstart: Jumpstart of each task after the first.
    :param jumpstart_fallback: Whether a jumpstart is a first evaluation after the window.
    :param episode_scores: Normalised return of each training episode.
    :param dips: Dip of each task (:func:`dip_scores`).
    """

    data: RunData
    bounds: tuple[float, ...]
    eval_scores: np.ndarray
    end_scores: np.ndarray
    auc_scores: np.ndarray
    jumpstart: np.ndarray
    jumpstart_fallback: bool
    episode_scores: np.ndarray
    dips: np.ndarray

    @property
    def cumulative_average(self) -> float:
        """Mean normalised return of the training episodes (NaN if none ended)."""
        return float(self.episode_scores.mean()) if len(self.episode_scores) else math.nan


def score_run(data: RunData, bounds: Sequence[float]) -> RunScores:
    """
    :param data: A finished run.
    :param bounds: The (positive) upper bound of each task of its schedule.
    :return: Its scores.
    :raises ConfigError: if a task of the schedule has no evaluation, or evaluations name no task of it.
    """
    args = data.args
    n_tasks = len(args.task_weights)
    if len(data.eval_tasks) and not 0 <= data.eval_tasks.min() <= data.eval_tasks.max() < n_tasks:
        raise ConfigError(
            f"{args.run_folder}: evaluations.npz has tasks outside its {n_tasks}-task schedule."
        )
    eval_bounds = np.asarray(bounds, dtype=np.float64)[data.eval_tasks.astype(np.int64)]
    eval_scores = data.eval_means / eval_bounds
    try:
        end = end_scores(data.eval_steps, eval_scores, data.eval_tasks, n_tasks)
        curve = auc_scores(eval_scores, data.eval_tasks, n_tasks)
        dips = dip_scores(data.eval_steps, eval_scores, data.eval_tasks, n_tasks)
        jump, fallback = jumpstart_scores(
            data.eval_steps, eval_scores, data.eval_tasks, args.steps_per_task, n_tasks
        )
    except ValueError as err:
        raise ConfigError(f"{args.run_folder} is finished but incomplete: {err}.") from err
    episodes = normalised_episode_rewards(
        data.episode_lengths, data.episode_rewards, bounds, args.steps_per_task
    )
    return RunScores(data, tuple(bounds), eval_scores, end, curve, jump, fallback, episodes, dips)


@dataclass(frozen=True)
class SkippedRun:
    """
    A run folder left out of the report.

    :param folder: The run folder.
    :param reason: Why.
    """

    folder: Path
    reason: str

    def __str__(self) -> str:
        return f"{self.folder}: {self.reason}"


class _Bounds:
    """Upper bounds per (env id, task), each env built once."""

    def __init__(self) -> None:
        self._envs: dict[str, gym.Env] = {}
        self._bounds: dict[tuple[str, tuple[float, ...]], float | None] = {}

    def _env(self, data: RunData) -> gym.Env:
        env_id = data.args.env_id
        if env_id not in self._envs:
            spec = resolve_run_env(data.args)  # (Gymnasium's module:EnvId: the module registers the env)
            try:
                self._envs[env_id] = spec.make()
            except ConfigError:
                raise
            except Exception as err:  # a third-party env may fail in any way
                raise ConfigError(f"cannot build the env {env_id!r}: {err}") from err
        return self._envs[env_id]

    def of(self, data: RunData) -> tuple[float, ...]:
        """
        :param data: A run.
        :return: The upper bound of each task of its schedule.
        :raises ConfigError: if the env cannot be built or a bound is missing or not positive.
        """
        out = []
        for w in data.args.task_weights:
            key = (data.args.env_id, w)
            if key not in self._bounds:
                self._bounds[key] = upper_bound(self._env(data), np.asarray(w, dtype=np.float64))
            bound = self._bounds[key]
            if normalised_score(1.0, bound) is None:
                raise ConfigError(
                    f"{data.args.env_id} has no positive upper bound for w = {format_task(w)}, so the "
                    "report, which scores returns against that bound, cannot score this run "
                    "(`cpesfa plot` draws its returns)"
                )
            assert bound is not None
            out.append(bound)
        return tuple(out)

    def close(self) -> None:
        """Close the envs."""
        for env in self._envs.values():
            env.close()


def _final_model(data: RunData) -> Path:
    return final_model_path(data.args.run_folder, env_name(data.args.env_id))


def load_finished_runs(
    paths: Iterable[str | os.PathLike[str]],
) -> tuple[list[RunScores], list[SkippedRun]]:
    """
    Load and score the finished runs among run folders.

    :param paths: Run folders, or folders holding them (``logs/``, ``logs/<algo>``).
    :return: The scored runs, and the runs left out with the reason (unfinished, no upper bound, ...).
    :raises ConfigError: for a missing path, one without runs, corrupt files, or no finished run at all.
    """
    folders = find_run_folders(paths)
    scored: list[RunScores] = []
    skipped: list[SkippedRun] = []
    bounds = _Bounds()
    try:
        for folder in folders:
            data = load_run(folder)
            if not _final_model(data).is_file():
                skipped.append(SkippedRun(folder, f"unfinished (no final model {_final_model(data).name})"))
                continue
            try:
                run_bounds = bounds.of(data)
            except ConfigError as err:
                skipped.append(SkippedRun(folder, str(err)))
                continue
            scored.append(score_run(data, run_bounds))
            gpi = data.gpi_view()
            if gpi is not None:  # trained with eval_gpi: GPI's evaluations are a row of their own
                scored.append(score_run(gpi, run_bounds))
    finally:
        bounds.close()
    if not scored:
        reasons = "; ".join(str(run) for run in skipped)
        raise ConfigError(f"No finished run to report: {reasons}.")
    return scored, skipped


def task_bounds(env_id: str, weights: Sequence[Sequence[float]]) -> list[float] | None:
    """
    The env's upper bound of each task, or ``None`` if it has none for some task (then the plot shows
    raw returns).

    :param env_id: The env id.
    :param weights: The tasks.
    :return: The bounds.
    """
    try:
        env = resolve_env(env_id).make()
    except ConfigError:
        return None
    try:
        bounds = [upper_bound(env, np.asarray(w, dtype=np.float64)) for w in weights]
    finally:
        env.close()
    if any(bound is None or bound <= 0 for bound in bounds):
        return None
    return [float(bound) for bound in bounds if bound is not None]


# ------------------------------------------------------------------------------------------ groups


@dataclass(frozen=True)
class AlgoResult:
    """
    The metrics of one algorithm on one env and task schedule.

    :param algo: The algorithm's CLI name ("<name> (GPI)" for the evaluations acted by GPI).
    :param runs: Its scored runs.
    :param end_score: End score over runs (mean over tasks per run).
    :param jumpstart: Jumpstart over runs (undefined for a single task).
    :param cumulative_average: Cumulative average over runs.
    :param task_end_scores: Mean end score of each task over the runs.
    :param auc: Mean evaluation score over runs (mean over tasks per run).
    :param task_aucs: Mean evaluation score of each task over the runs.
    :param largest_dip: Largest dip over runs (the largest over tasks per run).
    :param task_dips: Mean dip of each task over the runs.
    :param largest_switch_dip: Largest dip after a switch over runs (the largest over the tasks after
        the first per run; undefined for a single task): the first task's dip is part of learning from
        scratch, the later ones are what a switch costs.
    """

    algo: str
    runs: tuple[RunScores, ...]
    end_score: Statistic
    jumpstart: Statistic
    cumulative_average: Statistic
    task_end_scores: np.ndarray
    auc: Statistic
    task_aucs: np.ndarray
    largest_dip: Statistic
    task_dips: np.ndarray
    largest_switch_dip: Statistic

    @property
    def by_gpi(self) -> bool:
        """Whether these are evaluations acted by GPI (the runs' ``--eval-gpi`` episodes)."""
        return self.runs[0].data.acting == "gpi"

    @property
    def jumpstart_fallback(self) -> bool:
        """Whether a jumpstart of a run is a first evaluation after the window."""
        return any(run.jumpstart_fallback for run in self.runs)

    @property
    def seeds(self) -> list[int | None]:
        """The seeds of the runs."""
        return [run.data.args.seed for run in self.runs]


def algo_result(algo: str, runs: Sequence[RunScores]) -> AlgoResult:
    """
    :param algo: The algorithm's CLI name ("<name> (GPI)" for the evaluations acted by GPI).
    :param runs: Its runs of one env and task schedule.
    :return: Its metrics over the runs.
    """
    end = np.vstack([run.end_scores for run in runs])
    jump = np.vstack([run.jumpstart for run in runs])
    cumulative = np.array([[run.cumulative_average] for run in runs])
    curve = np.vstack([run.auc_scores for run in runs])
    dips = np.vstack([run.dips for run in runs])
    return AlgoResult(
        algo,
        tuple(runs),
        summarise(end),
        summarise(jump),
        summarise(cumulative),
        end.mean(axis=0),
        summarise(curve),
        curve.mean(axis=0),
        summarise(dips.max(axis=1, keepdims=True)),
        dips.mean(axis=0),
        summarise(dips[:, 1:].max(axis=1, keepdims=True) if dips.shape[1] > 1 else dips[:, 1:]),
    )


@dataclass
class GroupResult:
    """
    The runs of one env and task schedule.

    :param env_id: The env id.
    :param task_ids: Task ids of the schedule (``None`` for a literal task).
    :param task_weights: Task weights of the schedule.
    :param steps_per_task: Env steps per task.
    :param bounds: Upper bound of each task.
    :param algos: Metrics per algorithm.
    :param name: File-name stem of its figures.
    :param figures: The figures written, by kind (``scores``, ``cumulative``).
    :param benchmarks: The ``benchmark.json`` of the ``cpesfa benchmark`` runs that made these runs.
    """

    env_id: str
    task_ids: tuple[int | None, ...]
    task_weights: tuple[tuple[float, ...], ...]
    steps_per_task: int
    bounds: tuple[float, ...]
    algos: list[AlgoResult]
    name: str
    figures: dict[str, Path] = field(default_factory=dict)
    benchmarks: list[BenchmarkRecord] = field(default_factory=list)

    @property
    def task_labels(self) -> list[str]:
        """``task <id>`` per position (``#<position> w = ...`` for a literal task)."""
        return [
            f"task {task_id}" if task_id is not None else f"#{k + 1} w = {format_task(w)}"
            for k, (task_id, w) in enumerate(zip(self.task_ids, self.task_weights, strict=True))
        ]

    @property
    def run_folders(self) -> set[str]:
        """The resolved run folders of every run."""
        return {str(run.data.args.run_folder.resolve()) for algo in self.algos for run in algo.runs}

    @property
    def title(self) -> str:
        """The env and its schedule (a literal task by its weights)."""
        ids = ", ".join(
            f"w = {format_task(w)}" if i is None else str(i)
            for i, w in zip(self.task_ids, self.task_weights, strict=True)
        )
        return f"{self.env_id} — tasks {ids}, {self.steps_per_task} steps per task"


def _schedule_slug(task_ids: Sequence[int | None], steps_per_task: int) -> str:
    ids = "-".join("w" if i is None else str(i) for i in task_ids)
    return f"tasks-{ids}_{steps_per_task}-steps"


#: ``config.yml`` keys that do not tell apart how two runs of a group trained: the evaluation
#: settings, and the schedule (the group's key), which an rl-zoo3 run states as ``n_timesteps`` and
#: its ``callback`` where a ``cpesfa train`` run states ``steps_per_task``.
_NOT_TRAINING_SETTINGS = frozenset({*EVALUATION_SETTINGS, "steps_per_task", "n_timesteps", "callback"})


#: An algorithm's constructor defaults by its name (``AlgoSpec.constructor_defaults``), given by the
#: caller: this module does not import the algorithms.
DefaultsOf = Callable[[str], Mapping[str, Any]]


def _settings(data: RunData, defaults: Mapping[str, Any]) -> dict[str, Any] | None:
    """A run's hyperparameters as it trained with them: its ``config.yml`` less the keys of
    :data:`_NOT_TRAINING_SETTINGS`, a key it leaves out counting as its algorithm's constructor default
    in ``defaults`` (``None``: a run without a ``config.yml``)."""
    if data.config is None:
        return None
    setting = {**defaults, **data.config}
    return {key: value for key, value in setting.items() if key not in _NOT_TRAINING_SETTINGS}


def _comparable(value: Any) -> Any:
    """A ``config.yml`` value in a form that compares by value, not spelling: numbers as floats (``0`` and
    ``0.0`` are one value, as resuming compares them), a bool kept apart from the numbers 0 and 1,
    lists and mappings element by element."""
    if isinstance(value, bool):
        return ("bool", value)
    if isinstance(value, int | float):
        return float(value)
    if isinstance(value, list | tuple):
        return ("list", tuple(_comparable(item) for item in value))
    if isinstance(value, dict):
        return ("dict", tuple(sorted((str(k), _comparable(v)) for k, v in value.items())))
    return value


def _setting_labels(runs: Sequence[RunScores], defaults_of: DefaultsOf | None) -> list[str]:
    """
    The row labels of one algorithm's runs in one group: the algorithm's name where they trained alike,
    else ``algo [key:value ...]`` with the keys whose values differ among them, from their
    ``config.yml`` (so that runs made before and after a default changed are told apart, and runs
    whose ``-params`` only repeat a value are not), or from their ``-params`` where a run has none.
    """
    defaults = {} if defaults_of is None else plain_config(defaults_of(runs[0].data.args.algo))
    settings = [_settings(run.data, defaults) for run in runs]
    known = [s for s in settings if s is not None]
    if len(known) < len(settings):
        with_overrides = len({run.data.args.hyperparams for run in runs}) > 1
        return [run.data.label_for(with_overrides=with_overrides) for run in runs]
    keys = list(dict.fromkeys(key for s in known for key in s))
    differ = [key for key in keys if len({_comparable(s.get(key)) for s in known}) > 1]
    labels = []
    for run, setting in zip(runs, known, strict=True):
        label = run.data.label
        if differ:
            name = " ".join(f"{key}:{flow_text(setting.get(key))}" for key in differ)
            label = label.replace(run.data.args.algo, f"{run.data.args.algo} [{name}]", 1)
        labels.append(label)
    return labels


def group_runs(runs: Sequence[RunScores], defaults_of: DefaultsOf | None = None) -> list[GroupResult]:
    """
    Group runs by env and task schedule (weights and steps per task), then by algorithm. Where runs of
    one algorithm in a group trained with different hyperparameters (their ``config.yml``), each
    setting is a row of its own, labelled ``algo [key:value ...]`` by the keys that differ.

    :param runs: Scored runs.
    :param defaults_of: The constructor defaults of an algorithm by name, so that a key one run's
        ``config.yml`` leaves out counts as its default (``None``: it counts as unset).
    :return: One group per env and schedule, in the order first seen; algorithms in the order first seen.
    """
    runs_of_algo: dict[tuple[Any, ...], list[RunScores]] = {}
    for run in runs:
        args = run.data.args
        runs_of_algo.setdefault((args.env_id, args.task_weights, args.steps_per_task, args.algo), []).append(
            run
        )
    labels: dict[int, str] = {}
    for algo_runs in runs_of_algo.values():
        labels.update(zip(map(id, algo_runs), _setting_labels(algo_runs, defaults_of), strict=True))
    groups: dict[tuple[Any, ...], dict[str, list[RunScores]]] = {}
    for run in runs:
        args = run.data.args
        key = (args.env_id, args.task_weights, args.steps_per_task)
        groups.setdefault(key, {}).setdefault(labels[id(run)], []).append(run)
    per_env: dict[str, int] = {}
    for env_id, _, _ in groups:
        per_env[env_id] = per_env.get(env_id, 0) + 1
    out: list[GroupResult] = []
    names: set[str] = set()
    for (env_id, weights, steps), by_algo in groups.items():
        first = next(iter(by_algo.values()))[0]
        name = env_name(env_id)
        if per_env[env_id] > 1:
            name += "_" + _schedule_slug(first.data.args.task_ids, steps)
        unique, k = name, 1
        while unique in names:
            k += 1
            unique = f"{name}_{k}"
        names.add(unique)
        algos = [algo_result(algo, algo_runs) for algo, algo_runs in by_algo.items()]
        out.append(GroupResult(env_id, first.data.args.task_ids, weights, steps, first.bounds, algos, unique))
    return out
