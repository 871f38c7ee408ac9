"""The network's nodes in a co-simulation: controlled vehicles, RSUs and V2X-equipped background
vehicles, and what the orchestrator's V2X stack puts into their state beacons.

Nodes get indices in the order they appear, never reused: the controlled vehicles on the road at
t = 0 (in scenario order), the RSUs, then every controlled vehicle that departs later and every
equipped background vehicle as it departs. Which background vehicles are equipped is drawn, in
SUMO's departure order, from the run seed's own stream (``EQUIP_STREAM``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cosim import messages as wire
from cosim.beacons import BeaconClock, BeaconConfig

EQUIP_STREAM = 0x45515550
"""``SeedSequence(seed, spawn_key=(EQUIP_STREAM,))`` draws which background vehicles are equipped."""


@dataclass(frozen=True, slots=True)
class Beacon:
    """A state beacon as carried through the network model: the report the receivers get, and
    where its sender was at generation (its x_m frame, None for a vehicle without one; edge code
    and lane position, m), for mapping it onto a receiver's route."""

    report: wire.StateReport
    frame: int | None
    edge_code: int
    lane_pos_m: float


def extrapolated(x_m, y_m, heading_deg, v_mps, dt_s):
    """Positions (m) moved by v dt along headings (deg, 0 = north = +y, clockwise); arrays or floats."""
    h = np.radians(heading_deg)
    return x_m + v_mps * dt_s * np.sin(h), y_m + v_mps * dt_s * np.cos(h)


class Nodes:
    """Who each network node is, and the beacon clock of each that beacons."""

    def __init__(self, beacon: BeaconConfig, seed: int, v2x_share: float) -> None:
        self.names: list[str] = []
        self.of_vehicle: dict[int, int] = {}       # controlled vehicle index -> node, while on the road
        self.node_of: dict[int, int] = {}          # controlled vehicle index -> node, for good
        self.vehicle_of: dict[int, int] = {}       # node -> controlled vehicle index
        self.of_background: dict[str, int] = {}    # equipped background id -> node
        self.rsus: list[int] = []
        self.clocks: dict[int, BeaconClock] = {}
        self._beacon, self._seed, self._share = beacon, seed, v2x_share
        self._equip = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(EQUIP_STREAM,)))

    def _issue(self, name: str, beacons: bool, t_s: float) -> int:
        node = len(self.names)
        self.names.append(name)
        if beacons:
            self.clocks[node] = BeaconClock(self._beacon, self._seed, node, t_s)
        return node

    def add_vehicle(self, index: int, vehicle_id: str, t_s: float) -> int:
        """A controlled vehicle joins at t_s (s); its node."""
        node = self._issue(vehicle_id, True, t_s)
        self.of_vehicle[index] = self.node_of[index] = node
        self.vehicle_of[node] = index
        return node

    def add_rsu(self, rsu_id: str) -> int:
        node = self._issue(rsu_id, False, 0.0)
        self.rsus.append(node)
        return node

    def equipped(self, background_ids: list[str]) -> list[str]:
        """Those of the background vehicles that just departed (in SUMO's order) that are equipped."""
        if self._share <= 0.0 or not background_ids:
            return []
        draws = self._equip.random(len(background_ids))
        return [vid for vid, u in zip(background_ids, draws.tolist()) if u < self._share]

    def add_background(self, vehicle_id: str, t_s: float) -> int:
        """An equipped background vehicle joins at t_s (s); its node."""
        node = self._issue(vehicle_id, True, t_s)
        self.of_background[vehicle_id] = node
        return node

    def leave_background(self, vehicle_id: str) -> int | None:
        """The node of an equipped background vehicle that arrived (None if it was not equipped)."""
        node = self.of_background.pop(vehicle_id, None)
        if node is not None:
            self.clocks.pop(node, None)
        return node

    def leave_vehicle(self, index: int) -> int | None:
        node = self.of_vehicle.pop(index, None)
        if node is not None:
            self.clocks.pop(node, None)
        return node


def controlled_beacons(nodes: Nodes, truth, i: int, u_mps2: float, frame: int, t_s: float, step_s: float):
    """(node, offset s, Beacon) of controlled vehicle i's beacons in [t_s, t_s + step_s): its state
    at the step's start extrapolated with its speed, and the command just given."""
    node = nodes.of_vehicle[i]
    clock = nodes.clocks[node]
    first = clock.serial
    offsets = clock.offsets(t_s, step_s)
    if not offsets:
        return []
    vid = nodes.names[node]
    x, v, a, t0 = float(truth.x_m[i]), float(truth.v_mps[i]), float(truth.a_mps2[i]), truth.t_s
    px, py, h = float(truth.pos_x_m[i]), float(truth.pos_y_m[i]), float(truth.heading_deg[i])
    code, lane_pos = int(truth.edge_code[i]), float(truth.lane_pos_m[i])
    out = []
    for j, off in enumerate(offsets):
        bx, by = extrapolated(px, py, h, v, off)
        report = wire.StateReport(vid, first + j, t0 + off, x + v * off, v, a, u_mps2, float(bx), float(by), h)
        out.append((node, off, Beacon(report, frame, code, lane_pos + v * off)))
    return out


def background_beacons(nodes: Nodes, tracked, t_s: float, step_s: float):
    """(node, offset s, Beacon) of the tracked (equipped) background vehicles' beacons in
    [t_s, t_s + step_s) (no command: they have no controller here)."""
    out = []
    for k, vid in enumerate(tracked.ids):
        node = nodes.of_background.get(vid)
        clock = nodes.clocks.get(node) if node is not None else None
        if clock is None:
            continue
        first = clock.serial
        offsets = clock.offsets(t_s, step_s)
        if not offsets:
            continue
        v, h = float(tracked.v_mps[k]), float(tracked.heading_deg[k])
        px, py, x = float(tracked.pos_x_m[k]), float(tracked.pos_y_m[k]), float(tracked.x_m[k])
        code, lane_pos = int(tracked.edge_code[k]), float(tracked.lane_pos_m[k])
        for j, off in enumerate(offsets):
            bx, by = extrapolated(px, py, h, v, off)
            report = wire.StateReport(vid, first + j, tracked.t_s + off, x + v * off, v, None, None, float(bx),
                                      float(by), h)
            out.append((node, off, Beacon(report, None, code, lane_pos + v * off)))
    return out


def finite_or_none(x: float) -> float | None:
    return None if math.isnan(x) else x
