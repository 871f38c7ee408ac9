"""Bad input and a hostile environment: one line naming what is wrong, exit status 2, no
traceback, and no folder left that looks like a result."""
from __future__ import annotations

import resource
import subprocess
import sys
import time
from pathlib import Path

import pytest

PAPER_SHORT = ["paper", "--set", "run.duration_s=1", "--transport", "inproc"]


def cosim(tmp_path: Path, *args: str, preexec=None, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "cosim.cli", *args], capture_output=True, text=True,
                          timeout=timeout, cwd=tmp_path, preexec_fn=preexec)


def scenario_file(tmp_path: Path, text: str) -> str:
    path = tmp_path / "s.toml"
    path.write_text(text)
    return str(path)


VEHICLE = '[[vehicles]]\nid = "{id}"\nx_m = 100.0\nv_mps = 10.0\n'
CASES = {
    "seed beyond SUMO's range": (lambda p: ["run", *PAPER_SHORT, "--seed", "3000000000"], "run.seed = 3000000000"),
    "negative seed": (lambda p: ["run", *PAPER_SHORT, "--seed", "-1"], "run.seed = -1"),
    "vehicle id with a space and a star": (
        lambda p: ["run", scenario_file(p, VEHICLE.format(id="v 1*"))], "vehicles[0].id = 'v 1*'"),
    "scenario name with a star": (
        lambda p: ["run", scenario_file(p, 'name = "a*b"\n' + VEHICLE.format(id="v1"))], "name = 'a*b'"),
    "scenario name with a hash": (
        lambda p: ["run", scenario_file(p, 'name = "a#b"\n' + VEHICLE.format(id="v1"))], "name = 'a#b'"),
    "scenario name that is an absolute path": (
        lambda p: ["run", scenario_file(p, 'name = "/etc/x"\n' + VEHICLE.format(id="v1"))], "name = '/etc/x'"),
    "endpoint garbage": (
        lambda p: ["run", *PAPER_SHORT[:3], "--set", 'transport.endpoint="tcp/nowhere"'], "transport.endpoint"),
    "endpoint nobody answers": (
        lambda p: ["run", *PAPER_SHORT[:3], "--set", 'transport.endpoint="tcp/127.0.0.1:1"'],
        "no zenoh router answers there"),
    "a million vehicles": (
        lambda p: ["run", "relay_line", "--set", "platoon.n=1000000"], "road.length_m"),
    "non-finite distances": (lambda p: ["netexp", "pdr", "--config", scenario_file(p, ""), "--distances", "nan,inf",
                                        "--out", "x"], "finite distances"),
    "infinite timeout": (lambda p: ["run", *PAPER_SHORT, "--set", "transport.reply_timeout_s=inf"],
                         "transport.reply_timeout_s"),
    "an unknown external vehicle": (lambda p: ["run", *PAPER_SHORT[:3], "--external", "v9"], "--external = 'v9'"),
    "a controller that cannot be imported": (
        lambda p: ["run", scenario_file(p, VEHICLE.format(id="v1") + 'controller = "nowhere.at_all:Nothing"\n')],
        "cannot import it"),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_bad_input_is_one_line_exit_2_and_no_result(tmp_path, case):
    make_args, expected = CASES[case]
    t0 = time.monotonic()
    done = cosim(tmp_path, *make_args(tmp_path))
    assert done.returncode == 2, (done.returncode, done.stderr)
    assert "Traceback" not in done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and expected in lines[0], done.stderr
    assert not (tmp_path / "runs").exists() and not (tmp_path / "x").exists()
    assert time.monotonic() - t0 < 120, "validation took too long"


def test_too_few_file_descriptors_for_the_agents_is_one_line_with_the_hint(tmp_path):
    def limit():
        resource.setrlimit(resource.RLIMIT_NOFILE, (256, 256))

    done = cosim(tmp_path, "run", "long_road", "--transport", "zenoh", "--set", "transport.agents_per_process=1",
                 "--set", "run.duration_s=1", preexec=limit)
    assert done.returncode == 2 and "Traceback" not in done.stderr, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and "ulimit -n" in lines[0] and "agents_per_process" in lines[0]
    assert not (tmp_path / "runs").exists()
