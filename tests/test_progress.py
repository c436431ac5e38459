"""The progress display: the package's INFO lines shown once (itself, or not when logging prints them),
the task names, the current task's evaluation, each task's wall time and an ETA from the learning steps."""

from __future__ import annotations

import io
import logging
import re
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from rich.console import Console
from sb3_cpesfa_cli.main import app
from toy_envs import LineEnv
from typer.testing import CliRunner

from sb3_cpesfa import CPeSFASAC, TaskScheduleCallback
from sb3_cpesfa.experiment.progress import (
    PACKAGE_LOGGER,
    Pace,
    PackageLogLines,
    RichProgressCallback,
    task_text,
)
from sb3_cpesfa.experiment.schedule import TaskList

LINE = "compile_update: compiling a test program"
TINY = {"net_arch": [16], "repr_dim": 4, "encoder_arch": [8]}


class _Collect(logging.Handler):
    def __init__(self, level: int) -> None:
        super().__init__(level)
        self.messages: list[str] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.messages.append(record.getMessage())


@pytest.fixture
def package_logger() -> Iterator[logging.Logger]:
    """The package's logger, put back as it was (level, handlers, propagation) after the test."""
    logger = logging.getLogger(PACKAGE_LOGGER)
    saved = (logger.level, list(logger.handlers), logger.propagate)
    yield logger
    logger.setLevel(saved[0])
    logger.handlers[:] = saved[1]
    logger.propagate = saved[2]


def _shown_on_console(logger: logging.Logger) -> str:
    """What the display prints of one INFO line logged while it trains."""
    out = io.StringIO()
    lines = PackageLogLines(Console(file=out))
    handlers = list(logger.handlers)
    lines.show()
    logging.getLogger(f"{PACKAGE_LOGGER}.common.gradient_step").info(LINE)
    lines.hide()
    assert logger.handlers == handlers  # nothing of the display's is left on the logger
    return out.getvalue()


def test_the_display_shows_the_lines_when_nothing_else_does(package_logger: logging.Logger) -> None:
    # pytest's own capture handlers sit on the root logger, which lets only WARNING and up through
    assert _shown_on_console(package_logger).count(LINE) == 1
    assert package_logger.level == logging.NOTSET  # the level it raised to INFO is restored


def test_the_display_leaves_the_lines_to_a_logging_configuration(package_logger: logging.Logger) -> None:
    mine = _Collect(logging.INFO)
    package_logger.addHandler(mine)
    package_logger.setLevel(logging.INFO)
    assert LINE not in _shown_on_console(package_logger)
    assert mine.messages == [LINE]


def test_a_handler_that_drops_info_lines_does_not_count(package_logger: logging.Logger) -> None:
    quiet = _Collect(logging.WARNING)
    package_logger.addHandler(quiet)
    package_logger.setLevel(logging.INFO)
    package_logger.propagate = False
    assert _shown_on_console(package_logger).count(LINE) == 1
    assert quiet.messages == []


# --- what the display shows ----------------------------------------------------------------------------


def test_a_task_is_named_by_its_position_its_id_where_that_differs_and_its_w() -> None:
    literal = TaskList((None,), np.array([[1.0, 0.0]]))
    assert task_text(literal, 0) == "task 1/1 w=[1, 0]"
    table = TaskList((1, 2), np.array([[1.0, 0.0], [0.0, 1.0]]))
    assert task_text(table, 1) == "task 2/2 w=[0, 1]"
    assert task_text(TaskList((4,), np.array([[0.5, 0.5]])), 0) == "task 1/1 (id 4) w=[0.5, 0.5]"


def test_the_pace_is_measured_from_the_first_learning_step() -> None:
    pace = Pace(learning_starts=100)
    pace.start(0.0, done=0, timestep=0)
    pace.step(1.0, done=100, timestep=100)  # collected only: 100 steps/s, but no gradient step yet
    assert pace.speed(1.0, 100) == pytest.approx(100.0) and pace.eta(1.0, 100, 1100) is None
    pace.step(1.5, done=101, timestep=101)  # the first step that learns
    pace.step(2.0, done=102, timestep=102)
    assert pace.speed(11.5, 201) == pytest.approx(10.0)  # 100 steps in the 10 s since learning started
    assert pace.eta(11.5, 201, 1101) == pytest.approx(90.0)  # 900 steps left at 10 steps/s
    resumed = Pace(learning_starts=100)
    resumed.start(0.0, done=500, timestep=500)  # a resumed run learns from its first step
    assert resumed.eta(2.0, 520, 600) == pytest.approx(8.0)


def _two_tasks_shown(console: Console, **display_kwargs: Any) -> TaskScheduleCallback:
    """Two tasks of 40 steps trained with the display on ``console``; :return: the schedule."""
    model = CPeSFASAC("MlpPolicy", LineEnv(), policy_kwargs=TINY, learning_starts=20, batch_size=16, seed=0)
    weights = np.array([[1.0, 0.0], [0.0, 1.0]])
    schedule = TaskScheduleCallback(
        weights, steps_per_task=40, eval_env=LineEnv(), eval_freq=40, n_eval_episodes=1
    )
    display = RichProgressCallback(
        schedule, TaskList((None, None), weights), console=console, **display_kwargs
    )
    model.learn(schedule.total_timesteps, callback=[schedule, display])
    return schedule


def test_the_lines_show_the_current_tasks_evaluation_and_each_tasks_wall_time() -> None:
    out = io.StringIO()
    schedule = _two_tasks_shown(Console(file=out, width=300))
    lines = out.getvalue().splitlines()
    ends = [line for line in lines if " done in " in line]
    first_eval = float(np.mean(schedule.evaluations_results[0]))
    last_eval = float(np.mean(schedule.evaluations_results[1]))
    assert len(ends) == 2
    assert ends[0].startswith("task 1/2 done in 0:00:") and ends[0].endswith(f"| eval: {first_eval:.2f}")
    assert ends[1].startswith("task 2/2 done in 0:00:") and ends[1].endswith(f"| eval: {last_eval:.2f}")
    progress = {int(line.split()[1].split("/")[0]): line for line in lines if line.startswith("step ")}
    assert progress[0].startswith("step 0/80 (0%) | task 1/2 w=[1, 0] |")
    # at the switch: the new task, which has no evaluation yet (task 1's is on its task-end line)
    assert "| task 2/2 w=[0, 1] |" in progress[40] and progress[40].endswith("| eval: --")
    assert progress[80].endswith(f"| eval: {last_eval:.2f}")
    assert all("ETA --" in line for step, line in progress.items() if step <= 20)  # no learning step yet
    assert all("ETA --" not in line for step, line in progress.items() if step >= 28)


def test_on_a_terminal_the_bar_shows_the_same_fields() -> None:
    out = io.StringIO()
    console = Console(file=out, width=200, force_terminal=True, color_system=None)
    schedule = _two_tasks_shown(console, refresh_every=1)
    text = out.getvalue()
    last_eval = float(np.mean(schedule.evaluations_results[1]))
    assert text.count(" done in ") == 2 and "task 1/2 done in" in text and "task 2/2 done in" in text
    final = [frame for frame in re.split(r"[\r\n]", text) if "80/80" in frame][-1]  # the bar at the end
    assert "task 2/2 w=[0, 1]" in final and f"eval: {last_eval:.2f}" in final
    assert "ETA 0:00:00" in final and "steps/s" in final


def test_without_the_display_the_package_lines_go_to_stderr(
    package_logger: logging.Logger, monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    """``cpesfa train --no-progress``: a line the package logs while training (as the compiled step's
    build does) is printed on stderr, once."""
    learn = CPeSFASAC.learn

    def learn_and_log(self: CPeSFASAC, *args: Any, **kwargs: Any) -> CPeSFASAC:
        logging.getLogger(f"{PACKAGE_LOGGER}.common.gradient_step").info(LINE)
        return learn(self, *args, **kwargs)

    monkeypatch.setattr(CPeSFASAC, "learn", learn_and_log)
    args = ["train", "--env", "reacher", "--tasks", "1", "--steps-per-task", "60", "--no-progress",
            "-params", "learning_starts:30", "batch_size:16", "-f", str(tmp_path)]  # fmt: skip
    handlers = list(package_logger.handlers)
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    assert result.stderr.count(LINE) == 1
    assert package_logger.handlers == handlers  # nothing left on the logger
