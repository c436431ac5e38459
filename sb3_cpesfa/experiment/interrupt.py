"""Stop training cleanly on Ctrl-C (SIGINT) or SIGTERM: the first signal sets a flag that a callback
checks at the next env step (``learn`` then returns normally and the run saves a checkpoint); a second
signal acts at once, with the default handlers (SIGINT raises ``KeyboardInterrupt``, SIGTERM ends the
process)."""

from __future__ import annotations

import signal
import threading
from types import FrameType, TracebackType
from typing import Any

from stable_baselines3.common.callbacks import BaseCallback

#: The signals handled.
SIGNALS = (signal.SIGINT, signal.SIGTERM)
#: What a second signal does: SIGINT raises ``KeyboardInterrupt``, SIGTERM ends the process.
_DEFAULTS: dict[int, Any] = {signal.SIGINT: signal.default_int_handler, signal.SIGTERM: signal.SIG_DFL}


class StopSignals:
    """
    Context manager: while active, the first SIGINT/SIGTERM only records itself in :attr:`signum` and
    sets the default handlers, so that a second one stops the process at once; on exit the handlers
    from before are put back. A signal that is ignored on entry stays ignored. Outside the main thread
    (where handlers cannot be set) it does nothing.
    """

    def __init__(self) -> None:
        self.signum: int | None = None
        self._previous: dict[int, Any] = {}

    @property
    def requested(self) -> bool:
        """Whether a stop was asked for."""
        return self.signum is not None

    def _handle(self, signum: int, frame: FrameType | None) -> None:
        self.signum = signum
        for handled in self._previous:  # the defaults: a second signal acts now
            signal.signal(handled, _DEFAULTS[handled])

    def _restore(self) -> None:
        for signum, handler in self._previous.items():
            signal.signal(signum, handler)
        self._previous = {}

    def __enter__(self) -> StopSignals:
        if threading.current_thread() is threading.main_thread():
            for signum in SIGNALS:
                previous = signal.getsignal(signum)
                if previous is signal.SIG_IGN:
                    # Ignored when the process started (a background job of a script, nohup-style):
                    # stays ignored, as Python itself leaves it, so that a benchmark and its jobs agree.
                    continue
                self._previous[signum] = previous
                signal.signal(signum, self._handle)
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self._restore()


class StopOnSignalCallback(BaseCallback):
    """
    End ``learn`` at the next env step once :class:`StopSignals` has seen a signal, keeping that step's
    transition in the replay buffer (SB3 drops it when a callback stops training).

    :param signals: The active :class:`StopSignals`.
    """

    def __init__(self, signals: StopSignals) -> None:
        super().__init__()
        self.signals = signals

    def _on_step(self) -> bool:
        if not self.signals.requested:
            return True
        self._store_this_step()
        return False

    def _store_this_step(self) -> None:
        """
        Store this step's transition as the off-policy loop would right after the callbacks (it skips
        that when a callback stops training), so the checkpoint's buffer holds every counted step.
        """
        names = ("replay_buffer", "buffer_actions", "new_obs", "rewards", "dones", "infos")
        if any(self.locals.get(name) is None for name in names):
            return  # not SB3's off-policy collect_rollouts
        replay_buffer, actions, new_obs, rewards, dones, infos = (self.locals[name] for name in names)
        model: Any = self.model
        model._update_info_buffer(infos, dones)
        model._store_transition(replay_buffer, actions, new_obs, rewards, dones, infos)


def ignore_stop_signals() -> None:
    """
    Ignore SIGINT and SIGTERM from now on (in the main thread; elsewhere nothing). For a command whose
    work is done and whose exit status is decided: a signal while the interpreter shuts down would
    otherwise end the process without its message, or raise ``KeyboardInterrupt`` inside an exit
    handler and print a traceback. A signal that is ignored already stays ignored.
    """
    if threading.current_thread() is threading.main_thread():
        for signum in SIGNALS:
            signal.signal(signum, signal.SIG_IGN)
