"""Background traffic in the SUMO adapter: generated flows, fill and types, tracked vehicles and
snapshots, cut-ins, teleports, and the mapping of positions onto a controlled vehicle's route."""

import libsumo
import numpy as np
import pytest

from cosim import sumo
from cosim.sumo import Road, Simulation, Traffic, VehicleStart, VehicleType, VTypeShare
from cosim.sumo_files import write_xml
from tests.cosim.test_sumo_roads import bent_road, follow

VT = VehicleType(length_m=4.5, min_gap_m=2.0, a_max_mps2=5.0, v_max_mps=36.0)


def test_the_fill_populates_the_carriageway_and_keeps_clear_of_the_platoon(tmp_path):
    platoon = [VehicleStart(f"p{i}", 3000.0 - 40.0 * i, 30.0) for i in range(4)]
    traffic = Traffic(fill_veh_per_km=60.0, flow_vph=3600.0, ramp_flow_vph=600.0, until_s=30.0)
    with Simulation(tmp_path, Road("highway", 6000.0, lanes=3), VT, platoon, 0.1, seed=1, traffic=traffic) as sim:
        snap = sim.snapshot()
        assert len(snap.vehicle) == len(sim.events.background_departed)
        assert 300 <= len(snap.vehicle) <= 360  # 60 per km over 6 km, less edge ends and the platoon's lane span
        assert set(snap.edge) <= {"main0", "merge", "main1", "diverge", "main2"}
        np.testing.assert_allclose(snap.x_m, snap.pos_x_m, atol=4.0)  # x_m: along the road
        lane0 = snap.x_m[(snap.lane == 0) & np.isin(snap.edge, ["main0"])]
        assert not np.any((lane0 > 3000.0 - 120.0 - 4.5 - 25.0) & (lane0 < 3000.0 + 25.0))
        assert sim.truth().leader == [None, "p0", "p1", "p2"] or sim.truth().leader[1:] == ["p0", "p1", "p2"]
        departed, types = [], set()
        for _ in range(300):
            events = sim.step(follow(sim.truth()))
            departed += events.background_departed
        flows = [v for v in departed if v.startswith("flow.")]
        ramp = [v for v in flows if v.startswith("flow.ramp")]
        assert 15 <= len(flows) - len(ramp) <= 50 and 1 <= len(ramp) <= 12  # 3600 and 600 per hour for 30 s
        types = {t for t in sim.snapshot().vtype}
        assert types == {"passenger", "truck"}


def test_a_ramp_merge_puts_a_background_vehicle_into_the_platoon(tmp_path):
    # wide spacing: SUMO's merging drivers want safe gaps to a follower that does not yield
    platoon = [VehicleStart(f"p{i}", 1500.0 - 130.0 * i, 22.0) for i in range(6)]
    traffic = Traffic(ramp_flow_vph=2400.0, until_s=60.0)
    with Simulation(tmp_path, Road("highway", 6000.0, lanes=2), VT, platoon, 0.1, seed=2, traffic=traffic) as sim:
        cut_in = []
        for _ in range(600):
            t = sim.truth()
            cut_in += [(t.t_s, sim.ids[i], t.leader[i], t.gap_m[i]) for i in range(1, 6)
                       if t.leader[i] is not None and t.leader[i].startswith("flow.ramp")]
            sim.step(follow(t))
        assert cut_in, "no ramp vehicle came between two platoon vehicles"
        assert cut_in[0][3] < 130.0 - 4.5  # closer than its platoon leader had been


def test_a_cut_in_becomes_the_followers_leader_and_it_brakes(tmp_path):
    starts = [VehicleStart("lead", v_mps=20.0, route=("e0",), depart_pos_m=300.0),
              VehicleStart("follow", v_mps=20.0, route=("e0",), depart_pos_m=240.0)]
    bg = tmp_path / "bg.rou.xml"
    write_xml(bg, "routes", [("vehicle", {"id": "cutter", "depart": "0", "departLane": "1", "departPos": "275",
                                          "departSpeed": "20"}, [("route", {"edges": "e0"})])])
    net = tmp_path / "net"
    net.mkdir()
    road_net = sumo.roads.build(Road("straight", 2000.0, lanes=2), 36.0, net).net
    road = Road("sumo", net_file=road_net, route_files=(bg,))
    with Simulation(tmp_path / "run", road, VT, starts, 0.1) as sim:
        libsumo.vehicle.setLaneChangeMode("cutter", 0)
        libsumo.vehicle.setSpeedMode("cutter", 0)
        libsumo.vehicle.setSpeed("cutter", 20.0)
        assert sim.truth().leader == [None, "lead"] and sim.truth().gap_m[1] == pytest.approx(55.5)
        libsumo.vehicle.changeLane("cutter", 0, 10.0)
        libsumo.vehicle.setSpeed("cutter", 15.0)
        sim.step(np.zeros(2))
        t = sim.truth()
        assert t.leader == [None, "cutter"]
        gap = t.gap_m[1]
        rear = libsumo.vehicle.getLanePosition("cutter") - libsumo.vehicle.getLength("cutter")
        assert gap == pytest.approx(rear - t.x_m[1], abs=1e-9)
        assert t.rel_speed_mps[1] == pytest.approx(15.0 - 20.0)
        assert follow(t)[1] < -1.0  # the follower's law brakes for the slower cut-in
        sim.step(follow(t))
        assert sim.truth().v_mps[1] < 20.0 and sim.truth().leader[1] == "cutter"


def test_the_users_vtypes_are_used_and_unknown_ones_are_an_error(tmp_path):
    net = bent_road(tmp_path / "net")
    types = tmp_path / "types.add.xml"
    write_xml(types, "additional", [("vType", {"id": "bus", "vClass": "bus", "length": "13.5"}),
                                    ("vType", {"id": "mine", "length": "3.3", "maxSpeed": "20"})])
    road = Road("sumo", net_file=net, additional_files=(types,))
    traffic = Traffic(random_trips_vph=3600.0, vtypes=(VTypeShare("mine", 0.5), VTypeShare("passenger", 0.5)),
                      until_s=30.0)
    with Simulation(tmp_path / "run", road, VT, [VehicleStart("c", v_mps=10.0, route=("s1",), depart_pos_m=10.0)],
                    0.1, seed=1, traffic=traffic) as sim:
        seen = {}
        for _ in range(300):
            for v in sim.step(np.zeros(1)).background_departed:
                seen[v] = (libsumo.vehicle.getTypeID(v), libsumo.vehicle.getLength(v))
        assert {"mine", "passenger"} == {t for t, _ in seen.values()}
        assert {length for t, length in seen.values() if t == "mine"} == {3.3}
    with pytest.raises(ValueError, match="traffic.vtypes: 'theirs' is neither a vType"):
        Simulation(tmp_path / "bad", road, VT, [VehicleStart("c", v_mps=10.0, route=("s1",), depart_pos_m=10.0)],
                   0.1, traffic=Traffic(random_trips_vph=100.0, vtypes=(VTypeShare("theirs", 1.0),)))


def test_tracked_vehicles_and_snapshots_agree_with_the_plain_api(tmp_path):
    traffic = Traffic(fill_veh_per_km=40.0, flow_vph=1800.0, until_s=20.0)
    with Simulation(tmp_path, Road("highway", 3000.0, lanes=2), VT, [VehicleStart("c", 500.0, 25.0)], 0.1,
                    seed=3, traffic=traffic) as sim:
        first = sim.events.background_departed
        sim.track(first[::3])
        with pytest.raises(ValueError, match="'c' is a controlled vehicle"):
            sim.track(["c"])
        for _ in range(100):
            events = sim.step(np.zeros(1))
            sim.track(events.background_departed[::3])
        fast = sim.tracked()
        plain_getters = sim._get
        sim._get = sumo._Getters(libsumo, raw=False)  # the plain rule: libsumo's Python API
        plain = sim.tracked()
        sim._get = plain_getters
        assert fast.ids == plain.ids and len(fast.ids) > 10
        for key in ("pos_x_m", "pos_y_m", "heading_deg", "v_mps", "edge_code", "lane", "lane_pos_m", "x_m"):
            np.testing.assert_array_equal(getattr(fast, key), getattr(plain, key))
        assert fast.edge == plain.edge
        veh = libsumo.vehicle
        for i, v in enumerate(fast.ids):
            assert (fast.pos_x_m[i], fast.pos_y_m[i]) == veh.getPosition(v)
            assert fast.edge[i] == veh.getRoadID(v) and fast.lane[i] == veh.getLaneIndex(v)
            assert fast.x_m[i] == pytest.approx(sim._bg_x0[v] + veh.getDistance(v))
        gone = set(first[::3]) - set(fast.ids)
        assert gone <= {v for v in first if v not in veh.getIDList()}  # only arrived ones leave the set
        snap = sim.snapshot()
        assert set(fast.ids) <= set(snap.vehicle) and "c" not in snap.vehicle
        k = snap.vehicle.index(fast.ids[0])
        assert (snap.pos_x_m[k], snap.v_mps[k], snap.x_m[k]) == (fast.pos_x_m[0], fast.v_mps[0], fast.x_m[0])
        assert snap.a_mps2[k] == veh.getAcceleration(fast.ids[0]) and snap.vtype[k] == veh.getTypeID(fast.ids[0])


def test_background_vehicles_teleport_and_controlled_ones_never(tmp_path):
    net = tmp_path / "net"
    net.mkdir()
    road_net = sumo.roads.build(Road("straight", 1000.0, lanes=2), 36.0, net).net
    bg = tmp_path / "bg.rou.xml"
    write_xml(bg, "routes", [("vehicle", {"id": "b", "depart": "0", "departLane": "1", "departPos": "300",
                                          "departSpeed": "10"}, [("route", {"edges": "e0"})])])
    road = Road("sumo", net_file=road_net, route_files=(bg,), sumo_args=("--time-to-teleport", "3"))
    with Simulation(tmp_path / "run", road, VT, [VehicleStart("c", v_mps=10.0, route=("e0",), depart_pos_m=300.0)],
                    0.1) as sim:
        libsumo.vehicle.setSpeedMode("b", 0)
        teleports, controlled = [], []
        for _ in range(200):  # both stand still at the front of their lanes for 18 s
            if "b" in libsumo.vehicle.getIDList():
                libsumo.vehicle.setSpeed("b", 0.0)
            events = sim.step(np.array([-5.0]))
            controlled += events.teleported
            teleports += libsumo.simulation.getStartingTeleportIDList()
        assert teleports and set(teleports) == {"b"} and controlled == []
        assert sim.truth().present[0] and sim.truth().x_m[0] == pytest.approx(310.0)


def test_along_maps_positions_onto_a_vehicles_remaining_route(tmp_path):
    route = ("main0", "merge", "main1", "diverge", "main2")
    starts = [VehicleStart("a", 2400.0, 20.0), VehicleStart("b", 1000.0, 20.0, lane=2),
              VehicleStart("r", v_mps=10.0, route=("onramp",) + route[1:], depart_pos_m=200.0, lane_change="sumo")]
    with Simulation(tmp_path, Road("highway", 6000.0, lanes=3), VT, starts, 0.1) as sim:
        assert sim.frames == [0, 0, 1]  # the ramp's route is a frame of its own
        t = sim.truth()
        codes = sim.edge_codes(["main1", "main1", "main0", "merge", "diverge", "main2", "offramp", "onramp", "nowhere"])
        pos = np.array([0.0, 100.0, 900.0, 10.0, 20.0, 30.0, 40.0, 50.0, 60.0])
        got = sim.along(0, codes, pos)  # a is on main1 at 2400 m
        np.testing.assert_allclose(got[:2], [2250.0, 2350.0])  # its edge, also behind it, any lane
        assert np.isnan(got[2]) and np.isnan(got[3])  # edges it has left
        np.testing.assert_allclose(got[4:6], [3750.0 + 20.0, 4000.0 + 30.0])  # ahead on its route
        assert np.isnan(got[6:]).all()  # the off-ramp, the on-ramp, an unknown edge: not its route
        np.testing.assert_allclose(sim.along(1, codes, pos)[2:4], [900.0, 2010.0])  # b is still on main0
        ramp = sim.along(2, sim.edge_codes(["onramp", "merge", "main0"]), [250.0, 10.0, 5.0])
        np.testing.assert_allclose(ramp[:2], [250.0, 310.0])
        assert np.isnan(ramp[2])
        straight = sim.along(1, t.edge_code[:2], [libsumo.vehicle.getLanePosition(v) for v in ("a", "b")])
        np.testing.assert_allclose(straight, t.x_m[:2], atol=1e-9)  # a is ahead of b on b's route


def test_along_on_a_straight_road_is_the_position_and_absent_vehicles_map_nothing(tmp_path):
    starts = [VehicleStart("a", 600.0, 20.0), VehicleStart("b", 300.0, 20.0, depart_s=5.0)]
    with Simulation(tmp_path, Road("straight", 1000.0, lanes=2), VT, starts, 0.1) as sim:
        empty = sim.tracked()
        assert empty.ids == [] and empty.pos_x_m.shape == (0,) and empty.edge_code.shape == (0,)
        assert sim.snapshot().vehicle == []
        x = np.array([0.0, 123.4, 600.0, 999.0])
        code = sim.edge_codes(["e0"] * 4)
        np.testing.assert_allclose(sim.along(0, code, x), x, atol=1e-9)
        assert np.isnan(sim.along(1, code, x)).all()  # b has not departed
        for _ in range(30):
            sim.step(np.zeros(2))
        np.testing.assert_allclose(sim.along(0, code, x), x, atol=1e-9)


def test_the_fill_of_a_ring_goes_round_and_keeps_clear_of_the_platoon(tmp_path):
    platoon = [VehicleStart(f"p{i}", (990.0 + 30.0 * i) % 1000.0, 15.0) for i in range(3)]  # across the seam
    traffic = Traffic(fill_veh_per_km=40.0, until_s=60.0)
    with Simulation(tmp_path, Road("ring", 1000.0, lanes=2), VT, platoon, 0.1, seed=1, traffic=traffic) as sim:
        snap = sim.snapshot()
        lane0 = np.sort(np.mod(snap.x_m[snap.lane == 0], 1000.0))
        assert len(snap.vehicle) == len(sim.events.background_departed) >= 30
        # the platoon spans 990 .. 50 m (over the seam): no fill in lane 0 from 960.5 to 75 m
        assert not np.any((lane0 > 960.5) | (lane0 < 75.0))
        arrived = [v for _ in range(600) for v in sim.step(follow(sim.truth())).background_arrived]
        assert arrived == [] and len(sim.snapshot().vehicle) == len(snap.vehicle)
        assert sim.snapshot().x_m.max() > 1000.0  # x_m unwrapped: they went on round the ring
