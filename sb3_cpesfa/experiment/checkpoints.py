"""Checkpoints of a run: model, replay buffer and task-schedule position, saved atomically.

A checkpoint at env step ``N`` is ``rl_model_<N>_steps.zip`` (the model; its ``task_schedule``
attribute holds the schedule position) plus ``rl_model_replay_buffer_<N>_steps.pkl`` (rl-zoo3's and
SB3's ``CheckpointCallback`` names). The buffer is written first, so a model zip marks a complete
checkpoint; both are written through a temporary file and ``os.replace``, so an interrupted save never
harms the previous checkpoint. The buffer file holds only the filled part of the buffer
(:mod:`~sb3_cpesfa.common.buffer_files`). The model records the size of the run's monitor log at
the checkpoint (``monitor_bytes``), so that a resume can drop the rows written after it.
"""

from __future__ import annotations

import io
import os
import re
import zipfile
from dataclasses import dataclass
from pathlib import Path

from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback

from sb3_cpesfa.common.buffer_files import save_compact_buffer
from sb3_cpesfa.common.callbacks import EVALUATIONS_FILE
from sb3_cpesfa.common.io import atomic_write

#: The monitor log of a run folder (SB3's ``Monitor`` with prefix ``0``).
MONITOR_FILE = "0.monitor.csv"
#: File-name prefix of the checkpoints (rl-zoo3's).
CHECKPOINT_PREFIX = "rl_model"
_MODEL = re.compile(re.escape(CHECKPOINT_PREFIX) + r"_(\d+)_steps\.zip")
_BUFFER = re.compile(re.escape(CHECKPOINT_PREFIX) + r"_replay_buffer_(\d+)_steps\.pkl")


@dataclass(frozen=True)
class Checkpoint:
    """
    One checkpoint in a run folder.

    :param steps: The env step it was taken at.
    :param model_path: The model zip.
    :param buffer_path: The replay buffer pickle (``None`` if the algorithm has none or it is missing).
    """

    steps: int
    model_path: Path
    buffer_path: Path | None


def model_file(folder: Path, steps: int) -> Path:
    """:return: The model zip of the checkpoint at ``steps`` in ``folder``."""
    return folder / f"{CHECKPOINT_PREFIX}_{steps}_steps.zip"


def task_model_file(folder: Path, env_name: str, k: int) -> Path:
    """:return: The model a run saves at the end of its k-th task (counting from 1) in ``folder``."""
    return folder / f"task_{k}_{env_name}.zip"


def _task_of_model(name: str, env_name: str) -> int | None:
    """:return: k for the file name of :func:`task_model_file` ``(…, env_name, k)``, else ``None``."""
    match = re.fullmatch(r"task_(\d+)_" + re.escape(env_name) + r"\.zip", name)
    return None if match is None else int(match.group(1))


def buffer_file(folder: Path, steps: int) -> Path:
    """:return: The replay-buffer pickle of the checkpoint at ``steps`` in ``folder``."""
    return folder / f"{CHECKPOINT_PREFIX}_replay_buffer_{steps}_steps.pkl"


def describe_run_file(path: str | os.PathLike[str], env_name: str) -> str | None:
    """
    :param path: A file of a run folder.
    :param env_name: The run's env name (``cpesfa-Reacher-v0``).
    :return: What the file is, for messages (``"the checkpoint"``, ``"the model of task 2"``, ...);
        ``None`` for a file that is none of the run's own.
    """
    name = Path(path).name
    task = _task_of_model(name, env_name)
    if _MODEL.fullmatch(name):
        return "the checkpoint"
    if _BUFFER.fullmatch(name):
        return "the replay buffer of the checkpoint"
    if task is not None:
        return f"the model of task {task}"
    known = {
        f"{env_name}.zip": "the final model",
        EVALUATIONS_FILE: "the evaluations",
        MONITOR_FILE: "the monitor log",
    }
    return known.get(name)


def tasks_trained(path: str | os.PathLike[str], env_name: str, steps_per_task: int, n_tasks: int) -> int:
    """
    How many tasks of its run's schedule a model zip of the run had trained on.

    :param path: A model zip of the run: the model of task k (``task_<k>_<EnvName>.zip``), a checkpoint
        (``rl_model_<N>_steps.zip``: the tasks begun by step N) or the final model (every task).
    :param env_name: The run's env name (``cpesfa-Reacher-v0``).
    :param steps_per_task: The run's env steps per task.
    :param n_tasks: The tasks of its schedule.
    :return: A number in 1..``n_tasks``.
    """
    name = Path(path).name
    task = _task_of_model(name, env_name)
    checkpoint = _MODEL.fullmatch(name)
    if task is not None:
        begun = task
    elif checkpoint is not None:
        begun = -(-int(checkpoint.group(1)) // max(steps_per_task, 1))
    else:
        begun = n_tasks
    return min(max(begun, 1), n_tasks)


def save_model(model: BaseAlgorithm, path: Path) -> None:
    """
    ``model.save(path)``, atomically (through a temporary file beside ``path`` and ``os.replace``), its
    zip entries compressed (SB3 stores them uncompressed; a quarter smaller, SB3's ``load`` reads both).
    The folder must exist (a run folder deleted while training is not created again).

    :param model: The model.
    :param path: The zip file.
    :raises OSError: if it cannot be written (naming ``path``).
    """

    def write(tmp: Path) -> None:
        raw = io.BytesIO()
        model.save(raw)
        raw.seek(0)
        with zipfile.ZipFile(raw) as source, zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as target:
            for info in source.infolist():
                target.writestr(info.filename, source.read(info))

    atomic_write(path, write, make_parents=False)


def save_model_as(model: BaseAlgorithm, path: Path, same_as: Path | None) -> None:
    """
    Save a model that ``same_as`` already holds (saved at the same step, nothing changed since) as a
    second name of that file (an atomic hard link), else as :func:`save_model` does.

    :param model: The model.
    :param path: The zip file.
    :param same_as: A zip of the same model state, or ``None``.
    """
    if same_as is not None and same_as.is_file():
        tmp = path.with_name(f".{path.name}.link.tmp")
        try:
            tmp.unlink(missing_ok=True)
            os.link(same_as, tmp)
            os.replace(tmp, path)
            return
        except OSError:  # no hard links on this file system: write a copy
            tmp.unlink(missing_ok=True)
    save_model(model, path)


def save_replay_buffer(model: BaseAlgorithm, path: Path) -> bool:
    """
    Save the model's replay buffer (its filled part only), atomically, into an existing folder; SB3's
    ``load_replay_buffer`` reads it.

    :param model: The model.
    :param path: The pickle file.
    :return: Whether the model has a replay buffer (``False``: nothing was written).
    """
    if getattr(model, "replay_buffer", None) is None:
        return False

    def write(tmp: Path) -> None:
        with open(tmp, "wb") as handle:
            save_compact_buffer(model.replay_buffer, handle)  # type: ignore[attr-defined]

    atomic_write(path, write, make_parents=False)
    return True


def list_checkpoints(folder: Path) -> list[Checkpoint]:
    """
    :param folder: A run folder.
    :return: Its complete checkpoints, oldest first.
    """
    found = []
    for path in folder.glob(f"{CHECKPOINT_PREFIX}_*_steps.zip"):
        match = _MODEL.fullmatch(path.name)
        if match is None:
            continue
        steps = int(match.group(1))
        buffer = buffer_file(folder, steps)
        found.append(Checkpoint(steps, path, buffer if buffer.is_file() else None))
    return sorted(found, key=lambda checkpoint: checkpoint.steps)


def latest_checkpoint(folder: Path) -> Checkpoint | None:
    """
    :param folder: A run folder.
    :return: Its latest checkpoint, ``None`` if it has none.
    """
    checkpoints = list_checkpoints(folder)
    return checkpoints[-1] if checkpoints else None


def last_good_model(folder: Path) -> Path | None:
    """
    :param folder: A run folder.
    :return: Its latest checkpoint's model, else its latest task-end model, else ``None``.
    """
    checkpoint = latest_checkpoint(folder)
    if checkpoint is not None:
        return checkpoint.model_path
    task_models = sorted(folder.glob("task_*_*.zip"), key=lambda path: path.stat().st_mtime)
    return task_models[-1] if task_models else None


def save_checkpoint(model: BaseAlgorithm, folder: Path, keep: int) -> Checkpoint:
    """
    Save a checkpoint at ``model.num_timesteps`` and delete all but the latest ``keep`` checkpoints.

    :param model: The model (its ``task_schedule`` attribute goes into the zip with it).
    :param folder: The run folder.
    :param keep: How many checkpoints to keep (at least this one).
    :return: The new checkpoint.
    """
    steps = model.num_timesteps
    monitor = folder / MONITOR_FILE
    model.monitor_bytes = monitor.stat().st_size if monitor.is_file() else None  # type: ignore[attr-defined]
    buffer = buffer_file(folder, steps)
    has_buffer = save_replay_buffer(model, buffer)  # first: a model zip marks a complete checkpoint
    save_model(model, model_file(folder, steps))
    prune_checkpoints(folder, keep)
    return Checkpoint(steps, model_file(folder, steps), buffer if has_buffer else None)


def prune_checkpoints(folder: Path, keep: int) -> None:
    """
    Delete all but the latest ``keep`` checkpoints of a run folder (a finished run keeps one: the
    earlier ones are only fallbacks for resuming an interrupted run).

    :param folder: The run folder.
    :param keep: How many checkpoints to keep (at least one).
    """
    for old in list_checkpoints(folder)[: -max(keep, 1)]:
        old.model_path.unlink(missing_ok=True)  # the zip first: a leftover buffer alone is ignored
        buffer_file(folder, old.steps).unlink(missing_ok=True)


class RunCheckpointCallback(BaseCallback):
    """
    Save a checkpoint of a run (model, replay buffer, schedule position; :func:`save_checkpoint`) every
    ``save_freq`` env steps, keeping the latest ``keep`` while the run goes on (a finished run keeps
    only its last). Unlike SB3's ``CheckpointCallback`` it saves atomically, with the schedule position
    and the compact buffer. It is written at the end of the rollout (for SB3's
    default ``train_freq`` of one step: right after the step, before its gradient steps), when the
    step's transition is in the buffer; call :meth:`flush` after ``learn`` for one due at the step
    that ended training.

    :param save_freq: Env steps between checkpoints.
    :param folder: The run folder.
    :param keep: How many checkpoints to keep.
    """

    def __init__(self, save_freq: int, folder: Path, keep: int) -> None:
        super().__init__()
        self.save_freq = save_freq
        self.folder = folder
        self.keep = keep
        self._saved = -1
        self.pending = False

    def _init_callback(self) -> None:
        self._saved = self.model.num_timesteps // self.save_freq  # a resumed run does not redo its last one
        self.pending = False

    def _on_step(self) -> bool:
        if self.num_timesteps // self.save_freq > self._saved:
            self._saved = self.num_timesteps // self.save_freq
            self.pending = True  # saved at the rollout's end, once SB3 has stored this step's transition
        return True

    def _on_rollout_end(self) -> None:
        if self.pending:
            self.flush()

    def flush(self) -> None:
        """Save the checkpoint that is due now (if any)."""
        if self.pending:
            save_checkpoint(self.model, self.folder, self.keep)
            self.pending = False
