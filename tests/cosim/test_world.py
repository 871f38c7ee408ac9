"""Co-simulations beyond one lane: background traffic that cuts in and beacons, RSUs that relay,
vehicles that depart late and arrive early, a platoon that keeps its lane (real SUMO, real
network model, real Parquet)."""
from __future__ import annotations

import pyarrow.parquet as pq
import pytest

from cosim import scenario as sc
from cosim.orchestrator import run


def write(tmp_path, text: str):
    path = tmp_path / "s.toml"
    path.write_text(text)
    return path


def rows(folder, name, columns=None) -> dict:
    return pq.read_table(folder / f"{name}.parquet", columns=columns).to_pydict()


@pytest.fixture(scope="module")
def highway(tmp_path_factory):
    """highway_platoon, 40 s: ramp traffic merges into the platoon's lane."""
    out = tmp_path_factory.mktemp("hw") / "run"
    summary = run(sc.load("highway_platoon", ["transport.kind=inproc", "run.duration_s=40"]), out, quiet=True)
    assert summary["status"] == "ok", summary.get("error")
    return out, summary


def test_the_platoon_keeps_its_lane_and_senses_background_vehicles(highway):
    out, _ = highway
    v = rows(out, "vehicles", ["vehicle", "lane", "edge", "leader", "t_s"])
    platoon = {f"v{i}" for i in range(1, 9)}
    for vid in platoon:  # lane 0 of the carriageway is lane 1 where the acceleration lane runs beside it
        lanes = {(e, lane) for x, e, lane in zip(v["vehicle"], v["edge"], v["lane"]) if x == vid}
        assert {lane - (e in ("merge", "diverge")) for e, lane in lanes} == {0}, (vid, lanes)
    foreign = [(t, x, lead) for t, x, lead in zip(v["t_s"], v["vehicle"], v["leader"])
               if x in platoon and lead is not None and lead not in platoon]
    assert foreign, "no background vehicle ever came between platoon vehicles"


def test_a_follower_brakes_when_a_background_vehicle_cuts_in(highway):
    out, _ = highway
    v = rows(out, "vehicles", ["vehicle", "leader", "t_s", "u_mps2", "gap_m"])
    by = {}
    for t, x, lead, u, gap in zip(v["t_s"], v["vehicle"], v["leader"], v["u_mps2"], v["gap_m"]):
        by.setdefault(x, []).append((t, lead, u, gap))
    reacted = []
    for vid, series in by.items():
        for (t0, lead0, _, _), (t1, lead1, u1, gap1) in zip(series, series[1:]):
            if lead1 is not None and lead1 != lead0 and not lead1.startswith("v") and gap1 is not None:
                later = [u for t, lead, u, _ in series if t1 <= t <= t1 + 3.0 and lead == lead1]
                reacted.append((vid, t1, gap1, min(later)))
    assert reacted, "no cut-in in front of a platoon vehicle"
    assert any(u < 0 for *_, u in reacted), reacted  # the automaton brakes behind the vehicle that cut in


def test_equipped_background_vehicles_beacon_into_the_same_network(highway):
    out, summary = highway
    t = rows(out, "traffic", ["vehicle", "equipped", "t_s"])
    equipped = {x for x, e in zip(t["vehicle"], t["equipped"]) if e}
    assert equipped and len(equipped) < len(set(t["vehicle"]))  # a share of them
    share = len(equipped) / len(set(t["vehicle"]))
    assert 0.15 < share < 0.45  # v2x_share 0.3
    m = rows(out, "messages", ["kind", "source_vehicle", "vehicle"])
    sources = {s for k, s in zip(m["kind"], m["source_vehicle"]) if k == "generated"}
    assert len(equipped & sources) >= 0.9 * len(equipped)  # (one that departs in the last step may not yet)
    heard = {s for k, s, x in zip(m["kind"], m["source_vehicle"], m["vehicle"])
             if k == "handed_over" and s in equipped and x.startswith("v")}
    assert heard, "no controlled vehicle heard an equipped background vehicle"
    assert not (sources - equipped - {f"v{i}" for i in range(1, 9)})  # unequipped ones never send


def test_an_rsu_relays_to_a_vehicle_out_of_direct_range(tmp_path):
    text = '''name = "rsu"
[run]
duration_s = 3.0
[road]
length_m = 5000.0
[transport]
kind = "inproc"
[network.propagation]
model = "disk"
range_m = 750.0
[network.relay]
policy = "flooding"
[[vehicles]]
id = "v1"
x_m = 3000.0
v_mps = 0.0
[[vehicles]]
id = "v2"
x_m = 1800.0
v_mps = 0.0
'''
    plain = run(sc.load(write(tmp_path, text)), tmp_path / "plain", quiet=True)
    assert plain["status"] == "ok"
    with_rsu = run(sc.load(write(tmp_path, text + '[[rsus]]\nid = "rsu1"\nx_m = 2400.0\ny_m = 10.0\n')),
                   tmp_path / "rsu", quiet=True)
    assert with_rsu["status"] == "ok"
    heard = lambda folder: [(h, s) for k, s, x, h in zip(*rows(folder, "messages", ["kind", "source_vehicle", "vehicle", "hops"]).values())  # noqa: E731
                            if k == "delivered" and s == "v1" and x == "v2"]
    assert not heard(tmp_path / "plain")  # 1200 m apart, 750 m range: never directly
    got = heard(tmp_path / "rsu")
    assert got and all(h == 2 for h, _ in got)  # through the RSU, one relay
    m = rows(tmp_path / "rsu", "messages", ["kind", "vehicle"])
    assert any(k == "forwarded" and x == "rsu1" for k, x in zip(m["kind"], m["vehicle"]))


def test_a_vehicle_that_departs_late_and_one_that_leaves_the_road(tmp_path):
    text = '''name = "comings"
[run]
duration_s = 12.0
[road]
length_m = 1200.0
[transport]
kind = "inproc"
[[vehicles]]
id = "v1"
x_m = 1000.0
v_mps = 30.0
[[vehicles]]
id = "v2"
x_m = 100.0
v_mps = 20.0
[[vehicles]]
id = "v3"
x_m = 10.0
v_mps = 20.0
depart_s = 4.0
'''
    summary = run(sc.load(write(tmp_path, text)), tmp_path / "run", quiet=True)
    assert summary["status"] == "ok", summary.get("error")
    v = rows(tmp_path / "run", "vehicles", ["vehicle", "t_s", "x_m"])
    times = {vid: [t for t, x in zip(v["t_s"], v["vehicle"]) if x == vid] for vid in ("v1", "v2", "v3")}
    arrived = summary["vehicles"]["v1"]["arrived_s"]
    assert arrived is not None and 5.0 < arrived < 8.0  # 200 m to the road's end at 30+ m/s
    assert max(times["v1"]) < arrived and all(x is not None for x in v["x_m"])  # rows end, never NaN
    assert min(times["v3"]) == pytest.approx(4.0) and summary["vehicles"]["v3"]["arrived_s"] is None
    m = rows(tmp_path / "run", "messages", ["kind", "source_vehicle", "time_s"])
    v3_sent = [t for k, s, t in zip(m["kind"], m["source_vehicle"], m["time_s"]) if k == "generated" and s == "v3"]
    assert v3_sent and min(v3_sent) >= 4.0  # its node joined when it departed
    v1_sent = [t for k, s, t in zip(m["kind"], m["source_vehicle"], m["time_s"]) if k == "generated" and s == "v1"]
    assert max(v1_sent) < arrived + 0.1  # and v1's left when it arrived
