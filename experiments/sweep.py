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
from concurrent.futures import ThreadPoolExecutor, as_completed
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from cosim.progress import Progress
from experiments.grid import RunTask

SKIPPED_SUMMARY_KEYS = ("status", "error", "seed", "collision_events")
INTERRUPTED_EXITS = (130, -signal.SIGINT)
STOP_FILE = "STOP"
POLL_S = 0.5
"""How often a run's watcher looks for the STOP_FILE, s."""
DASK_CONNECT_S = 10.0


def usable_cores() -> int:
    """The cores this process may run on."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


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


def request_stop(out: Path) -> None:
    """Ask every run of the sweep in ``out`` to stop after its current step (and queued ones not
    to start), wherever they run: the STOP_FILE in the sweep folder."""
    (Path(out) / STOP_FILE).touch()


def execute(task: RunTask, out: str) -> dict:
    """Run ``task`` with ``cosim run`` in a child process; its summary (``failed`` with the last
    line of the child's ``stderr.log`` if it wrote none). A STOP_FILE in ``out`` sends the child
    SIGINT (it stops after its step and says ``interrupted``) or keeps it from starting."""
    folder = run_folder(Path(out), task)
    stop = Path(out) / STOP_FILE
    if stop.exists():
        return {"status": "interrupted", "error": "the sweep was interrupted before this run began"}
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "input.toml").write_text(task.config)
    (folder / "summary.json").unlink(missing_ok=True)
    cmd = [sys.executable, "-m", "cosim.cli", "run", str(folder / "input.toml"), "--out", str(folder),
           "--quiet", "--no-plots"]
    with open(folder / "stderr.log", "wb") as err:
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=err,
                                start_new_session=True)  # signals reach it from us only, once
        asked = False
        while proc.poll() is None:
            try:
                proc.wait(timeout=POLL_S)
            except subprocess.TimeoutExpired:
                if not asked and stop.exists():
                    proc.send_signal(signal.SIGINT)
                    asked = True
    interrupted = proc.returncode in INTERRUPTED_EXITS
    try:
        summary = json.loads((folder / "summary.json").read_text())
    except (FileNotFoundError, json.JSONDecodeError):  # stopped before the run began
        summary = {"status": "interrupted" if interrupted else "failed"}
    if summary.get("status") == "running":  # ended before it could finish its summary
        summary["status"] = "interrupted" if interrupted else "failed"
    if summary["status"] != "ok" and not summary.get("error"):
        lines = (folder / "stderr.log").read_text(errors="replace").strip().splitlines()
        summary["error"] = f"exit status {proc.returncode}" + (f": {lines[-1]}" if lines else "")
    return summary


def _result(future) -> dict:
    """A finished future's summary; an exception in the runner itself is a failed run."""
    try:
        return future.result()
    except Exception as err:  # noqa: BLE001 - recorded as the run's error, the sweep goes on
        return {"status": "failed", "error": f"{type(err).__name__}: {err}"}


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


def _collect(futures: dict, on_done, out: Path, wait_all) -> None:
    """Hand each finished future to ``on_done``; on an interrupt (or any error) request the stop,
    let every run end (queued ones do not start, running ones stop after their step), record
    them, then re-raise."""
    todo = dict(futures)
    try:
        for f in wait_all(list(todo)):
            on_done(todo.pop(f), _result(f))
    except BaseException:
        request_stop(out)
        for f in wait_all(list(todo)):
            on_done(todo.pop(f), _result(f))
        raise


def _local_run(workers: int, pending: list[RunTask], out: Path, on_done) -> None:
    with ThreadPoolExecutor(workers) as pool:
        _collect({pool.submit(execute, t, str(out)): t for t in pending}, on_done, out, as_completed)


def _dask_run(scheduler: str, pending: list[RunTask], out: Path, on_done) -> None:
    try:
        from distributed import Client
        from distributed import as_completed as dask_completed
    except ImportError:
        raise ValueError(f"--scheduler {scheduler}: needs dask.distributed "
                         "(pip install 'v2x-cosim[dask]')") from None
    try:
        client = Client(scheduler, timeout=DASK_CONNECT_S)
    except (OSError, TimeoutError) as err:
        raise ValueError(f"--scheduler {scheduler}: cannot connect: {err}") from None
    with client:
        futures = {client.submit(execute, t, str(out), pure=False): t for t in pending}
        _collect(futures, on_done, out, dask_completed)


def run_sweep(all_tasks: list[RunTask], out: Path, workers: int | None = None,
              scheduler: str | None = None, quiet: bool = False) -> list[dict]:
    """Run what is not finished yet and write ``out/runs.parquet``; returns its rows (task order).

    Tasks with the same run_id (grid points that resolve to one config) run once.
    """
    out = Path(out)
    (out / "runs").mkdir(parents=True, exist_ok=True)
    (out / STOP_FILE).unlink(missing_ok=True)
    summaries: dict[str, dict] = {}
    for t in all_tasks:
        if t.run_id not in summaries and (s := finished(out, t)) is not None:
            summaries[t.run_id] = s
    pending = list({t.run_id: t for t in all_tasks if t.run_id not in summaries}.values())
    total = len({t.run_id for t in all_tasks})
    progress = Progress(total, not quiet, start=len(summaries))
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
            _local_run(workers or usable_cores(), pending, out, on_done)
    return rows()
