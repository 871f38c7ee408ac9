"""The sweep runner: each ``RunTask`` in a fresh ``cosim run`` process (libsumo holds one
simulation per process), on local cores or on a Dask cluster.

The sweep folder ``DIR``:

- ``sweep.lock``: held by the one sweep that runs in the folder (``experiments.lock``);
- ``runs.parquet``: one row per run and sweep, every spec's rows kept (``experiments.runs_table``);
- ``runs/<run_id>/``: each run's results folder (``cosim run --out``);
- ``tasks/<run_id>/``: what the sweep handed the run (``input.toml``; on Dask ``files/``, its
  input files) and what the run said on stderr (``stderr.log``);
- ``specs/<name>.toml``: the spec files run into the folder, by sweep name;
- ``STOP``: asks the sweep that holds the folder to stop (``request_stop``).

Rerunning a sweep resumes it: a run whose folder holds the same config (compared as identities,
``grid.config_run_id``), an ``ok`` summary and readable traces is kept; a corrupt or crashed one is
redone (one line names it and why); failed and interrupted ones are retried; one still running
(on another host, or a live process here) is left alone. A run's child process gets SIGTERM once
when the sweep process dies, however it dies (``experiments.reaper``).
"""
from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
from collections import Counter, defaultdict
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import pyarrow as pa

from cosim.progress import Progress
from cosim.results import ResultsError, read_summary, read_table, status
from experiments import reaper
from experiments.grid import PROGRESS_AFTER_S, RunTask, config_run_id
from experiments.inputs import materialise, read_file, run_files
from experiments.lock import SweepLock, describe
from experiments.runs_table import RunsTable

INTERRUPTED_EXITS = (130, -signal.SIGINT)
STOP_FILE = "STOP"
RUNS_DIR, TASKS_DIR, SPECS_DIR, TABLE = "runs", "tasks", "specs", "runs.parquet"
POLL_S = 0.5
"""How often a run's watcher looks for the STOP_FILE, s."""
DASK_CONNECT_S = 10.0
CHECKED_TRACES = ("vehicles", "messages")
"""The traces a kept run must have, readable."""
QUEUED = {"status": "queued"}
NOT_BEGUN = {"status": "interrupted", "error": "the sweep was interrupted before this run began"}


def usable_cores() -> int:
    """The cores this process may run on."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


def run_folder(out: Path, task: RunTask) -> Path:
    return Path(out) / RUNS_DIR / task.run_id


def task_folder(out: Path, task: RunTask) -> Path:
    return Path(out) / TASKS_DIR / task.run_id


def request_stop(out: Path) -> None:
    """Ask every run of the sweep that holds ``out`` to stop after its current step (and queued
    ones not to start), wherever they run: the STOP_FILE in the sweep folder."""
    (Path(out) / STOP_FILE).touch()


@dataclass(frozen=True)
class Verdict:
    """What a resumed sweep does with a run: ``run`` (no folder yet), ``keep`` (finished and sound;
    ``summary``), ``redo`` (corrupt or crashed; ``why``), ``retry`` (failed or interrupted),
    ``leave`` (still running; ``why`` and the running ``summary``)."""

    action: str
    why: str | None = None
    summary: dict | None = None


def _one_line(err) -> str:
    text = " ".join(str(err).split())
    return text if len(text) <= 160 else text[:157] + "..."


def inspect(out: Path, task: RunTask) -> Verdict:
    """What to do with ``task``'s folder in ``out``: a run is kept only if its summary parses and
    says ``ok``, its config.toml resolves to the task's identity and its traces read."""
    folder = run_folder(out, task)
    if not folder.exists():
        return Verdict("run")
    try:
        state = status(folder)
        summary = read_summary(folder)
    except ResultsError as err:
        return Verdict("redo", _one_line(err))
    if state.status == "running":
        where = f"on {state.host}" if state.host else f"pid {summary.get('pid')} on this host"
        return Verdict("leave", f"running ({where})", {**summary, "error": f"still running ({where})"})
    if state.status == "crashed":
        return Verdict("redo", "crashed (its process is gone)")
    if state.status != "ok":
        return Verdict("retry", state.status)
    try:
        same = config_run_id((folder / "config.toml").read_text()) == task.run_id
    except (OSError, UnicodeDecodeError, ValueError) as err:
        return Verdict("redo", f"config.toml: {_one_line(err)}")
    if not same:
        return Verdict("redo", "its config.toml is another config")
    for name in CHECKED_TRACES:
        try:
            if read_table(folder, name) is None:
                return Verdict("redo", f"no {name} trace")
        except (OSError, pa.ArrowException) as err:
            return Verdict("redo", f"{name} trace unreadable: {_one_line(err)}")
    return Verdict("keep", summary=summary)


def execute(task: RunTask, out: str, files: dict[str, bytes] | None = None) -> dict:
    """Run ``task`` with ``cosim run`` in a child process into an empty ``runs/<run_id>/``; its
    summary (``failed`` with the last line of the child's stderr if it wrote none). ``files``
    ({path: bytes}, on Dask) are the run's input files, written under its task folder. A
    STOP_FILE in ``out`` sends the child SIGINT (it stops after its step and says
    ``interrupted``) or keeps it from starting."""
    out = Path(out)
    folder, work, stop = run_folder(out, task), task_folder(out, task), out / STOP_FILE
    if stop.exists():
        return dict(NOT_BEGUN)
    work.mkdir(parents=True, exist_ok=True)
    (work / "input.toml").write_text(materialise(task.config, files, work) if files else task.config)
    if folder.exists():
        shutil.rmtree(folder)  # a run done again starts in an empty results folder
    cmd = [sys.executable, "-m", "cosim.cli", "run", str(work / "input.toml"), "--out", str(folder),
           "--quiet", "--no-plots"]
    with open(work / "stderr.log", "wb") as err:
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=err,
                                start_new_session=True)  # signals reach it from us only, once
        reaper.watch(proc.pid)
        asked = False
        try:
            while proc.poll() is None:
                try:
                    proc.wait(timeout=POLL_S)
                except subprocess.TimeoutExpired:
                    if not asked and stop.exists():
                        proc.send_signal(signal.SIGINT)
                        asked = True
        finally:
            reaper.forget(proc.pid)
    interrupted = proc.returncode in INTERRUPTED_EXITS
    try:
        summary = read_summary(folder)
    except ResultsError:  # stopped before the run began
        summary = {"status": "interrupted" if interrupted else "failed"}
    if summary["status"] == "running":  # ended before it could finish its summary
        summary["status"] = "interrupted" if interrupted else "failed"
    if summary["status"] != "ok" and not summary.get("error"):
        lines = (work / "stderr.log").read_text(errors="replace").strip().splitlines()
        summary["error"] = f"exit status {proc.returncode}" + (f": {lines[-1]}" if lines else "")
    return summary


def _result(future) -> dict:
    """A finished future's summary; an exception in the runner itself is a failed run."""
    try:
        return future.result()
    except Exception as err:  # noqa: BLE001 - recorded as the run's error, the sweep goes on
        return {"status": "failed", "error": f"{type(err).__name__}: {err}"}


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
    """Every run as a Dask task; the input files are read here once and scattered to the cluster
    (``experiments.inputs``), so workers need not see them."""
    try:
        from distributed import Client
        from distributed import as_completed as dask_completed
    except ImportError:
        raise ValueError(f"--scheduler {scheduler}: needs dask.distributed "
                         "(pip install 'v2x-cosim[dask]')") from None
    config_files: dict[str, list[str]] = {}
    needs = {t.run_id: run_files(t.inputs, config_files) for t in pending}
    paths = list(dict.fromkeys(p for names in needs.values() for p in names))
    contents = [read_file(p) for p in paths]
    try:
        client = Client(scheduler, timeout=DASK_CONNECT_S)
    except (OSError, TimeoutError) as err:
        raise ValueError(f"--scheduler {scheduler}: cannot connect: {err}") from None
    with client:
        shipped = dict(zip(paths, client.scatter(contents))) if paths else {}
        futures = {client.submit(execute, t, str(out), {p: shipped[p] for p in needs[t.run_id]} or None,
                                 pure=False): t for t in pending}
        _collect(futures, on_done, out, dask_completed)


class _Sweep:
    """The runs of one sweep in a locked folder: their rows, the resume check, the runs."""

    def __init__(self, all_tasks: list[RunTask], out: Path, quiet: bool, say: Callable[[str], None]) -> None:
        self.out, self.quiet, self.say = out, quiet, say
        self.keyed: dict[tuple[str, str], RunTask] = {}
        for t in all_tasks:
            self.keyed.setdefault((t.run_id, t.sweep), t)
        self.rows_of: dict[str, list[RunTask]] = defaultdict(list)  # run_id -> its task per sweep
        for t in self.keyed.values():
            self.rows_of[t.run_id].append(t)
        self.runs = {rid: tasks[0] for rid, tasks in self.rows_of.items()}  # one run per config
        self.table = RunsTable(out / TABLE)
        self.table.assign(list(self.runs))
        for t in self.keyed.values():
            if self.table.status(t) is None:
                self.table.put(t, QUEUED)
        self.table.write()
        self.counts: Counter = Counter()

    def record(self, run_id: str, summary: dict) -> None:
        for t in self.rows_of[run_id]:
            self.table.put(t, summary)

    def resume(self) -> list[RunTask]:
        """Check the runs that have a folder (in parallel), say what is kept, redone and left
        alone; the runs still to do."""
        there = [t for t in self.runs.values() if run_folder(self.out, t).exists()]
        verdicts: dict[str, Verdict] = {}
        if not there:
            return list(self.runs.values())
        progress = Progress(len(there), not self.quiet, delay_s=PROGRESS_AFTER_S)
        pool = ThreadPoolExecutor(usable_cores())
        try:
            futures = {pool.submit(inspect, self.out, t): t for t in there}
            for f in as_completed(futures):
                verdicts[futures[f].run_id] = f.result()
                progress.update(len(verdicts), f"checking the runs done before: {len(verdicts)}/{len(there)} ")
        finally:
            pool.shutdown(cancel_futures=True)
        for t in there:
            v = verdicts[t.run_id]
            self.counts[v.action] += 1
            if v.action in ("keep", "leave"):
                self.record(t.run_id, v.summary)
            if v.action in ("redo", "leave"):
                verb = "redo" if v.action == "redo" else "left alone"
                self.say(f"{verb} {RUNS_DIR}/{t.run_id} (index {self.table.index[t.run_id]}): {v.why}")
        c = self.counts
        self.say(f"resume: {c['keep']} finished runs kept, {c['redo']} redone, {c['retry']} failed or "
                 f"interrupted runs retried" + (f", {c['leave']} left alone (still running)" if c["leave"] else ""))
        self.table.write()
        return [t for t in self.runs.values() if t.run_id not in verdicts
                or verdicts[t.run_id].action in ("redo", "retry")]

    def run(self, workers: int | None, scheduler: str | None) -> list[dict]:
        try:
            pending = self.resume()
            total, done = len(self.runs), len(self.runs) - len(pending)
            progress = Progress(total, not self.quiet, start=done)
            failed = 0

            def note() -> str:
                c = self.counts
                return f"{done}/{total} runs ({c['keep']} kept, {c['redo']} redone), {failed} failed "

            def on_done(task: RunTask, summary: dict) -> None:
                nonlocal done, failed
                self.record(task.run_id, summary)
                done, failed = done + 1, failed + (summary.get("status") != "ok")
                progress.update(done, note())

            progress.update(done, note())
            with self.table.flushing():
                if pending and scheduler:
                    _dask_run(scheduler, pending, self.out, on_done)
                elif pending:
                    _local_run(workers or usable_cores(), pending, self.out, on_done)
        finally:
            for t in self.keyed.values():
                if self.table.status(t) == QUEUED["status"]:
                    self.table.put(t, NOT_BEGUN)
            self.table.write()
        return [self.table.rows[k] for k in self.keyed]


def run_sweep(all_tasks: list[RunTask], out: Path, workers: int | None = None, scheduler: str | None = None,
              quiet: bool = False, specs: dict[str, bytes] | None = None,
              say: Callable[[str], None] = print) -> list[dict]:
    """Run what is not finished yet into ``out`` and keep ``out/runs.parquet``; returns the rows of
    ``all_tasks`` (task order, one per run and sweep). ``specs`` ({name: file bytes}) are saved
    as ``out/specs/<name>.toml``; ``say`` gets the resume's lines.

    Tasks with the same run_id (grid points that resolve to one config) run once. FolderLocked if
    another sweep holds ``out``.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    with SweepLock(out) as lock:
        if lock.took_over is not None:
            say(f"took over {lock.path}: its holder ({describe(lock.took_over)}) is gone")
        (out / STOP_FILE).unlink(missing_ok=True)
        for name, text in (specs or {}).items():
            (out / SPECS_DIR).mkdir(exist_ok=True)
            (out / SPECS_DIR / f"{name}.toml").write_bytes(text)
        return _Sweep(all_tasks, out, quiet, say).run(workers, scheduler)
