"""Every study's --quick grid from the command line: runs.parquet, figures and a report whose key
numbers are the ones the issue asks for."""
import subprocess
import sys

import pyarrow.parquet as pq
import pytest


def _study(name, out):
    done = subprocess.run([sys.executable, "-m", "cosim.cli", "study", name, "--quick", "--out", str(out),
                           "--quiet"], capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, done.stderr
    report = (out / "report.md").read_text()
    for line in report.splitlines():
        if line.startswith("![") and line.endswith(")"):
            assert (out / line[line.index("(") + 1:-1]).stat().st_size > 10_000, line
    rows = pq.read_table(out / "runs.parquet").to_pylist()
    assert rows and all(r["status"] == "ok" for r in rows), [r["error"] for r in rows]
    return report, rows


@pytest.mark.slow
def test_paper_study_shows_the_earlier_braking_with_vdt(tmp_path):
    report, rows = _study("paper", tmp_path)
    first = {r["vdt.enabled"]: r["vehicles.v5.first_brake_s"] for r in rows if r["sweep"] == "vdt"}
    assert first[True] < first[False] - 5.0
    assert "VDT makes vehicle 5 brake" in report and "gamma.png" in report


@pytest.mark.slow
def test_delay_sweep_shows_printed_thresholds_collide_and_corrected_ones_do_not(tmp_path):
    report, rows = _study("delay_sweep", tmp_path)
    emergency = [r for r in rows if r["sweep"] == "emergency"]
    assert {"automaton.emergency", "network.impairment.delay_s", "network.impairment.loss_rate"} <= set(emergency[0])
    assert all(r["collisions"] == 0 for r in emergency if r["automaton.emergency"] == "stopping")
    assert any(r["collisions"] > 0 for r in emergency if r["automaton.emergency"] == "paper")
    clean = [r for r in rows if r["sweep"] == "fixed" and r["network.impairment.delay_s"] == 0.0
             and r["network.impairment.loss_rate"] == 0.0][0]
    worst = [r for r in rows if r["sweep"] == "fixed" and r["network.impairment.delay_s"] == 1.0][0]
    assert clean["vehicles.v5.alpha_t_rmse_vs_oracle"] < worst["vehicles.v5.alpha_t_rmse_vs_oracle"]
    assert "heatmap_fixed.png" in report and "collisions in **0 of" in report


@pytest.mark.slow
def test_relay_study_reproduces_the_four_hop_worst_case_under_80_ms(tmp_path):
    report, rows = _study("relay_topology", tmp_path)
    worst = [r for r in rows if r["sweep"] == "disk" and r["platoon.spacing_m"] == 500.0
             and r["network.relay.policy"] != "none"]
    assert worst and all(r["network.leader_to_tail.hops_max"] == 4 for r in worst)
    assert all(r["network.leader_to_tail.delay_ms.max"] < 80.0 for r in worst)
    assert all(r["network.leader_to_tail.delivered_ratio"] > 0.99 for r in worst)
    assert "**holds** (4 hops, < 80 ms)" in report


@pytest.mark.slow
def test_load_study_busy_ratio_grows_with_vehicles_and_rate(tmp_path):
    _, rows = _study("load", tmp_path)
    busy = {(r["platoon.n"], r["beacon.rate_hz"]): r["network.busy_ratio_mean"] for r in rows}
    assert busy[(10, 10.0)] < busy[(40, 10.0)] < busy[(40, 20.0)]
    assert busy[(10, 10.0)] < busy[(10, 20.0)]
