"""The exception types of the experiment layer (bad user input, diverged training, a failed write, a
run folder lost while training), reported without a traceback, and the exit status of a process that
meets them.

A message names the parameters of the library's functions in single backquotes, as in
"`keep_checkpoints` must be an integer >= 1"; the ``cpesfa`` CLI prints each such name as its option
("--keep-checkpoints must be an integer >= 1").
"""

from __future__ import annotations

import errno
import os
import signal
from pathlib import Path

#: Exit status for bad input (:class:`ConfigError`, as click's usage errors).
EXIT_BAD_INPUT = 2
#: Exit status when training diverged, a write failed, the run folder was lost or ``compile_update``
#: could not be compiled (nothing more is saved).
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


#: ``errno`` values of a write that failed for want of space, and for want of permission.
_NO_SPACE = frozenset({errno.ENOSPC, errno.EDQUOT})
_NOT_PERMITTED = frozenset({errno.EACCES, errno.EPERM, errno.EROFS})


def failed_file(error: OSError) -> str | None:
    """
    :param error: An ``OSError``.
    :return: The file it is about, as text (``None`` if it names none).
    """
    name = error.filename
    if isinstance(name, (str, bytes, os.PathLike)):
        return os.fsdecode(name)
    return None


class WriteFailed(RuntimeError):
    """
    A file of a run could not be written (e.g. the disk is full): training stopped there. The files
    already written are whole (atomic saves); the run resumes from its last checkpoint once the cause
    is fixed. The CLI prints the message and exits with status 1.

    :param error: The ``OSError``.
    :param run_folder: The run folder.
    :param last_good: The latest checkpoint or task-end model saved before (``None`` if none).
    :param step: The env step training stopped at (``None``: not known).
    :param what: What the file is (``"the checkpoint"``; ``None``: not one of the run's own files).
    """

    def __init__(
        self,
        error: OSError,
        run_folder: Path,
        last_good: Path | None,
        step: int | None = None,
        what: str | None = None,
    ) -> None:
        self.error = error
        self.run_folder = run_folder
        self.last_good = last_good
        self.step = step
        at = "" if step is None else f" at step {step}"
        cause = error.strerror or str(error)
        file = failed_file(error)
        if what is not None and file is not None:
            message = f"could not save {what}{at} to {file}: {cause}"
        elif file is not None:
            message = f"could not write {file}{at}: {cause}"
        else:
            message = f"a file of the run could not be written{at}: {cause}"
        super().__init__(message)

    @property
    def remedy(self) -> str:
        """What to do before resuming, in words (``"free some space"``)."""
        if self.error.errno in _NO_SPACE:
            return "free some space"
        if self.error.errno in _NOT_PERMITTED:
            return "make the run folder writable"
        return "fix the cause"


class RunFolderLost(RuntimeError):
    """
    The run folder stopped being this run's while it trained: it was deleted, moved or replaced, or its
    lock file was removed. Training stopped at that step and nothing more was written (and nothing
    created again). The CLI prints the message and exits with status 1.

    :param reason: What happened to the folder (``"was deleted or moved"``).
    :param run_folder: The run folder.
    :param step: The env step training stopped at.
    """

    def __init__(self, reason: str, run_folder: Path, step: int) -> None:
        self.reason = reason
        self.run_folder = run_folder
        self.step = step
        super().__init__(
            f"the run folder {run_folder} {reason} at step {step}: training stopped there, and nothing "
            "more was written or created again"
        )

    @property
    def resumable(self) -> bool:
        """Whether the folder is still there (with its checkpoints), so that the run can resume."""
        return self.run_folder.is_dir()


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
