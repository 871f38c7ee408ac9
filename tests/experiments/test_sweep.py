"""The sweep runner with real cosim run processes: rows, failures, resume, Dask."""
import json
import os
import signal
import subprocess
import sys
import threading
import time
import tomllib

import pyarrow.parquet as pq
import pytest

from experiments.grid import spec_from_table, tasks
from experiments.sweep import run_sweep

SHORT = {"run.duration_s": 2.0}


def _spec(**grid):
    return spec_from_table({"scenario": "paper", "seeds": [1, 2], "set": SHORT, "grid": grid})


def test_one_row_per_run_with_index_parameters_metrics_and_status(tmp_path):
    runs = tasks(_spec(**{"vdt.enabled": [True, False]}))
    rows = run_sweep(runs, tmp_path, workers=2, quiet=True)
    table = pq.read_table(tmp_path / "runs.parquet")
    assert table.num_rows == 4 and [r["status"] for r in rows] == ["ok"] * 4
    assert table.column_names[:5] == ["index", "run_id", "sweep", "status", "seed"]
    assert {"vdt.enabled", "run.duration_s", "error", "collisions", "min_gap_m", "vehicles.v5.alpha_t_rmse_vs_oracle",
            "network.pdr", "network.leader_to_tail.hops_max"} <= set(table.column_names)
    assert table.schema.field("vdt.enabled").type == "bool"
    assert table.column("index").to_pylist() == [0, 1, 2, 3]
    assert table.column("run_id").to_pylist() == [t.run_id for t in runs]  # index = task order
    assert sorted(zip(table.column("vdt.enabled").to_pylist(), table.column("seed").to_pylist())) == [
        (False, 1), (False, 2), (True, 1), (True, 2)]
    run = tmp_path / "runs" / rows[0]["run_id"]
    assert json.loads((run / "summary.json").read_text())["status"] == "ok"
    assert (run / "vehicles.parquet").exists() and not (run / "plots").exists()
    assert sorted(p.name for p in run.iterdir() if p.suffix != ".parquet") == ["config.toml", "summary.json", "sumo"]
    given = tmp_path / "tasks" / rows[0]["run_id"]
    assert (given / "input.toml").read_text() == runs[0].config and (given / "stderr.log").exists()
    assert not list(tmp_path.glob("*.tmp")) and not list(tmp_path.glob(".*"))  # no temp file left


def test_a_failed_run_is_a_row_with_its_error_not_the_end_of_the_sweep(tmp_path):
    spec = spec_from_table({"scenario": "emergency_stop", "seeds": [1],
                            "set": {"run.stop_on_collision": True, "run.duration_s": 40.0},
                            "grid": {"automaton.emergency": ["paper", "stopping"]}})
    rows = {r["automaton.emergency"]: r for r in run_sweep(tasks(spec), tmp_path, workers=2, quiet=True)}
    assert rows["paper"]["status"] == "failed" and "collision" in rows["paper"]["error"]
    assert rows["stopping"]["status"] == "ok" and rows["stopping"]["collisions"] == 0
    assert pq.read_table(tmp_path / "runs.parquet").num_rows == 2


def pgrep_children(out) -> list[str]:
    found = subprocess.run(["pgrep", "-f", f"cosim.cli run {out}"], capture_output=True, text=True)
    return found.stdout.split()


def wait_for(condition, what: str, timeout_s: float = 180.0):
    """Poll ``condition`` until it returns something true; fail naming ``what`` at the deadline."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        found = condition()
        if found:
            return found
        time.sleep(0.05)
    raise AssertionError(f"timed out waiting for {what}")


def ok_rows(out) -> list[dict]:
    try:
        return [r for r in pq.read_table(out / "runs.parquet").to_pylist() if r["status"] == "ok"]
    except (FileNotFoundError, OSError):
        return []


def under_way(out) -> list[str]:
    """Run folders whose run has begun and not ended."""
    found = []
    for folder in (out / "runs").glob("*"):
        try:
            ended = json.loads((folder / "summary.json").read_text())["status"] != "running"
        except (FileNotFoundError, json.JSONDecodeError, KeyError):
            ended = False
        if not ended:
            found.append(folder.name)
    return found


def _write_spec(path, n_gammas, duration_s=8.0, name="sweep"):
    gammas = ", ".join(str(1.0 + i) for i in range(n_gammas))
    path.write_text(f'name = "{name}"\nscenario = "paper"\nseeds = [1]\n[set]\n"run.duration_s" = {duration_s}\n'
                    f'[grid]\n"vdt.gamma" = [{gammas}]\n')


def test_an_interrupted_sweep_resumes_without_redoing_finished_runs(tmp_path):
    spec, out = tmp_path / "spec.toml", tmp_path / "sweep"
    _write_spec(spec, 6, duration_s=30.0)  # a run takes seconds: one under way cannot end before it is stopped
    cmd = [sys.executable, "-m", "cosim.cli", "sweep", str(spec), "--out", str(out), "--workers", "2", "--quiet"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    wait_for(lambda: ok_rows(out) and under_way(out), "a finished run and one under way")
    proc.send_signal(signal.SIGINT)
    proc.communicate(timeout=120)
    assert proc.returncode == 130
    first = pq.read_table(out / "runs.parquet").to_pylist()
    done = {r["run_id"]: r["wall_time_s"] for r in first if r["status"] == "ok"}
    assert len(first) == 6 and 1 <= len(done) < 6  # every run has its row, finished or not
    assert all(r["status"] == "interrupted" for r in first if r["run_id"] not in done), first
    assert not pgrep_children(out), "runs left behind"

    again = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert again.returncode == 0, again.stderr
    assert f"resume: {len(done)} finished runs kept, 0 redone, " in again.stdout, again.stdout
    final = pq.read_table(out / "runs.parquet").to_pylist()
    assert len(final) == 6 and all(r["status"] == "ok" for r in final)
    assert all(r["wall_time_s"] == done[r["run_id"]] for r in final if r["run_id"] in done)  # not rerun
    assert [r["index"] for r in final] == [r["index"] for r in first] == list(range(6))  # stable


def test_the_dask_path_runs_on_a_local_cluster(tmp_path):
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        rows = run_sweep(tasks(_spec(**{"vdt.enabled": [True, False]})), tmp_path,
                         scheduler=cluster.scheduler_address, quiet=True)
        assert len(rows) == 4 and all(r["status"] == "ok" for r in rows)
        spec = tmp_path / "spec.toml"
        _write_spec(spec, 2, duration_s=1.0)
        cli = subprocess.run([sys.executable, "-m", "cosim.cli", "sweep", str(spec), "--out",
                              str(tmp_path / "cli"), "--scheduler", cluster.scheduler_address, "--quiet"],
                             capture_output=True, text=True, timeout=300)
        shipped, originals = _ship_input_files(tmp_path, cluster.scheduler_address)
    assert cli.returncode == 0, cli.stderr
    assert pq.read_table(tmp_path / "cli" / "runs.parquet").num_rows == 2
    for original, data in originals.items():  # the worker's copies, in the same layout, named by its input
        assert (shipped / "files" / original.relative_to(tmp_path / "inputs")).read_bytes() == data
    road = tomllib.loads((shipped / "input.toml").read_text())["road"]
    assert road["config_file"] == str(shipped / "files" / "a.sumocfg")
    assert road["additional_files"] == [str(shipped / "files" / "b.add.xml")]
    local = run_sweep(tasks(_spec(**{"vdt.enabled": [True, False]})), tmp_path / "local", workers=2, quiet=True)
    same = {r["run_id"]: r["vehicles.v5.alpha_t_rmse_vs_oracle"] for r in local}
    assert {r["run_id"]: r["vehicles.v5.alpha_t_rmse_vs_oracle"] for r in rows} == same


def _ship_input_files(tmp_path, scheduler):
    """A run naming a SUMO configuration (which names a net and a route file) and an additional
    file, run on the cluster: its task folder, and the originals' bytes by path."""
    from cosim.scenario import to_toml
    from experiments.grid import RunTask, run_id

    src = tmp_path / "inputs"
    (src / "net").mkdir(parents=True)
    (src / "net" / "a.net.xml").write_text("<net/>")
    (src / "r.rou.xml").write_text("<routes/>")
    (src / "a.sumocfg").write_text('<configuration><input><net-file value="net/a.net.xml"/>'
                                   '<route-files value="r.rou.xml"/></input></configuration>')
    (src / "b.add.xml").write_text("<additional/>")
    table = tomllib.loads(tasks(_spec())[0].config)
    table["road"].update(config_file=str(src / "a.sumocfg"), additional_files=[str(src / "b.add.xml")])
    config = to_toml(table)
    task = RunTask(run_id(config), 1, {}, config, "files", (str(src / "a.sumocfg"), str(src / "b.add.xml")))
    originals = {f: f.read_bytes() for f in src.rglob("*") if f.is_file()}
    out = tmp_path / "shipped"
    run_sweep([task], out, scheduler=scheduler, quiet=True)  # the run's outcome depends on cosim's road keys
    return out / "tasks" / task.run_id, originals


def test_bad_spec_is_a_clear_error_with_exit_status_2(tmp_path):
    spec = tmp_path / "spec.toml"
    spec.write_text('scenario = "paper"\n[grid]\n"automaton.lam" = [0.5]\n')
    out = subprocess.run([sys.executable, "-m", "cosim.cli", "sweep", str(spec), "--out", str(tmp_path / "o")],
                         capture_output=True, text=True)
    assert out.returncode == 2 and "automaton.lam = 0.5" in out.stderr and "Traceback" not in out.stderr


def test_runs_table_types_columns_and_keeps_lists_and_mixed_values_as_text(tmp_path):
    from experiments.runs_table import write_table

    write_table([{"a": 1, "b": [[0.0, 33.0]], "c": True}, {"a": 2.5, "d": "x", "c": "yes"}], tmp_path / "t.parquet")
    t = pq.read_table(tmp_path / "t.parquet")
    assert t.column_names == ["a", "b", "c", "d"]
    assert t.column("a").to_pylist() == [1.0, 2.5] and t.column("b").to_pylist() == ["[[0.0, 33.0]]", None]
    assert t.column("c").to_pylist() == ["True", "yes"] and t.column("d").to_pylist() == [None, "x"]


def test_concurrent_writes_of_one_table_use_their_own_temp_files(tmp_path):
    from experiments.runs_table import write_table

    errors = []

    def write(n):
        try:
            for i in range(30):
                write_table([{"writer": n, "i": i}], tmp_path / "runs.parquet")
        except Exception as err:  # noqa: BLE001 - collected for the assert
            errors.append(err)

    threads = [threading.Thread(target=write, args=(n,)) for n in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors and pq.read_table(tmp_path / "runs.parquet").num_rows == 1
    assert [p.name for p in tmp_path.iterdir()] == ["runs.parquet"]


def test_provenance_and_nested_summary_keys_become_dotted_columns():
    from experiments.grid import RunTask
    from experiments.runs_table import row

    summary = {"status": "ok", "error": None, "pid": 12, "process": "x", "host": "h",
               "provenance": {"version": "0.2.0", "commit": "abc123", "dirty": False},
               "warnings": ["budget dropped 100 % of messages"], "network": {"delay_ms": {"p95": 1.5}}}
    r = row(RunTask("r1", 3, {"vdt.gamma": 2.0}, "", "s"), summary, 7)
    assert list(r)[:7] == ["index", "run_id", "sweep", "status", "seed", "vdt.gamma", "error"]
    assert r["provenance.version"] == "0.2.0" and r["provenance.commit"] == "abc123"
    assert r["network.delay_ms.p95"] == 1.5 and r["warnings"] == ["budget dropped 100 % of messages"]
    assert "pid" not in r and "process" not in r and r["index"] == 7


def _gamma_spec(name, gammas, seeds=(1,)):
    return spec_from_table({"name": name, "scenario": "paper", "seeds": list(seeds), "set": {"run.duration_s": 1.0},
                            "grid": {"vdt.gamma": gammas}})


def test_specs_sharing_a_folder_keep_all_their_rows_and_every_run_its_index(tmp_path):
    first = run_sweep(tasks(_gamma_spec("a", [1.0, 2.0])), tmp_path, workers=2, quiet=True)
    said = []
    second = run_sweep(tasks(_gamma_spec("b", [2.0, 3.0])), tmp_path, workers=2, quiet=True, say=said.append)
    more = run_sweep(tasks(_gamma_spec("a", [1.0, 2.0], seeds=(1, 2))), tmp_path, workers=2, quiet=True)
    table = pq.read_table(tmp_path / "runs.parquet").to_pylist()
    by = {(r["sweep"], r["vdt.gamma"], r["seed"]): r for r in table}
    assert sorted(by) == [("a", 1.0, 1), ("a", 1.0, 2), ("a", 2.0, 1), ("a", 2.0, 2), ("b", 2.0, 1), ("b", 3.0, 1)]
    assert len(table) == 6 and all(r["status"] == "ok" for r in table)
    assert [r["index"] for r in first] == [0, 1] and [r["index"] for r in second] == [1, 2]
    assert [r["index"] for r in more] == [0, 3, 1, 4]  # seed 2 is new: the next free numbers
    assert [r["index"] for r in table] == sorted(r["index"] for r in table)
    assert second[0]["run_id"] == first[1]["run_id"]  # the same config: one run, two rows
    assert by[("b", 2.0, 1)]["wall_time_s"] == by[("a", 2.0, 1)]["wall_time_s"]
    assert said == ["resume: 1 finished runs kept, 0 redone, 0 failed or interrupted runs retried"]


def test_a_finished_run_is_recognised_by_its_identity_not_its_text(tmp_path):
    runs = tasks(_gamma_spec("a", [1.0, 2.0]))
    run_sweep(runs, tmp_path, workers=2, quiet=True)
    before = {r["run_id"]: r["wall_time_s"] for r in pq.read_table(tmp_path / "runs.parquet").to_pylist()}
    older = tmp_path / "runs" / runs[0].run_id / "config.toml"  # as written before [run] had stop_on_collision
    older.write_text(older.read_text().replace("stop_on_collision = false\n", ""))
    other = tmp_path / "runs" / runs[1].run_id / "config.toml"
    other.write_text(other.read_text().replace("duration_s = 1.0", "duration_s = 2.0"))
    said = []
    run_sweep(runs, tmp_path, workers=2, quiet=True, say=said.append)
    after = {r["run_id"]: r["wall_time_s"] for r in pq.read_table(tmp_path / "runs.parquet").to_pylist()}
    assert after[runs[0].run_id] == before[runs[0].run_id] and after[runs[1].run_id] != before[runs[1].run_id]
    assert said == [f"redo runs/{runs[1].run_id} (index 1): its config.toml is another config",
                    "resume: 1 finished runs kept, 1 redone, 0 failed or interrupted runs retried"]


def test_a_spec_beyond_max_runs_is_one_line_with_exit_status_2(tmp_path):
    spec = tmp_path / "spec.toml"
    _write_spec(spec, 4)
    out = subprocess.run([sys.executable, "-m", "cosim.cli", "sweep", str(spec), "--out", str(tmp_path / "o"),
                          "--max-runs", "3"], capture_output=True, text=True)
    assert out.returncode == 2 and "Traceback" not in out.stderr
    assert out.stderr.strip().splitlines() == [
        "cosim: error: the sweep expands to 4 runs (4 x 1 seeds), more than --max-runs 3: "
        "shrink the grid or raise --max-runs"]
    assert not (tmp_path / "o").exists()


def test_a_large_grid_shows_its_resolution_on_a_terminal(tmp_path):
    spec = tmp_path / "spec.toml"
    spec.write_text('scenario = "paper"\n[grid]\n"vdt.gamma" = {start = 1.0, stop = 50.0, num = 5000}\n')
    main, child = os.openpty()
    proc = subprocess.Popen([sys.executable, "-m", "cosim.cli", "sweep", str(spec), "--out", str(tmp_path / "o")],
                            stdout=subprocess.DEVNULL, stderr=child)
    os.close(child)
    seen = b""
    deadline = time.monotonic() + 120
    while b"/5,000 runs" not in seen and time.monotonic() < deadline:
        seen += os.read(main, 4096)
    proc.send_signal(signal.SIGINT)
    assert proc.wait(timeout=60) == 130
    os.close(main)
    assert b"resolving the grid" in seen and b"/5,000 runs" in seen and b"nan" not in seen
    assert not (tmp_path / "o").exists()  # nothing ran
