"""Faults around sweeps: two sweeps on one folder, SIGKILL of the sweep process, corrupt and
crashed runs found on resume, stale and foreign locks. Real ``cosim sweep`` processes; every
wait on another process is a condition polled up to a deadline."""
import json
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import pyarrow.parquet as pq

from cosim.results import process_identity, status

HOST = socket.gethostname()


def wait_for(condition, what: str, timeout_s: float = 240.0):
    """Poll ``condition`` until it returns something true; fail naming ``what`` at the deadline."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        found = condition()
        if found:
            return found
        time.sleep(0.05)
    raise AssertionError(f"timed out waiting for {what}")


def write_spec(path: Path, name: str, gammas: list[float], duration_s: float) -> Path:
    path.write_text(f'name = "{name}"\nscenario = "paper"\nseeds = [1]\n[set]\n"run.duration_s" = {duration_s}\n'
                    f'[grid]\n"vdt.gamma" = {gammas}\n')
    return path


def sweep_cmd(spec: Path, out: Path, *extra: str) -> list[str]:
    return [sys.executable, "-m", "cosim.cli", "sweep", str(spec), "--out", str(out), "--quiet", *extra]


def lock_record(out: Path) -> dict | None:
    try:
        text = (out / "sweep.lock").read_text()
        return json.loads(text) if text.strip() else None
    except (FileNotFoundError, json.JSONDecodeError):
        return None


def rows(out: Path) -> list[dict]:
    return pq.read_table(out / "runs.parquet").to_pylist()


def _stat(pid: int) -> str | None:
    try:
        return Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None


def live(pids: dict[int, str]) -> list[int]:
    """Those of ``pids`` ({pid: process identity}) that still run (not gone, not a zombie)."""
    out = []
    for pid, identity in pids.items():
        stat = _stat(pid)
        if stat is not None and stat.rsplit(")", 1)[1].split()[0] != "Z" and process_identity(pid) == identity:
            out.append(pid)
    return out


def run_children(pid: int) -> dict[int, str]:
    """The ``cosim run`` children of process ``pid``, by pid with their identities."""
    found = {}
    for tasks in Path(f"/proc/{pid}/task").glob("*/children"):
        try:
            kids = [int(k) for k in tasks.read_text().split()]
        except OSError:
            continue
        for kid in kids:
            try:
                cmd = Path(f"/proc/{kid}/cmdline").read_bytes().split(b"\0")
            except OSError:
                continue
            if b"cosim.cli" in cmd and b"run" in cmd and (identity := process_identity(kid)):
                found[kid] = identity
    return found


def processes_naming(text: str) -> list[int]:
    """Live processes (not zombies) whose command line contains ``text``."""
    found = []
    for proc in Path("/proc").iterdir():
        if not proc.name.isdigit() or int(proc.name) == os.getpid():
            continue
        try:
            cmd = (proc / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except OSError:
            continue
        stat = _stat(int(proc.name))
        if text in cmd and stat is not None and stat.rsplit(")", 1)[1].split()[0] != "Z":
            found.append(int(proc.name))
    return found


def running(out: Path) -> list[str]:
    """The runs whose summary says ``running``."""
    found = []
    for folder in (out / "runs").glob("*"):
        try:
            if json.loads((folder / "summary.json").read_text())["status"] == "running":
                found.append(folder.name)
        except (FileNotFoundError, json.JSONDecodeError, KeyError):
            continue
    return found


def test_a_second_sweep_on_a_folder_is_refused_and_the_first_keeps_its_rows(tmp_path):
    out = tmp_path / "sweep"
    a = write_spec(tmp_path / "a.toml", "a", [1.0], 60.0)  # it runs while the second starts
    b = write_spec(tmp_path / "b.toml", "b", [3.0], 1.0)
    first = subprocess.Popen(sweep_cmd(a, out), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                             text=True)
    wait_for(lambda: run_children(first.pid), "the first sweep's first run")
    assert lock_record(out)["pid"] == first.pid
    second = subprocess.run(sweep_cmd(b, out), capture_output=True, text=True, timeout=300)
    assert second.returncode == 2, second.stderr
    assert len(second.stderr.strip().splitlines()) == 1 and "Traceback" not in second.stderr
    assert f"another sweep runs in this folder (pid {first.pid} on {HOST}" in second.stderr
    assert first.poll() is None  # it held the folder all along
    stdout, stderr = first.communicate(timeout=600)
    assert first.returncode == 0, stderr
    assert [(r["sweep"], r["vdt.gamma"], r["status"]) for r in rows(out)] == [("a", 1.0, "ok")]
    assert not (out / "STOP").exists() and not (out / "specs" / "b.toml").exists()
    assert lock_record(out) is None  # released

    later = subprocess.run(sweep_cmd(b, out), capture_output=True, text=True, timeout=300)
    assert later.returncode == 0, later.stderr
    assert [(r["sweep"], r["vdt.gamma"], r["status"]) for r in rows(out)] == [("a", 1.0, "ok"), ("b", 3.0, "ok")]


def test_the_runs_of_a_killed_sweep_die_with_it_and_the_folder_resumes(tmp_path):
    out = tmp_path / "sweep"
    spec = write_spec(tmp_path / "spec.toml", "k", [1.0, 2.0, 3.0, 4.0], 20.0)
    proc = subprocess.Popen(sweep_cmd(spec, out, "--workers", "2"), stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    kids = wait_for(lambda: len(found := run_children(proc.pid)) == 2 and len(running(out)) == 2 and found,
                    "two runs under way")
    proc.kill()
    proc.wait(timeout=60)
    wait_for(lambda: not live(kids), "the runs of the killed sweep to end")
    wait_for(lambda: not processes_naming(str(out)), "every process of the sweep to end")
    assert len(rows(out)) == 4  # the table of the killed sweep is readable
    assert [status(out / "runs" / rid).status for rid in running(out)] == []  # they stopped, and said so
    assert sorted(status(f).status for f in (out / "runs").iterdir()) == ["interrupted", "interrupted"]

    again = subprocess.run(sweep_cmd(spec, out), capture_output=True, text=True, timeout=600)
    assert again.returncode == 0, again.stderr
    assert "resume: " in again.stdout and "left alone" not in again.stdout, again.stdout
    assert [r["status"] for r in rows(out)] == ["ok"] * 4
    assert [r["index"] for r in rows(out)] == [0, 1, 2, 3]


def test_resume_redoes_corrupt_and_crashed_runs_naming_them_and_leaves_another_host_s(tmp_path):
    out = tmp_path / "sweep"
    spec = write_spec(tmp_path / "spec.toml", "c", [1.0, 2.0, 3.0, 4.0, 5.0], 1.0)
    done = subprocess.run(sweep_cmd(spec, out), capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    before = rows(out)
    ids = [r["run_id"] for r in before]
    folders = [out / "runs" / rid for rid in ids]
    vehicles = folders[0] / "vehicles.parquet"
    vehicles.write_bytes(vehicles.read_bytes()[: vehicles.stat().st_size // 2])
    (folders[1] / "summary.json").write_text('{"status": "ok", "steps": ')
    gone = subprocess.Popen([sys.executable, "-c", "pass"])
    gone.wait()
    (folders[2] / "summary.json").write_text(json.dumps({"status": "running", "pid": gone.pid, "host": HOST,
                                                          "process": "not-a-live-process"}))
    elsewhere = json.dumps({"status": "running", "pid": 1, "host": "elsewhere.invalid", "process": "x"})
    (folders[3] / "summary.json").write_text(elsewhere)

    again = subprocess.run(sweep_cmd(spec, out), capture_output=True, text=True, timeout=600)
    assert again.returncode == 1, again.stderr  # one run is not finished (it runs on another host)
    said = again.stdout.splitlines()
    assert said[0].startswith(f"redo runs/{ids[0]} (index 0): vehicles trace unreadable: "), said
    assert said[1].startswith(f"redo runs/{ids[1]} (index 1): {folders[1] / 'summary.json'}: unreadable summary"), said
    assert said[2] == f"redo runs/{ids[2]} (index 2): crashed (its process is gone)", said
    assert said[3] == f"left alone runs/{ids[3]} (index 3): running (on elsewhere.invalid)", said
    assert said[4] == ("resume: 1 finished runs kept, 3 redone, 0 failed or interrupted runs retried, "
                       "1 left alone (still running)"), said
    after = rows(out)
    assert [r["status"] for r in after] == ["ok", "ok", "ok", "running", "ok"]
    assert after[4]["wall_time_s"] == before[4]["wall_time_s"]  # kept, not rerun
    assert (folders[3] / "summary.json").read_text() == elsewhere  # never touched from here
    assert pq.read_table(vehicles).num_rows > 0


def test_a_stale_lock_is_taken_over_and_another_host_s_lock_never(tmp_path):
    out = tmp_path / "sweep"
    out.mkdir()
    spec = write_spec(tmp_path / "spec.toml", "s", [1.0], 1.0)
    holder = subprocess.Popen([sys.executable, "-c", "import sys; sys.stdin.read()"], stdin=subprocess.PIPE)
    identity = process_identity(holder.pid)
    holder.communicate(b"")  # the holder ends; its record stays
    stale = {"pid": holder.pid, "host": HOST, "process": identity, "since": "2026-01-01 00:00:00"}
    (out / "sweep.lock").write_text(json.dumps(stale))
    taken = subprocess.run(sweep_cmd(spec, out), capture_output=True, text=True, timeout=600)
    assert taken.returncode == 0, taken.stderr
    assert taken.stdout.splitlines()[0] == (f"took over {out / 'sweep.lock'}: its holder (pid {holder.pid} on "
                                            f"{HOST} since 2026-01-01 00:00:00) is gone"), taken.stdout
    assert lock_record(out) is None and [r["status"] for r in rows(out)] == ["ok"]

    foreign = json.dumps({"pid": os.getpid(), "host": "elsewhere.invalid", "process": "x", "since": "now"})
    (out / "sweep.lock").write_text(foreign)
    table = (out / "runs.parquet").read_bytes()
    refused = subprocess.run(sweep_cmd(spec, out), capture_output=True, text=True, timeout=300)
    assert refused.returncode == 2 and len(refused.stderr.strip().splitlines()) == 1, refused.stderr
    assert "locked by a sweep on host elsewhere.invalid" in refused.stderr and "remove" in refused.stderr
    assert (out / "sweep.lock").read_text() == foreign and (out / "runs.parquet").read_bytes() == table
