"""Reading a results folder: its traces in either layout, its summary, and whether its run lives.

A trace ``NAME`` (``vehicles``, ``messages``, ...) is ``NAME.parquet`` once the run closed it, and
``NAME.parts/part-NNNNNN.parquet`` while the run goes or after it died (each part a complete
Parquet file, written under a hidden name and renamed into place). ``summary.json`` says
``running`` from the start, with the process id, host and process start time, so a reader can
tell a live run from one whose process is gone (``crashed``).
"""
from __future__ import annotations

import json
import os
import shutil
import socket
from dataclasses import dataclass
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

PARTS_SUFFIX = ".parts"
PART_GLOB = "part-*.parquet"
STATUSES = ("running", "ok", "failed", "interrupted", "crashed")


class ResultsError(ValueError):
    """A folder that is not a readable results folder (the message names the file)."""


def trace_files(folder: Path, name: str) -> list[Path]:
    """The Parquet files of trace ``name`` in ``folder``: the merged file, else the parts in order
    (empty if the trace was never written)."""
    folder = Path(folder)
    merged = folder / f"{name}.parquet"
    if merged.is_file():
        return [merged]
    return sorted((folder / f"{name}{PARTS_SUFFIX}").glob(PART_GLOB))


def read_table(folder: Path, name: str, columns: list[str] | None = None) -> pa.Table | None:
    """Trace ``name`` of ``folder`` as one table (both layouts), or None if it was never written."""
    files = trace_files(folder, name)
    if not files:
        return None
    tables = [pq.read_table(f, columns=columns) for f in files]
    return tables[0] if len(tables) == 1 else pa.concat_tables(tables)


def read_summary(folder: Path) -> dict:
    """``summary.json`` of ``folder``; ResultsError naming the file if it is missing or not JSON."""
    path = Path(folder) / "summary.json"
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise ResultsError(f"{path}: no summary.json; not a results folder") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise ResultsError(f"{path}: unreadable summary ({err})") from None
    if not isinstance(data, dict) or "status" not in data:
        raise ResultsError(f"{path}: not a run summary (no status)")
    return data


def is_results_folder(folder: Path) -> bool:
    """Whether ``folder`` holds a run's ``summary.json`` or ``config.toml``."""
    folder = Path(folder)
    return (folder / "summary.json").is_file() or (folder / "config.toml").is_file()


def process_identity(pid: int | None = None) -> str | None:
    """``<boot id>:<start time in clock ticks>`` of a process (this one by default), None where
    /proc does not tell: the same pid after a restart or a reboot gives another identity."""
    pid = os.getpid() if pid is None else pid
    try:
        boot = Path("/proc/sys/kernel/random/boot_id").read_text().strip()
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    return f"{boot}:{stat.rsplit(')', 1)[1].split()[19]}"  # field 22, starttime


def owner() -> dict:
    """What a running run writes into its summary so that readers can check it lives."""
    return {"pid": os.getpid(), "host": socket.gethostname(), "process": process_identity()}


def alive(summary: dict) -> bool | None:
    """Whether the process that wrote a ``running`` summary still runs: None if it ran on another
    host (this host cannot tell)."""
    if summary.get("host") not in (None, socket.gethostname()):
        return None
    pid = summary.get("pid")
    if not isinstance(pid, int) or pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        pass  # it exists, under another user
    recorded = summary.get("process")
    return recorded is None or recorded == process_identity(pid)


@dataclass(frozen=True)
class RunStatus:
    """status: one of STATUSES; host: where a running run runs (set when it is not this host)."""

    status: str
    steps: int | None
    simulated_s: float | None
    host: str | None = None

    def line(self) -> str:
        """``<status> ...``: the word first, then steps and the last simulated time."""
        word = self.status if self.host is None else f"{self.status} (on {self.host})"
        steps = "?" if self.steps is None else str(self.steps)
        t = "?" if self.simulated_s is None else f"{self.simulated_s:g}"
        return f"{word}: {steps} steps, simulated to t = {t} s"


def status(folder: Path) -> RunStatus:
    """The status of the run in ``folder``; a ``running`` run whose process is gone is ``crashed``,
    one on another host ``running`` with its host. ResultsError if it is not a results folder."""
    summary = read_summary(folder)
    word = summary["status"]
    steps, simulated = summary.get("steps"), summary.get("simulated_s")
    if word == "running":
        live = alive(summary)
        steps, simulated = _progress(Path(folder), summary.get("step_s"))
        if live is None:
            return RunStatus("running", steps, simulated, summary.get("host"))
        if not live:
            word = "crashed"
    return RunStatus(word, steps, simulated)


def _progress(folder: Path, step_s) -> tuple[int | None, float | None]:
    """Steps whose vehicle rows are on disk, and the simulated time they reach (s)."""
    times = set()
    for f in trace_files(folder, "vehicles"):
        try:
            times.update(pq.read_table(f, columns=["t_s"]).column("t_s").to_pylist())
        except (OSError, pa.ArrowException):
            continue
    if not times:
        return 0, 0.0
    last = max(times)
    return len(times), last + step_s if isinstance(step_s, (int, float)) else last


def prepare_folder(out: Path, overwrite: bool = False) -> None:
    """Make ``out`` ready for a new run, or raise ResultsError naming it: a folder that holds a run
    is emptied only with ``overwrite`` (never while that run lives); any other non-empty folder,
    and a file, are refused."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ResultsError(f"--out {out}: is a file, not a folder")
    if out.is_dir() and any(out.iterdir()):
        if not is_results_folder(out):
            raise ResultsError(f"--out {out}: the folder is not empty and holds no run; "
                               "choose a new or empty folder")
        if not overwrite:
            raise ResultsError(f"--out {out}: holds the results of a run; use --overwrite to replace "
                               "them, or choose another folder")
        try:
            live = status(out).status == "running"
        except ResultsError:
            live = False  # (no readable summary: no run to protect)
        if live:
            raise ResultsError(f"--out {out}: its run is still running; stop it first")
        for item in out.iterdir():
            shutil.rmtree(item) if item.is_dir() and not item.is_symlink() else item.unlink()
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / f".write-test.{os.getpid()}"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as err:
        raise ResultsError(f"--out {out}: cannot write there: {err.strerror}") from None
