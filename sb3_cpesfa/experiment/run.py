"""Run one experiment: :func:`run` creates (or takes a resumed run's) run folder and trains the task
schedule of a prepared experiment; :func:`run_experiment` prepares then runs.

The steps live in modules of their own: checking the inputs and building the envs and the model
(:func:`~sb3_cpesfa.experiment.build.prepare`), a new run's folder and records
(:mod:`~sb3_cpesfa.experiment.new_run`), training the schedule in it
(:mod:`~sb3_cpesfa.experiment.training`), the result types (:mod:`~sb3_cpesfa.experiment.results`) and
resuming a run from its latest checkpoint (:func:`~sb3_cpesfa.experiment.resume.prepare_resume`). Their
public names are importable from here too.

Every file is written atomically, and one process at a time writes a run folder
(:class:`~sb3_cpesfa.experiment.locks.RunLock`). Training stops at the first non-finite number
(:class:`~sb3_cpesfa.common.safety.FiniteCheckCallback`;
:class:`~sb3_cpesfa.experiment.errors.TrainingDiverged`, nothing saved), at a failed write
(:class:`~sb3_cpesfa.experiment.errors.WriteFailed`, e.g. a full disk), when the run folder is deleted
or replaced (:class:`~sb3_cpesfa.experiment.errors.RunFolderLost`) and cleanly at the first
SIGINT/SIGTERM (a checkpoint is saved). The lock's release never hides the error that stopped a run.
See ``docs/reliability.md``.
"""

from __future__ import annotations

import warnings
from pathlib import Path

from rich.console import Console

from sb3_cpesfa.common.buffers import EnvContractError
from sb3_cpesfa.experiment.build import constructor_default, prepare
from sb3_cpesfa.experiment.checkpoints import last_good_model
from sb3_cpesfa.experiment.errors import ConfigError, StoppedBeforeTraining
from sb3_cpesfa.experiment.interrupt import StopSignals
from sb3_cpesfa.experiment.new_run import create_folder, discard_new_run, resolved_options
from sb3_cpesfa.experiment.options import TrainOptions
from sb3_cpesfa.experiment.prepared import Experiment, close_envs, release_lock
from sb3_cpesfa.experiment.results import RunResult, TaskResult
from sb3_cpesfa.experiment.resume import (
    prepare_resume,
    remove_temporary_files,
    resume_options,
    truncate_monitor,
)
from sb3_cpesfa.experiment.training import train_in

__all__ = [
    "Experiment",
    "RunResult",
    "TaskResult",
    "TrainOptions",
    "constructor_default",
    "last_good_model",
    "prepare",
    "prepare_resume",
    "remove_temporary_files",
    "resolved_options",
    "resume_options",
    "run",
    "run_experiment",
    "train",
]


def _run_folder(exp: Experiment) -> Path:
    """A new run's folder, created and locked, or a resumed run's, its monitor log cut to the checkpoint."""
    if exp.resume_from is None:
        return create_folder(exp)
    assert exp.run_folder is not None, "a resumed experiment knows its run folder"
    truncate_monitor(exp, exp.run_folder)
    return exp.run_folder


def run(exp: Experiment, console: Console | None = None, progress: bool = True) -> RunResult:
    """
    Create and lock the run folder (or take a resumed run's, locked by
    :func:`~sb3_cpesfa.experiment.resume.prepare_resume`), record the config, and train the task
    schedule.

    The first SIGINT or SIGTERM stops training at the next env step and saves a checkpoint (model,
    replay buffer, schedule position) at that step; a second one acts at once (SIGINT raises
    ``KeyboardInterrupt`` and nothing more is saved). A signal that comes after the last step (during
    the final evaluation) lets the run finish: the final model is written. One that comes while the run
    is being set up (its folder created, its envs wrapped) stops it before its first step
    (:class:`~sb3_cpesfa.experiment.errors.StoppedBeforeTraining`; a new run's folder is removed again).
    A non-finite number stops training without saving anything more; so does a failed write.

    :param exp: A prepared experiment (:func:`~sb3_cpesfa.experiment.build.prepare` or
        :func:`~sb3_cpesfa.experiment.resume.prepare_resume`).
    :param console: Where the live progress display draws (default: stderr).
    :param progress: Show the live progress display.
    :return: The run's result.
    :raises ConfigError: if the run folder cannot be created or another process holds it (nothing kept),
        or the env breaks the SF task contract while training (no valid ``info["phi"]``; a new run's
        folder is removed unless a model was saved before).
    :raises TrainingDiverged: at a non-finite loss, φ, reward, gradient or parameter.
    :raises WriteFailed: when a file of the run cannot be written (e.g. a full disk), naming it and the
        step.
    :raises RunFolderLost: when the run folder is deleted, moved or replaced while training (nothing is
        created again).
    :raises StoppedBeforeTraining: at a signal before the first step.
    """
    # From here on the first signal only sets a flag: one during the set-up stops the run before its
    # first step (a new run's folder removed again), one during the final saves lets them finish.
    signals = StopSignals()
    given = exp.options.run_folder
    existed = given is not None and Path(given).exists()  # an empty --run-folder: kept, emptied again
    with signals:
        try:
            folder = _run_folder(exp)
        except BaseException:
            release_lock(exp)
            close_envs(exp)
            raise
        try:
            return train_in(exp, folder, console, progress, signals)
        except StoppedBeforeTraining:
            release_lock(exp)
            discard_new_run(exp, folder, existed)
            raise
        except EnvContractError as err:
            release_lock(exp)
            kept = list(folder.glob("*.zip"))  # a model saved before the env broke the contract stays
            if not kept:
                discard_new_run(exp, folder, existed)
            where = f"; the run folder {folder} keeps what was saved before" if kept else ""
            raise ConfigError(f"{err} (at step {exp.model.num_timesteps}{where})") from err
        finally:
            release_lock(exp)


def run_experiment(options: TrainOptions, console: Console | None = None, progress: bool = True) -> RunResult:
    """
    One training run from its options: :func:`~sb3_cpesfa.experiment.build.prepare` then :func:`run`
    (what ``cpesfa train`` does).

    :param options: The inputs.
    :param console: Where the live progress display draws.
    :param progress: Show the live progress display.
    :return: The run's result.
    :raises ConfigError: for invalid input (before anything is written).
    """
    return run(prepare(options), console, progress)


def train(options: TrainOptions, console: Console | None = None, progress: bool = True) -> RunResult:
    """
    Deprecated name of :func:`run_experiment`: warns with a ``DeprecationWarning``, then calls it.

    :param options: The inputs.
    :param console: Where the live progress display draws.
    :param progress: Show the live progress display.
    :return: The run's result.
    :raises ConfigError: for invalid input (before anything is written).
    """
    warnings.warn(
        "sb3_cpesfa.experiment.train is deprecated: call sb3_cpesfa.experiment.run_experiment, which "
        "takes the same arguments.",
        DeprecationWarning,
        stacklevel=2,
    )
    return run_experiment(options, console, progress)
