"""A one-line progress bar with an ETA on stderr, drawn only on a terminal."""
from __future__ import annotations

import sys
import time


class Progress:
    """``update(done, note)`` redraws at most every 0.2 s; ``note`` is shown after the ETA."""

    def __init__(self, total: int, enabled: bool) -> None:
        self.total, self.enabled = total, enabled and sys.stderr.isatty()
        self.t0, self._last = time.perf_counter(), 0.0

    def update(self, done: int, note: str = "") -> None:
        now = time.perf_counter()
        if not self.enabled or (now - self._last < 0.2 and done < self.total):
            return
        self._last = now
        frac = done / self.total if self.total else 1.0
        eta = (now - self.t0) * (1 - frac) / frac if frac > 0 else float("nan")
        bar = "#" * int(30 * frac)
        sys.stderr.write(f"\r[{bar:<30}] {100 * frac:5.1f} %  ETA {eta:6.1f} s {note}")
        if done >= self.total:
            sys.stderr.write("\n")
        sys.stderr.flush()
