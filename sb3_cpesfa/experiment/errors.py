"""The exception types of the experiment layer: bad user input and diverged training, reported without
a traceback."""

from __future__ import annotations

from pathlib import Path


class ConfigError(ValueError):
    """
    Invalid user input to an experiment (unknown env or algorithm, bad task spec or weights, unknown
    hyperparameter, missing or corrupt file, ...). Raised before anything is written; the CLI prints
    the message and exits with status 2.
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
