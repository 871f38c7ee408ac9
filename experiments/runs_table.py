"""``DIR/runs.parquet``: one row per run and sweep, shared by every spec run into the folder.

A row holds ``index`` (the folder's number for the run: 0, 1, 2, ... in the order the folder first
saw each run_id, kept for good), ``run_id``, ``sweep``, ``status``, ``seed``, the spec's
parameters by dotted key, ``error``, then the run's summary flattened to dotted names
(``vehicles.v5.first_brake_s``, ``provenance.commit``). The rows of other specs stay as they are.
"""
from __future__ import annotations

import json
import os
import tempfile
import threading
import time
from contextlib import contextmanager
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from experiments.grid import RunTask

SKIPPED_SUMMARY_KEYS = ("status", "error", "seed", "collision_events", "pid", "process")
WRITE_SHARE = 0.1
"""The runs table is rewritten at most so often that writing it takes this share of the time."""
FLUSH_S = 0.5
"""How often rows not written yet are looked at while a sweep runs, s."""


def _flatten(prefix: str, value, out: dict) -> None:
    if isinstance(value, dict):
        for k, v in value.items():
            _flatten(f"{prefix}.{k}" if prefix else k, v, out)
    else:
        out[prefix] = value


def row(task: RunTask, summary: dict, index: int) -> dict:
    """The runs.parquet row of ``task``: index, run_id, sweep, status, seed, its parameters by
    dotted key, error, then the summary's metrics flattened to dotted names."""
    out = {"index": index, "run_id": task.run_id, "sweep": task.sweep, "status": summary.get("status", "failed"),
           "seed": task.seed, **task.params, "error": summary.get("error")}
    _flatten("", {k: v for k, v in summary.items() if k not in SKIPPED_SUMMARY_KEYS}, out)
    return out


def _column(values: list) -> pa.Array:
    """One typed column; lists and tables as JSON text, mixed types as text."""
    cells = [json.dumps(v) if isinstance(v, (list, dict)) else v for v in values]
    try:
        return pa.array(cells)
    except (pa.ArrowInvalid, pa.ArrowTypeError):
        return pa.array([None if v is None else str(v) for v in cells])


def write_table(rows: list[dict], path: Path) -> None:
    """Write ``rows`` (union of their keys, first-seen order) as Parquet, atomically (a temp file
    of its own in the same folder, synced, then renamed over ``path``)."""
    path = Path(path)
    names = list(dict.fromkeys(k for r in rows for k in r))
    table = pa.table({k: _column([r.get(k) for r in rows]) for k in names})
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            pq.write_table(table, f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


class RunsTable:
    """The rows of ``path`` keyed by (run_id, sweep), and the index of every run_id. ``put`` and
    ``write`` may be called from different threads."""

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        self.rows: dict[tuple[str, str], dict] = {}
        if self.path.exists():
            try:
                found = pq.read_table(self.path).to_pylist()
            except (OSError, pa.ArrowException) as err:
                raise ValueError(f"{self.path}: unreadable ({err}); move it away to start the table "
                                 "afresh (the run folders keep every result)") from None
            self.rows = {(r["run_id"], r["sweep"]): r for r in found}
        self.index = {r["run_id"]: r["index"] for r in self.rows.values() if r.get("index") is not None}
        self._lock = threading.Lock()
        self._next_write, self._dirty = 0.0, False

    def assign(self, run_ids: list[str]) -> None:
        """Give each new run_id the next index, in order; then rows of an older table without one."""
        upcoming = max(self.index.values(), default=-1) + 1
        for rid in [*run_ids, *(r["run_id"] for r in self.rows.values())]:
            if rid not in self.index:
                self.index[rid], upcoming = upcoming, upcoming + 1
        with self._lock:
            self.rows = {key: {"index": self.index[r["run_id"]], **{k: v for k, v in r.items() if k != "index"}}
                         for key, r in self.rows.items()}
            self._dirty = True

    def put(self, task: RunTask, summary: dict) -> None:
        """Set the row of ``task`` (its run_id must have an index)."""
        new = row(task, summary, self.index[task.run_id])
        with self._lock:
            self.rows[(task.run_id, task.sweep)] = new
            self._dirty = True

    def status(self, task: RunTask) -> str | None:
        found = self.rows.get((task.run_id, task.sweep))
        return None if found is None else found["status"]

    def write(self, force: bool = True) -> None:
        """Rewrite the file (sorted by index) if a row changed; unless ``force``, only if it is due
        (WRITE_SHARE)."""
        with self._lock:
            start = time.monotonic()
            if not self._dirty or (not force and start < self._next_write):
                return
            write_table(sorted(self.rows.values(), key=lambda r: r["index"]), self.path)
            end = time.monotonic()
            self._dirty, self._next_write = False, end + (end - start) / WRITE_SHARE

    @contextmanager
    def flushing(self):
        """Within: rows not written yet are written when due, every FLUSH_S, from a thread."""
        stop = threading.Event()

        def loop() -> None:
            while not stop.wait(FLUSH_S):
                self.write(force=False)

        flusher = threading.Thread(target=loop, name="runs-table", daemon=True)
        flusher.start()
        try:
            yield self
        finally:
            stop.set()
            flusher.join()
