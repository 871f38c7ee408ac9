"""The sweep runner with real cosim run processes: rows, failures, resume, Dask."""
import json
import signal
import subprocess
import sys
import time

import pyarrow.parquet as pq
import pytest

from experiments.grid import spec_from_table, tasks
from experiments.sweep import run_sweep

SHORT = {"run.duration_s": 2.0}


def _spec(**grid):
    return spec_from_table({"scenario": "paper", "seeds": [1, 2], "set": SHORT, "grid": grid})


def test_one_row_per_run_with_parameters_metrics_and_status(tmp_path):
    rows = run_sweep(tasks(_spec(**{"vdt.enabled": [True, False]})), tmp_path, workers=2, quiet=True)
    table = pq.read_table(tmp_path / "runs.parquet")
    assert table.num_rows == 4 and [r["status"] for r in rows] == ["ok"] * 4
    assert {"run_id", "sweep", "status", "seed", "vdt.enabled", "run.duration_s", "error", "collisions",
            "min_gap_m", "vehicles.v5.alpha_t_rmse_vs_oracle", "network.pdr",
            "network.leader_to_tail.hops_max"} <= set(table.column_names)
    assert table.schema.field("vdt.enabled").type == "bool"
    assert sorted(zip(table.column("vdt.enabled").to_pylist(), table.column("seed").to_pylist())) == [
        (False, 1), (False, 2), (True, 1), (True, 2)]
    run = tmp_path / "runs" / rows[0]["run_id"]
    assert json.loads((run / "summary.json").read_text())["status"] == "ok"
    assert (run / "vehicles.parquet").exists() and not (run / "plots").exists()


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


def _write_spec(path, n_gammas):
    gammas = ", ".join(str(1.0 + i) for i in range(n_gammas))
    path.write_text(f'scenario = "paper"\nseeds = [1]\n[set]\n"run.duration_s" = 8.0\n'
                    f'[grid]\n"vdt.gamma" = [{gammas}]\n')


@pytest.mark.parametrize("workers", [1, 2])
def test_an_interrupted_sweep_resumes_without_redoing_finished_runs(tmp_path, workers):
    spec, out = tmp_path / "spec.toml", tmp_path / "sweep"
    _write_spec(spec, 6)
    cmd = [sys.executable, "-m", "cosim.cli", "sweep", str(spec), "--out", str(out), "--workers", str(workers),
           "--quiet"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 120
    while time.time() < deadline and not (out / "runs.parquet").exists():
        time.sleep(0.1)
    time.sleep(0.5)  # the second run is under way
    proc.send_signal(signal.SIGINT)
    proc.communicate(timeout=60)
    assert proc.returncode == 130
    first = pq.read_table(out / "runs.parquet").to_pylist()
    done = {r["run_id"]: r["wall_time_s"] for r in first if r["status"] == "ok"}
    assert len(first) == 6 and 1 <= len(done) < 6  # every run has its row, finished or not
    assert all(r["status"] == "interrupted" for r in first if r["run_id"] not in done), first
    assert not pgrep_children(out), "runs left behind"

    again = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert again.returncode == 0, again.stderr
    final = pq.read_table(out / "runs.parquet").to_pylist()
    assert len(final) == 6 and all(r["status"] == "ok" for r in final)
    assert all(r["wall_time_s"] == done[r["run_id"]] for r in final if r["run_id"] in done)  # not rerun


def test_the_dask_path_runs_on_a_local_cluster(tmp_path):
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        rows = run_sweep(tasks(_spec(**{"vdt.enabled": [True, False]})), tmp_path,
                         scheduler=cluster.scheduler_address, quiet=True)
        assert len(rows) == 4 and all(r["status"] == "ok" for r in rows)
        spec = tmp_path / "spec.toml"
        _write_spec(spec, 2)
        cli = subprocess.run([sys.executable, "-m", "cosim.cli", "sweep", str(spec), "--out",
                              str(tmp_path / "cli"), "--scheduler", cluster.scheduler_address, "--quiet"],
                             capture_output=True, text=True, timeout=300)
    assert cli.returncode == 0, cli.stderr
    assert pq.read_table(tmp_path / "cli" / "runs.parquet").num_rows == 2
    local = run_sweep(tasks(_spec(**{"vdt.enabled": [True, False]})), tmp_path / "local", workers=2, quiet=True)
    same = {r["run_id"]: r["vehicles.v5.alpha_t_rmse_vs_oracle"] for r in local}
    assert {r["run_id"]: r["vehicles.v5.alpha_t_rmse_vs_oracle"] for r in rows} == same


def test_bad_spec_is_a_clear_error_with_exit_status_2(tmp_path):
    spec = tmp_path / "spec.toml"
    spec.write_text('scenario = "paper"\n[grid]\n"automaton.lam" = [0.5]\n')
    out = subprocess.run([sys.executable, "-m", "cosim.cli", "sweep", str(spec), "--out", str(tmp_path / "o")],
                         capture_output=True, text=True)
    assert out.returncode == 2 and "automaton.lam = 0.5" in out.stderr and "Traceback" not in out.stderr


def test_runs_table_types_columns_and_keeps_lists_and_mixed_values_as_text(tmp_path):
    from experiments.sweep import write_table

    write_table([{"a": 1, "b": [[0.0, 33.0]], "c": True}, {"a": 2.5, "d": "x", "c": "yes"}], tmp_path / "t.parquet")
    t = pq.read_table(tmp_path / "t.parquet")
    assert t.column_names == ["a", "b", "c", "d"]
    assert t.column("a").to_pylist() == [1.0, 2.5] and t.column("b").to_pylist() == ["[[0.0, 33.0]]", None]
    assert t.column("c").to_pylist() == ["True", "yes"] and t.column("d").to_pylist() == [None, "x"]
