"""The worked example of docs/scenarios.md as a user would run it: its shell commands, its
scenario file, `cosim run`."""
from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pyarrow.parquet as pq

DOC = Path(__file__).resolve().parents[2] / "docs" / "scenarios.md"


def test_the_scenario_file_example_runs_on_the_network_it_makes(tmp_path):
    text = DOC.read_text().split("## A worked example as a scenario file", 1)[1]
    shell = re.search(r"```sh\n(.*?)```", text, re.S).group(1)
    scenario = re.search(r"```toml\n(.*?)```", text, re.S).group(1)
    bin_dir = Path(sys.executable).parent
    done = subprocess.run(["bash", "-euo", "pipefail", "-c", shell], cwd=tmp_path, capture_output=True, text=True,
                          timeout=600, env={"PATH": f"{bin_dir}:/usr/bin:/bin", "HOME": str(tmp_path)})
    assert done.returncode == 0, done.stderr
    (tmp_path / "spider.toml").write_text(scenario.replace("duration_s = 60.0", "duration_s = 15.0"))
    run = subprocess.run([sys.executable, "-m", "cosim.cli", "run", "spider.toml", "--transport", "inproc", "--quiet",
                          "--no-plots", "--out", "runs/spider"], cwd=tmp_path, capture_output=True, text=True,
                         timeout=900)
    assert run.returncode == 0, run.stderr
    out = tmp_path / "runs" / "spider"
    config = (out / "config.toml").read_text()
    assert f'config_file = "{tmp_path / "spider.sumocfg"}"' in config and "config_file_sha256" in config
    v = pq.read_table(out / "vehicles.parquet").to_pydict()
    route = ["E1D1", "D1C1", "C1B1", "B1A1", "A1B4", "B4C4", "C4D4", "D4E4"]
    driven = list(dict.fromkeys(e for x, e in zip(v["vehicle"], v["edge"]) if x == "v1" and not e.startswith(":")))
    assert len(driven) >= 2 and driven == route[:len(driven)]  # along its route, through the junctions
    assert set(v["controller"]) == {"acc"}
    m = pq.read_table(out / "messages.parquet", columns=["kind", "vehicle", "source_vehicle"]).to_pydict()
    nodes = set(m["vehicle"])
    assert {"v1", "v2", "v3", "hub"} <= nodes and nodes - {"v1", "v2", "v3", "hub", None}  # and background ones
    assert any(k == "forwarded" and x == "hub" for k, x in zip(m["kind"], m["vehicle"]))
    t = pq.read_table(out / "traffic.parquet", columns=["vehicle", "equipped"]).to_pydict()
    assert t["vehicle"] and any(t["equipped"]) and not all(t["equipped"])
