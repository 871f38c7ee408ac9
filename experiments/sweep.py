"""The sweep runner: each ``RunTask`` in a fresh ``cosim run`` process (libsumo holds one
simulation per process), on local cores or on a Dask cluster, into ``DIR/runs/<run_id>/``;
``DIR/runs.parquet`` holds one row per task (its parameters, seed, status, error and the
flattened summary metrics) and is rewritten after every finished run.

A run whose folder already holds its config and an ``ok`` summary is not run again, so an
interrupted sweep restarted with the same spec finishes only what is missing (failed and
interrupted runs are retried). With Dask, ``DIR`` must be reachable at the same path from
the workers (a shared file system), and the workers need this package installed.
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from concurrent.futures import FIRST_COMPLETED, ThreadPoolExecutor, wait
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from cosim.progress import Progress
from experiments.grid import RunTask

SKIPPED_SUMMARY_KEYS = ("status", "error", "seed", "collision_events")
INTERRUPTED_EXITS = (130, -signal.SIGINT)


def run_folder(out: Path, task: RunTask) -> Path:
    return Path(out) / "runs" / task.run_id


def finished(out: Path, task: RunTask) -> dict | None:
    """The summary of a completed run of ``task`` in ``out``, or None if it must (re)run."""
    folder = run_folder(out, task)
    try:
        if (folder / "input.toml").read_text() != task.config:
            return None
        summary = json.loads((folder / "summary.json").read_text())
    except (FileNotFoundError, json.JSONDecodeError):
        return None
    return summary if summary.get("status") == "ok" else None


def execute(task: RunTask, out: str, started=None) -> dict:
    """Run ``task`` with ``cosim run`` in a child process; its summary (status ``failed`` with the
    child's last error line if it wrote none). ``started(proc)`` sees the child once launched."""
    folder = run_folder(Path(out), task)
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "input.toml").write_text(task.config)
    (folder / "summary.json").unlink(missing_ok=True)
    cmd = [sys.executable, "-m", "cosim.cli", "run", str(folder / "input.toml"), "--out", str(folder),
           "--quiet", "--no-plots"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)  # a sweep's Ctrl-C reaches each child once, from us
    if started is not None:
        started(proc)
    _, err = proc.communicate()
    try:
        summary = json.loads((folder / "summary.json").read_text())
    except (FileNotFoundError, json.JSONDecodeError):  # stopped before the run began
        summary = {"status": "interrupted" if proc.returncode in INTERRUPTED_EXITS else "failed"}
    if summary.get("status") == "running":  # killed before it could finish its summary
        summary["status"] = "failed"
    if summary["status"] != "ok" and not summary.get("error"):
        lines = [s for s in err.strip().splitlines() if s.strip()]
        summary["error"] = f"exit status {proc.returncode}" + (f": {lines[-1]}" if lines else "")
    return summary


def _flatten(prefix: str, value, out: dict) -> None:
    if isinstance(value, dict):
        for k, v in value.items():
            _flatten(f"{prefix}.{k}" if prefix else k, v, out)
    else:
        out[prefix] = value


def row(task: RunTask, summary: dict) -> dict:
    """The runs.parquet row of ``task``: run_id, sweep, status, seed, its parameters by dotted key,
    error, then the summary's metrics flattened to dotted names (``vehicles.v5.first_brake_s``)."""
    out = {"run_id": task.run_id, "sweep": task.sweep, "status": summary.get("status", "failed"),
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
    """Write ``rows`` (union of their keys, first-seen order) as Parquet, atomically."""
    names = list(dict.fromkeys(k for r in rows for k in r))
    table = pa.table({k: _column([r.get(k) for r in rows]) for k in names})
    tmp = path.with_suffix(".parquet.tmp")
    pq.write_table(table, tmp)
    os.replace(tmp, path)


class LocalPool:
    """``workers`` child processes at a time; on Ctrl-C or SIGTERM every running child is asked to
    stop (it writes its summary as interrupted) before the interrupt propagates."""

    def __init__(self, workers: int) -> None:
        self.workers = workers
        self._live: set[subprocess.Popen] = set()
        self._stopping = False

    def _started(self, proc: subprocess.Popen) -> None:
        self._live.add(proc)
        if self._stopping:  # launched just as the sweep was interrupted
            proc.send_signal(signal.SIGINT)

    def run(self, pending: list[RunTask], out: Path, on_done) -> None:
        with ThreadPoolExecutor(self.workers) as pool:
            futures = {pool.submit(execute, t, str(out), self._started): t for t in pending}
            todo = set(futures)
            try:
                while todo:
                    done, todo = wait(todo, timeout=0.5, return_when=FIRST_COMPLETED)
                    for f in done:
                        on_done(futures[f], f.result())
            except KeyboardInterrupt:
                self._stopping = True
                for f in todo:
                    f.cancel()
                for proc in list(self._live):
                    if proc.poll() is None:
                        proc.send_signal(signal.SIGINT)
                for f in todo:  # the runs that were going: their summaries say interrupted
                    if not f.cancelled():
                        on_done(futures[f], f.result())
                raise


def _dask_run(scheduler: str, pending: list[RunTask], out: Path, on_done) -> None:
    try:
        from distributed import Client, as_completed
    except ImportError:
        raise ValueError(f"--scheduler {scheduler}: needs dask.distributed "
                         "(pip install 'v2x-cosim[dask]')") from None
    with Client(scheduler) as client:
        futures = {client.submit(execute, t, str(out), key=f"cosim-run-{t.run_id}", pure=False): t
                   for t in pending}
        try:
            for f in as_completed(futures):
                on_done(futures[f], f.result())
        except KeyboardInterrupt:
            client.cancel(list(futures))
            raise


def run_sweep(all_tasks: list[RunTask], out: Path, workers: int | None = None,
              scheduler: str | None = None, quiet: bool = False) -> list[dict]:
    """Run what is not finished yet and write ``out/runs.parquet``; returns its rows (task order).

    Tasks with the same run_id (grid points that resolve to one config) run once.
    """
    out = Path(out)
    (out / "runs").mkdir(parents=True, exist_ok=True)
    summaries: dict[str, dict] = {}
    for t in all_tasks:
        if t.run_id not in summaries and (s := finished(out, t)) is not None:
            summaries[t.run_id] = s
    pending = list({t.run_id: t for t in all_tasks if t.run_id not in summaries}.values())
    total = len({t.run_id for t in all_tasks})
    progress = Progress(total, not quiet)
    failed = 0

    def rows() -> list[dict]:
        return [row(t, summaries[t.run_id]) for t in all_tasks if t.run_id in summaries]

    def on_done(task: RunTask, summary: dict) -> None:
        nonlocal failed
        summaries[task.run_id] = summary
        failed += summary.get("status") != "ok"
        write_table(rows(), out / "runs.parquet")
        progress.update(len(summaries), f"{len(summaries)}/{total} runs, {failed} failed ")

    if summaries:
        write_table(rows(), out / "runs.parquet")
    progress.update(len(summaries), f"{len(summaries)}/{total} runs (resumed) ")
    if pending:
        if scheduler:
            _dask_run(scheduler, pending, out, on_done)
        else:
            LocalPool(workers or len(os.sched_getaffinity(0))).run(pending, out, on_done)
    return rows()
