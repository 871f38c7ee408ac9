"""Duplicate discovery by timestamp and serial number (the paper's Section 4).

A WSM is identified by (source, serial). A receiver remembers each one it has seen until
``window_s`` after its generation timestamp; a copy seen again in that time is a duplicate, and a
copy generated more than ``window_s`` ago is stale (a late relay or a replay) and dropped without
being remembered. The window must stay below the serial wrap period of a source.
"""
from __future__ import annotations

import heapq
from enum import Enum


class Verdict(Enum):
    NEW = "new"
    DUPLICATE = "duplicate"
    STALE = "stale"


class DuplicateFilter:
    """One receiver's memory of WSMs seen."""

    def __init__(self, window_s: float) -> None:
        if not window_s > 0:
            raise ValueError(f"window_s = {window_s!r}: must be > 0")
        self.window_s = window_s
        self._seen: set[tuple[int, int]] = set()
        self._expiry: list[tuple[float, int, int]] = []  # (forget at, source, serial)

    def check(self, source: int, serial: int, generated_s: float, now_s: float) -> Verdict:
        """Classify a copy received at ``now_s``; a NEW one is remembered."""
        while self._expiry and self._expiry[0][0] < now_s:
            _, src, ser = heapq.heappop(self._expiry)
            self._seen.discard((src, ser))
        if now_s - generated_s > self.window_s:
            return Verdict.STALE
        key = (source, serial)
        if key in self._seen:
            return Verdict.DUPLICATE
        self._seen.add(key)
        heapq.heappush(self._expiry, (generated_s + self.window_s, source, serial))
        return Verdict.NEW
