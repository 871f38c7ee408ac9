"""The simulated world of a run: SUMO (roads, controlled and background vehicles) and the network
model with its nodes (controlled vehicles, RSUs, equipped background vehicles), stepped together.

Per step: ``ticks`` hands each controlled vehicle on the road its sensing and the messages of the
last step; ``advance`` generates the step's beacons and the controllers' messages, runs the network
to the step's end and applies the accelerations in SUMO; what SUMO reports (departures, arrivals,
teleports, collisions) changes the nodes.
"""
from __future__ import annotations

from pathlib import Path

import msgspec
import numpy as np

from cosim import messages as wire
from cosim.nodes import Beacon, Nodes, background_beacons, controlled_beacons, extrapolated
from cosim.scenario import Scenario
from cosim.sumo import Road, Simulation, Traffic, VehicleStart, VehicleType, VTypeShare
from cosim.v2x import Arrival, Send, V2xLink


def road_of(s: Scenario) -> Road:
    """The adapter's road of a scenario (its paths are absolute already)."""
    r = s.road
    path = (lambda p: Path(p) if p else None)
    built_in = r.kind != "sumo"  # (your network has its own lanes and limits)
    return Road(r.kind, r.length_m, r.lanes if built_in else None, (r.speed_limit_mps or None) if built_in else None,
                r.junctions, r.block_m, path(r.config_file),
                path(r.net_file), tuple(Path(p) for p in r.route_files), tuple(Path(p) for p in r.additional_files),
                tuple(r.sumo_args))


def starts_of(s: Scenario) -> list[VehicleStart]:
    """Where and when each controlled vehicle appears."""
    return [VehicleStart(v.id, None if v.routed else v.x_m, v.v_mps, v.route, v.route_id, v.lane,
                         v.x_m if v.routed else None, v.depart_s, v.lane_change) for v in s.vehicles]


def traffic_of(s: Scenario) -> Traffic:
    t = s.traffic
    return Traffic(t.flow_vph, t.ramp_flow_vph, t.random_trips_vph, t.fill_veh_per_km,
                   tuple(VTypeShare(v["id"], float(v["share"])) for v in t.vtypes), t.action_step_s or None,
                   s.run.duration_s)


def payload_bytes(content) -> bytes:
    """The bytes a message carries in frames.pcap: a state report as MessagePack, an application
    message's payload as it is."""
    if isinstance(content, Beacon):
        return msgspec.msgpack.encode(content.report)
    return content.payload


class World:
    """SUMO and the network of one run (``close`` ends both)."""

    def __init__(self, s: Scenario, run_dir: Path, gui: bool = False) -> None:
        p, run_cfg = s.automaton, s.run
        self.scenario, self.step_s = s, run_cfg.step_s
        self.ids = [v.id for v in s.vehicles]
        self.sim = Simulation(run_dir / "sumo", road_of(s), VehicleType(p.length, p.min_gap, p.a_max, p.v_max),
                              starts_of(s), run_cfg.step_s, seed=run_cfg.seed, traffic=traffic_of(s),
                              sensing_range_m=s.sensing.range_m, gui=gui)
        try:
            self.frames = list(self.sim.frames)
            self._frame = np.array(self.frames)
            self.nodes = Nodes(s.beacon, run_cfg.seed, s.traffic.v2x_share)
            truth = self.sim.truth()
            first = np.flatnonzero(truth.present)
            for i in first.tolist():
                self.nodes.add_vehicle(i, self.ids[i], truth.t_s)
            self.link = V2xLink(s.network, np.c_[truth.pos_x_m[first], truth.pos_y_m[first]],
                                truth.heading_deg[first], run_cfg.seed, s.trace.level,
                                run_dir / "frames.pcap" if s.trace.pcap else None, payload_bytes)
            self._pos = np.c_[truth.pos_x_m[first], truth.pos_y_m[first]]
            self._heading = truth.heading_deg[first].copy()
            self._speed = truth.v_mps[first].copy()
            for r in s.rsus:
                self._add_node(self.nodes.add_rsu(r.id), (r.x_m, r.y_m), np.nan, 0.0, r.tx_power_dbm)
            self._background(self.sim.events)
            self.tracked = self.sim.tracked()
        except BaseException:
            self.sim.close()
            raise
        self.arrivals: list[list[Arrival]] = [[] for _ in range(self.link.n)]
        self.arrived_s: dict[int, float] = {}
        self.teleported: dict[int, int] = {}
        self._app_serials = [0] * len(self.ids)

    def _add_node(self, node: int, position, heading: float, speed: float, tx_power: float | None = None) -> None:
        if self.link.add(position, heading, tx_power, listening=node in self.nodes.vehicle_of) != node:
            raise RuntimeError(f"node {node}: the network and the run disagree on node indices")
        self._pos = np.vstack([self._pos, [position]])
        self._heading = np.append(self._heading, heading)
        self._speed = np.append(self._speed, speed)

    def _background(self, events) -> None:
        """Equipped background vehicles join the network as they depart and leave as they arrive."""
        for vid in events.background_arrived:
            node = self.nodes.leave_background(vid)
            if node is not None:
                self.link.remove(node)
        equipped = self.nodes.equipped(events.background_departed)
        if equipped:
            self.sim.track(equipped)
            t = self.sim.tracked()
            at = {vid: k for k, vid in enumerate(t.ids)}
            for vid in equipped:
                k = at[vid]
                self._add_node(self.nodes.add_background(vid, t.t_s), (t.pos_x_m[k], t.pos_y_m[k]),
                               t.heading_deg[k], t.v_mps[k])

    # -- the controllers' view -----------------------------------------------------------------
    def sensing(self, truth, i: int) -> wire.Sensing:
        """Vehicle i's on-board sensing: its state, and the vehicle ahead within sensing range."""
        x, v, a = float(truth.x_m[i]), float(truth.v_mps[i]), float(truth.a_mps2[i])
        gap = float(truth.gap_m[i])
        if not np.isfinite(gap):
            return wire.Sensing(truth.t_s, x, v, None, None, a, None)
        return wire.Sensing(truth.t_s, x, v, gap, float(truth.rel_speed_mps[i]), a, truth.leader[i])

    def ticks(self, truth) -> list[wire.VehicleTick]:
        """One tick per controlled vehicle on the road: its sensing and the messages of the last step."""
        out = []
        for i in np.flatnonzero(truth.present).tolist():
            node = self.nodes.of_vehicle.get(i)
            arrivals = self.arrivals[node] if node is not None else []
            out.append(wire.VehicleTick(i, self.sensing(truth, i), self._deliveries(i, arrivals)))
        return out

    def _deliveries(self, i: int, arrivals: list[Arrival]) -> list[wire.Delivery]:
        """Arrivals as Deliveries: a report from the same route frame lies at its own x_m along the
        receiver's route; any other is mapped onto the receiver's remaining route (None: not on it)."""
        mapped = [k for k, a in enumerate(arrivals) if isinstance(a.content, Beacon) and a.content.frame != self.frames[i]]
        along: dict[int, float | None] = {}
        if mapped:
            codes = np.array([arrivals[k].content.edge_code for k in mapped], dtype=np.int64)
            pos = np.array([arrivals[k].content.lane_pos_m for k in mapped])
            for k, x in zip(mapped, self.sim.along(i, codes, pos).tolist()):
                along[k] = None if x != x else x
        out = []
        for k, a in enumerate(arrivals):
            c = a.content
            if isinstance(c, Beacon):
                out.append(wire.Delivery(a.t_rx_s, a.hops, along[k] if k in along else c.report.x_m, c.report, None))
            else:
                out.append(wire.Delivery(a.t_rx_s, a.hops, None, None, c))
        return out

    def handed(self, truth) -> tuple[list[int], list[list[Arrival]]]:
        """(vehicle indices, their arrivals) handed over at this step."""
        present = np.flatnonzero(truth.present).tolist()
        return present, [self.arrivals[self.nodes.of_vehicle[i]] if i in self.nodes.of_vehicle else [] for i in present]

    # -- ground truth for the instruments ------------------------------------------------------
    def ahead_speeds(self, truth, i: int) -> list[float]:
        """True speeds (m/s) of the equipped nodes ahead of controlled vehicle i on its route: the
        vehicles of its frame further along, and the others mapped onto its remaining route."""
        x, v, present, frame = truth.x_m, truth.v_mps, truth.present, self._frame
        same = present & (frame == self.frames[i])
        out = v[same & (x > x[i])].tolist()
        others = np.flatnonzero(present & (frame != self.frames[i]))
        if others.size:
            along = self.sim.along(i, truth.edge_code[others], truth.lane_pos_m[others])
            out += v[others[along > x[i]]].tolist()
        t = self.tracked
        if t.ids:
            along = self.sim.along(i, t.edge_code, t.lane_pos_m)
            out += t.v_mps[along > x[i]].tolist()
        return out

    # -- one step ------------------------------------------------------------------------------
    def sends(self, truth, replies: list[wire.VehicleReply], t_s: float) -> list[Send]:
        """The step's state beacons (controlled vehicles with the command they just gave, then the
        equipped background vehicles) and the controllers' application messages."""
        out = []
        size = self.scenario.beacon.size_bytes
        for r in replies:
            i = r.vehicle
            for node, off, beacon in controlled_beacons(self.nodes, truth, i, r.u_mps2, self.frames[i], t_s, self.step_s):
                out.append(Send(node, off, beacon.report.t_gen_s, size, beacon))
            node = self.nodes.of_vehicle[i]
            for m in r.messages:
                app = wire.AppMessage(self.ids[i], self._app_serials[i], truth.t_s + m.offset_s, m.psid, m.msg_class,
                                      m.payload)
                self._app_serials[i] += 1
                out.append(Send(node, m.offset_s, truth.t_s + m.offset_s, len(m.payload), app, m.psid, m.msg_class,
                                m.access_category, m.relay))
        for node, off, beacon in background_beacons(self.nodes, self.tracked, t_s, self.step_s):
            out.append(Send(node, off, beacon.report.t_gen_s, size, beacon))
        return out

    def _positions(self, truth) -> tuple[np.ndarray, np.ndarray]:
        """Every node's position in the middle of the step (extrapolated with its speed), and heading."""
        nodes = self.nodes
        for i, node in nodes.of_vehicle.items():
            if truth.present[i]:
                self._pos[node] = (truth.pos_x_m[i], truth.pos_y_m[i])
                self._heading[node], self._speed[node] = truth.heading_deg[i], truth.v_mps[i]
        t = self.tracked
        for k, vid in enumerate(t.ids):
            node = nodes.of_background.get(vid)
            if node is not None:
                self._pos[node] = (t.pos_x_m[k], t.pos_y_m[k])
                self._heading[node], self._speed[node] = t.heading_deg[k], t.v_mps[k]
        x, y = extrapolated(self._pos[:, 0], self._pos[:, 1], self._heading, self._speed, self.step_s / 2)
        moving = np.isfinite(self._heading)  # (RSUs have no heading: they stay)
        return np.c_[np.where(moving, x, self._pos[:, 0]), np.where(moving, y, self._pos[:, 1])], self._heading

    def advance(self, truth, t_s: float, sends: list[Send], accel_mps2: np.ndarray):
        """Run the network over the step with ``sends``, apply the accelerations (one per controlled
        vehicle) in SUMO and step it; SUMO's events of the step."""
        positions, headings = self._positions(truth)
        self.arrivals = self.link.advance(t_s, self.step_s, positions, headings, sends)
        events = self.sim.step(accel_mps2)
        after = self.sim.truth()
        for vid in events.departed:
            i = self.ids.index(vid)
            if i not in self.nodes.of_vehicle:
                self._add_node(self.nodes.add_vehicle(i, vid, after.t_s), (after.pos_x_m[i], after.pos_y_m[i]),
                               after.heading_deg[i], after.v_mps[i])
        for vid in events.arrived:
            i = self.ids.index(vid)
            self.arrived_s[i] = events.t_s
            node = self.nodes.leave_vehicle(i)
            if node is not None:
                self.link.remove(node)
        for vid in events.teleported:
            i = self.ids.index(vid)
            self.teleported[i] = self.teleported.get(i, 0) + 1
        self._background(events)
        self.arrivals += [[] for _ in range(self.link.n - len(self.arrivals))]  # (nodes that joined)
        self.tracked = self.sim.tracked()
        return events

    def close(self) -> None:
        try:
            self.link.close()
        finally:
            self.sim.close()
