"""The runs die with their sweep: a small watchdog process per sweep process.

The sweep starts it once (``watch``) and tells it over a pipe which run processes it started
(``+PID IDENTITY``) and which ended (``-PID``). When the pipe closes, because the sweep process
ended in whatever way (SIGKILL included), the watchdog sends SIGTERM exactly once to every run
still listed whose process is still the same one (``cosim.results.process_identity``): the run
stops after its current step and says ``interrupted``. (Linux's parent-death signal is not used:
a child of a thread of a dying process gets it again at every reparenting, and a second SIGTERM
can cut a run's clean-up short.)

    python -m experiments.reaper        # reads the list on stdin; started by ``watch``
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading

from cosim.results import process_identity

_lock = threading.Lock()
_pipe = None


def _send(line: str) -> None:
    """Give the watchdog ``line``, starting it first (again, if it was killed)."""
    global _pipe
    with _lock:
        for _ in range(2):
            if _pipe is None:
                _pipe = subprocess.Popen([sys.executable, "-m", "experiments.reaper"], stdin=subprocess.PIPE,
                                         start_new_session=True).stdin  # no terminal signal reaches it
            try:
                _pipe.write(line.encode())
                _pipe.flush()
                return
            except BrokenPipeError:
                _pipe = None


def watch(pid: int) -> None:
    """SIGTERM to process ``pid`` if this process dies before ``forget(pid)``."""
    _send(f"+{pid} {process_identity(pid) or '-'}\n")


def forget(pid: int) -> None:
    """Process ``pid`` ended (or needs no watching any more)."""
    _send(f"-{pid}\n")


def main() -> None:
    """Read the list until the pipe closes, then stop what is still listed."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    runs: dict[int, str] = {}
    for line in sys.stdin:
        sign, rest = line[0], line[1:].split()
        if sign == "+":
            runs[int(rest[0])] = rest[1]
        else:
            runs.pop(int(rest[0]), None)
    for pid, identity in runs.items():
        if identity == "-" or process_identity(pid) == identity:
            try:
                os.kill(pid, signal.SIGTERM)
            except ProcessLookupError:
                pass


if __name__ == "__main__":
    main()
