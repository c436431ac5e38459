"""Atomic file writes: a crash while writing never leaves a half-written file in place."""

from __future__ import annotations

import contextlib
import os
import signal
import tempfile
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from types import FrameType
from typing import Any

import numpy as np


def _umask() -> int:
    """The process's umask (reading it means setting it, so set it straight back)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


#: The signals held back while a file is written (see :func:`signals_deferred`).
DEFERRED_SIGNALS = (signal.SIGINT, signal.SIGTERM)


@contextmanager
def signals_deferred() -> Iterator[None]:
    """
    Hold SIGINT and SIGTERM back until the block is done: their Python handlers are swapped for one
    that only records them, and a signal that came meanwhile is raised again, to the handler from
    before, at the end. A Ctrl-C in the middle of ``torch.save`` would otherwise surface as a
    ``RuntimeError`` of PyTorch's zip writer instead of ``KeyboardInterrupt``. Outside the main thread
    (where handlers cannot be set) it does nothing.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    caught: list[int] = []
    previous = {signum: signal.getsignal(signum) for signum in DEFERRED_SIGNALS}

    def hold(signum: int, frame: FrameType | None) -> None:
        caught.append(signum)

    for signum in DEFERRED_SIGNALS:
        signal.signal(signum, hold)
    try:
        yield
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, signal.SIG_DFL if handler is None else handler)
        for number in dict.fromkeys(caught):
            signal.raise_signal(number)


def _names_the_target(err: OSError, target: Path) -> None:
    """Name ``target`` in an ``OSError`` about its temporary file (or about no file), so that a message
    names the file being saved, not ``.<name>.<random>.tmp``."""
    about = None if err.filename is None else Path(os.fsdecode(err.filename))
    if about is None or (about.parent == target.parent and about.name.startswith(f".{target.name}.")):
        err.filename = os.fspath(target)
        err.filename2 = None


def atomic_write(
    path: str | os.PathLike[str],
    write: Callable[[Path], Any],
    keep_suffix: bool = False,
    make_parents: bool = True,
) -> None:
    """
    Call ``write(tmp_path)`` on a temporary file beside ``path`` (``.<name>.<random>.tmp``), then
    rename it onto ``path``; SIGINT and SIGTERM wait until that is done (:func:`signals_deferred`).
    An ``OSError`` about the temporary file (or about no file) names ``path`` instead.

    :param path: The final file.
    :param write: Writes the content to the path it is given (it may not add a suffix).
    :param keep_suffix: End the temporary file's name in ``path``'s suffix too
        (``.<name>.<random>.tmp.mp4``), for writers that choose the format by the name (ffmpeg).
    :param make_parents: Create the missing folders above ``path``; without it a missing folder is a
        ``FileNotFoundError`` (a run folder deleted while training is not created again).
    """
    target = Path(path)
    try:
        if make_parents:
            target.parent.mkdir(parents=True, exist_ok=True)
        suffix = f".tmp{target.suffix}" if keep_suffix else ".tmp"
        fd, tmp_name = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.", suffix=suffix)
    except OSError as err:
        _names_the_target(err, target)
        raise
    os.close(fd)
    tmp = Path(tmp_name)
    try:
        with signals_deferred():
            os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600 files; a plain open() honours the umask
            write(tmp)
            os.replace(tmp, target)
    except OSError as err:
        _names_the_target(err, target)
        raise
    finally:
        with contextlib.suppress(OSError):  # (a folder gone or replaced meanwhile: nothing to delete)
            tmp.unlink(missing_ok=True)


def atomic_savez(path: str | os.PathLike[str], *, make_parents: bool = True, **arrays: Any) -> None:
    """
    ``np.savez(path, **arrays)``, atomically.

    :param path: The ``.npz`` file.
    :param make_parents: Create the missing folders above ``path`` (:func:`atomic_write`).
    :param arrays: The arrays to store.
    """

    def write(tmp: Path) -> None:
        with open(tmp, "wb") as handle:
            np.savez(handle, **arrays)

    atomic_write(path, write, make_parents=make_parents)
