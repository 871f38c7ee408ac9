"""A one-line progress bar with an ETA on stderr, drawn only on a terminal."""
from __future__ import annotations

import sys
import time


class Progress:
    """``update(done, note)`` redraws at most every 0.2 s; ``note`` is shown after the ETA, which
    extrapolates from the items done since ``start`` (those done before, e.g. resumed, took no
    time) and reads ``ETA --`` until one of them is done. Nothing is drawn during the first
    ``delay_s`` (s), so that work that ends sooner shows no bar at all."""

    def __init__(self, total: int, enabled: bool, start: int = 0, delay_s: float = 0.0) -> None:
        self.total, self.enabled, self.start = total, enabled and sys.stderr.isatty(), start
        self.delay_s = delay_s
        self.t0, self._last = time.perf_counter(), 0.0

    def update(self, done: int, note: str = "") -> None:
        now = time.perf_counter()
        if not self.enabled or now - self.t0 < self.delay_s or (now - self._last < 0.2 and done < self.total):
            return
        self._last = now
        frac = done / self.total if self.total else 1.0
        rate = (done - self.start) / (now - self.t0)
        eta = f"{(self.total - done) / rate:6.1f} s" if rate > 0 else "--".ljust(8)
        bar = "#" * int(30 * frac)
        sys.stderr.write(f"\r[{bar:<30}] {100 * frac:5.1f} %  ETA {eta} {note}")
        if done >= self.total:
            sys.stderr.write("\n")
        sys.stderr.flush()
