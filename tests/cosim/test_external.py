"""External agents: a vehicle whose agent someone else starts (here the reference agent, started
by the test when the run says it waits), and application messages between two agents."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pyarrow.parquet as pq

from cosim import results
from tests.cosim.test_protocol_security import same_traces, waiting_line


def run_with_external(out: Path, scenario: str, vehicle: str, *extra: str) -> subprocess.CompletedProcess:
    """``cosim run`` with ``vehicle`` external; its reference agent started on the waiting line."""
    run = subprocess.Popen([sys.executable, "-m", "cosim.cli", "run", scenario, "--quiet", "--no-plots", "--out",
                            str(out), "--external", vehicle, *extra], stdout=subprocess.PIPE,
                           stderr=subprocess.PIPE, text=True)
    line = waiting_line(run)
    assert line["vehicle"] == vehicle and line["endpoint"].startswith("tcp/127.0.0.1:")
    agent = subprocess.Popen([sys.executable, "-m", "cosim.agent", "--vehicle", vehicle, "--secret-file",
                              line["secret_file"]], stderr=subprocess.PIPE, text=True)
    out_text, err = run.communicate(timeout=600)
    agent_err = agent.communicate(timeout=60)[1]
    assert agent.returncode == 0, agent_err
    assert not Path(line["secret_file"]).exists()  # removed with the run
    return subprocess.CompletedProcess(run.args, run.returncode, out_text, err)


def test_an_external_reference_agent_gives_the_traces_of_the_built_in_one(tmp_path):
    settings = ["--set", "run.duration_s=20"]
    done = run_with_external(tmp_path / "ext", "paper", "v5", *settings)
    assert done.returncode == 0, done.stderr
    builtin = subprocess.run([sys.executable, "-m", "cosim.cli", "run", "paper", "--quiet", "--no-plots", "--out",
                              str(tmp_path / "builtin"), *settings], capture_output=True, text=True, timeout=600)
    assert builtin.returncode == 0, builtin.stderr
    same_traces(tmp_path / "ext", tmp_path / "builtin")


def test_an_external_vehicle_nobody_starts_fails_naming_it(tmp_path):
    done = subprocess.run([sys.executable, "-m", "cosim.cli", "run", "paper", "--quiet", "--no-plots", "--out",
                           str(tmp_path / "run"), "--external", "v4,v5", "--set", "transport.join_timeout_s=2"],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 1 and "Traceback" not in done.stderr
    assert "no external agent joined for vehicle(s) v4, v5 within 2 s" in results.read_summary(tmp_path / "run")["error"]


def test_application_messages_go_end_to_end_between_two_agents(tmp_path):
    scenario = tmp_path / "join.toml"
    scenario.write_text(f'''name = "join"
[run]
duration_s = 6.0
[road]
length_m = 3000.0
[[vehicles]]
id = "v1"
x_m = 1500.0
v_mps = 20.0
controller = "tests.cosim.controllers:JoinLeader"
[[vehicles]]
id = "v2"
gap_m = 60.0
v_mps = 20.0
controller = "tests.cosim.controllers:JoinFollower"
[controllers."tests.cosim.controllers:JoinFollower"]
after_mps2 = 0.5
''')
    done = run_with_external(tmp_path / "run", str(scenario), "v2")
    assert done.returncode == 0, done.stderr
    v = pq.read_table(tmp_path / "run" / "vehicles.parquet").to_pydict()
    follower = [(t, u) for t, vid, u in zip(v["t_s"], v["vehicle"], v["u_mps2"]) if vid == "v2"]
    welcomed = [t for t, u in follower if u == 0.5]
    assert welcomed and 0.0 < welcomed[0] < 1.0  # asked at t = 0, answered, let in within the first second
    assert all(u == 0.5 for t, u in follower if t >= welcomed[0])
