"""Both transports against each other with real agent processes over zenoh (no mocks)."""
from __future__ import annotations

import os
import signal
import time

import pytest
import zenoh

from cosim import bus
from cosim.host import BeaconConfig, HostConfig, SpeedSchedule
from cosim.messages import Delivery, Report, Sense, Tick, decode_replies, encode
from cosim.transport import AgentLost, InprocTransport, ZenohTransport, group_vehicles
from vehicles import AutomatonParams, VdtParams

STEP_S = 0.1
LENGTH_M = AutomatonParams().length


def entries(n: int = 5, seed: int = 7) -> list:
    """n vehicles; the leader slows from 25 to 15 m/s at 5 s so that the followers brake."""
    base = HostConfig(AutomatonParams(), VdtParams(), STEP_S, BeaconConfig(jitter_s=0.01), seed)
    leader = HostConfig(base.params, base.vdt, STEP_S, base.beacon, seed,
                        SpeedSchedule((0.0, 5.0), (25.0, 15.0)))
    return [(f"v{i + 1}", i, leader if i == 0 else base) for i in range(n)]


def drive(transport, steps: int, n: int = 5, spacing_m: float = 40.0) -> list[bytes]:
    """A closed kinematic loop (perfect radio: every beacon delivered 2 ms after generation);
    the encoded replies of each step."""
    ids = [f"v{i + 1}" for i in range(n)]
    x = [1000.0 - spacing_m * i for i in range(n)]
    v = [22.0] * n
    inbox: dict[str, list[Delivery]] = {vid: [] for vid in ids}
    out = []
    for k in range(steps):
        t = k * STEP_S
        truth = [Report(vid, k, t, x[i], v[i]) for i, vid in enumerate(ids)]
        ticks = [Tick(k, vid, Sense(t, x[i], v[i],
                                    x[i - 1] - x[i] - LENGTH_M if i else None,
                                    v[i - 1] - v[i] if i else None), inbox[vid], truth)
                 for i, vid in enumerate(ids)]
        replies = transport.step(ticks)
        assert [r.vehicle for r in replies] == ids and all(r.step == k for r in replies)
        out.append(encode(replies))
        sent = [(r.vehicle, b.report) for r in replies for b in r.beacons]
        inbox = {vid: [Delivery(rep, rep.t_gen_s + 0.002) for src, rep in sent if src != vid]
                 for vid in ids}
        for i, r in enumerate(replies):
            v_next = max(v[i] + r.u_mps2 * STEP_S, 0.0)
            x[i] += 0.5 * (v[i] + v_next) * STEP_S
            v[i] = v_next
    return out


def test_group_vehicles_contiguous_chunks():
    es = entries(5)
    assert [[v for v, _, _ in g] for g in group_vehicles(es, 2)] == [["v1", "v2"], ["v3", "v4"], ["v5"]]
    assert len(group_vehicles(es, 1)) == 5
    with pytest.raises(ValueError):
        group_vehicles(es, 0)


def test_inproc_rejects_wrong_ticks():
    with InprocTransport(entries(2)) as t:
        tick = Tick(0, "v1", Sense(0.0, 0.0, 0.0, None, None), [], [])
        with pytest.raises(ValueError, match="one tick per vehicle"):
            t.step([tick])


@pytest.mark.parametrize("per_process", [1, 2])
def test_zenoh_and_inproc_give_identical_replies(tmp_path, per_process):
    es = entries()
    with InprocTransport(es) as inproc:
        expected = drive(inproc, 300)
    with ZenohTransport("equiv", group_vehicles(es, per_process), tmp_path) as zt:
        got = drive(zt, 300)
        assert len(zt.wall_barrier_s) == 300 and zt.dropped_replies == 0
    assert got == expected
    replies = [r for step in expected for r in decode_replies(step)]  # a run worth comparing:
    assert min(r.u_mps2 for r in replies) < -1.0 and sum(r.accepted for r in replies) > 1000
    assert [p.returncode for p in zt.processes.values()] == [0] * len(zt.agents)


def test_killed_agent_is_named_within_2_s(tmp_path):
    with ZenohTransport("kill", group_vehicles(entries(), 2), tmp_path) as zt:
        drive(zt, 20)
        zt.processes["a1"].kill()
        t0 = time.monotonic()
        with pytest.raises(AgentLost) as lost:
            drive_from(zt, 20)
        elapsed = time.monotonic() - t0
    assert lost.value.vehicles == ["v3", "v4"] and "v3" in str(lost.value)
    print(f"killed agent detected after {elapsed * 1e3:.0f} ms: {lost.value}")
    assert elapsed < 2.0, f"detected after {elapsed:.2f} s"


def test_hung_agent_times_out(tmp_path):
    with ZenohTransport("hang", group_vehicles(entries(), 2), tmp_path, reply_timeout_s=1.0) as zt:
        drive(zt, 5)
        stop_process(zt.processes["a2"].pid)
        t0 = time.monotonic()
        with pytest.raises(AgentLost, match="no reply to step 5") as lost:
            drive_from(zt, 5)
        assert lost.value.vehicles == ["v5"] and time.monotonic() - t0 < 2.0
    assert zt.processes["a2"].returncode == -signal.SIGKILL  # close() killed the straggler


def stop_process(pid: int) -> None:
    """SIGSTOP, and wait until every thread of the process is stopped (a signal is asynchronous:
    a thread running at that moment could still answer the next tick)."""
    os.kill(pid, signal.SIGSTOP)
    deadline = time.monotonic() + 5.0
    while time.monotonic() < deadline:
        states = [open(f"/proc/{pid}/task/{tid}/stat").read().rsplit(")", 1)[1].split()[0]
                  for tid in os.listdir(f"/proc/{pid}/task")]
        if all(st in "tT" for st in states):
            return
        time.sleep(0.001)
    raise AssertionError(f"process {pid} did not stop")


def drive_from(zt: ZenohTransport, k: int) -> None:
    """Keep stepping (static ticks from step k on) until something raises."""
    for step in range(k, k + 10_000):
        zt.step([Tick(step, v, Sense(step * STEP_S, 0.0, 0.0, None, None), [], [])
                 for vs in zt.agents.values() for v in vs])


def test_two_runs_on_one_router_do_not_interfere(tmp_path):
    """Same agent names and vehicles, different run ids and traffic, through one zenoh router."""
    endpoint = f"tcp/127.0.0.1:{bus.free_port()}"
    with zenoh.open(bus.zenoh_config(listen=endpoint, mode="router")):
        runs = {name: (spacing, entries(seed=seed)) for name, spacing, seed in
                (("runA", 40.0, 1), ("runB", 25.0, 2))}
        expected = {}
        for name, (spacing, es) in runs.items():
            with InprocTransport(es) as inproc:
                expected[name] = drive(inproc, 100, spacing_m=spacing)
        with (ZenohTransport("runA", group_vehicles(runs["runA"][1], 2), tmp_path / "a",
                             endpoint=endpoint) as a,
              ZenohTransport("runB", group_vehicles(runs["runB"][1], 2), tmp_path / "b",
                             endpoint=endpoint) as b):
            got = {"runA": drive(a, 100, spacing_m=40.0), "runB": drive(b, 100, spacing_m=25.0)}
            assert a.dropped_replies == b.dropped_replies == 0
    assert got == expected and expected["runA"] != expected["runB"]


def test_agent_crashing_at_start_is_named(tmp_path):
    bad = HostConfig(AutomatonParams(), VdtParams(), -0.1, BeaconConfig(), 0)  # step_s < 0
    es = entries(3)
    zt = ZenohTransport("crash", [es[:2], [("v3", 2, bad)]], tmp_path)
    with pytest.raises(AgentLost, match="exited with status 1: ValueError") as lost:
        with zt:
            pass
    assert lost.value.vehicles == ["v3"]
    assert zt.processes["a0"].poll() is not None  # no agent left behind


def test_agent_whose_controller_raises_mid_run_exits_and_is_named_with_the_error(tmp_path):
    with ZenohTransport("raise", group_vehicles(entries(), 2), tmp_path) as zt:
        drive(zt, 5)
        broken = Sense(0.5, 0.0, 20.0, 10.0, None)  # a gap without its rate: the controller raises
        ticks = [Tick(5, v, broken if v == "v3" else Sense(0.5, 0.0, 20.0, None, None), [], [])
                 for vs in zt.agents.values() for v in vs]
        t0 = time.monotonic()
        with pytest.raises(AgentLost, match=r"exited with status 1: TypeError") as lost:
            zt.step(ticks)
        assert time.monotonic() - t0 < 2.0
    assert lost.value.vehicles == ["v3", "v4"]
