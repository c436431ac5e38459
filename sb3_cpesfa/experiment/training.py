"""Train a prepared run's task schedule in its run folder: :func:`train_in` monitors the training envs,
runs one ``learn`` over the schedule with its callbacks (the check that the folder is still the run's,
finite checks, the task schedule with its evaluations and task-end models, the stop on SIGINT/SIGTERM,
checkpoints, the progress display) and saves the final model, or a checkpoint when a signal stopped it
before the end. A failed write stops it with :func:`write_failure`'s error."""

from __future__ import annotations

import sys
import time
import warnings
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import TextIO

from rich.console import Console
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from stable_baselines3.common.monitor import ResultsWriter
from stable_baselines3.common.vec_env import VecMonitor

from sb3_cpesfa.common.buffers import EnvContractWarning
from sb3_cpesfa.common.callbacks import TaskScheduleCallback
from sb3_cpesfa.common.safety import FiniteCheckCallback, NonFiniteError
from sb3_cpesfa.experiment.checkpoints import (
    RunCheckpointCallback,
    describe_run_file,
    last_good_model,
    prune_checkpoints,
    save_checkpoint,
    save_model,
    save_model_as,
    task_model_file,
)
from sb3_cpesfa.experiment.env_specs import upper_bound
from sb3_cpesfa.experiment.errors import (
    ConfigError,
    RunFolderLost,
    StoppedBeforeTraining,
    TrainingDiverged,
    WriteFailed,
    failed_file,
)
from sb3_cpesfa.experiment.folders import MONITOR_PREFIX, final_model_path
from sb3_cpesfa.experiment.interrupt import StopOnSignalCallback, StopSignals
from sb3_cpesfa.experiment.locks import FolderCheckCallback
from sb3_cpesfa.experiment.prepared import Experiment, close_envs, close_training
from sb3_cpesfa.experiment.progress import PackageLogLines, RichProgressCallback
from sb3_cpesfa.experiment.results import RunResult, final_results


@dataclass
class _Callbacks:
    """
    The callbacks of the ``learn`` of one run, and what its task ends record.

    :param schedule: The task schedule, with its evaluations.
    :param folder_check: The check that the run folder is still this run's (``None`` without a lock).
    :param finite_check: The finite checks.
    :param stop: The stop at a signal.
    :param checkpoints: The checkpoints (``None`` without ``save_freq``).
    :param display: The live progress display (``None`` without it).
    :param on_task_end: The task-end hook: a final evaluation, then the task's model.
    :param saved_at: The task-end models this process wrote, with the step of each.
    """

    schedule: TaskScheduleCallback
    folder_check: FolderCheckCallback | None
    finite_check: FiniteCheckCallback
    stop: StopOnSignalCallback
    checkpoints: RunCheckpointCallback | None
    display: RichProgressCallback | None
    on_task_end: Callable[[int], None]
    saved_at: dict[Path, int]

    def callback_list(self) -> CallbackList:
        """:return: The callbacks in the order ``learn`` calls them."""
        # The checks first: a step after the folder was lost, or a non-finite one, must not reach a
        # task-end save or a checkpoint.
        callbacks: list[BaseCallback] = [self.finite_check, self.schedule, self.stop]
        if self.folder_check is not None:
            callbacks.insert(0, self.folder_check)
        if self.checkpoints is not None:
            callbacks.append(self.checkpoints)
        if self.display is not None:
            callbacks.append(self.display)
        return CallbackList(callbacks)


def _task_end_hook(
    exp: Experiment, folder: Path, schedule_ref: list[TaskScheduleCallback], saved_at: dict[Path, int]
) -> Callable[[int], None]:
    def on_task_end(position: int) -> None:
        schedule = schedule_ref[0]
        done = schedule.evaluations_timesteps and schedule.evaluations_timesteps[-1] == schedule.num_timesteps
        if not done:
            schedule.evaluate()  # every task gets a final evaluation, whatever eval_freq is
        path = task_model_file(folder, exp.env.name, position + 1)
        save_model(exp.model, path)
        saved_at[path] = exp.model.num_timesteps

    return on_task_end


def _monitor(exp: Experiment, folder: Path) -> VecMonitor:
    filename = str(folder / MONITOR_PREFIX)
    if exp.resume_from is None:
        return VecMonitor(exp.train_env, filename=filename)
    monitor = VecMonitor(exp.train_env)  # SB3's VecMonitor always truncates: append to the file ourselves
    header: dict[str, float | str] = {"t_start": monitor.t_start, "env_id": exp.env.env_id}
    monitor.results_writer = ResultsWriter(filename, header=header, override_existing=False)
    return monitor


def _callbacks(
    exp: Experiment, folder: Path, console: Console | None, progress: bool, signals: StopSignals
) -> _Callbacks:
    schedule_ref: list[TaskScheduleCallback] = []
    saved_at: dict[Path, int] = {}  # task-end models written by this process, and their step
    on_task_end = _task_end_hook(exp, folder, schedule_ref, saved_at)
    schedule = TaskScheduleCallback(
        exp.tasks.weights,
        exp.steps_per_task,
        eval_env=exp.eval_env,
        eval_freq=exp.config.run_setting("eval_freq"),
        n_eval_episodes=exp.config.run_setting("eval_episodes"),
        log_path=folder,
        eval_gpi=exp.options.eval_gpi,
        on_task_end=on_task_end,
        upper_bounds=[upper_bound(exp.eval_env.envs[0], w) for w in exp.tasks.weights],
    )
    schedule_ref.append(schedule)
    finite_check = FiniteCheckCallback()
    stop = StopOnSignalCallback(signals)
    checkpoints = None
    if exp.options.save_freq > 0:
        checkpoints = RunCheckpointCallback(exp.options.save_freq, folder, exp.options.keep_checkpoints)
    display = RichProgressCallback(schedule, exp.tasks, console) if progress else None
    folder_check = None if exp.lock is None else FolderCheckCallback(exp.lock)
    return _Callbacks(schedule, folder_check, finite_check, stop, checkpoints, display, on_task_end, saved_at)


def _learn(exp: Experiment, callbacks: _Callbacks, remaining: int) -> float:
    """Train the ``remaining`` steps of the schedule; :return: the seconds it took. Without the progress
    display the package's ``INFO`` lines (the compiled step being built) go to stderr as plain lines."""
    start = time.perf_counter()
    log_lines = PackageLogLines(Console(stderr=True)) if callbacks.display is None else None
    if log_lines is not None:
        log_lines.show()
    try:
        exp.model.learn(
            remaining,
            callback=callbacks.callback_list(),
            tb_log_name=exp.algo.name,
            reset_num_timesteps=exp.resume_from is None,
        )
    finally:
        wall_time = time.perf_counter() - start
        callbacks.finite_check.on_training_end()  # unhooks the optimizers, also when learn raised
        if callbacks.display is not None:
            callbacks.display.on_training_end()
        if log_lines is not None:
            log_lines.hide()
    return wall_time


@contextmanager
def _contract_warnings(exp: Experiment, console: Console | None) -> Iterator[None]:
    """
    Show each :class:`~sb3_cpesfa.common.buffers.EnvContractWarning` of the block as one line,
    ``Warning: at step N: ...``, on ``console`` (default: stderr); other warnings as Python shows them.
    """
    with warnings.catch_warnings():
        show_other = warnings.showwarning

        def show(
            message: Warning | str,
            category: type[Warning],
            filename: str,
            lineno: int,
            file: TextIO | None = None,
            line: str | None = None,
        ) -> None:
            if not issubclass(category, EnvContractWarning):
                show_other(message, category, filename, lineno, file, line)
                return
            text = f"Warning: at step {exp.model.num_timesteps}: {message}"
            if console is None:
                print(text, file=sys.stderr)
            else:
                console.print(text, markup=False, highlight=False, soft_wrap=True)

        warnings.showwarning = show
        yield


def _save_final(exp: Experiment, folder: Path, callbacks: _Callbacks, remaining: int) -> Path:
    """Save the model of a finished schedule as the final model; :return: its path."""
    model = exp.model
    if callbacks.folder_check is not None:
        callbacks.folder_check.check()  # (a folder replaced by another one would take the saves)
    if remaining <= 0:  # resumed at the last step: only the final evaluation and saves were left
        callbacks.on_task_end(len(exp.tasks) - 1)
    if callbacks.checkpoints is not None:
        callbacks.checkpoints.flush()
    model_path = final_model_path(folder, exp.env.name)
    last_task = task_model_file(folder, exp.env.name, len(exp.tasks))
    same = callbacks.saved_at.get(last_task) == model.num_timesteps  # nothing trained since: the same model
    save_model_as(model, model_path, last_task if same else None)
    # Finished: earlier checkpoints were fallbacks for an interrupted run; the last one stays.
    prune_checkpoints(folder, 1)
    return model_path


def write_failure(exp: Experiment, folder: Path, error: OSError) -> RunFolderLost | WriteFailed:
    """
    The error to stop a run with at a failed write: :class:`RunFolderLost` where the folder is no
    longer the run's (a write into a deleted folder fails as "no such file"), else
    :class:`WriteFailed` naming the file, what it is and the step.

    :param exp: The experiment.
    :param folder: Its run folder.
    :param error: The ``OSError`` of the write.
    :return: The error.
    """
    step = exp.model.num_timesteps
    reason = None if exp.lock is None else exp.lock.lost()
    if reason is not None:
        return RunFolderLost(reason, folder, step)
    file = failed_file(error)
    what = None if file is None else describe_run_file(file, exp.env.name)
    return WriteFailed(error, folder, last_good_model(folder), step, what)


def train_in(
    exp: Experiment, folder: Path, console: Console | None, progress: bool, signals: StopSignals
) -> RunResult:
    """
    Train an experiment's schedule (what is left of it, for a resumed run) in its run folder, then
    close its envs.

    :param exp: A prepared experiment whose folder is created (or, resumed, locked).
    :param folder: Its run folder.
    :param console: Where the live progress display draws.
    :param progress: Show the live progress display.
    :param signals: The stop signals, installed by the caller.
    :return: The run's result.
    :raises StoppedBeforeTraining: at a signal that came before the first step.
    :raises TrainingDiverged: at a non-finite number (nothing more is saved).
    :raises WriteFailed: when a file cannot be written.
    :raises ConfigError: when the env record's upper bound cannot be loaded.
    :raises RunFolderLost: when the run folder was deleted, moved or replaced.
    """
    model = exp.model
    try:
        model.set_env(_monitor(exp, folder))  # force_reset: the first step resets the envs (resumed too)
    except OSError as err:
        close_envs(exp)
        raise write_failure(exp, folder, err) from err
    try:
        callbacks = _callbacks(exp, folder, console, progress, signals)
    except ConfigError:  # an env record's upper bound that cannot be loaded
        close_training(exp)
        raise
    remaining = exp.total_timesteps - model.num_timesteps
    if signals.signum is not None:
        close_training(exp)
        raise StoppedBeforeTraining(signals.signum, folder if exp.resume_from is not None else None)
    try:
        with _contract_warnings(exp, console):
            wall_time = _learn(exp, callbacks, remaining)
        complete = model.num_timesteps >= exp.total_timesteps
        if complete:
            model_path = _save_final(exp, folder, callbacks, remaining)
        else:  # stopped by a signal before the end
            if callbacks.folder_check is not None:
                callbacks.folder_check.check()
            model_path = save_checkpoint(model, folder, exp.options.keep_checkpoints).model_path
    except NonFiniteError as err:
        close_training(exp)
        raise TrainingDiverged(str(err), folder, last_good_model(folder)) from err
    except OSError as err:
        close_training(exp)
        raise write_failure(exp, folder, err) from err
    except BaseException:  # a second Ctrl-C: stop at once, save nothing more
        close_training(exp)
        raise
    close_training(exp)
    trained = model.num_timesteps - (0 if exp.resume_from is None else exp.resume_from.steps)
    return RunResult(
        folder,
        model_path,
        final_results(exp, callbacks.schedule),
        trained,
        wall_time,
        not complete,
        signals.signum,
    )
