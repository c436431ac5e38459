"""A live rich progress display of a task schedule: task k/n and its w, steps, speed, ETA, last evaluation.

Without a terminal (output to a log file or a pipe) it prints plain progress lines instead: one every
:data:`LINE_FRACTION` of the run and one at each task switch. While it runs, the package's ``INFO`` log
lines (e.g. that ``compile_update`` is compiling, which stalls training for tens of seconds) are shown
above the display.
"""

from __future__ import annotations

import datetime
import logging
import time

from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    ProgressColumn,
    TaskID,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)
from rich.text import Text
from stable_baselines3.common.callbacks import BaseCallback

from sb3_cpesfa.common.callbacks import TaskScheduleCallback
from sb3_cpesfa.experiment.schedule import TaskList

#: Without a terminal, a progress line every this fraction of the run's steps.
LINE_FRACTION = 0.05


def _duration(seconds: float) -> str:
    return str(datetime.timedelta(seconds=round(seconds)))


class _SpeedColumn(ProgressColumn):
    """Env steps per second."""

    def render(self, task: object) -> Text:
        speed = getattr(task, "speed", None)
        return Text("-- steps/s" if speed is None else f"{speed:,.0f} steps/s", style="progress.data.speed")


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


class RichProgressCallback(BaseCallback):
    """
    Show the progress of a :class:`~sb3_cpesfa.common.callbacks.TaskScheduleCallback` run as a rich
    progress bar, or, where the console is not a terminal, as plain lines (every
    :data:`LINE_FRACTION` of the run and at each task switch). Put it after the schedule callback in the
    callback list. While it trains, the package's ``INFO`` log lines (``compile_update`` compiling)
    appear above the display, unless the program's logging configuration prints them already.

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
        self._start_done = 0
        self._log_handler: _ConsoleHandler | None = None
        self._logger_level = logging.NOTSET

    def _show_package_log(self) -> None:
        """Show the package's ``INFO`` lines on the console until :meth:`_hide_package_log`."""
        if self._log_handler is not None:
            return
        logger = logging.getLogger(PACKAGE_LOGGER)
        if _shown_by_logging(logger):
            return  # the program's own logging configuration prints them already: once is enough
        self._logger_level = logger.level
        if logger.getEffectiveLevel() > logging.INFO:
            logger.setLevel(logging.INFO)
        self._log_handler = _ConsoleHandler(self.console)
        logger.addHandler(self._log_handler)

    def _hide_package_log(self) -> None:
        if self._log_handler is None:
            return
        logger = logging.getLogger(PACKAGE_LOGGER)
        logger.removeHandler(self._log_handler)
        logger.setLevel(self._logger_level)
        self._log_handler = None

    def _description(self) -> str:
        k = self.schedule.task_index
        return f"{k + 1}/{len(self.tasks)} {self.tasks.describe(k)}"

    def _last_eval(self) -> str:
        value = self.schedule.last_mean_reward
        return "eval: --" if value is None else f"eval: {value:.2f}"

    def _done(self) -> int:
        return self.model.num_timesteps - self.schedule.start_timestep

    def _print_line(self) -> None:
        done, total = self._done(), self.schedule.total_timesteps
        elapsed = time.perf_counter() - self._start_time
        speed = (done - self._start_done) / elapsed if elapsed > 0 else float("nan")
        eta = (total - done) / speed if speed > 0 else float("nan")
        parts = [
            f"step {done}/{total} ({done / max(total, 1):.0%})",
            f"task {self._description()}",
            f"{speed:,.0f} steps/s" if speed == speed else "-- steps/s",
            f"elapsed {_duration(elapsed)}",
            f"ETA {_duration(eta)}" if eta == eta else "ETA --",
            self._last_eval(),
        ]
        self.console.print(" | ".join(parts), highlight=False, markup=False, soft_wrap=True)
        self._line_task = self.schedule.task_index
        self._printed_done = done

    def _on_training_start(self) -> None:
        self._start_time = time.perf_counter()
        self._start_done = self._done()
        self._show_package_log()
        if not self.console.is_terminal:
            self._plain = True
            step = max(1, round(self.schedule.total_timesteps * LINE_FRACTION))
            self._line_step = step
            self._next_line = (self._start_done // step + 1) * step
            self._print_line()
            return
        self._progress = Progress(
            TextColumn("[bold]{task.description}"),
            BarColumn(),
            MofNCompleteColumn(),
            _SpeedColumn(),
            TimeElapsedColumn(),
            TextColumn("ETA"),
            TimeRemainingColumn(),
            TextColumn("{task.fields[last_eval]}"),
            console=self.console,
        )
        self._progress.start()
        done = self.model.num_timesteps - self.schedule.start_timestep
        self._bar = self._progress.add_task(
            self._description(),
            total=self.schedule.total_timesteps,
            completed=done,
            last_eval=self._last_eval(),
        )

    def _update(self) -> None:
        if self._progress is None or self._bar is None:
            return
        self._progress.update(
            self._bar,
            completed=self.num_timesteps - self.schedule.start_timestep,
            description=self._description(),
            last_eval=self._last_eval(),
        )

    def _on_step(self) -> bool:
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
        self._hide_package_log()
        if self._plain:
            if self._done() != self._printed_done:
                self._print_line()  # the last step (once, however often training end is signalled)
            return
        self._update()
        if self._progress is not None:
            self._progress.stop()
            self._progress = None
