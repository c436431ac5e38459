"""One writer per run folder: a lock file ``cpesfa.lock`` with the holder's PID and host.

The lock is an exclusive ``flock`` on the file, so it ends with its process however that ends
(``kill -9`` included); the file's content only names the holder for messages. A lock file left by a
process that is gone is taken over, with a note saying so.
"""

from __future__ import annotations

import fcntl
import json
import os
import socket
import time
from pathlib import Path
from types import TracebackType

from sb3_cpesfa.experiment.errors import ConfigError

#: The lock file's name in a run folder.
LOCK_FILE = "cpesfa.lock"


def _describe(record: dict[str, object] | None) -> str:
    if not record:
        return "another process"
    since = f", since {record['started']}" if record.get("started") else ""
    return f"process {record.get('pid', '?')} on host {record.get('host', '?')}{since}"


def read_holder(folder: Path) -> dict[str, object] | None:
    """
    :param folder: A run folder.
    :return: What its lock file says about the holder (``None``: no lock file, or unreadable).
    """
    try:
        data = json.loads((folder / LOCK_FILE).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) else None


def describe_holder(folder: Path) -> str:
    """
    :param folder: A run folder.
    :return: Who holds its lock, for messages (``process 123 on host vm, since ...``).
    """
    return _describe(read_holder(folder))


def is_locked(folder: Path) -> bool:
    """
    :param folder: A run folder.
    :return: Whether a live process holds its lock.
    """
    path = folder / LOCK_FILE
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
    except BlockingIOError:
        return True
    finally:
        os.close(fd)
    return False


def _in_use(folder: Path) -> ConfigError:
    return ConfigError(
        f"{folder} is in use by {describe_holder(folder)} (lock file {folder / LOCK_FILE}): "
        "wait until it has finished, or stop it first."
    )


def check_not_in_use(folder: Path) -> None:
    """
    :param folder: A run folder.
    :raises ConfigError: if a live process holds its lock (naming it), e.g. a run that a second
        ``cpesfa benchmark`` of the same folder would otherwise take for a dead one.
    """
    if is_locked(folder):
        raise _in_use(folder)


class RunLock:
    """
    The lock of a run folder, held from :meth:`acquire` to :meth:`release` (or as a context manager).

    :param folder: The run folder (it must exist).
    """

    def __init__(self, folder: Path) -> None:
        self.folder = folder
        self.path = folder / LOCK_FILE
        self.note: str | None = None
        self._fd: int | None = None

    @property
    def held(self) -> bool:
        """Whether this process holds the lock."""
        return self._fd is not None

    def acquire(self) -> RunLock:
        """
        Take the lock, or refuse.

        :return: This lock.
        :raises ConfigError: if another live process holds it (naming it).
        """
        while True:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                os.close(fd)
                raise _in_use(self.folder) from None
            try:
                same = os.fstat(fd).st_ino == os.stat(self.path).st_ino
            except FileNotFoundError:
                same = False
            if same:
                break
            os.close(fd)  # the holder released and removed the file in between: lock the new one
        previous = read_holder(self.folder)
        if previous is not None:
            self.note = (
                f"Took over the stale lock of {_describe(previous)} (that process is no longer running): "
                f"{self.path}"
            )
        record = {
            "pid": os.getpid(),
            "host": socket.gethostname(),
            "started": time.strftime("%Y-%m-%d %H:%M:%S"),
        }
        os.ftruncate(fd, 0)
        os.pwrite(fd, (json.dumps(record) + "\n").encode(), 0)
        self._fd = fd
        return self

    def release(self) -> None:
        """Remove the lock file and let go of the lock (nothing if not held)."""
        if self._fd is None:
            return
        try:
            self.path.unlink(missing_ok=True)
        finally:
            os.close(self._fd)
            self._fd = None

    def __enter__(self) -> RunLock:
        return self.acquire()

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.release()
