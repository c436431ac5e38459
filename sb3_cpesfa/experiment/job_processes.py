"""The job processes of a benchmark on this machine, and the signals they hear.

Each job runs in a session of its own, so that a Ctrl-C at the terminal, or a signal sent to the
benchmark alone (``kill PID``, ``timeout``, the terminal closing), reaches the jobs once, through the
benchmark: :func:`relay_stop_signals` passes every SIGINT and SIGTERM on to the running jobs (the
first makes each save a checkpoint and stop; a second, as for ``cpesfa train``, stops them at once)
and starts no job after the first. Without the relay a job would not hear a signal sent to the
benchmark's PID and would train on, unwatched, to its end.
"""

from __future__ import annotations

import contextlib
import signal
import subprocess
import threading
from collections.abc import Iterator, Sequence
from types import FrameType
from typing import IO, Any

from sb3_cpesfa.experiment.interrupt import SIGNALS

#: The terminal hung up (the jobs, in sessions of their own, would not hear it): relayed as SIGTERM.
_SIGHUP: int | None = getattr(signal, "SIGHUP", None)


class BenchmarkTerminated(BaseException):
    """SIGTERM (or SIGHUP) reached the benchmark: its running jobs got SIGTERM too (and save a checkpoint)."""


class NotStarted(Exception):
    """A queued job that was not started because the benchmark is stopping."""


class JobProcesses:
    """The live job processes of a benchmark: :meth:`run` starts one, :meth:`stop` signals them all."""

    def __init__(self) -> None:
        # Re-entrant: the signal handler calls stop() in the main thread, which may already be in it.
        self._lock = threading.RLock()
        self._live: set[subprocess.Popen[bytes]] = set()
        self.stopping = False

    def run(self, command: Sequence[str], log: IO[str]) -> int:
        """
        Run a command in a session of its own, its output going to ``log``, and wait for it.

        :param command: The command line.
        :param log: The open log file.
        :return: Its exit status.
        :raises NotStarted: when the benchmark is stopping (no job starts after a stop signal).
        """
        with self._lock:
            if self.stopping:
                raise NotStarted
            process = subprocess.Popen(
                command,
                stdin=subprocess.DEVNULL,
                stdout=log,
                stderr=subprocess.STDOUT,
                start_new_session=True,
            )
            self._live.add(process)
        try:
            return process.wait()
        finally:
            with self._lock:
                self._live.discard(process)

    def stop(self, signum: int | None = None) -> None:
        """
        Start no more jobs, and send ``signum`` to the running ones.

        :param signum: The signal (``None``: none, only start no more).
        """
        with self._lock:
            self.stopping = True
            live = list(self._live)
        if signum is None:
            return
        for process in live:
            with contextlib.suppress(ProcessLookupError):
                process.send_signal(signum)


@contextlib.contextmanager
def relay_stop_signals(processes: JobProcesses) -> Iterator[None]:
    """
    While active (in the main thread; elsewhere it does nothing), every SIGINT and SIGTERM the process
    gets is passed on to the running jobs (a SIGHUP, the terminal closing, as SIGTERM); the first also
    raises ``KeyboardInterrupt`` (SIGINT) or :class:`BenchmarkTerminated` (SIGTERM, SIGHUP) in the
    benchmark, which then waits for its jobs to end. A signal ignored on entry stays ignored (a
    benchmark started with ``nohup`` ignores SIGHUP, and so do its jobs). The handlers from before are
    put back on exit.

    :param processes: The benchmark's jobs.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous: dict[int, Any] = {}
    raised = False

    def handle(signum: int, frame: FrameType | None) -> None:
        nonlocal raised
        processes.stop(signal.SIGTERM if signum == _SIGHUP else signum)
        if not raised:
            raised = True
            raise KeyboardInterrupt if signum == signal.SIGINT else BenchmarkTerminated

    for signum in (*SIGNALS, *([_SIGHUP] if _SIGHUP is not None else [])):
        handler = signal.getsignal(signum)
        if handler is signal.SIG_IGN:
            continue
        previous[signum] = handler
        signal.signal(signum, handle)
    try:
        yield
    finally:
        for number, handler in previous.items():
            signal.signal(number, handler)
