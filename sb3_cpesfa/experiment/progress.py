"""A live rich progress display of a task schedule: task k/n and its w, steps, speed, ETA, last evaluation."""

from __future__ import annotations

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


class _SpeedColumn(ProgressColumn):
    """Env steps per second."""

    def render(self, task: object) -> Text:
        speed = getattr(task, "speed", None)
        return Text("-- steps/s" if speed is None else f"{speed:,.0f} steps/s", style="progress.data.speed")


class RichProgressCallback(BaseCallback):
    """
    Show the progress of a :class:`~sb3_cpesfa.common.callbacks.TaskScheduleCallback` run as a rich
    progress bar. Put it after the schedule callback in the callback list.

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

    def _description(self) -> str:
        k = self.schedule.task_index
        return f"{k + 1}/{len(self.tasks)} {self.tasks.describe(k)}"

    def _last_eval(self) -> str:
        value = self.schedule.last_mean_reward
        return "eval: --" if value is None else f"eval: {value:.2f}"

    def _on_training_start(self) -> None:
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
        if self.n_calls % self.refresh_every == 0:
            self._update()
        return True

    def _on_training_end(self) -> None:
        self._update()
        if self._progress is not None:
            self._progress.stop()
            self._progress = None
