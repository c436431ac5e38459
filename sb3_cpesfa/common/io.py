"""Atomic file writes: a crash while writing never leaves a half-written file in place."""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np


def _umask() -> int:
    """The process's umask (reading it means setting it, so set it straight back)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def atomic_write(path: str | os.PathLike[str], write: Callable[[Path], Any]) -> None:
    """
    Call ``write(tmp_path)`` on a temporary file beside ``path``, then rename it onto ``path``.

    :param path: The final file.
    :param write: Writes the content to the path it is given (it may not add a suffix).
    """
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.", suffix=".tmp")
    os.close(fd)
    tmp = Path(tmp_name)
    try:
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600 files; a plain open() honours the umask
        write(tmp)
        os.replace(tmp, target)
    finally:
        tmp.unlink(missing_ok=True)


def atomic_savez(path: str | os.PathLike[str], **arrays: Any) -> None:
    """
    ``np.savez(path, **arrays)``, atomically.

    :param path: The ``.npz`` file.
    :param arrays: The arrays to store.
    """

    def write(tmp: Path) -> None:
        with open(tmp, "wb") as handle:
            np.savez(handle, **arrays)

    atomic_write(path, write)
