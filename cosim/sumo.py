"""SUMO adapter: one single-lane road, vehicles driven only by commanded accelerations.

SUMO runs in-process through libsumo (one simulation per process at a time), or in sumo-gui through
TraCI with ``gui=True``. Integration is SUMO's ballistic method (``--step-method.ballistic``): over a
step of length dt a command u moves a vehicle with the constant acceleration a = (v' - v) / dt,

    v' = clip(v + u dt, 0, v_max),    x' = x + (v + v') dt / 2,

the exact solution of x'' = a over the step. a equals u unless the speed limits cut it (a vehicle
stops, never reverses, and never exceeds v_max). SUMO's default Euler update (x' = x + v' dt) would
add an error of u dt^2 / 2 per step. The speed is imposed with ``vehicle.setSpeed`` under speed mode 0;
measured on SUMO 1.28, setSpeed and setAcceleration give the same v', a and x' bit for bit, and
neither clips at the vType's maxSpeed, so the adapter clips.

Positions x_m are front-bumper positions in metres from the road's start; on the ring they are
unwrapped (start position plus SUMO's odometer), so they keep increasing across laps.

The road network (netconvert, 0.1 s) is built once per road and kept in the user cache,
``$XDG_CACHE_HOME/v2x-cosim/sumo-net`` (default ``~/.cache``), under a hash of netconvert's input
files, options and binary; every run folder gets its own copy.
"""

from __future__ import annotations

import hashlib
import math
import os
import shutil
import subprocess
import xml.etree.ElementTree as ET
from contextlib import redirect_stdout
from dataclasses import dataclass
from io import StringIO
from pathlib import Path

import numpy as np

with redirect_stdout(StringIO()):  # libsumo prints a pyarrow version warning on import
    import libsumo

ROADS = ("straight", "ring")
COLLISION_ACTIONS = ("warn", "teleport", "remove")
RING_EDGES = 4  # the ring is this many equal edges (netconvert rejects an edge from a node to itself)
NETCONVERT_OPTIONS = ("--no-internal-links", "--no-turnarounds", "--no-warnings")


@dataclass(frozen=True)
class VehicleType:
    """Vehicle type shared by all vehicles: length and min gap in m, a_max in m/s^2, v_max in m/s."""

    length_m: float
    min_gap_m: float
    a_max_mps2: float
    v_max_mps: float


@dataclass(frozen=True)
class VehicleStart:
    """Initial state: front-bumper position along the road from its start (m) and speed (m/s)."""

    id: str
    x_m: float
    v_mps: float


@dataclass(frozen=True)
class Truth:
    """Ground truth at t_s (s); arrays in the order of SumoSim.ids, NaN for a vehicle not on the road.

    a_mps2 is the acceleration SUMO applied in the last step; gap_m the bumper-to-bumper distance
    (own front to the rear of the vehicle ahead, m) and rel_speed_mps the speed of the vehicle ahead
    minus own (m/s), NaN without a vehicle ahead; ahead the id of that vehicle.
    """

    t_s: float
    x_m: np.ndarray
    v_mps: np.ndarray
    a_mps2: np.ndarray
    gap_m: np.ndarray
    rel_speed_mps: np.ndarray
    ahead: list[str | None]


@dataclass(frozen=True)
class Collision:
    """A collision SUMO detected at t_s (s); kind is SUMO's collision type (e.g. "collision")."""

    t_s: float
    collider: str
    victim: str
    kind: str


class SumoSim:
    """One road with vehicles in SUMO; ``step`` applies one acceleration command per vehicle.

    road "straight" is one lane of length_m (a vehicle leaves the road when its front passes the
    end); "ring" a closed one-lane loop of circumference length_m. The network and the vehicle files
    are written into run_dir. step_s (s) is SUMO's step length, a multiple of 1 ms. collision_action
    is SUMO's ``--collision.action``: "warn" keeps the vehicles going, "teleport" and "remove" take
    the collider (and for "remove" the victim) off the road; only a physical overlap is a collision.
    """

    _open = False  # libsumo holds one simulation per process

    def __init__(self, run_dir: Path, road: str, length_m: float, vtype: VehicleType,
                 vehicles: list[VehicleStart], step_s: float, seed: int = 0,
                 gui: bool = False, collision_action: str = "warn"):
        _validate(road, length_m, vtype, vehicles, step_s, seed, collision_action)
        if gui and not os.environ.get("DISPLAY"):
            raise ValueError("gui=True (--gui) needs a display, but DISPLAY is not set; run without --gui")
        if SumoSim._open:
            raise RuntimeError("a SumoSim is already open in this process; libsumo runs one at a time")
        self.ids = [v.id for v in vehicles]
        self._road, self._length_m, self._step_s = road, float(length_m), float(step_s)
        self._vtype = vtype
        self._x0 = np.array([v.x_m for v in vehicles], dtype=float)
        run_dir = Path(run_dir)
        run_dir.mkdir(parents=True, exist_ok=True)
        net, add, rou = _write_inputs(run_dir, road, self._length_m, vtype, vehicles, self._step_s)
        if gui:
            import traci
        self._api = traci if gui else libsumo
        cmd = [_binary("sumo-gui") if gui else "sumo", "-n", str(net), "-a", str(add), "-r", str(rou),
               "--step-length", f"{step_s:.3f}", "--step-method.ballistic", "true", "--seed", str(seed),
               "--collision.action", collision_action, "--collision.mingap-factor", "0",
               "--time-to-teleport", "-1", "--no-step-log", "--no-warnings", "--duration-log.disable"]
        if gui:
            cmd += ["--start", "--quit-on-end"]
        self._api.start(cmd)  # on failure there is nothing to close
        SumoSim._open = True
        try:
            self._api.simulationStep()  # SUMO inserts vehicles during a step: that step is t = 0
            self._t0 = self._api.simulation.getTime()
            for vid in self.ids:
                self._api.vehicle.setSpeedMode(vid, 0)
            self._truth = self._read()
            self._check_start(vehicles)
        except BaseException:
            self.close()
            raise

    def truth(self) -> Truth:
        """Ground truth now."""
        return self._truth

    def step(self, accel_mps2: np.ndarray) -> list[Collision]:
        """Apply one commanded acceleration per vehicle (m/s^2, order of ids) for one step and advance
        SUMO by step_s; returns the collisions SUMO detected in that step. Commands for vehicles not on
        the road are ignored."""
        u = np.asarray(accel_mps2, dtype=float)
        if u.shape != (len(self.ids),) or not np.all(np.isfinite(u)):
            raise ValueError(f"accel_mps2: need {len(self.ids)} finite values (one per vehicle), "
                             f"got shape {u.shape}")
        v_new = np.clip(self._truth.v_mps + u * self._step_s, 0.0, self._vtype.v_max_mps)
        for vid, v in zip(self.ids, v_new.tolist()):
            if not math.isnan(v):
                self._api.vehicle.setSpeed(vid, v)
        self._api.simulationStep()
        self._truth = self._read()
        return [Collision(self._truth.t_s, c.collider, c.victim, c.type)
                for c in self._api.simulation.getCollisions()]

    def close(self) -> None:
        """End the simulation (idempotent)."""
        if self._api is not None:
            self._api.close()
            self._api = None
            SumoSim._open = False

    def __enter__(self) -> SumoSim:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _read(self) -> Truth:
        veh = self._api.vehicle
        on_road = set(veh.getIDList())
        state = np.full((len(self.ids), 3), np.nan)
        for i, vid in enumerate(self.ids):
            if vid in on_road:
                state[i] = veh.getSpeed(vid), veh.getAcceleration(vid), veh.getDistance(vid)
        v, a = state[:, 0], state[:, 1]
        x = self._x0 + state[:, 2]
        gap, rel, ahead = _ahead(x, v, self.ids, self._vtype.length_m,
                                 self._length_m if self._road == "ring" else None)
        t = round(self._api.simulation.getTime() - self._t0, 6)
        return Truth(t, x, v, a, gap, rel, ahead)

    def _check_start(self, vehicles: list[VehicleStart]) -> None:
        seg = self._length_m / RING_EDGES if self._road == "ring" else 0.0
        for i, s in enumerate(vehicles):
            if self._truth.v_mps[i] != s.v_mps or math.isnan(self._truth.x_m[i]):
                raise RuntimeError(f"SUMO did not insert vehicle {s.id!r} at v_mps={s.v_mps}")
            edge = self._api.vehicle.getRoadID(s.id)
            x = self._api.vehicle.getLanePosition(s.id) + (seg * int(edge[1:]) if seg else 0.0)
            if abs(x - s.x_m) > 1e-6:
                raise RuntimeError(f"SUMO inserted vehicle {s.id!r} at x_m={x}, not {s.x_m}")


def _ahead(x: np.ndarray, v: np.ndarray, ids: list[str], length_m: float, ring_m: float | None):
    """Gap (m), relative speed (m/s) and id of the vehicle ahead of each vehicle (NaN/None if none)."""
    n = len(ids)
    gap, rel, ahead = np.full(n, np.nan), np.full(n, np.nan), [None] * n
    on = np.flatnonzero(~np.isnan(x))
    if len(on) < 2:
        return gap, rel, ahead
    pos = np.mod(x[on], ring_m) if ring_m else x[on]
    order = on[np.argsort(pos, kind="stable")]
    back, front = (order, np.roll(order, -1)) if ring_m else (order[:-1], order[1:])
    dist = x[front] - x[back]
    gap[back] = (np.mod(dist, ring_m) if ring_m else dist) - length_m
    rel[back] = v[front] - v[back]
    for b, f in zip(back.tolist(), front.tolist()):
        ahead[b] = ids[f]
    return gap, rel, ahead


def _validate(road, length_m, vtype, vehicles, step_s, seed, collision_action) -> None:
    if road not in ROADS:
        raise ValueError(f"road: {road!r} is not one of {', '.join(ROADS)}")
    if not (math.isfinite(length_m) and length_m > 0):
        raise ValueError(f"length_m: {length_m} is not allowed; the road length must be > 0 m")
    for field in ("length_m", "a_max_mps2", "v_max_mps"):
        value = getattr(vtype, field)
        if not (math.isfinite(value) and value > 0):
            raise ValueError(f"vtype.{field}: {value} is not allowed; it must be > 0")
    if not (math.isfinite(vtype.min_gap_m) and vtype.min_gap_m >= 0):
        raise ValueError(f"vtype.min_gap_m: {vtype.min_gap_m} is not allowed; it must be >= 0")
    ms = step_s * 1000
    if not (math.isfinite(step_s) and step_s > 0 and abs(ms - round(ms)) < 1e-9):
        raise ValueError(f"step_s: {step_s} is not allowed; it must be a positive multiple of 0.001 s")
    if not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed: {seed!r} is not allowed; it must be an integer >= 0")
    if collision_action not in COLLISION_ACTIONS:
        raise ValueError(f"collision_action: {collision_action!r} is not one of {', '.join(COLLISION_ACTIONS)}")
    if not vehicles:
        raise ValueError("vehicles: empty; at least one vehicle is needed")
    seen = set()
    lo = 0.0 if road == "ring" else vtype.length_m
    for s in vehicles:
        if not isinstance(s.id, str) or not s.id or s.id in seen:
            raise ValueError(f"vehicles: id {s.id!r} is empty or duplicate; ids must be unique strings")
        seen.add(s.id)
        if not (math.isfinite(s.x_m) and lo <= s.x_m < length_m):
            raise ValueError(f"vehicles: {s.id!r} x_m={s.x_m} is outside the road; allowed "
                             f"{lo:g} <= x_m < {length_m:g} (front bumper, vehicle length {vtype.length_m:g} m)")
        if not (math.isfinite(s.v_mps) and 0 <= s.v_mps <= vtype.v_max_mps):
            raise ValueError(f"vehicles: {s.id!r} v_mps={s.v_mps} is not allowed; "
                             f"0 <= v_mps <= v_max_mps={vtype.v_max_mps:g}")
    x = np.array([s.x_m for s in vehicles])
    order = np.argsort(x, kind="stable")
    gaps = np.diff(x[order]) - vtype.length_m
    if road == "ring" and len(x) > 1:
        gaps = np.append(gaps, x[order[0]] + length_m - x[order[-1]] - vtype.length_m)
    bad = np.flatnonzero(gaps < 0)
    if len(bad):
        back, front = vehicles[order[bad[0]]], vehicles[order[(bad[0] + 1) % len(x)]]
        raise ValueError(f"vehicles: {back.id!r} (x_m={back.x_m}) overlaps {front.id!r} (x_m={front.x_m}); "
                         f"front bumpers must be at least the vehicle length {vtype.length_m:g} m apart")


def _write_inputs(run_dir: Path, road: str, length_m: float, vtype: VehicleType,
                  vehicles: list[VehicleStart], step_s: float) -> tuple[Path, Path, Path]:
    """Write the network (built with netconvert), the vType/routes and the vehicles; their paths."""
    speed = f"{vtype.v_max_mps!r}"
    if road == "straight":
        nodes = [("n0", 0.0, 0.0), ("n1", length_m, 0.0)]
        edges = [{"id": "e0", "from": "n0", "to": "n1", "length": f"{length_m!r}", "speed": speed}]
    else:
        radius, seg = length_m / (2 * math.pi), length_m / RING_EDGES
        arc = [radius * np.exp(2j * np.pi * k / (8 * RING_EDGES)) for k in range(8 * RING_EDGES + 1)]
        nodes = [(f"n{i}", arc[8 * i].real, arc[8 * i].imag) for i in range(RING_EDGES)]
        edges = [{"id": f"e{i}", "from": f"n{i}", "to": f"n{(i + 1) % RING_EDGES}", "length": f"{seg!r}",
                  "speed": speed, "shape": " ".join(f"{p.real:.4f},{p.imag:.4f}" for p in arc[8 * i:8 * i + 9])}
                 for i in range(RING_EDGES)]
    nod, edg, net = run_dir / "road.nod.xml", run_dir / "road.edg.xml", run_dir / "road.net.xml"
    _write_xml(nod, "nodes", [("node", {"id": i, "x": f"{x:.4f}", "y": f"{y:.4f}"}) for i, x, y in nodes])
    _write_xml(edg, "edges", [("edge", {**e, "numLanes": "1"}) for e in edges])
    _netconvert(nod, edg, net)

    n_edges = 1 if road == "straight" else RING_EDGES
    seg = length_m / n_edges
    a = f"{vtype.a_max_mps2!r}"
    add = [("vType", {"id": "automaton", "length": f"{vtype.length_m!r}", "minGap": f"{vtype.min_gap_m!r}",
                      "accel": a, "decel": a, "emergencyDecel": a, "maxSpeed": speed, "sigma": "0",
                      "tau": f"{step_s!r}", "speedFactor": "1", "speedDev": "0"})]
    add += [("route", {"id": f"r{i}", "edges": " ".join(f"e{(i + k) % n_edges}" for k in range(n_edges))})
            for i in range(n_edges)]
    if road == "ring":  # entering edge i, a vehicle gets route r{i} again: it goes round forever
        add += [("rerouter", {"id": f"loop{i}", "edges": f"e{i}"}, [("interval", {"begin": "0", "end": "1e12"},
                 [("routeProbReroute", {"id": f"r{i}"})])]) for i in range(n_edges)]
    rou = []
    for s in vehicles:
        edge = min(int(s.x_m // seg), n_edges - 1)
        rou.append(("vehicle", {"id": s.id, "type": "automaton", "route": f"r{edge}", "depart": "0",
                                "departPos": f"{s.x_m - edge * seg!r}", "departSpeed": f"{s.v_mps!r}",
                                "insertionChecks": "none"}))
    add_path, rou_path = run_dir / "road.add.xml", run_dir / "vehicles.rou.xml"
    _write_xml(add_path, "additional", add)
    _write_xml(rou_path, "routes", rou)
    return net, add_path, rou_path


def _netconvert(nod: Path, edg: Path, net: Path) -> None:
    """Build ``net`` from the node and edge files (all in one folder), or copy it from the cache."""
    binary = _binary("netconvert")
    stat = os.stat(binary)
    key = hashlib.sha256(b"\0".join([nod.read_bytes(), edg.read_bytes(), " ".join(NETCONVERT_OPTIONS).encode(),
                                     f"{binary} {stat.st_size} {stat.st_mtime_ns}".encode()])).hexdigest()
    cached = _cache_dir() / f"{key}.net.xml"
    if cached.is_file():
        shutil.copyfile(cached, net)
        return
    # relative names, so that the header netconvert writes into the network names no folder
    proc = subprocess.run([binary, "--node-files", nod.name, "--edge-files", edg.name, "-o", net.name,
                           *NETCONVERT_OPTIONS], cwd=net.parent, capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"netconvert failed on {edg}: {proc.stderr.strip()}")
    try:  # a unique name renamed into place: concurrent runs never see a partial file
        cached.parent.mkdir(parents=True, exist_ok=True)
        partial = cached.with_name(f"{key}.{os.getpid()}.partial")
        shutil.copyfile(net, partial)
        os.replace(partial, cached)
    except OSError:  # no writable cache: every run builds its network
        pass


def _cache_dir() -> Path:
    """The folder of cached road networks."""
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "v2x-cosim" / "sumo-net"


def _write_xml(path: Path, root: str, children: list) -> None:
    """children: (tag, attributes) or (tag, attributes, children) tuples."""
    def build(parent, items):
        for tag, attrs, *sub in items:
            build(ET.SubElement(parent, tag, attrs), sub[0] if sub else [])
    tree = ET.Element(root)
    build(tree, children)
    ET.indent(tree)
    ET.ElementTree(tree).write(path, encoding="utf-8", xml_declaration=True)


def _binary(name: str) -> str:
    """Path of a SUMO program: the eclipse-sumo package's bin, else PATH."""
    try:
        import sumo
        path = Path(sumo.SUMO_HOME) / "bin" / name
        if path.is_file():
            return str(path)
    except ImportError:
        pass
    found = shutil.which(name)
    if found is None:
        raise FileNotFoundError(f"SUMO program {name!r} not found: pip install 'eclipse-sumo>=1.20' "
                                f"(it ships netconvert and sumo-gui) or put SUMO's bin on PATH")
    return found

