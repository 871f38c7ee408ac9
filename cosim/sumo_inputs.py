"""The SUMO adapter's inputs: the road, the controlled vehicles and their type, background traffic.

The checks here need no network; those that do (edges, lanes, positions, routes) run when the
simulation starts (``cosim.sumo``). Every violation is an ``InputError`` (a ``ValueError``) of one
line naming the key (``road.*``, ``vehicles: '<id>' ...``, ``traffic.*``) and what is allowed.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from cosim.sumo_files import InputError

ROAD_KINDS = ("straight", "ring", "highway", "grid", "sumo")
BUILT_IN = ("straight", "ring", "highway", "grid")
ROADS_BY_X = ("straight", "ring", "highway")  # roads along which x_m places a vehicle
LANE_CHANGES = ("off", "sumo")
MAX_LANES = 6
HIGHWAY_MIN_M = 2000.0  # ramps at 1/3 and 2/3 of the length with their 250 m auxiliary lanes between
VCLASSES = ("passenger", "private", "taxi", "bus", "coach", "delivery", "truck", "trailer",
            "motorcycle", "moped", "emergency", "evehicle")
# SUMO options the adapter sets itself: given in sumo_args they would break what it reports
OWN_OPTIONS = ("-c", "--configuration-file", "-n", "--net-file", "-r", "--route-files", "-a",
               "--additional-files", "--step-length", "--seed", "--begin", "-b",
               "--step-method.ballistic", "--collision.action", "--collision.mingap-factor")


def _finite(value, lo: float = -math.inf) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value) \
        and value >= lo


@dataclass(frozen=True)
class VehicleType:
    """Vehicle type shared by all controlled vehicles: length and min gap in m, a_max in m/s^2
    (SUMO's accel, decel and emergency decel), v_max in m/s."""

    length_m: float
    min_gap_m: float
    a_max_mps2: float
    v_max_mps: float

    def check(self) -> None:
        for name in ("length_m", "a_max_mps2", "v_max_mps"):
            value = getattr(self, name)
            if not (_finite(value) and value > 0):
                raise InputError(f"vtype.{name}: {value} is not allowed; it must be > 0")
        if not _finite(self.min_gap_m, 0.0):
            raise InputError(f"vtype.min_gap_m: {self.min_gap_m} is not allowed; it must be >= 0")


@dataclass(frozen=True)
class Road:
    """Where the vehicles drive.

    kind "straight" (one edge ``e0`` of length_m), "ring" (a closed loop of circumference length_m),
    "highway" (a motorway of length_m with an on-ramp and an off-ramp), "grid" (a netgenerate grid of
    ``junctions`` x ``junctions`` junctions ``block_m`` apart) or "sumo" (the user's files: config_file,
    or net_file with route_files and additional_files; sumo_args are passed last). lanes per direction:
    None gives 1 (straight, ring), 3 (highway), 2 (grid). speed_limit_mps: None gives the controlled
    vehicles' v_max (grid: 13.89 m/s, 50 km/h). Paths are absolute.
    """

    kind: str = "straight"
    length_m: float = 8000.0
    lanes: int | None = None
    speed_limit_mps: float | None = None
    junctions: int = 5
    block_m: float = 200.0
    config_file: Path | None = None
    net_file: Path | None = None
    route_files: tuple[Path, ...] = ()
    additional_files: tuple[Path, ...] = ()
    sumo_args: tuple[str, ...] = ()

    @property
    def lane_count(self) -> int:
        if self.lanes is not None:
            return self.lanes
        return {"highway": 3, "grid": 2}.get(self.kind, 1)

    def speed_mps(self, v_max_mps: float) -> float:
        if self.speed_limit_mps is not None:
            return self.speed_limit_mps
        return 13.89 if self.kind == "grid" else v_max_mps

    def check(self) -> None:
        if self.kind not in ROAD_KINDS:
            raise InputError(f"road.kind: {self.kind!r} is not one of {', '.join(ROAD_KINDS)}")
        if self.lanes is not None and (not isinstance(self.lanes, int) or isinstance(self.lanes, bool)
                                       or not 1 <= self.lanes <= MAX_LANES):
            raise InputError(f"road.lanes: {self.lanes!r} is not allowed; 1 <= lanes <= {MAX_LANES}")
        if self.speed_limit_mps is not None and not (_finite(self.speed_limit_mps) and self.speed_limit_mps > 0):
            raise InputError(f"road.speed_limit_mps: {self.speed_limit_mps!r} is not allowed; it must be > 0")
        if self.kind in ("straight", "ring", "highway") and not (_finite(self.length_m) and self.length_m > 0):
            raise InputError(f"road.length_m: {self.length_m} is not allowed; the road length must be > 0 m")
        if self.kind == "highway" and self.length_m < HIGHWAY_MIN_M:
            raise InputError(f"road.length_m: {self.length_m:g} is too short for a highway; it must be >= "
                             f"{HIGHWAY_MIN_M:g} m (ramps at 1/3 and 2/3 of the length)")
        if self.kind == "grid":
            if not isinstance(self.junctions, int) or isinstance(self.junctions, bool) or self.junctions < 2:
                raise InputError(f"road.junctions: {self.junctions!r} is not allowed; a grid needs >= 2 per side")
            if not (_finite(self.block_m) and self.block_m >= 50):
                raise InputError(f"road.block_m: {self.block_m!r} is not allowed; it must be >= 50 m")
        if self.kind == "sumo":
            if (self.config_file is None) == (self.net_file is None):
                raise InputError("road: kind 'sumo' needs exactly one of config_file and net_file")
            for name in ("lanes", "speed_limit_mps"):
                if getattr(self, name) is not None:
                    raise InputError(f"road.{name}: not with kind = 'sumo' (the network's lanes and limits hold)")
        else:
            for name in ("config_file", "net_file", "route_files", "additional_files", "sumo_args"):
                if getattr(self, name):
                    raise InputError(f"road.{name}: only with kind = 'sumo', not {self.kind!r}")
        for arg in self.sumo_args:
            if not isinstance(arg, str):
                raise InputError(f"road.sumo_args: {arg!r} is not a string")
            if arg.split("=", 1)[0] in OWN_OPTIONS:
                raise InputError(f"road.sumo_args: {arg!r} is set by the co-simulator; give files in "
                                 f"road.route_files/additional_files and step and seed in [run]")


@dataclass(frozen=True)
class VehicleStart:
    """A controlled vehicle: where and when it appears, and how it keeps its lane.

    On the built-in straight, ring and highway roads x_m places its front bumper along the road (on
    the highway along the main carriageway; lane is then SUMO's lane index on the edge at x_m). Else
    (and on the straight road and the highway instead of x_m) it drives a route, ``route`` (edge ids)
    or ``route_id`` (from the route files), and starts at depart_pos_m (front bumper, m) along the
    first edge. It appears at depart_s (s) with speed v_mps (m/s). lane_change "off" keeps its lane,
    "sumo" lets SUMO's lane-change model choose lanes (the speed stays commanded).
    """

    id: str
    x_m: float | None = None
    v_mps: float = 0.0
    route: tuple[str, ...] = ()
    route_id: str = ""
    lane: int = 0
    depart_pos_m: float | None = None
    depart_s: float = 0.0
    lane_change: str = "off"

    def check(self, road: str, vtype: VehicleType) -> None:
        who = f"vehicles: {self.id!r}"
        if self.route and self.route_id:
            raise InputError(f"{who} has both route and route_id; give one")
        routed = bool(self.route or self.route_id)
        if self.x_m is not None and (routed or self.depart_pos_m is not None):
            raise InputError(f"{who} has x_m and a route or depart_pos_m; place it by one of them")
        if self.x_m is not None and road not in ROADS_BY_X:
            raise InputError(f"{who} x_m: a {road!r} road has no x_m; give route (or route_id) and depart_pos_m")
        if self.x_m is None and not routed:
            raise InputError(f"{who} needs x_m, or route (or route_id) and depart_pos_m")
        if routed and road == "ring":
            raise InputError(f"{who}: vehicles on the ring are placed by x_m, not by a route")
        if routed and self.depart_pos_m is None:
            raise InputError(f"{who} needs depart_pos_m (front bumper along the first edge of its route)")
        if self.route_id and road in BUILT_IN:
            raise InputError(f"{who} route_id: built-in roads have no route files; give route = [edges]")
        for name, value in (("x_m", self.x_m), ("depart_pos_m", self.depart_pos_m)):
            if value is not None and not _finite(value):
                raise InputError(f"{who} {name}={value!r} is not a finite number")
        if not (_finite(self.v_mps) and 0 <= self.v_mps <= vtype.v_max_mps):
            raise InputError(f"{who} v_mps={self.v_mps} is not allowed; 0 <= v_mps <= v_max_mps={vtype.v_max_mps:g}")
        if not _finite(self.depart_s, 0.0):
            raise InputError(f"{who} depart_s={self.depart_s!r} is not allowed; it must be >= 0")
        if not isinstance(self.lane, int) or isinstance(self.lane, bool) or self.lane < 0:
            raise InputError(f"{who} lane={self.lane!r} is not allowed; it must be an integer >= 0")
        if self.lane_change not in LANE_CHANGES:
            raise InputError(f"{who} lane_change={self.lane_change!r} is not one of {', '.join(LANE_CHANGES)}")


@dataclass(frozen=True)
class VTypeShare:
    """One vehicle type of the generated background traffic and its share of the vehicles."""

    id: str
    share: float


@dataclass(frozen=True)
class Traffic:
    """Background traffic generated for the run (SUMO drives it; the route files add their own).

    flow_vph: vehicles per hour entering at the start of a straight road or highway, split evenly over
    the lanes; ramp_flow_vph: at the highway's on-ramp; random_trips_vph: randomTrips.py trips over a
    grid or the user's network; fill_veh_per_km: vehicles per km of road (all lanes) placed at t = 0
    on a straight road, ring or highway. vtypes: the mix of SUMO vehicle types (a type defined in the
    user's files is used as defined, else the vehicle class of that name with SUMO's defaults).
    action_step_s: how often the generated types' drivers decide (SUMO's actionStepLength, s; None:
    every step, SUMO's default); 1 s makes SUMO's step about 3 times cheaper on a busy highway.
    Generated vehicles depart until until_s (s, the run's duration).
    """

    flow_vph: float = 0.0
    ramp_flow_vph: float = 0.0
    random_trips_vph: float = 0.0
    fill_veh_per_km: float = 0.0
    vtypes: tuple[VTypeShare, ...] = (VTypeShare("passenger", 0.9), VTypeShare("truck", 0.1))
    action_step_s: float | None = None
    until_s: float = 3600.0

    @property
    def generated(self) -> bool:
        return any((self.flow_vph, self.ramp_flow_vph, self.random_trips_vph, self.fill_veh_per_km))

    def check(self, road: str) -> None:
        allowed = {"flow_vph": ("straight", "highway"), "ramp_flow_vph": ("highway",),
                   "random_trips_vph": ("grid", "sumo"), "fill_veh_per_km": ROADS_BY_X}
        for name, kinds in allowed.items():
            value = getattr(self, name)
            if not _finite(value, 0.0):
                raise InputError(f"traffic.{name}: {value!r} is not allowed; it must be >= 0")
            if value and road not in kinds:
                raise InputError(f"traffic.{name}: not on a {road!r} road; only on {', '.join(kinds)}")
        if self.action_step_s is not None and not (_finite(self.action_step_s) and self.action_step_s > 0):
            raise InputError(f"traffic.action_step_s: {self.action_step_s!r} is not allowed; it must be > 0")
        if not (_finite(self.until_s) and self.until_s > 0):
            raise InputError(f"traffic.until_s: {self.until_s!r} is not allowed; it must be > 0")
        if not self.vtypes:
            raise InputError("traffic.vtypes: empty; give at least one {id, share}")
        ids = [t.id for t in self.vtypes]
        if len(set(ids)) != len(ids) or not all(isinstance(i, str) and i for i in ids):
            raise InputError(f"traffic.vtypes: ids {ids} must be unique non-empty strings")
        for t in self.vtypes:
            if not (_finite(t.share) and t.share > 0):
                raise InputError(f"traffic.vtypes: share of {t.id!r} = {t.share!r}; it must be > 0")
        total = sum(t.share for t in self.vtypes)
        if abs(total - 1.0) > 1e-9:
            raise InputError(f"traffic.vtypes: the shares sum to {total:g}; they must sum to 1")
