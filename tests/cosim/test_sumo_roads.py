"""SUMO adapter on multi-lane roads: the built-in highway and grid, and networks the tests build
with netconvert (a bent two-lane road) and netgenerate (a spider), as a user brings them."""
import math
import subprocess
from pathlib import Path

import libsumo
import numpy as np
import pytest

from cosim import roads
from cosim.sumo import Road, Simulation, Traffic, VehicleStart, VehicleType
from cosim.sumo_files import write_xml

VT = VehicleType(length_m=4.5, min_gap_m=2.0, a_max_mps2=5.0, v_max_mps=36.0)


def follow(truth, headway_s: float = 1.2, standstill_m: float = 4.0) -> np.ndarray:
    """A simple gap law for the controlled vehicles (free road: hold the speed)."""
    u = 0.2 * (truth.gap_m - standstill_m - headway_s * truth.v_mps) + 0.7 * truth.rel_speed_mps
    return np.nan_to_num(np.clip(u, -5.0, 1.5))


def bent_road(folder: Path) -> Path:
    """Two lanes east for 800 m, a quarter circle of radius 200 m to the north, 800 m north:
    edges s1, bend, s2 (with internal junction lanes, as netconvert makes them by default)."""
    folder.mkdir(parents=True, exist_ok=True)
    arc = [(800 + 200 * math.sin(a), 200 - 200 * math.cos(a)) for a in np.linspace(0, math.pi / 2, 17)]
    write_xml(folder / "b.nod.xml", "nodes", [("node", {"id": n, "x": f"{x}", "y": f"{y}"}) for n, x, y in
                                               (("a", 0, 0), ("b", 800, 0), ("c", 1000, 200), ("d", 1000, 1000))])
    write_xml(folder / "b.edg.xml", "edges", [
        ("edge", {"id": "s1", "from": "a", "to": "b", "numLanes": "2", "speed": "30"}),
        ("edge", {"id": "bend", "from": "b", "to": "c", "numLanes": "2", "speed": "30",
                  "shape": " ".join(f"{x:.3f},{y:.3f}" for x, y in arc)}),
        ("edge", {"id": "s2", "from": "c", "to": "d", "numLanes": "2", "speed": "30"})])
    net = folder / "bent.net.xml"
    subprocess.run([roads.binary_path("netconvert"), "-n", "b.nod.xml", "-e", "b.edg.xml", "-o", net.name,
                    "--no-turnarounds"], cwd=folder, check=True, capture_output=True)
    return net


def spider(folder: Path) -> Path:
    """netgenerate's spider: 5 arms, 3 circles 100 m apart, 2 lanes."""
    folder.mkdir(parents=True, exist_ok=True)
    net = folder / "spider.net.xml"
    subprocess.run([roads.binary_path("netgenerate"), "--spider", "--spider.arm-number", "5",
                    "--spider.circle-number", "3", "--spider.space-radius", "100", "--default.lanenumber", "2",
                    "--no-warnings", "-o", str(net)], check=True, capture_output=True)
    return net


def _same_lane_gaps(sim, t):
    """(follower, leader) index pairs of controlled vehicles where the leader is controlled."""
    return [(i, sim.ids.index(t.leader[i])) for i in range(len(sim.ids)) if t.leader[i] in sim.ids]


def test_highway_edges_lanes_and_positions_along_the_carriageway(tmp_path):
    starts = [VehicleStart("a", 1000.0, 30.0), VehicleStart("b", 2100.0, 30.0, lane=1),
              VehicleStart("c", 3000.0, 30.0, lane=2), VehicleStart("d", 3900.0, 30.0, lane=1),
              VehicleStart("e", 5000.0, 30.0), VehicleStart("f", 1990.0, 30.0, lane=1)]
    with Simulation(tmp_path, Road("highway", 6000.0, lanes=3), VT, starts, 0.1) as sim:
        t = sim.truth()
        assert t.edge == ["main0", "merge", "main1", "diverge", "main2", "main0"]
        assert t.x_m.tolist() == [1000.0, 2100.0, 3000.0, 3900.0, 5000.0, 1990.0]
        assert sim.frames == [0] * 6  # all on the carriageway's route
        # lanes 3.2 m wide to the right of y = 0; on merge and diverge lane 0 is the auxiliary lane
        np.testing.assert_allclose(t.pos_y_m, [-8.0, -8.0, -1.6, -8.0, -8.0, -4.8], atol=1e-6)
        np.testing.assert_allclose(t.pos_x_m, t.x_m, atol=4.0)
        x = [t.x_m[5]]
        for _ in range(50):  # f crosses from main0 (lane 1) into merge (lane 2), x_m goes on
            sim.step(np.zeros(6))
            x.append(sim.truth().x_m[5])
        t = sim.truth()
        assert t.edge[5] == "merge" and t.lane[5] == 2
        np.testing.assert_allclose(np.diff(x), 3.0, atol=1e-9)
        own = sim.along(5, t.edge_code[5:6], [libsumo.vehicle.getLanePosition("f")])
        assert own[0] == pytest.approx(t.x_m[5], abs=1e-9)


def test_a_vehicle_from_the_on_ramp_merges_with_sumo_lane_changes(tmp_path):
    ramp = ("onramp", "merge", "main1", "diverge", "main2")
    starts = [VehicleStart("r", v_mps=20.0, route=ramp, depart_pos_m=100.0, lane_change="sumo")]
    with Simulation(tmp_path, Road("highway", 6000.0, lanes=2), VT, starts, 0.1) as sim:
        seen = set()
        for _ in range(400):
            sim.step(np.array([1.0]))
            t = sim.truth()
            seen.add((t.edge[0], int(t.lane[0])))
        assert ("main1", 0) in seen and sim.truth().present[0]  # it left the acceleration lane
        assert sim.frames == [0] and sim.truth().x_m[0] > 300.0  # x_m from the ramp's start


def test_a_platoon_keeps_its_lane_among_traffic_and_its_gaps_are_getleaders(tmp_path):
    """Three lanes with SUMO traffic changing lanes around a platoon in the middle lane: with
    lane_change = "off" it never leaves lane 1, and each gap is getLeader's (+ minGap) and, with
    the leader in the platoon, the difference of the positions minus the length."""
    platoon = [VehicleStart(f"p{i}", 1500.0 - 30.0 * i, 25.0, lane=1) for i in range(5)]
    traffic = Traffic(flow_vph=2400.0, fill_veh_per_km=30.0, until_s=60.0)
    with Simulation(tmp_path, Road("straight", 4000.0, lanes=3), VT, platoon, 0.1, seed=4, traffic=traffic) as sim:
        background_lanes = set()
        for _ in range(400):
            t = sim.truth()
            assert t.lane.tolist() == [1] * 5
            for i, vid in enumerate(sim.ids):
                leader, dist = libsumo.vehicle.getLeader(vid, 500.0) or ("", -1.0)
                assert t.leader[i] == (leader or None)
                if leader:
                    assert t.gap_m[i] == dist + VT.min_gap_m
            for i, j in _same_lane_gaps(sim, t):
                assert t.gap_m[i] == pytest.approx(t.x_m[j] - t.x_m[i] - VT.length_m, abs=1e-9)
            snap_lanes = {libsumo.vehicle.getLaneIndex(v) for v in sim.events.background_departed}
            background_lanes |= snap_lanes
            sim.step(follow(t))
        assert background_lanes == {0, 1, 2}


def test_the_ring_with_two_lanes_finds_the_leader_round_the_ring(tmp_path):
    starts = [VehicleStart("a", 50.0, 15.0, lane=1), VehicleStart("b", 250.0, 15.0, lane=1),
              VehicleStart("c", 260.0, 15.0, lane=0)]
    with Simulation(tmp_path, Road("ring", 400.0, lanes=2), VT, starts, 0.1) as sim:
        for _ in range(100):
            sim.step(np.zeros(3))
        t = sim.truth()
        assert t.leader == ["b", "a", None]  # b, ahead in lane 1, senses a across the ring's seam
        np.testing.assert_allclose(t.gap_m[:2], [200 - 4.5, 200 - 4.5], atol=1e-6)
        ahead = sim.along(1, sim.edge_codes([t.edge[0]]), [libsumo.vehicle.getLanePosition("a")])
        assert ahead[0] == pytest.approx(t.x_m[0] + 400.0, abs=1e-6)  # a, met at b's next pass


def test_the_grid_is_generated_once_and_a_platoon_crosses_it_turning(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    route = ("A0A1", "A1A2", "A2B2", "B2C2")
    platoon = [VehicleStart(f"p{i}", v_mps=10.0, route=route, depart_pos_m=150.0 - 25.0 * i) for i in range(4)]
    vt = VehicleType(4.5, 2.0, 3.0, 13.89)
    for run in ("a", "b"):
        with Simulation(tmp_path / run, Road("grid"), vt, platoon, 0.1, seed=1) as sim:
            assert sim.frames == [0] * 4
            arrived, inside = {}, 0
            for _ in range(1200):
                t = sim.truth()
                inside += sum(e is not None and e.startswith(":") for e in t.edge)
                for i, j in _same_lane_gaps(sim, t):
                    assert t.gap_m[i] == pytest.approx(t.x_m[j] - t.x_m[i] - vt.length_m, abs=1e-6)
                    # the leader's position, mapped onto the follower's route, is the leader's x_m
                    ahead = sim.along(i, t.edge_code[j:j + 1], t.lane_pos_m[j:j + 1])[0]
                    assert ahead == pytest.approx(t.x_m[j], abs=1e-6), (t.edge[i], t.edge[j])
                for vid in sim.step(follow(t, standstill_m=2.0)).arrived:
                    arrived[vid] = sim.truth().t_s
                if len(arrived) == 4:
                    break
            assert inside > 0  # they drove through the junctions' internal lanes
            assert list(arrived) == ["p0", "p1", "p2", "p3"] and not sim.truth().present.any()
        assert len(list((tmp_path / "cache" / "v2x-cosim" / "sumo-net").iterdir())) == 1
    assert (tmp_path / "a" / "road.net.xml").read_bytes() == (tmp_path / "b" / "road.net.xml").read_bytes()


def test_a_platoon_on_the_users_bent_road(tmp_path):
    net = bent_road(tmp_path / "net")
    flow = tmp_path / "net" / "flow.rou.xml"
    write_xml(flow, "routes", [("route", {"id": "through", "edges": "s1 bend s2"}),
                               ("flow", {"id": "f", "route": "through", "begin": "0", "end": "100",
                                         "period": "3", "departLane": "0", "departSpeed": "max"})])
    route = ("s1", "bend", "s2")
    platoon = [VehicleStart(f"p{i}", v_mps=20.0, route=route, lane=1, depart_pos_m=300.0 - 30.0 * i)
               for i in range(4)]
    road = Road("sumo", net_file=net, route_files=(flow,))
    with Simulation(tmp_path / "run", road, VT, platoon, 0.1, seed=2) as sim:
        assert sim.frames == [0] * 4
        chord_shorter = False
        for _ in range(700):
            t = sim.truth()
            for i, e in enumerate(t.edge):
                if e is not None and not e.startswith(":"):
                    assert t.lane[i] == 1
            for i, j in _same_lane_gaps(sim, t):
                assert t.gap_m[i] == pytest.approx(t.x_m[j] - t.x_m[i] - VT.length_m, abs=1e-6)
                if t.edge[i] == t.edge[j] == "bend":
                    chord = math.hypot(t.pos_x_m[j] - t.pos_x_m[i], t.pos_y_m[j] - t.pos_y_m[i])
                    chord_shorter |= chord < t.x_m[j] - t.x_m[i] - 1e-3
            sim.step(follow(t))
        assert chord_shorter and t.edge == ["s2"] * 4
        np.testing.assert_allclose(t.heading_deg, 0.0, atol=1e-6)  # north


def test_random_trips_on_a_spider_and_a_platoon_that_arrives(tmp_path):
    net = spider(tmp_path / "net")
    route = ("D1C1", "C1B1", "B1A1")
    platoon = [VehicleStart(f"p{i}", v_mps=10.0, route=route, depart_pos_m=60.0 - 20.0 * i) for i in range(3)]
    vt = VehicleType(4.5, 2.0, 3.0, 13.89)
    road = Road("sumo", net_file=net)
    with Simulation(tmp_path / "run", road, vt, platoon, 0.1, seed=5,
                    traffic=Traffic(random_trips_vph=1800.0, until_s=60.0)) as sim:
        departed, arrived, done = set(), set(), {}
        for _ in range(600):
            events = sim.step(follow(sim.truth(), standstill_m=2.0))
            departed |= set(events.background_departed)
            arrived |= set(events.background_arrived)
            done.update({v: events.t_s for v in events.arrived})
        assert sorted(done) == ["p0", "p1", "p2"] and not sim.truth().present.any()
        assert all(v.startswith("trip.") for v in departed) and 20 <= len(departed) <= 40
        assert arrived and arrived <= departed
        assert {libsumo.vehicle.getTypeID(v) for v in departed - arrived} <= {"passenger", "truck"}


def test_a_sumocfg_keeps_its_begin_and_the_run_sets_step_and_seed(tmp_path):
    net = bent_road(tmp_path / "net")
    write_xml(tmp_path / "net" / "traffic.rou.xml", "routes", [
        ("route", {"id": "through", "edges": "s1 bend s2"}),
        ("vehicle", {"id": "early", "route": "through", "depart": "100", "departLane": "0"})])
    write_xml(tmp_path / "net" / "run.sumocfg", "configuration", [
        ("input", {}, [("net-file", {"value": net.name}), ("route-files", {"value": "traffic.rou.xml"})]),
        ("time", {}, [("begin", {"value": "100"}), ("step-length", {"value": "1"})]),
        ("random_number", {}, [("seed", {"value": "42"})])])
    road = Road("sumo", config_file=tmp_path / "net" / "run.sumocfg", sumo_args=("--time-to-teleport", "7"))
    starts = [VehicleStart("c", v_mps=10.0, route_id="through", lane=1, depart_pos_m=50.0, depart_s=2.0)]
    with Simulation(tmp_path / "run", road, VT, starts, 0.1, seed=3) as sim:
        assert sim.events.background_departed == ["early"] and not sim.truth().present[0]
        assert libsumo.simulation.getTime() == pytest.approx(100.1)  # t = 0 is the end of SUMO's first step
        assert libsumo.simulation.getDeltaT() == 0.1
        assert libsumo.simulation.getOption("seed") == "3" and libsumo.simulation.getOption("time-to-teleport") == "7"
        for _ in range(20):
            events = sim.step(np.zeros(1))
        assert events.departed == ["c"] and events.t_s == pytest.approx(2.0)
        assert sim.truth().x_m[0] == 50.0 and sim.truth().edge == ["s1"]


def test_the_worked_example_of_the_docs_runs(tmp_path, monkeypatch):
    import contextlib
    import io
    import re
    doc = (Path(__file__).resolve().parents[2] / "docs" / "scenarios.md").read_text()
    code = re.search(r"## A worked example.*?```python\n(.*?)```", doc, re.S).group(1)
    monkeypatch.chdir(tmp_path)
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        exec(code, {})
    assert out.getvalue().startswith("['s2', 's2', 's2', 's2']")
