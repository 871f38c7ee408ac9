"""What a run writes beside its traces: frames.pcap read by Wireshark's dissector (tshark), the
input files of the user's SUMO network recorded by content, the trace levels."""
from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from cosim import results
from cosim import scenario as sc
from cosim.orchestrator import run
from tests.cosim.controllers import JOIN_PSID

TSHARK = shutil.which("tshark")


def tshark(pcap: Path, fields: list[str], display: str = "wsmp") -> list[list[str]]:
    done = subprocess.run([TSHARK, "-r", str(pcap), "-Y", display, "-T", "fields", *sum((["-e", f] for f in fields), [])],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    return [line.split("\t") for line in done.stdout.splitlines()]


JOIN = '''name = "join"
[run]
duration_s = 4.0
[road]
length_m = 3000.0
[transport]
kind = "inproc"
[trace]
pcap = true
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
'''


@pytest.mark.skipif(TSHARK is None, reason="tshark (Debian package tshark) is not installed")
def test_every_transmission_is_a_wsmp_packet_with_its_psid_in_frames_pcap(tmp_path):
    path = tmp_path / "join.toml"
    path.write_text(JOIN)
    summary = run(sc.load(path), tmp_path / "run", quiet=True)
    assert summary["status"] == "ok"
    m = pq.read_table(tmp_path / "run" / "messages.parquet").to_pydict()
    sent = sorted((round(t, 9), n, p) for k, t, n, p in zip(m["kind"], m["time_s"], m["node"], m["psid"]) if k == "tx_start")
    packets = tshark(tmp_path / "run" / "frames.pcap", ["frame.time_epoch", "wlan.sa", "wsmp.psid"])
    got = sorted((round(float(t), 9), int(sa.replace(":", "")[4:], 16), int(psid, 16)) for t, sa, psid in packets)
    assert len(got) == len(sent) > 50
    assert got == sent  # the same transmissions: time, sender, PSID
    assert JOIN_PSID in {p for *_, p in got} and 0x20 in {p for *_, p in got}  # application messages and beacons
    assert len(tshark(tmp_path / "run" / "frames.pcap", ["frame.number"], display="frame")) == len(sent)
    app = [(c, s) for k, p, c, s in zip(m["kind"], m["psid"], m["msg_class"], m["source_vehicle"])
           if k == "delivered" and p == JOIN_PSID]
    assert app and {c for c, _ in app} == {"traffic_efficiency"} and {s for _, s in app} == {"v1", "v2"}


def _grid_network(folder: Path) -> Path:
    import sumo

    net = folder / "grid.net.xml"
    done = subprocess.run([str(Path(sumo.SUMO_HOME) / "bin" / "netgenerate"), "--grid", "--grid.number", "3",
                           "--grid.length", "200", "-o", str(net)], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    return net


def test_a_changed_input_file_is_refused_on_rerun_unless_allowed(tmp_path):
    inputs = tmp_path / "inputs"
    inputs.mkdir()
    net = _grid_network(inputs)
    (inputs / "s.toml").write_text('[run]\nduration_s = 2.0\n[road]\nkind = "sumo"\nnet_file = "grid.net.xml"\n'
                                   '[transport]\nkind = "inproc"\n[[vehicles]]\nid = "v1"\nroute = ["A0A1", "A1A2"]\n'
                                   'depart_pos_m = 10.0\nv_mps = 5.0\n')
    first = subprocess.run([sys.executable, "-m", "cosim.cli", "run", str(inputs / "s.toml"), "--quiet", "--no-plots",
                            "--out", str(tmp_path / "a")], capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert first.returncode == 0, first.stderr
    config = (tmp_path / "a" / "config.toml").read_text()
    assert f'net_file = "{net}"' in config and "net_file_sha256" in config
    again = lambda *extra: subprocess.run(  # noqa: E731
        [sys.executable, "-m", "cosim.cli", "run", str(tmp_path / "a" / "config.toml"), "--quiet", "--no-plots",
         "--out", str(tmp_path / "b"), "--overwrite", *extra], capture_output=True, text=True, timeout=300)
    assert again().returncode == 0  # the same inputs: it reruns
    with open(net, "a") as f:
        f.write("<!-- changed -->\n")
    refused = again()
    assert refused.returncode == 2 and "Traceback" not in refused.stderr
    assert "road.net_file" in refused.stderr and "changed" in refused.stderr and "--allow-changed-inputs" in refused.stderr
    assert again("--allow-changed-inputs").returncode == 0


@pytest.mark.parametrize("level", ["deliveries", "summary"])
def test_trace_levels_keep_the_counts_and_drop_rows(tmp_path, level):
    full = run(sc.load("paper", ["run.duration_s=5", "transport.kind=inproc"]), tmp_path / "events", quiet=True)
    lean = run(sc.load("paper", ["run.duration_s=5", "transport.kind=inproc", f"trace.level={level}"]),
               tmp_path / level, quiet=True)
    assert full["status"] == lean["status"] == "ok"
    for key in ("generated", "delivered", "budget_violations", "duplicates_suppressed", "own_echo_dropped",
                "transmissions", "forwarded"):
        assert lean["network"][key] == full["network"][key], key
    assert lean["network"]["delay_ms"]["p50"] == pytest.approx(full["network"]["delay_ms"]["p50"], rel=1e-5)
    kinds = set(results.read_table(tmp_path / level, "messages").column("kind").to_pylist())
    if level == "summary":
        assert kinds == set()
    else:
        assert "tx_start" not in kinds and {"generated", "delivered", "handed_over"} <= kinds
    assert results.read_table(tmp_path / level, "vehicles").equals(results.read_table(tmp_path / "events", "vehicles"))
