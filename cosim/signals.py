"""Signals during a run: SIGINT, SIGTERM and SIGHUP ask the run to stop after its current step; a
second one asks to abort the step being waited for. Neither ever raises inside the handler, so a
signal can never cut a file write or the clean-up in half: the loop and the barrier poll
``requested`` and ``abort`` at safe points."""
from __future__ import annotations

import signal
import threading

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


class StopRequest:
    """The handler of STOP_SIGNALS while installed (a context manager; main thread only,
    elsewhere it installs nothing and only records what the caller sets)."""

    def __init__(self) -> None:
        self.requested = False
        self.abort = False
        self.signals: list[int] = []
        self._previous: dict = {}

    def __call__(self, signum, frame) -> None:
        self.signals.append(signum)
        if self.requested:
            self.abort = True
        self.requested = True

    def __enter__(self) -> StopRequest:
        if threading.current_thread() is threading.main_thread():
            self._previous = {sig: signal.signal(sig, self) for sig in STOP_SIGNALS}
        return self

    def __exit__(self, *exc) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)
        self._previous = {}
