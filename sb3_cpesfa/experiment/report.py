"""``cpesfa report``: the benchmark report of finished run folders — ``report.md``, ``summary.json`` and
figures — with three metrics of continual transfer, per env and task schedule, per algorithm.

Every score is normalised: a mean return divided by the env's upper bound of the task
(:func:`~sb3_cpesfa.experiment.envs.upper_bound`). Per run:

* **end score** of task ``p``: the score of its last evaluation (made at the task's end, before the
  switch);
* **jumpstart** of task ``p >= 1``: the mean score of its evaluations in the first
  :data:`JUMPSTART_FRACTION` of the task (the first evaluation after the switch where there is none);
* **cumulative average**: the mean score of all training episodes, each normalised by the bound of the
  task it ended in.

Over the runs (seeds) of an algorithm, as rliable (Agarwal et al., 2021) does: the mean of the per-run
means over tasks with a 95% percentile-bootstrap confidence interval, and the interquartile mean (IQM)
of the runs x tasks matrix of scores. rliable itself is not used: it is broken with current pandas, so
the same statistics come from :func:`scipy.stats.bootstrap` and :func:`scipy.stats.trim_mean`.
"""

from __future__ import annotations

import importlib
import json
import math
import os
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from matplotlib.axes import Axes

from sb3_cpesfa.experiment.benchmark import BenchmarkRecord, read_summary
from sb3_cpesfa.experiment.envs import env_name, normalised_score, resolve_env, upper_bound
from sb3_cpesfa.experiment.errors import ConfigError
from sb3_cpesfa.experiment.figures import band, new_figure, save_png
from sb3_cpesfa.experiment.folders import check_output, find_run_folders, read_yaml_mapping, write_text
from sb3_cpesfa.experiment.plotting import GRID_POINTS, RunData, load_run
from sb3_cpesfa.experiment.scores import (
    BOOTSTRAP_RESAMPLES,
    CONFIDENCE,
    DECIMALS,
    JUMPSTART_FRACTION,
    Statistic,
    auc_scores,
    end_scores,
    jumpstart_scores,
    normalised_episode_rewards,
    running_average,
    summarise,
)
from sb3_cpesfa.experiment.throughput import Throughput, load_throughput, throughput_figure
from sb3_cpesfa.tasks import format_task

#: Where ``cpesfa report`` writes by default.
DEFAULT_OUTPUT = Path("docs/results")
REPORT_FILE = "report.md"
SUMMARY_FILE = "summary.json"
THROUGHPUT_FIGURE = "throughput.png"
#: How a jumpstart is marked when a task had no evaluation in its first :data:`JUMPSTART_FRACTION`.
JUMPSTART_FALLBACK_NOTE = (
    f"first evaluation after the switch (eval_freq > {JUMPSTART_FRACTION:.0%} of a task)"
)
#: The keys of a throughput file of ``benchmarks/throughput.py``, with their types.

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
    """

    data: RunData
    bounds: tuple[float, ...]
    eval_scores: np.ndarray
    end_scores: np.ndarray
    auc_scores: np.ndarray
    jumpstart: np.ndarray
    jumpstart_fallback: bool
    episode_scores: np.ndarray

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
        jump, fallback = jumpstart_scores(
            data.eval_steps, eval_scores, data.eval_tasks, args.steps_per_task, n_tasks
        )
    except ValueError as err:
        raise ConfigError(f"{args.run_folder} is finished but incomplete: {err}.") from err
    episodes = normalised_episode_rewards(
        data.episode_lengths, data.episode_rewards, bounds, args.steps_per_task
    )
    return RunScores(data, tuple(bounds), eval_scores, end, curve, jump, fallback, episodes)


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
            env_arg = read_yaml_mapping(data.args.path).get("env_arg")
            if isinstance(env_arg, str) and ":" in env_arg:
                try:  # Gymnasium's module:EnvId: the module registers the env
                    importlib.import_module(env_arg.split(":", 1)[0])
                except ImportError as err:
                    raise ConfigError(f"cannot import the module of the env {env_arg!r}: {err}") from err
            try:
                self._envs[env_id] = resolve_env(env_id).make()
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
                    f"{data.args.env_id} has no positive upper bound for w = {format_task(w)}, "
                    "so its returns cannot be normalised"
                )
            assert bound is not None
            out.append(bound)
        return tuple(out)

    def close(self) -> None:
        """Close the envs."""
        for env in self._envs.values():
            env.close()


def _final_model(data: RunData) -> Path:
    return data.args.run_folder / f"{env_name(data.args.env_id)}.zip"


def load_finished_runs(
    paths: Iterable[str | os.PathLike[str]],
) -> tuple[list[RunScores], list[SkippedRun]]:
    """
    Load and score the finished runs among run folders.

    :param paths: Run folders, or folders holding them (``logs/``, ``logs/<algo>``).
    :return: The scored runs, and the runs left out with the reason (unfinished, no upper bound, ...).
    :raises ConfigError: for a missing path, one without runs, corrupt files, or no finished run at all.
    """
    folders = list({path.resolve(): path for path in find_run_folders(paths)}.values())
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
    finally:
        bounds.close()
    if not scored:
        reasons = "; ".join(str(run) for run in skipped)
        raise ConfigError(f"No finished run to report: {reasons}.")
    return scored, skipped


# ------------------------------------------------------------------------------------------ groups


@dataclass(frozen=True)
class AlgoResult:
    """
    The metrics of one algorithm on one env and task schedule.

    :param algo: The algorithm's CLI name.
    :param runs: Its scored runs.
    :param end_score: End score over runs (mean over tasks per run).
    :param jumpstart: Jumpstart over runs (undefined for a single task).
    :param cumulative_average: Cumulative average over runs.
    :param task_end_scores: Mean end score of each task over the runs.
    :param auc: Mean evaluation score over runs (mean over tasks per run).
    :param task_aucs: Mean evaluation score of each task over the runs.
    """

    algo: str
    runs: tuple[RunScores, ...]
    end_score: Statistic
    jumpstart: Statistic
    cumulative_average: Statistic
    task_end_scores: np.ndarray
    auc: Statistic
    task_aucs: np.ndarray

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
    :param algo: The algorithm's CLI name.
    :param runs: Its runs of one env and task schedule.
    :return: Its metrics over the runs.
    """
    end = np.vstack([run.end_scores for run in runs])
    jump = np.vstack([run.jumpstart for run in runs])
    cumulative = np.array([[run.cumulative_average] for run in runs])
    curve = np.vstack([run.auc_scores for run in runs])
    return AlgoResult(
        algo,
        tuple(runs),
        summarise(end),
        summarise(jump),
        summarise(cumulative),
        end.mean(axis=0),
        summarise(curve),
        curve.mean(axis=0),
    )


def load_benchmark_records(paths: Iterable[str | os.PathLike[str]]) -> list[BenchmarkRecord]:
    """
    The ``benchmark.json`` files directly in the given folders.

    :param paths: Folders given to the report.
    :return: Their records.
    :raises ConfigError: for a corrupt file.
    """
    return [record for item in paths if (record := read_summary(Path(item))) is not None]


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
        """The env and its schedule."""
        ids = ", ".join("w" if i is None else str(i) for i in self.task_ids)
        return f"{self.env_id} — tasks {ids}, {self.steps_per_task} steps per task"


def _schedule_slug(task_ids: Sequence[int | None], steps_per_task: int) -> str:
    ids = "-".join("w" if i is None else str(i) for i in task_ids)
    return f"tasks-{ids}_{steps_per_task}-steps"


def group_runs(runs: Sequence[RunScores]) -> list[GroupResult]:
    """
    Group runs by env and task schedule (weights and steps per task), then by algorithm.

    :param runs: Scored runs.
    :return: One group per env and schedule, in the order first seen; algorithms in the order first seen.
    """
    groups: dict[tuple[Any, ...], dict[str, list[RunScores]]] = {}
    for run in runs:
        args = run.data.args
        key = (args.env_id, args.task_weights, args.steps_per_task)
        groups.setdefault(key, {}).setdefault(args.algo, []).append(run)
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


# ----------------------------------------------------------------------------------------- figures


def _task_switches(ax: Axes, group: GroupResult) -> None:
    for k in range(1, len(group.task_weights)):
        ax.axvline(k * group.steps_per_task, color="0.6", linestyle="--", linewidth=0.8)
    ax.set_xlim(0, group.steps_per_task * len(group.task_weights))
    ax.set_xlabel("env steps (dashed: task switches)")


def scores_figure(group: GroupResult, path: Path) -> Path:
    """
    The normalised evaluation score over env steps, per algorithm the mean over seeds with a min/max
    band, task switches dashed.

    :param group: The group.
    :param path: The PNG.
    :return: The PNG's path.
    """
    fig = new_figure(8, 4)
    ax = fig.add_subplot()
    for k, algo in enumerate(group.algos):
        curves = []
        for run in algo.runs:
            order = np.argsort(run.data.eval_steps, kind="stable")
            curves.append((run.data.eval_steps[order].astype(np.float64), run.eval_scores[order]))
        grid = np.unique(np.concatenate([x for x, _ in curves]))
        ys = [np.interp(grid, x, y, left=np.nan, right=np.nan) for x, y in curves]
        band(ax, grid, ys, f"{algo.algo} ({len(algo.runs)})", f"C{k % 10}", marker="o", spread="minmax")
    _task_switches(ax, group)
    ax.set_ylabel("normalised evaluation score")
    ax.set_title(f"{group.title}\nmean over seeds, band: min-max", fontsize=10)
    ax.legend(loc="best", fontsize=9)
    return save_png(fig, path)


def cumulative_figure(group: GroupResult, path: Path) -> Path:
    """
    The cumulative average normalised training reward over env steps: each run's running mean on a
    common step grid, per algorithm the mean over seeds with a min/max band.

    :param group: The group.
    :param path: The PNG.
    :return: The PNG's path.
    """
    fig = new_figure(8, 4)
    ax = fig.add_subplot()
    grid = np.linspace(0, group.steps_per_task * len(group.task_weights), GRID_POINTS)
    for k, algo in enumerate(group.algos):
        ys = []
        for run in algo.runs:
            if len(run.episode_scores) == 0:
                continue
            ends, means = running_average(run.data.episode_lengths, run.episode_scores)
            ys.append(np.interp(grid, ends, means, left=np.nan, right=means[-1]))
        if ys:
            band(ax, grid, ys, f"{algo.algo} ({len(algo.runs)})", f"C{k % 10}", spread="minmax")
    _task_switches(ax, group)
    ax.set_ylabel("cumulative average normalised reward")
    ax.set_title(f"{group.title}\nmean over seeds, band: min-max", fontsize=10)
    ax.legend(loc="best", fontsize=9)
    return save_png(fig, path)


# ------------------------------------------------------------------------------------------ output


def _num(value: float | None) -> str:
    return "—" if value is None else f"{value:.{DECIMALS}f}"


def format_statistic(stat: Statistic) -> str:
    """
    :param stat: A statistic.
    :return: ``"mean [low, high]"``, ``"mean [n/a]"`` for a single run, ``"—"`` if undefined.
    """
    if stat.mean is None:
        return "—"
    ci = "n/a" if stat.ci is None else f"{_num(stat.ci[0])}, {_num(stat.ci[1])}"
    return f"{_num(stat.mean)} [{ci}]"


def _definitions() -> str:
    return (
        "Scores are normalised: a mean return divided by the env's upper bound of the task. "
        "*End score*: the score of a task's last evaluation (at its end, before the switch). "
        "*AUC*: the mean score of a task's evaluations (the normalised area under its learning "
        "curve: higher when the task is learned sooner). "
        f"*Jumpstart*: the mean score of a task's evaluations in its first {JUMPSTART_FRACTION:.0%} "
        "(tasks after the first; — for a single task). "
        "*Cumulative avg*: the mean normalised return of all training episodes, each normalised by the "
        "bound of the task it ended in. Per run the mean over tasks; over runs the mean with a "
        f"{CONFIDENCE:.0%} percentile-bootstrap confidence interval ({BOOTSTRAP_RESAMPLES} resamples, "
        "n/a for a single run) and the interquartile mean (IQM) of the runs x tasks scores, "
        "as rliable defines them (computed with scipy)."
    )


def _md_table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(row) + " |" for row in rows]
    return lines


#: Header of the metrics table of report.md.
METRICS_HEADER = (
    "algorithm", "runs",
    *(f"{metric} {kind}" for metric in ("end score", "AUC", "jumpstart", "cumulative avg")
      for kind in (f"mean [{CONFIDENCE:.0%} CI]", "IQM")),
)  # fmt: skip


def _group_markdown(group: GroupResult, output: Path) -> list[str]:
    seeds = ", ".join(f"{a.algo} {len(a.runs)}" for a in group.algos)
    tasks = "; ".join(
        f"{label}: w = {format_task(w)} (bound {_num(b)})"
        for label, w, b in zip(group.task_labels, group.task_weights, group.bounds, strict=True)
    )
    lines = [f"## {group.title}", ""]
    lines += [f"- Tasks: {tasks}", f"- Steps per task: {group.steps_per_task}", f"- Seeds: {seeds}"]
    for record in group.benchmarks:
        folders = group.run_folders
        runs = [t for folder, t in record.run_wall_times_s.items() if str(Path(folder).resolve()) in folders]
        at_once = "on Ray" if record.jobs_at_once is None else f"{record.jobs_at_once} jobs at once"
        lines.append(f"- Made by: `{record.command}` ({at_once})")
        if runs:
            lines.append(
                f"- Wall time: {record.wall_time_s / 60:.1f} min for the command; per run "
                f"{min(runs):.0f}-{max(runs):.0f} s, {sum(runs) / 60:.1f} min in all"
            )
    lines += [""]
    rows = []
    for algo in group.algos:
        mark = "*" if algo.jumpstart_fallback else ""
        rows.append([
            algo.algo, str(len(algo.runs)),
            format_statistic(algo.end_score), _num(algo.end_score.iqm),
            format_statistic(algo.auc), _num(algo.auc.iqm),
            format_statistic(algo.jumpstart) + mark, _num(algo.jumpstart.iqm) + mark,
            format_statistic(algo.cumulative_average), _num(algo.cumulative_average.iqm),
        ])  # fmt: skip
    lines += _md_table(METRICS_HEADER, rows)
    if any(algo.jumpstart_fallback for algo in group.algos):
        lines += ["", f"\\* jumpstart: {JUMPSTART_FALLBACK_NOTE}."]
    lines += ["", "End score of each task (mean over runs):", ""]
    per_task = [[a.algo, *(_num(float(s)) for s in a.task_end_scores)] for a in group.algos]
    lines += _md_table(["algorithm", *group.task_labels], per_task)
    lines += ["", "AUC of each task (its mean evaluation score, mean over runs):", ""]
    per_task = [[a.algo, *(_num(float(s)) for s in a.task_aucs)] for a in group.algos]
    lines += _md_table(["algorithm", *group.task_labels], per_task)
    lines += [""]
    for kind, path in group.figures.items():
        link = os.path.relpath(path, output)
        lines += [f"[{kind} figure]({link})", "", f"![{group.env_id} {kind}]({link})", ""]
    return lines


def _throughput_markdown(throughput: Throughput, figure: Path, output: Path) -> list[str]:
    lines = ["## Throughput", ""]
    lines += _md_table(
        ["algorithm", "median steps/s", "repeats (steps/s)"],
        [
            [algo, f"{throughput.median[algo]:.1f}", ", ".join(f"{x:.1f}" for x in throughput.runs[algo])]
            for algo in throughput.runs
        ],
    )
    adam = "fused Adam" if throughput.fused_adam else "plain Adam"
    lines += [
        "",
        f"Ratio: {throughput.ratio:.{DECIMALS}f}. {throughput.steps} env steps per repeat, "
        f"{throughput.repeats} repeats, {throughput.threads} PyTorch thread(s), {adam}.",
        "",
        f"Command: `{throughput.command}`",
        "",
        f"![throughput]({os.path.relpath(figure, output)})",
        "",
    ]
    return lines


@dataclass
class Report:
    """
    What :func:`write_report` wrote.

    :param groups: The results per env and task schedule.
    :param skipped: The runs left out.
    :param throughput: The throughput measurement (``None`` if none was given).
    :param files: The files written.
    """

    groups: list[GroupResult]
    skipped: list[SkippedRun]
    throughput: Throughput | None
    files: list[Path]


def report_markdown(report: Report, output: Path) -> str:
    """
    :param report: The report.
    :param output: The folder of ``report.md`` (links are relative to it).
    :return: The text of ``report.md``.
    """
    n_runs = sum(len(a.runs) for g in report.groups for a in g.algos)
    lines = ["# Benchmark report", "", f"{n_runs} finished run(s), made by `cpesfa report`.", ""]
    lines += [_definitions(), ""]
    for group in report.groups:
        lines += _group_markdown(group, output)
    if report.throughput is not None:
        lines += _throughput_markdown(report.throughput, output / THROUGHPUT_FIGURE, output)
    if report.skipped:
        lines += ["## Skipped runs", ""]
        lines += [f"- `{run.folder}`: {run.reason}" for run in report.skipped]
        lines += [""]
    return "\n".join(lines).rstrip("\n") + "\n"


def _finite(value: float) -> float | None:
    return float(value) if math.isfinite(value) else None


def _algo_summary(algo: AlgoResult) -> dict[str, Any]:
    return {
        "runs": len(algo.runs),
        "seeds": algo.seeds,
        "run_folders": [str(run.data.args.run_folder) for run in algo.runs],
        "end_score": algo.end_score.to_dict(),
        "jumpstart": {**algo.jumpstart.to_dict(), "first_evaluation_fallback": algo.jumpstart_fallback},
        "cumulative_average": algo.cumulative_average.to_dict(),
        "end_score_per_task": [_finite(s) for s in algo.task_end_scores],
        "auc": algo.auc.to_dict(),
        "auc_per_task": [_finite(s) for s in algo.task_aucs],
    }


def report_summary(report: Report) -> dict[str, Any]:
    """
    :param report: The report.
    :return: Its numbers as JSON-ready data (``summary.json``).
    """
    return {
        "definitions": _definitions(),
        "confidence": CONFIDENCE,
        "bootstrap_resamples": BOOTSTRAP_RESAMPLES,
        "jumpstart_fraction": JUMPSTART_FRACTION,
        "groups": [
            {
                "name": group.name,
                "env_id": group.env_id,
                "task_ids": list(group.task_ids),
                "task_weights": [list(w) for w in group.task_weights],
                "steps_per_task": group.steps_per_task,
                "upper_bounds": list(group.bounds),
                "figures": {kind: path.name for kind, path in group.figures.items()},
                "algorithms": {algo.algo: _algo_summary(algo) for algo in group.algos},
            }
            for group in report.groups
        ],
        "throughput": None if report.throughput is None else report.throughput.to_dict(),
        "skipped": [{"run_folder": str(run.folder), "reason": run.reason} for run in report.skipped],
    }


def _check_output(output: Path) -> None:
    check_output(output, "-o", folder=True)


def write_report(
    paths: Iterable[str | os.PathLike[str]],
    output: str | os.PathLike[str] = DEFAULT_OUTPUT,
    throughput: str | os.PathLike[str] | None = None,
) -> Report:
    """
    Write the benchmark report of finished runs into a folder: ``report.md``, ``summary.json``,
    ``<env>_scores.png`` and ``<env>_cumulative.png`` per env and task schedule, and with a throughput
    file also ``throughput.png``. Other files in the folder are left alone; unfinished runs are skipped
    and listed.

    :param paths: Run folders, or folders holding them (``logs/``, ``logs/<algo>``).
    :param output: The folder (created if missing).
    :param throughput: A JSON file of ``benchmarks/throughput.py`` (``None``: no throughput section).
    :return: What was written.
    :raises ConfigError: for missing or corrupt inputs, no finished run, or a bad output folder.
    """
    paths = list(paths)  # read twice: for the runs and for the benchmark records
    out = Path(output)
    _check_output(out)
    measured = None if throughput is None else load_throughput(throughput)
    runs, skipped = load_finished_runs(paths)
    groups = group_runs(runs)
    for record in load_benchmark_records(paths):
        for group in groups:
            if group.env_id == record.env_id and group.steps_per_task == record.steps_per_task:
                group.benchmarks.append(record)
    files = [out / REPORT_FILE, out / SUMMARY_FILE]
    for group in groups:
        group.figures["scores"] = scores_figure(group, out / f"{group.name}_scores.png")
        group.figures["cumulative"] = cumulative_figure(group, out / f"{group.name}_cumulative.png")
        files += group.figures.values()
    if measured is not None:
        files.append(throughput_figure(measured, out / THROUGHPUT_FIGURE))
    report = Report(groups, skipped, measured, files)
    write_text(out / REPORT_FILE, report_markdown(report, out))
    write_text(out / SUMMARY_FILE, json.dumps(report_summary(report), indent=2) + "\n")
    return report
