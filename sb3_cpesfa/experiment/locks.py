"""One writer per run folder: a lock file ``cpesfa.lock`` with the holder's PID and host.

The lock is an exclusive ``flock`` on the file, so it ends with its process however that ends
(``kill -9`` included); the file's content only names the holder for messages. A lock file left by a
process that is gone is taken over, with a note saying so. While it trains, a run checks at every env
step that its folder still holds the file it locked (:class:`FolderCheckCallback`), and stops when the
folder was deleted, moved or replaced.
"""

from __future__ import annotations

import fcntl
import json
import os
import socket
import time
from pathlib import Path
from types import TracebackType

from stable_baselines3.common.callbacks import BaseCallback

from sb3_cpesfa.experiment.errors import ConfigError, RunFolderLost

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

    def lost(self) -> str | None:
        """
        :return: Why the folder no longer holds this lock, in words (``"was deleted or moved"``), or
            ``None`` while it does (or while the lock is not held). The folder holds it while its
            ``cpesfa.lock`` is the file this process locked.
        """
        if self._fd is None:
            return None
        try:
            found = os.stat(self.path)
        except FileNotFoundError:
            return f"lost its lock file {LOCK_FILE}" if self.folder.is_dir() else "was deleted or moved"
        except NotADirectoryError:
            return "was replaced by a file"
        except OSError as err:
            return f"cannot be reached ({err.strerror or err})"
        if found.st_ino != os.fstat(self._fd).st_ino:  # (as acquire compares them)
            return f"was replaced (its lock file {LOCK_FILE} is not this run's)"
        return None

    def release(self) -> str | None:
        """
        Remove the lock file and let go of the lock (nothing if not held). It never raises: a lock file
        that is no longer this process's (the folder was deleted or replaced) is left alone, and one
        that cannot be removed (a read-only folder) is emptied, so that it names no holder and, once
        this process lets go, locks nothing.

        :return: A note about a lock file that could not be removed, else ``None``.
        """
        if self._fd is None:
            return None
        note = None
        try:
            if self.lost() is None:
                self.path.unlink()
        except OSError as err:
            note = self._leave_empty(err)
        finally:
            os.close(self._fd)
            self._fd = None
        return note

    def _leave_empty(self, err: OSError) -> str:
        """Empty the lock file that could not be removed; :return: a note saying what is left."""
        assert self._fd is not None
        why = err.strerror or str(err)
        try:
            os.ftruncate(self._fd, 0)
        except OSError:
            return (
                f"Could not remove the lock file {self.path} ({why}); remove it once the folder is writable."
            )
        return (
            f"Could not remove the lock file {self.path} ({why}); it is empty and locks nothing now "
            "(remove it once the folder is writable)."
        )

    def __enter__(self) -> RunLock:
        return self.acquire()

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.release()


class FolderCheckCallback(BaseCallback):
    """
    Stop training at the first env step at which the run folder no longer holds its lock
    (:meth:`RunLock.lost`: the folder was deleted, moved or replaced, or its lock file removed), before
    anything more is written there.

    :param lock: The run folder's lock, held by this process.
    """

    def __init__(self, lock: RunLock) -> None:
        super().__init__()
        self.lock = lock

    def check(self) -> None:
        """
        :raises RunFolderLost: if the folder no longer holds the lock.
        """
        reason = self.lock.lost()
        if reason is not None:
            raise RunFolderLost(reason, self.lock.folder, self.model.num_timesteps)

    def _on_step(self) -> bool:
        self.check()
        return True
