"""Figures of runs (matplotlib, Agg): per-task evaluation curves (paper Figs 2-4) and the cumulative
average reward over the whole training (paper Fig 5); runs of one algorithm are averaged, with a
mean ± std band."""

from __future__ import annotations

import csv
import json
import math
import os
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from sb3_cpesfa.common.callbacks import EVALUATIONS_FILE
from sb3_cpesfa.experiment.envs import resolve_env, upper_bound
from sb3_cpesfa.experiment.errors import ConfigError
from sb3_cpesfa.experiment.figures import band, new_figure, save_png
from sb3_cpesfa.experiment.folders import (
    RunArgs,
    check_output,
    find_run_folders,
    read_run_args,
    run_args_file,
)
from sb3_cpesfa.experiment.scores import running_average
from sb3_cpesfa.tasks import format_task

#: Points of the common step grid that cumulative-reward curves of several runs are averaged on.
GRID_POINTS = 400


@dataclass(frozen=True)
class RunData:
    """
    What a plot needs from one run folder.

    :param args: The run's ``args.yml``.
    :param eval_steps: Env step of each evaluation.
    :param eval_means: Mean return of each evaluation.
    :param eval_tasks: Schedule position (0-based) of each evaluation.
    :param episode_lengths: Length of each training episode, in the order they ended.
    :param episode_rewards: Return of each training episode, in the same order.
    """

    args: RunArgs
    eval_steps: np.ndarray
    eval_means: np.ndarray
    eval_tasks: np.ndarray
    episode_lengths: np.ndarray
    episode_rewards: np.ndarray

    @property
    def total_timesteps(self) -> int:
        """Env steps of the whole schedule."""
        return self.args.steps_per_task * len(self.args.task_weights)


def read_monitor(folder: Path) -> tuple[np.ndarray, np.ndarray]:
    """
    Read the episodes of every ``*.monitor.csv`` (SB3 ``Monitor``/``VecMonitor``) in a folder.

    :param folder: The run folder.
    :return: Episode lengths and returns, ordered by the time each episode ended.
    :raises ConfigError: for a malformed file.
    """
    rows: list[tuple[float, int, float]] = []
    for file in sorted(folder.glob("*monitor.csv")):
        with open(file, encoding="utf-8", newline="") as handle:
            header = handle.readline()
            if not header.startswith("#") or not isinstance(json.loads(header[1:]), dict):
                raise ConfigError(f"{file} is not an SB3 monitor file.")
            try:
                rows.extend((float(r["t"]), int(r["l"]), float(r["r"])) for r in csv.DictReader(handle))
            except (KeyError, TypeError, ValueError) as err:
                raise ConfigError(f"{file} is corrupt: {err}") from err
    rows.sort()
    lengths = np.array([length for _, length, _ in rows], dtype=np.int64)
    return lengths, np.array([reward for _, _, reward in rows], dtype=np.float64)


def load_run(folder: str | os.PathLike[str]) -> RunData:
    """
    Read a run folder's ``args.yml``, ``evaluations.npz`` and monitor files.

    :param folder: The run folder.
    :return: The run's data.
    :raises ConfigError: for a folder that is not a run folder or holds corrupt files.
    """
    path = Path(folder)
    args_file = run_args_file(path)
    if args_file is None:
        raise ConfigError(f"{path} is not a run folder (no <EnvName>/args.yml).")
    args = read_run_args(args_file)
    steps, means, tasks = np.zeros(0, dtype=np.int64), np.zeros(0), np.zeros(0, dtype=np.int64)
    evaluations = path / EVALUATIONS_FILE
    if evaluations.is_file():
        try:
            with np.load(evaluations) as data:
                steps = data["timesteps"]
                # rl-zoo3's EvalCallback writes no tasks: an evaluation at a task's last step is of that task
                tasks = data["tasks"] if "tasks" in data else _tasks_of_steps(steps, args)
                means = data["results"].mean(axis=1) if len(steps) else means
        except (OSError, KeyError, ValueError) as err:
            raise ConfigError(f"{evaluations} is corrupt: {err}") from err
    lengths, rewards = read_monitor(path)
    return RunData(args, steps, means, tasks, lengths, rewards)


def _tasks_of_steps(steps: np.ndarray, args: RunArgs) -> np.ndarray:
    """The schedule position of evaluations at these env steps."""
    positions = (np.asarray(steps, dtype=np.int64) - 1) // args.steps_per_task
    return np.clip(positions, 0, len(args.task_weights) - 1)


def _task_curves(
    ax: Axes, groups: dict[str, list[RunData]], position: int, colors: dict[str, str], scale: float
) -> list[float]:
    """Plot each algorithm's evaluations of one task, divided by ``scale``; return the plotted values."""
    values: list[float] = []
    for algo, runs in groups.items():
        curves = []
        for run in runs:
            mask = run.eval_tasks == position
            if mask.any():
                x = run.eval_steps[mask] - position * run.args.steps_per_task
                curves.append((x.astype(np.float64), run.eval_means[mask] / scale))
        if not curves:
            continue
        grid = max(curves, key=lambda c: len(c[0]))[0]
        ys = [np.interp(grid, x, y, left=np.nan, right=np.nan) for x, y in curves]
        band(ax, grid, ys, f"{algo} ({len(runs)})", colors[algo], marker="o")
        values += [float(v) for y in ys for v in y if np.isfinite(v)]
    return values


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


def _cumulative_curves(
    ax: Axes, groups: dict[str, list[RunData]], total: int, colors: dict[str, str]
) -> None:
    grid = np.linspace(0, total, GRID_POINTS)
    for algo, runs in groups.items():
        ys = []
        for run in runs:
            if len(run.episode_rewards) == 0:
                continue
            ends, running_mean = running_average(run.episode_lengths, run.episode_rewards)
            ys.append(np.interp(grid, ends, running_mean, left=np.nan, right=running_mean[-1]))
        if ys:
            band(ax, grid, ys, f"{algo} ({len(runs)})", colors[algo])


def _check_comparable(runs: list[RunData]) -> None:
    first = runs[0].args
    for run in runs[1:]:
        other = run.args
        if other.env_id != first.env_id:
            raise ConfigError(
                f"Runs of different envs cannot share a plot: {first.run_folder} ({first.env_id}), "
                f"{other.run_folder} ({other.env_id})."
            )
        if other.task_weights != first.task_weights or other.steps_per_task != first.steps_per_task:
            raise ConfigError(
                "Runs with different task schedules cannot share a plot: "
                f"{first.run_folder} and {other.run_folder}."
            )


def plot_runs(
    run_folders: Iterable[str | os.PathLike[str]], output: str | os.PathLike[str] = "plot.png"
) -> Path:
    """
    Plot runs of one env and task schedule into one PNG (:func:`plot_figure`).

    :param run_folders: Run folders, or folders holding them (``logs/``, ``logs/<algo>``).
    :param output: The PNG file.
    :return: The PNG's path.
    :raises ConfigError: for missing or incomparable runs or a bad output path.
    """
    out = Path(output)
    if out.suffix.lower() != ".png":
        raise ConfigError(f"The plot is a PNG: -o must end in .png, got {out.name!r}.")
    if out.is_dir():
        raise ConfigError(f"-o {out} is a folder; give a file name ending in .png.")
    check_output(out, "-o")
    runs = [load_run(folder) for folder in find_run_folders(run_folders)]
    return save_png(plot_figure(runs), out)


def plot_figure(runs: Sequence[RunData]) -> Figure:
    """
    A subplot per task with the evaluation score (mean return / the env's upper bound of the task, on one
    y-axis shared by all tasks, the bound drawn at 1; raw returns for an env without bounds) against the
    steps within that task (title: the task's w), and below them the cumulative average training-episode
    reward against the steps of the whole run, task boundaries marked. Runs of one algorithm are
    averaged (mean ± std band).

    :param runs: Runs of one env and task schedule.
    :return: The figure.
    :raises ConfigError: for no runs or incomparable ones.
    """
    runs = list(runs)
    if not runs:
        raise ConfigError("No runs to plot.")
    _check_comparable(runs)
    groups: dict[str, list[RunData]] = {}
    for run in runs:
        groups.setdefault(run.args.algo, []).append(run)
    colors = {algo: f"C{i % 10}" for i, algo in enumerate(groups)}
    args = runs[0].args
    n_tasks = len(args.task_weights)
    n_cols = min(3, n_tasks)
    n_rows = math.ceil(n_tasks / n_cols)
    fig = new_figure(max(4.5 * n_cols, 8.0), 3.2 * (n_rows + 1))
    grid = fig.add_gridspec(n_rows + 1, n_cols)
    bounds = task_bounds(args.env_id, args.task_weights)
    first: Axes | None = None
    values: list[float] = []
    for position in range(n_tasks):
        ax = fig.add_subplot(grid[position // n_cols, position % n_cols], sharey=first)
        first = first or ax
        values += _task_curves(ax, groups, position, colors, 1.0 if bounds is None else bounds[position])
        task_id = args.task_ids[position]
        label = "" if task_id is None else f"task {task_id}: "
        ax.set_title(f"{label}w = {format_task(args.task_weights[position])}", fontsize=10)
        ax.set_xlabel("steps in task")
        ax.set_ylabel("mean eval return" if bounds is None else "score (return / bound)")
        ax.set_xlim(0, args.steps_per_task)
        if bounds is not None:
            ax.axhline(1.0, color="0.4", linestyle=":", linewidth=1.0, label="upper bound")
    if first is not None and bounds is not None:
        # One scale for every task: from 0 (or below, for negative scores) to just above the bound.
        first.set_ylim(min([0.0, *values]) - 0.05, max([1.0, *values]) + 0.05)
    ax = fig.add_subplot(grid[n_rows, :])
    _cumulative_curves(ax, groups, runs[0].total_timesteps, colors)
    for k in range(1, n_tasks):
        ax.axvline(k * args.steps_per_task, color="0.6", linestyle="--", linewidth=0.8)
    ax.set_xlim(0, runs[0].total_timesteps)
    ax.set_title("cumulative average episode reward\n(dashed: task switches)", fontsize=10)
    ax.set_xlabel("env steps")
    ax.set_ylabel("average episode reward")
    ax.legend(loc="best", fontsize=9)
    fig.suptitle(f"{args.env_id}: {', '.join(f'{a} ({len(r)} runs)' for a, r in groups.items())}")
    return fig
