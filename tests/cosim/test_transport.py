"""Both transports against each other with real agent processes over zenoh (no mocks)."""
from __future__ import annotations

import os
import signal
import time
from dataclasses import asdict

import msgspec
import pytest
import zenoh

from cosim import bus
from cosim import messages as wire
from cosim.transport import AgentLost, InprocTransport, ZenohTransport, group_vehicles
from vehicles import AutomatonParams, VdtParams

STEP_S = 0.1
LENGTH_M = AutomatonParams().length


def configs(n: int = 5, controller: str = "automaton", params: dict | None = None) -> list[wire.VehicleConfig]:
    """n vehicles; the leader slows from 25 to 15 m/s at 5 s so that the followers brake."""
    base = params if params is not None else {"automaton": asdict(AutomatonParams()), "vdt": asdict(VdtParams())}
    leader = {**base, "speed_schedule": [[0.0, 25.0], [5.0, 15.0]]}
    return [wire.VehicleConfig(i, f"v{i + 1}", controller, leader if i == 0 else base) for i in range(n)]


def drive(transport, steps: int, n: int = 5, spacing_m: float = 40.0, first: int = 0) -> list[bytes]:
    """A closed kinematic loop (perfect radio: every vehicle's state reaches the others 2 ms after
    each step's start); the encoded replies of each step."""
    x = [1000.0 - spacing_m * i for i in range(n)]
    v = [22.0] * n
    inbox: list[list[wire.Delivery]] = [[] for _ in range(n)]
    out = []
    for k in range(first, first + steps):
        t = k * STEP_S
        ticks = [wire.VehicleTick(i, wire.Sensing(t, x[i], v[i], x[i - 1] - x[i] - LENGTH_M if i else None,
                                                  v[i - 1] - v[i] if i else None, 0.0, f"v{i}" if i else None),
                                  inbox[i]) for i in range(n)]
        replies = transport.step(k, t, ticks)
        assert [r.vehicle for r in replies] == list(range(n))
        out.append(wire.encode(replies))
        reports = [wire.StateReport(f"v{i + 1}", k, t, x[i], v[i], None, r.u_mps2, None, None, None)
                   for i, r in enumerate(replies)]
        inbox = [[wire.Delivery(t + 0.002, 1, rep.x_m, rep, None) for j, rep in enumerate(reports) if j != i]
                 for i in range(n)]
        for i, r in enumerate(replies):
            v_next = max(v[i] + r.u_mps2 * STEP_S, 0.0)
            x[i] += 0.5 * (v[i] + v_next) * STEP_S
            v[i] = v_next
    return out


def static_step(transport, k: int, vehicles: list[int]) -> list[wire.VehicleReply]:
    return transport.step(k, k * STEP_S, [wire.VehicleTick(i, wire.Sensing(k * STEP_S, 0.0, 0.0, None, None, None,
                                                                            None), []) for i in vehicles])


def drive_from(zt: ZenohTransport, k: int, vehicles: list[int]) -> None:
    """Keep stepping (static ticks from step k on) until something raises."""
    for step in range(k, k + 10_000):
        static_step(zt, step, vehicles)


def test_group_vehicles_contiguous_chunks():
    cs = configs(5)
    assert [[c.id for c in g] for g in group_vehicles(cs, 2)] == [["v1", "v2"], ["v3", "v4"], ["v5"]]
    assert len(group_vehicles(cs, 1)) == 5
    with pytest.raises(ValueError):
        group_vehicles(cs, 0)


def test_inproc_rejects_steps_out_of_order():
    with InprocTransport(configs(2), STEP_S) as t:
        static_step(t, 3, [0, 1])
        with pytest.raises(ValueError, match="does not follow step 3"):
            static_step(t, 3, [0, 1])


@pytest.mark.parametrize("per_process", [1, 2])
def test_zenoh_and_inproc_give_identical_replies(tmp_path, per_process):
    cs = configs()
    with InprocTransport(cs, STEP_S) as inproc:
        expected = drive(inproc, 300)
    with ZenohTransport("equiv", group_vehicles(cs, per_process), tmp_path, STEP_S) as zt:
        got = drive(zt, 300)
        assert len(zt.wall_barrier_s) == 300 and zt.counters == {"duplicate_replies": 0, "late_replies": 0,
                                                               "rejected_replies": 0}
    assert got == expected
    decoded = [r for step in expected for r in msgspec.msgpack.decode(step, type=list[wire.VehicleReply])]
    assert min(r.u_mps2 for r in decoded) < -1.0 and sum(r.accepted for r in decoded) > 1000  # worth comparing
    assert [p.returncode for p in zt.processes.values()] == [0] * len(zt.processes)
    assert not zt.secret_file("a0").exists()  # the secrets are gone with the run


def test_a_vehicle_that_leaves_gets_no_more_ticks(tmp_path):
    with ZenohTransport("leave", group_vehicles(configs(3), 3), tmp_path, STEP_S) as zt:
        assert len(static_step(zt, 0, [0, 1, 2])) == 3
        assert [r.vehicle for r in static_step(zt, 1, [0, 2])] == [0, 2]


def test_killed_agent_is_named_within_2_s(tmp_path):
    with ZenohTransport("kill", group_vehicles(configs(), 2), tmp_path, STEP_S) as zt:
        drive(zt, 20)
        zt.processes["a1"].kill()
        t0 = time.monotonic()
        with pytest.raises(AgentLost) as lost:
            drive_from(zt, 20, list(range(5)))
        elapsed = time.monotonic() - t0
    assert lost.value.vehicles == ["v3", "v4"] and "v3" in str(lost.value)
    assert elapsed < 2.0, f"detected after {elapsed:.2f} s"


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


def test_hung_agent_times_out(tmp_path):
    with ZenohTransport("hang", group_vehicles(configs(), 2), tmp_path, STEP_S, reply_timeout_s=1.0) as zt:
        drive(zt, 5)
        stop_process(zt.processes["a2"].pid)
        t0 = time.monotonic()
        with pytest.raises(AgentLost, match="no reply to step 5") as lost:
            drive_from(zt, 5, list(range(5)))
        assert lost.value.vehicles == ["v5"] and time.monotonic() - t0 < 2.0
    assert zt.processes["a2"].returncode == -signal.SIGKILL  # close() killed the straggler


def test_two_runs_on_one_router_do_not_interfere(tmp_path):
    """Same agent names and vehicles, different runs and traffic, through one zenoh router."""
    port = _free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    with zenoh.open(bus.zenoh_config(listen=endpoint, mode="router")):
        runs = {"runA": 40.0, "runB": 25.0}
        expected = {}
        for name, spacing in runs.items():
            with InprocTransport(configs(), STEP_S) as inproc:
                expected[name] = drive(inproc, 100, spacing_m=spacing)
        with (ZenohTransport("runA", group_vehicles(configs(), 2), tmp_path / "a", STEP_S, endpoint=endpoint) as a,
              ZenohTransport("runB", group_vehicles(configs(), 2), tmp_path / "b", STEP_S, endpoint=endpoint) as b):
            got = {"runA": drive(a, 100, spacing_m=40.0), "runB": drive(b, 100, spacing_m=25.0)}
            assert a.counters["rejected_replies"] == b.counters["rejected_replies"] == 0
    assert got == expected and expected["runA"] != expected["runB"]


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_agent_failing_at_start_is_named(tmp_path):
    bad = configs(3)
    bad[2] = wire.VehicleConfig(2, "v3", "automaton", {"vdt": {}})  # no automaton table
    zt = ZenohTransport("crash", [bad[:2], [bad[2]]], tmp_path, STEP_S)
    with pytest.raises(AgentLost, match="exited with status 1: .*vehicle v3") as lost:
        with zt:
            pass
    assert lost.value.vehicles == ["v3"]
    assert all(p.poll() is not None for p in zt.processes.values())  # no agent left behind


def test_agent_whose_controller_raises_mid_run_is_named_with_the_error(tmp_path):
    cs = [wire.VehicleConfig(i, f"v{i + 1}", "tests.cosim.controllers:RaisesAt", {"step": 5 if i == 2 else 10**9})
          for i in range(4)]
    with ZenohTransport("raise", group_vehicles(cs, 2), tmp_path, STEP_S) as zt:
        for k in range(5):
            static_step(zt, k, list(range(4)))
        t0 = time.monotonic()
        with pytest.raises(AgentLost, match=r"exited with status 1: .*vehicle v3: controller .* raised ZeroDivisionError"):
            static_step(zt, 5, list(range(4)))
        assert time.monotonic() - t0 < 2.0


def test_inproc_names_the_vehicle_whose_controller_raises():
    from cosim.host import ControllerError

    cs = [wire.VehicleConfig(0, "v1", "tests.cosim.controllers:RaisesAt", {"step": 1})]
    with InprocTransport(cs, STEP_S) as t:
        static_step(t, 0, [0])
        with pytest.raises(ControllerError, match="vehicle v1: controller tests.cosim.controllers:RaisesAt raised"):
            static_step(t, 1, [0])
