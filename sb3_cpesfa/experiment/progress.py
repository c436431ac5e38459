"""A live rich progress display of a task schedule: task k/n and its w, steps, speed, ETA, the current
task's last evaluation, and a line with each task's wall time when it ends.

Without a terminal (output to a log file or a pipe) it prints plain progress lines instead: one every
:data:`LINE_FRACTION` of the run and one at each task switch. While it runs, the package's ``INFO`` log
lines (e.g. that ``compile_update`` is compiling, which stalls training for tens of seconds) are shown
above the display.

The speed and the time left are measured from the first step at which the model learns: the steps
before ``learning_starts`` only collect (random actions, no gradient step) and run many times faster,
so until learning has started the display shows no ETA.
"""

from __future__ import annotations

import datetime
import logging
import time

import numpy as np
from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TaskID,
    TextColumn,
    TimeElapsedColumn,
)
from stable_baselines3.common.callbacks import BaseCallback

from sb3_cpesfa.common.callbacks import TaskScheduleCallback
from sb3_cpesfa.experiment.schedule import TaskList
from sb3_cpesfa.tasks import format_task

#: Without a terminal, a progress line every this fraction of the run's steps.
LINE_FRACTION = 0.05


def _duration(seconds: float) -> str:
    return str(datetime.timedelta(seconds=round(seconds)))


def task_text(tasks: TaskList, position: int) -> str:
    """
    The task at a schedule position as the display names it: ``"task 3/9 w=[0, 0, 1, 0]"``, with its
    id in the env's task table where that is not its position (``"task 1/2 (id 4) w=[...]"``).

    :param tasks: The task list.
    :param position: 0-based position in the schedule.
    :return: The text.
    """
    task_id = tasks.ids[position]
    shown_id = "" if task_id is None or task_id == position + 1 else f" (id {task_id})"
    return f"task {position + 1}/{len(tasks)}{shown_id} w={format_task(tasks.weights[position])}"


class Pace:
    """
    The speed of a run and its time left, measured from the first step at which the model learns
    (``num_timesteps > learning_starts``, where SB3's off-policy loop starts its gradient steps); before
    it, the speed of the steps so far and no time left.

    :param learning_starts: The model's ``learning_starts``.
    """

    def __init__(self, learning_starts: int) -> None:
        self.learning_starts = int(learning_starts)
        self._start: tuple[float, int] = (0.0, 0)
        self._learning: tuple[float, int] | None = None

    def start(self, now: float, done: int, timestep: int) -> None:
        """
        :param now: The time (``time.perf_counter()``).
        :param done: The schedule's steps done at the start of training.
        :param timestep: The model's ``num_timesteps`` then.
        """
        self._start = (now, done)
        self._learning = (now, done) if timestep > self.learning_starts else None

    def step(self, now: float, done: int, timestep: int) -> None:
        """Take a step: the first one past ``learning_starts`` starts the measurement."""
        if self._learning is None and timestep > self.learning_starts:
            self._learning = (now, done)

    def speed(self, now: float, done: int) -> float | None:
        """:return: Env steps per second (since learning started, once it has), or ``None``."""
        since, done_then = self._learning if self._learning is not None else self._start
        if now <= since or done <= done_then:
            return None
        return (done - done_then) / (now - since)

    def eta(self, now: float, done: int, total: int) -> float | None:
        """:return: Seconds left at the speed since learning started, or ``None`` before it can be told."""
        if self._learning is None:
            return None
        speed = self.speed(now, done)
        return None if speed is None else (total - done) / speed


#: The logger whose ``INFO`` lines the display shows: the package's.
PACKAGE_LOGGER = "sb3_cpesfa"


class _ConsoleHandler(logging.Handler):
    """Log records as lines of a rich console (above its live display, when one is running)."""

    def __init__(self, console: Console) -> None:
        super().__init__(logging.INFO)
        self.console = console

    def emit(self, record: logging.LogRecord) -> None:
        self.console.print(self.format(record), highlight=False, markup=False, soft_wrap=True)


def _shown_by_logging(logger: logging.Logger) -> bool:
    """
    Whether the logging configuration already prints ``logger``'s ``INFO`` records: the logger lets
    them through and a handler on it or on an ancestor it propagates to takes them (as
    :meth:`logging.Logger.callHandlers` walks them).
    """
    if not logger.isEnabledFor(logging.INFO):
        return False
    current: logging.Logger | None = logger
    while current is not None:
        if any(handler.level <= logging.INFO for handler in current.handlers):
            return True
        current = current.parent if current.propagate else None
    return False


class PackageLogLines:
    """
    The package's ``INFO`` log lines (e.g. that the compiled gradient step is being built, which
    stalls training for seconds to tens of seconds) printed on a rich console between :meth:`show` and
    :meth:`hide`, unless the program's logging configuration prints them already.

    :param console: Where the lines go.
    """

    def __init__(self, console: Console) -> None:
        self.console = console
        self._handler: _ConsoleHandler | None = None
        self._level = logging.NOTSET

    def show(self) -> None:
        """Print the package's ``INFO`` lines from now on (once: a second call does nothing)."""
        if self._handler is not None:
            return
        logger = logging.getLogger(PACKAGE_LOGGER)
        if _shown_by_logging(logger):
            return  # the program's own logging configuration prints them already: once is enough
        self._level = logger.level
        if logger.getEffectiveLevel() > logging.INFO:
            logger.setLevel(logging.INFO)
        self._handler = _ConsoleHandler(self.console)
        logger.addHandler(self._handler)

    def hide(self) -> None:
        """Stop printing them; the logger's level is as before :meth:`show`."""
        if self._handler is None:
            return
        logger = logging.getLogger(PACKAGE_LOGGER)
        logger.removeHandler(self._handler)
        logger.setLevel(self._level)
        self._handler = None


class RichProgressCallback(BaseCallback):
    """
    Show the progress of a :class:`~sb3_cpesfa.common.callbacks.TaskScheduleCallback` run as a rich
    progress bar, or, where the console is not a terminal, as plain lines (every
    :data:`LINE_FRACTION` of the run and at each task switch). At the end of each task it prints the
    task's wall time and last evaluation (``task 3/9 done in 0:01:42 | eval: 41.20``). The last
    evaluation shown is always the current task's (none yet right after a switch), the speed and the
    ETA are measured from the first learning step (:class:`Pace`). Put it after the schedule callback
    in the callback list. While it trains, the package's ``INFO`` log lines (``compile_update``
    compiling) appear above the display, unless the program's logging configuration prints them already.

    :param schedule: The schedule being trained.
    :param tasks: The task list (for the task labels).
    :param console: Where to draw (stderr by default, so stdout keeps only results).
    :param refresh_every: Update the display every this many calls (env steps / n_envs).
    """

    def __init__(
        self,
        schedule: TaskScheduleCallback,
        tasks: TaskList,
        console: Console | None = None,
        refresh_every: int = 10,
    ) -> None:
        super().__init__(verbose=0)
        self.schedule = schedule
        self.tasks = tasks
        self.console = console if console is not None else Console(stderr=True)
        self.refresh_every = max(1, refresh_every)
        self._progress: Progress | None = None
        self._bar: TaskID | None = None
        self._plain = False
        self._next_line = 0
        self._line_step = 1
        self._line_task = -1
        self._printed_done = -1
        self._start_time = 0.0
        self._pace = Pace(0)
        self._task_start = (0.0, 0)  # when and at which step the task being trained started here
        self._ended_at = -1  # the schedule step of the last task end shown
        self._log_lines = PackageLogLines(self.console)

    def _description(self) -> str:
        return task_text(self.tasks, self.schedule.task_index)

    def _last_eval(self, position: int | None = None) -> str:
        """The last evaluation of the task at ``position`` (default: the current one), if it has one."""
        schedule = self.schedule
        position = schedule.task_index if position is None else position
        if not schedule.evaluations_tasks or schedule.evaluations_tasks[-1] != position:
            return "eval: --"
        return f"eval: {float(np.mean(schedule.evaluations_results[-1])):.2f}"

    def _done(self) -> int:
        return self.model.num_timesteps - self.schedule.start_timestep

    def _speed_text(self, now: float) -> str:
        speed = self._pace.speed(now, self._done())
        return "-- steps/s" if speed is None else f"{speed:,.0f} steps/s"

    def _eta_text(self, now: float) -> str:
        eta = self._pace.eta(now, self._done(), self.schedule.total_timesteps)
        return "ETA --" if eta is None else f"ETA {_duration(eta)}"

    def _print_line(self) -> None:
        done, total = self._done(), self.schedule.total_timesteps
        now = time.perf_counter()
        parts = [
            f"step {done}/{total} ({done / max(total, 1):.0%})",
            self._description(),
            self._speed_text(now),
            f"elapsed {_duration(now - self._start_time)}",
            self._eta_text(now),
            self._last_eval(),
        ]
        self.console.print(" | ".join(parts), highlight=False, markup=False, soft_wrap=True)
        self._line_task = self.schedule.task_index
        self._printed_done = done

    def _show_task_end(self, now: float) -> None:
        """At a task's last step: one line with the task's wall time (and its last evaluation)."""
        done, steps_per_task = self._done(), self.schedule.steps_per_task
        if done == 0 or done % steps_per_task != 0 or done == self._ended_at:
            return
        position = done // steps_per_task - 1
        started, started_done = self._task_start
        partial = " (since the resume)" if started_done % steps_per_task != 0 else ""
        line = (
            f"task {position + 1}/{len(self.tasks)} done in {_duration(now - started)}{partial} | "
            f"{self._last_eval(position)}"
        )
        self.console.print(line, highlight=False, markup=False, soft_wrap=True)
        self._task_start = (now, done)
        self._ended_at = done

    def _on_training_start(self) -> None:
        self._start_time = time.perf_counter()
        start_done = self._done()
        self._pace = Pace(getattr(self.model, "learning_starts", 0))
        self._pace.start(self._start_time, start_done, self.model.num_timesteps)
        self._task_start = (self._start_time, start_done)
        self._ended_at = start_done
        self._log_lines.show()
        if not self.console.is_terminal:
            self._plain = True
            step = max(1, round(self.schedule.total_timesteps * LINE_FRACTION))
            self._line_step = step
            self._next_line = (start_done // step + 1) * step
            self._print_line()
            return
        self._progress = Progress(
            TextColumn("[bold]{task.description}"),
            BarColumn(),
            MofNCompleteColumn(),
            TextColumn("[progress.data.speed]{task.fields[speed]}"),
            TimeElapsedColumn(),
            TextColumn("[progress.remaining]{task.fields[eta]}"),
            TextColumn("{task.fields[last_eval]}"),
            console=self.console,
        )
        self._progress.start()
        speed, eta, last_eval = self._fields()
        self._bar = self._progress.add_task(
            self._description(),
            total=self.schedule.total_timesteps,
            completed=start_done,
            speed=speed,
            eta=eta,
            last_eval=last_eval,
        )

    def _fields(self) -> tuple[str, str, str]:
        """The bar's fields that rich does not compute: speed, ETA and the last evaluation."""
        now = time.perf_counter()
        return self._speed_text(now), self._eta_text(now), self._last_eval()

    def _update(self) -> None:
        if self._progress is None or self._bar is None:
            return
        speed, eta, last_eval = self._fields()
        self._progress.update(
            self._bar,
            completed=self.num_timesteps - self.schedule.start_timestep,
            description=self._description(),
            speed=speed,
            eta=eta,
            last_eval=last_eval,
        )

    def _on_step(self) -> bool:
        now = time.perf_counter()
        self._pace.step(now, self._done(), self.model.num_timesteps)
        self._show_task_end(now)
        if self._plain:
            done = self._done()
            if done >= self._next_line or self.schedule.task_index != self._line_task:
                self._print_line()
                while self._next_line <= done:
                    self._next_line += self._line_step
        elif self.n_calls % self.refresh_every == 0:
            self._update()
        return True

    def _on_training_end(self) -> None:
        self._log_lines.hide()
        if self._plain:
            if self._done() != self._printed_done:
                self._print_line()  # the last step (once, however often training end is signalled)
            return
        self._update()
        if self._progress is not None:
            self._progress.stop()
            self._progress = None
