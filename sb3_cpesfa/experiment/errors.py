"""The exception types of the experiment layer (bad user input, diverged training, a failed write),
reported without a traceback, and the exit status of a process that meets them.

A message names the parameters of the library's functions in single backquotes, as in
"`keep_checkpoints` must be an integer >= 1"; the ``cpesfa`` CLI prints each such name as its option
("--keep-checkpoints must be an integer >= 1").
"""

from __future__ import annotations

import signal
from pathlib import Path

#: Exit status for bad input (:class:`ConfigError`, as click's usage errors).
EXIT_BAD_INPUT = 2
#: Exit status when training diverged, a write failed or ``compile_update`` could not be compiled
#: (nothing more is saved).
EXIT_DIVERGED = 1
#: Exit status after SIGINT (128 + 2; a checkpoint is saved first unless it came twice).
EXIT_INTERRUPTED = 130
#: Exit status after SIGTERM (128 + 15; a checkpoint is saved first).
EXIT_TERMINATED = 143


class ConfigError(ValueError):
    """
    Invalid user input to an experiment (unknown env or algorithm, bad task spec or weights, unknown
    hyperparameter, missing or corrupt file, ...). Raised before anything is written; the CLI prints
    the message (its backquoted parameter names as options) and exits with status 2.
    """


class TrainingDiverged(RuntimeError):
    """
    Training stopped at a non-finite number (a NaN or infinite loss, φ or reward). Nothing was saved
    after it: the final model and the checkpoints are those from before. The CLI prints the message
    and exits with status 1.

    :param message: What was not finite, and at which step.
    :param run_folder: The run folder.
    :param last_good: The latest checkpoint or task-end model saved before (``None`` if none).
    """

    def __init__(self, message: str, run_folder: Path, last_good: Path | None) -> None:
        self.run_folder = run_folder
        self.last_good = last_good
        super().__init__(message)


class WriteFailed(RuntimeError):
    """
    A file of a run could not be written (e.g. the disk is full): training stopped there. The files
    already written are whole (atomic saves); the run resumes from its last checkpoint once the cause
    is fixed. The CLI prints the message and exits with status 1.

    :param error: The ``OSError``.
    :param run_folder: The run folder.
    :param last_good: The latest checkpoint or task-end model saved before (``None`` if none).
    """

    def __init__(self, error: OSError, run_folder: Path, last_good: Path | None) -> None:
        self.error = error
        self.run_folder = run_folder
        self.last_good = last_good
        where = f" {error.filename}" if error.filename else ""
        super().__init__(f"cannot write{where}: {error.strerror or error}")


class StoppedBeforeTraining(RuntimeError):
    """
    A SIGINT or SIGTERM came while the run was being set up, before its first env step: the run
    stopped there. A new run's folder is removed again (nothing was trained); a resumed run is left as
    it was. The CLI prints the message and exits with 130 (SIGINT) or 143 (SIGTERM).

    :param signum: The signal.
    :param run_folder: The run folder (``None`` when it was removed).
    """

    def __init__(self, signum: int, run_folder: Path | None) -> None:
        self.signum = signum
        self.run_folder = run_folder
        self.exit_status = EXIT_TERMINATED if signum == signal.SIGTERM else EXIT_INTERRUPTED
        kept = f"{run_folder} is as it was" if run_folder is not None else "nothing was kept"
        super().__init__(f"stopped by {signal.Signals(signum).name} before training started: {kept}")
