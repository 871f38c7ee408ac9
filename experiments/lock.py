"""One sweep per folder at a time: ``DIR/sweep.lock``.

The lock is an OS file lock (``fcntl.flock``; the kernel drops it when its holder dies, however it
dies) on a file that records the holder: host, pid, process start time and since when. A sweep
that finds the lock held is refused with the holder's name. A record left behind by a holder that
is gone (SIGKILL, power loss) is taken over when it names a dead process of this host; a record of
another host is never taken over from here (this host cannot tell whether that sweep still runs).
"""
from __future__ import annotations

import fcntl
import json
import os
import sys
import time
from pathlib import Path

from cosim.results import alive, owner

LOCK_FILE = "sweep.lock"


class FolderLocked(ValueError):
    """Another sweep holds (or may hold) the folder; the message names it."""


def _read(fd: int) -> dict | None:
    """The holder record in the lock file: None if empty, {} if it is not a record."""
    os.lseek(fd, 0, os.SEEK_SET)
    text = os.read(fd, 65536).decode(errors="replace").strip()
    if not text:
        return None
    try:
        record = json.loads(text)
    except json.JSONDecodeError:
        return {}
    return record if isinstance(record, dict) else {}


def describe(record: dict) -> str:
    """``pid N on HOST since TIME`` (what the record tells)."""
    return f"pid {record.get('pid', '?')} on {record.get('host', '?')} since {record.get('since', '?')}"


class SweepLock:
    """``with SweepLock(out):`` holds ``out/sweep.lock`` or raises FolderLocked. ``took_over`` is the
    record of a dead holder whose lock was taken over (None if there was none)."""

    def __init__(self, out: Path) -> None:
        self.path = Path(out) / LOCK_FILE
        self.took_over: dict | None = None
        self._fd: int | None = None

    def __enter__(self) -> SweepLock:
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
        try:
            self._take(fd)
        except BaseException:
            os.close(fd)
            raise
        self._fd = fd
        return self

    def _take(self, fd: int) -> None:
        folder = self.path.parent
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = _read(fd) or {}
            raise FolderLocked(f"{folder}: another sweep runs in this folder ({describe(holder)}); "
                               "wait for it to end or stop it") from None
        holder = _read(fd)
        if holder is not None:
            live = alive(holder)
            if live is None:
                raise FolderLocked(f"{folder}: locked by a sweep on host {holder['host']} ({describe(holder)}); "
                                   f"this host cannot tell whether it still runs: if it does not, remove {self.path}")
            if live:
                raise FolderLocked(f"{folder}: the sweep of {describe(holder)} still runs but its lock is not "
                                   f"held (a file system without file locks?); wait for it to end")
            self.took_over = holder
        record = {**owner(), "since": time.strftime("%Y-%m-%d %H:%M:%S"), "command": sys.argv}
        os.ftruncate(fd, 0)
        os.pwrite(fd, (json.dumps(record) + "\n").encode(), 0)
        os.fsync(fd)

    def __exit__(self, *exc) -> None:
        if self._fd is not None:
            os.ftruncate(self._fd, 0)  # an empty record: nobody holds it
            os.close(self._fd)  # releases the flock
            self._fd = None
