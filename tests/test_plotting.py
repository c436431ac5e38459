"""``cpesfa plot``'s figure: one normalised score axis for every task, titles inside the figure."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest
from matplotlib.artist import Artist
from matplotlib.figure import Figure

from sb3_cpesfa.experiment.env_specs import resolve_env, upper_bound
from sb3_cpesfa.experiment.figures import plot_figure
from sb3_cpesfa.experiment.folders import RunArgs
from sb3_cpesfa.experiment.run_data import RunData
from sb3_cpesfa.tasks import task_table


def _run(env_id: str, task_ids: tuple[int, ...], means: list[list[float]]) -> RunData:
    family = "reacher" if "Reacher" in env_id else "objects"
    weights = tuple(tuple(float(x) for x in task_table(family)[k - 1]) for k in task_ids)
    args = RunArgs(Path("run") / "x" / "args.yml", "cpesfa_sac", env_id, task_ids, weights, 100, 0)
    steps = np.array([50 + 100 * k + 50 * j for k in range(len(task_ids)) for j in range(2)])
    tasks = np.repeat(np.arange(len(task_ids)), 2)
    lengths, rewards = np.full(8, 50), np.linspace(0.0, 10.0, 8)
    return RunData(args, steps, np.array(means).ravel(), tasks, lengths, rewards)


def _extent_inside(fig: Figure, artist: Artist) -> bool:
    box = artist.get_window_extent(fig.canvas.get_renderer())
    return box.x0 >= 0 and box.y0 >= 0 and box.x1 <= fig.bbox.width and box.y1 <= fig.bbox.height


def test_task_panels_share_a_normalised_score_axis() -> None:
    env = resolve_env("cpesfa/Reacher-v0").make()
    bounds = [upper_bound(env, np.array(task_table("reacher")[k - 1])) for k in (1, 4, 5)]
    env.close()
    # Task 1 nearly at its bound, task 4 at 40%, task 5 wobbling by 0.3 return points at 90%.
    means = [
        [0.9 * bounds[0], 0.97 * bounds[0]],
        [0.4 * bounds[1]] * 2,
        [0.9 * bounds[2], 0.9 * bounds[2] + 0.3],
    ]
    fig = plot_figure([_run("cpesfa/Reacher-v0", (1, 4, 5), means)])
    fig.canvas.draw()
    task_axes = fig.axes[:3]
    limits = {ax.get_ylim() for ax in task_axes}
    assert len(limits) == 1  # one y-range for every task
    low, high = limits.pop()
    assert low <= 0.0 and 1.0 < high <= 1.1  # from 0 to just above the upper bound
    for ax, bound, mean in zip(task_axes, bounds, means, strict=True):
        (line,) = [line for line in ax.get_lines() if line.get_label() != "upper bound"]
        np.testing.assert_allclose(line.get_ydata(), np.array(mean) / bound)
        assert any(line.get_label() == "upper bound" for line in ax.get_lines())
        assert "score" in ax.get_ylabel()


@pytest.mark.parametrize("n_tasks", [1, 3])
def test_titles_are_inside_the_figure(n_tasks: int) -> None:
    means = [[5.0, 6.0]] * n_tasks
    fig = plot_figure([_run("cpesfa/Reacher-v0", tuple(range(1, n_tasks + 1)), means)])
    fig.canvas.draw()
    for ax in fig.axes:
        assert _extent_inside(fig, ax.title), ax.get_title()


def test_runs_of_other_schedules_are_refused_with_what_differs() -> None:
    """One plot holds runs of one env and schedule; the error names both schedules and points at report."""
    from sb3_cpesfa.experiment.errors import ConfigError
    from sb3_cpesfa.experiment.figures import _check_comparable

    env = "cpesfa/Reacher-v0"
    one, two = _run(env, (1, 2), [[1, 2], [3, 4]]), _run(env, (2, 3), [[1, 2], [3, 4]])
    with pytest.raises(
        ConfigError, match=r"\(2 tasks x 100 steps, other task weights\)\. Give .*cpesfa report"
    ):
        _check_comparable([one, two])
    single = _run(env, (1,), [[1, 2]])
    with pytest.raises(ConfigError, match=r"\(2 tasks x 100 steps\) and run \(1 task x 100 steps\)\."):
        _check_comparable([one, single])
    _check_comparable([one, _run(env, (1, 2), [[5, 6], [7, 8]])])


def test_the_cumulative_line_stops_where_a_runs_episodes_stop() -> None:
    """A run stopped early (4 episodes of 50 steps: at step 200 of 300) draws no line past its last
    episode, and a run without episodes says so instead of an empty legend."""
    run = _run("cpesfa/Reacher-v0", (1, 4, 5), [[5.0, 6.0]] * 3)
    short = RunData(run.args, run.eval_steps, run.eval_means, run.eval_tasks, np.full(4, 50), np.ones(4))
    fig = plot_figure([short])
    ax = fig.axes[-1]
    (line,) = ax.get_lines()[:1]
    x, y = np.asarray(line.get_xdata()), np.asarray(line.get_ydata())
    assert np.all(np.isnan(y[x > 200])) and np.all(np.isfinite(y[(x >= 50) & (x <= 200)]))
    empty = RunData(run.args, run.eval_steps, run.eval_means, run.eval_tasks, np.zeros(0), np.zeros(0))
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # matplotlib's "No artists with labels found to put in legend"
        fig = plot_figure([empty])
    texts = [text.get_text() for text in fig.axes[-1].texts]
    assert texts == ["no finished training episode yet"] and fig.axes[-1].get_legend() is None
