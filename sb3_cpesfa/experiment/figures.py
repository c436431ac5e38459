"""Every figure of runs (matplotlib, Agg: headless, no global pyplot state), written as atomic PNGs.

``cpesfa plot`` (:func:`plot_runs`): per-task evaluation curves (paper Figs 2-4) and the cumulative
average reward over the whole training (paper Fig 5), runs of one algorithm averaged with a mean ± std
band. ``cpesfa report``: per env and task schedule the normalised evaluation score over env steps
(:func:`scores_figure`) and the cumulative average normalised training reward
(:func:`cumulative_figure`), mean over seeds with a min/max band. The helpers (:func:`new_figure`,
:func:`save_png`, :func:`band`, :func:`cumulative_curves`) serve them all.
"""

from __future__ import annotations

import math
import os
import warnings
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Literal

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from sb3_cpesfa.common.io import atomic_write
from sb3_cpesfa.experiment.errors import ConfigError
from sb3_cpesfa.experiment.folders import RunArgs, check_output, find_run_folders
from sb3_cpesfa.experiment.run_data import RunData, load_run
from sb3_cpesfa.experiment.run_scores import GroupResult, task_bounds
from sb3_cpesfa.experiment.scores import running_average
from sb3_cpesfa.tasks import format_task

#: Points of the common step grid that cumulative-reward curves of several runs are averaged on.
GRID_POINTS = 400


#: Resolution of every PNG.
DPI = 110


def new_figure(width: float, height: float) -> Figure:
    """
    A figure drawn by the Agg canvas (no display, no global pyplot state).

    :param width: Width in inches.
    :param height: Height in inches.
    :return: The figure.
    """
    fig = Figure(figsize=(width, height), layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def save_png(fig: Figure, path: str | Path) -> Path:
    """
    Write a figure as PNG, atomically.

    :param fig: The figure.
    :param path: The PNG file.
    :return: Its path.
    """
    atomic_write(path, lambda tmp: fig.savefig(tmp, format="png", dpi=DPI))
    return Path(path)


#: What an axes of training episodes says when no run has finished one.
NO_EPISODES = "no finished training episode yet"


def band(
    ax: Axes,
    x: np.ndarray,
    ys: list[np.ndarray],
    label: str,
    color: str,
    marker: str = "",
    spread: Literal["std", "minmax"] = "std",
) -> None:
    """
    Plot the mean of several runs' curves on a common x, with a band when there are several runs.
    NaN marks points outside a run's steps.

    :param ax: The axes.
    :param x: The common x values.
    :param ys: One curve per run, each on ``x``.
    :param label: The legend label.
    :param color: The colour.
    :param marker: The point marker.
    :param spread: The band: mean ± std, or min to max.
    """
    stacked = np.vstack(ys)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN columns outside a run's steps
        mean = np.nanmean(stacked, axis=0)
        if spread == "std":
            std = np.nanstd(stacked, axis=0)
            low, high = mean - std, mean + std
        else:
            low, high = np.nanmin(stacked, axis=0), np.nanmax(stacked, axis=0)
    ax.plot(x, mean, color=color, label=label, marker=marker, markersize=3)
    if len(ys) > 1:
        ax.fill_between(x, low, high, color=color, alpha=0.2, linewidth=0)


def cumulative_curves(
    ax: Axes,
    episodes: Mapping[str, Sequence[tuple[np.ndarray, np.ndarray]]],
    total_timesteps: int,
    colors: Mapping[str, str],
    spread: Literal["std", "minmax"],
) -> None:
    """
    The cumulative average of the training episodes over env steps: each run's running mean on a
    common step grid, per algorithm the mean over its runs with a band (:func:`band`).

    :param ax: The axes.
    :param episodes: Per algorithm, each run's episode lengths and the values to average (returns or
        normalised scores), in the order the episodes ended; a run without episodes draws nothing but
        counts in the label.
    :param total_timesteps: Env steps of the whole schedule (the grid's end).
    :param colors: The colour of each algorithm.
    :param spread: The band: mean ± std, or min to max.
    """
    grid = np.linspace(0, total_timesteps, GRID_POINTS)
    for algo, runs in episodes.items():
        ys = []
        for lengths, values in runs:
            if len(values) == 0:
                continue
            ends, means = running_average(lengths, values)
            # NaN outside the run's episodes: a run stopped early draws no line past its last episode
            ys.append(np.interp(grid, ends, means, left=np.nan, right=np.nan))
        if ys:
            band(ax, grid, ys, f"{algo} ({len(runs)})", colors[algo], spread=spread)


def legend(ax: Axes, empty: str) -> None:
    """
    The legend of the axes' curves, or where there is none (no run has data yet), ``empty`` written
    across the axes.

    :param ax: The axes.
    :param empty: What to write instead of a legend, e.g. ``"no finished training episode yet"``.
    """
    if ax.get_legend_handles_labels()[0]:
        ax.legend(loc="best", fontsize=9)
    else:
        ax.text(0.5, 0.5, empty, transform=ax.transAxes, ha="center", va="center", color="0.4")


def task_switches(ax: Axes, steps_per_task: int, n_tasks: int) -> None:
    """
    Mark the task switches (dashed) and limit the x axis to the schedule.

    :param ax: The axes.
    :param steps_per_task: Env steps per task.
    :param n_tasks: Tasks of the schedule.
    """
    for k in range(1, n_tasks):
        ax.axvline(k * steps_per_task, color="0.6", linestyle="--", linewidth=0.8)
    ax.set_xlim(0, steps_per_task * n_tasks)


# ------------------------------------------------------------------------------------- cpesfa plot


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


_ONE_GROUP = (
    " Give the run folders of one of them"
    " (`cpesfa report` takes them all and groups them by env and schedule)."
)


def _schedule(args: RunArgs) -> str:
    """:return: A run's schedule in words, e.g. ``"3 tasks x 400 steps"``."""
    n_tasks = len(args.task_weights)
    return f"{n_tasks} task{'s' if n_tasks != 1 else ''} x {args.steps_per_task} steps"


def _check_comparable(runs: list[RunData]) -> None:
    first = runs[0].args
    for run in runs[1:]:
        other = run.args
        if other.env_id != first.env_id:
            raise ConfigError(
                f"Runs of different envs cannot share a plot: {first.run_folder} ({first.env_id}), "
                f"{other.run_folder} ({other.env_id}).{_ONE_GROUP}"
            )
        if other.task_weights != first.task_weights or other.steps_per_task != first.steps_per_task:
            raise ConfigError(
                "Runs with different task schedules cannot share a plot: "
                f"{first.run_folder} ({_schedule(first)}) and {other.run_folder} ({_schedule(other)}"
                + (", other task weights" if _schedule(first) == _schedule(other) else "")
                + ")."
                + _ONE_GROUP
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
        raise ConfigError(f"The plot is a PNG: `output` must end in .png, got {out.name!r}.")
    if out.is_dir():
        raise ConfigError(f"`output` {out} is a folder; give a file name ending in .png.")
    check_output(out, "output")
    runs = [load_run(folder) for folder in find_run_folders(run_folders)]
    for run in runs:
        _check_zoo_run_started(run)
    return save_png(plot_figure(runs), out)


def _check_zoo_run_started(run: RunData) -> None:
    """
    :param run: A run to plot.
    :raises ConfigError: for an rl-zoo3 run with nothing to plot and no model (one stopped at its start).
    """
    folder = run.args.run_folder
    started = len(run.eval_steps) or len(run.episode_lengths) or any(folder.glob("*.zip"))
    if run.args.from_zoo and not started:
        raise ConfigError(
            f"{folder} is an rl-zoo3 run with no evaluation, no finished episode and no model: it stopped at "
            "its start (or has only just started). Leave it out of the plot, or remove it."
        )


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
    episodes = {
        algo: [(r.episode_lengths, r.episode_rewards) for r in group] for algo, group in groups.items()
    }
    cumulative_curves(ax, episodes, runs[0].total_timesteps, colors, spread="std")
    task_switches(ax, args.steps_per_task, n_tasks)
    ax.set_title("cumulative average episode reward\n(dashed: task switches)", fontsize=10)
    ax.set_xlabel("env steps")
    ax.set_ylabel("average episode reward")
    legend(ax, NO_EPISODES)
    counts = ", ".join(f"{a} ({len(r)} run{'' if len(r) == 1 else 's'})" for a, r in groups.items())
    fig.suptitle(f"{args.env_id}: {counts}")
    return fig


# ----------------------------------------------------------------------------------- cpesfa report


def _report_axes(ax: Axes, group: GroupResult) -> None:
    task_switches(ax, group.steps_per_task, len(group.task_weights))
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
    _report_axes(ax, group)
    ax.set_ylabel("normalised evaluation score")
    ax.set_title(f"{group.title}\nmean over seeds, band: min-max", fontsize=10)
    legend(ax, "no evaluation yet")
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
    episodes = {
        a.algo: [(run.data.episode_lengths, run.episode_scores) for run in a.runs] for a in group.algos
    }
    colors = {a.algo: f"C{k % 10}" for k, a in enumerate(group.algos)}
    cumulative_curves(ax, episodes, group.steps_per_task * len(group.task_weights), colors, spread="minmax")
    _report_axes(ax, group)
    ax.set_ylabel("cumulative average normalised reward")
    ax.set_title(f"{group.title}\nmean over seeds, band: min-max", fontsize=10)
    legend(ax, NO_EPISODES)
    return save_png(fig, path)
