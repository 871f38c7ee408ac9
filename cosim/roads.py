"""The built-in road networks: straight road, ring, highway with ramps, grid.

Each network is built with SUMO's netconvert or netgenerate once per set of inputs and kept in the
user cache, ``$XDG_CACHE_HOME/v2x-cosim/sumo-net`` (default ``~/.cache``), under a hash of the tool's
input files, options and binary; every run folder gets its own copy. The straight road, the ring
and the highway have no internal junction lanes (``--no-internal-links``), so the distance along
the road is the sum of the edge lengths; the grid has them, as a city map does.

Geometry (x along the road from its start, lanes numbered from the right, 3.2 m wide):

- straight: one edge ``e0`` from (0, 0) to (length_m, 0).
- ring: edges ``e0`` .. ``e3`` of length_m / 4 on a circle of circumference length_m, centred on
  (0, 0), counter-clockwise from (r, 0).
- highway: the carriageway runs along +x (L/3 and 2L/3 rounded to 0.01 m): ``main0`` [0, L/3], ``merge`` [L/3, L/3 + 250 m] with the
  acceleration lane as lane 0 (it ends there), ``main1``, ``diverge`` [2L/3 - 250 m, 2L/3] with the
  deceleration lane as lane 0, ``main2`` [2L/3, L]. The single-lane ``onramp`` (300 m) joins lane 0
  of ``merge``; the ``offramp`` (300 m) leaves from lane 0 of ``diverge``. Ramps have the speed
  limit 22.22 m/s (80 km/h) or the road's if lower.
- grid: netgenerate's ``--grid`` with junctions x junctions junctions ``A0`` .. and block_m between
  them, two-way streets (edges like ``A0A1``), priority junctions, SUMO's default junction layout.
"""
from __future__ import annotations

import hashlib
import math
import os
import shutil
import subprocess
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cosim.sumo_files import write_xml
from cosim.sumo_inputs import Road

RING_EDGES = 4  # the ring is this many equal edges (netconvert rejects an edge from a node to itself)
NETCONVERT_OPTIONS = ("--no-internal-links", "--no-turnarounds", "--offset.disable-normalization", "--no-warnings")
AUX_LANE_M = 250.0      # highway acceleration and deceleration lanes
RAMP_M = 300.0          # highway on-ramp and off-ramp
RAMP_SPEED_MPS = 22.22  # 80 km/h
RAMP_ANGLE = math.radians(6.0)
RAMP_PARALLEL_M = 40.0  # the ramps' ends run beside the carriageway, so the junctions stay small
LANE_WIDTH_M = 3.2


@dataclass(frozen=True)
class Layout:
    """A built-in road: its network and the edges along it in driving order.

    starts_m: x of each edge's start along the road; shifts: the SUMO lane index of the road's lane 0
    on each edge (1 on the highway's edges with an auxiliary lane). ring_m: the circumference of a
    ring (None otherwise). ramp / exit: the highway's routes from the on-ramp and to the off-ramp.
    """

    net: Path
    edges: tuple[str, ...]
    starts_m: tuple[float, ...]
    shifts: tuple[int, ...]
    lanes: int
    length_m: float
    ring_m: float | None = None
    ramp: tuple[str, ...] = ()
    exit: tuple[str, ...] = ()

    def locate(self, x_m: float) -> int:
        """Index of the edge that holds road position x_m (its front bumper)."""
        i = int(np.searchsorted(self.starts_m, x_m, side="right")) - 1
        return min(max(i, 0), len(self.edges) - 1)


def build(road: Road, speed_mps: float, folder: Path) -> Layout | Path:
    """Write the network of a built-in road into folder; its Layout (grid: the network's path)."""
    net = folder / "road.net.xml"
    lanes = road.lane_count
    if road.kind == "grid":
        _generate(net, ["--grid", "--grid.number", str(road.junctions), "--grid.length", f"{road.block_m!r}",
                        "--default.lanenumber", str(lanes), "--default.speed", f"{speed_mps!r}"])
        return net
    length = float(road.length_m)
    speed = f"{speed_mps!r}"
    if road.kind == "straight":
        nodes = [("n0", 0.0, 0.0), ("n1", length, 0.0)]
        edges = [{"id": "e0", "from": "n0", "to": "n1", "length": f"{length!r}", "speed": speed,
                  "numLanes": str(lanes)}]
        _convert(folder, nodes, edges)
        return Layout(net, ("e0",), (0.0,), (0,), lanes, length)
    if road.kind == "ring":
        radius, seg = length / (2 * math.pi), length / RING_EDGES
        arc = [radius * np.exp(2j * np.pi * k / (8 * RING_EDGES)) for k in range(8 * RING_EDGES + 1)]
        nodes = [(f"n{i}", arc[8 * i].real, arc[8 * i].imag) for i in range(RING_EDGES)]
        edges = [{"id": f"e{i}", "from": f"n{i}", "to": f"n{(i + 1) % RING_EDGES}", "length": f"{seg!r}",
                  "speed": speed, "shape": " ".join(f"{p.real:.4f},{p.imag:.4f}" for p in arc[8 * i:8 * i + 9]),
                  "numLanes": str(lanes)}
                 for i in range(RING_EDGES)]
        _convert(folder, nodes, edges)
        return Layout(net, tuple(f"e{i}" for i in range(RING_EDGES)),
                      tuple(seg * i for i in range(RING_EDGES)), (0,) * RING_EDGES, lanes, length, ring_m=length)
    return _highway(folder, length, lanes, speed_mps)


def _highway(folder: Path, length: float, lanes: int, speed_mps: float) -> Layout:
    merge, diverge = round(length / 3, 2), round(2 * length / 3, 2)  # netconvert keeps lengths to 0.01 m
    xs = {"start": 0.0, "merge_begin": merge, "merge_end": merge + AUX_LANE_M,
          "diverge_begin": diverge - AUX_LANE_M, "diverge_end": diverge, "end": length}
    dx, dy = RAMP_M * math.cos(RAMP_ANGLE), RAMP_M * math.sin(RAMP_ANGLE)
    side = -LANE_WIDTH_M * lanes  # the ramps' edge line beside the carriageway's lane 0
    nodes = [(n, x, 0.0) for n, x in xs.items()]
    nodes += [("ramp_start", merge - RAMP_PARALLEL_M - dx, side - dy), ("exit_end", diverge + RAMP_PARALLEL_M + dx, side - dy)]
    shapes = {n: _box(xs[n], lanes) for n in ("merge_begin", "merge_end", "diverge_begin", "diverge_end")}
    main = [("main0", "start", "merge_begin", lanes), ("merge", "merge_begin", "merge_end", lanes + 1),
            ("main1", "merge_end", "diverge_begin", lanes), ("diverge", "diverge_begin", "diverge_end", lanes + 1),
            ("main2", "diverge_end", "end", lanes)]
    speed, ramp_speed = f"{speed_mps!r}", f"{min(speed_mps, RAMP_SPEED_MPS)!r}"
    edges = [{"id": e, "from": a, "to": b, "length": f"{xs[b] - xs[a]!r}", "speed": speed,
              "numLanes": str(n), "priority": "2"} for e, a, b, n in main]
    edges += [{"id": "onramp", "from": "ramp_start", "to": "merge_begin", "length": f"{RAMP_M!r}",
               "speed": ramp_speed, "numLanes": "1", "priority": "1",
               "shape": _points([(merge - RAMP_PARALLEL_M - dx, side - dy), (merge - RAMP_PARALLEL_M, side),
                                 (merge - 1.0, side)])},
              {"id": "offramp", "from": "diverge_end", "to": "exit_end", "length": f"{RAMP_M!r}",
               "speed": ramp_speed, "numLanes": "1", "priority": "1",
               "shape": _points([(diverge + 1.0, side), (diverge + RAMP_PARALLEL_M, side),
                                 (diverge + RAMP_PARALLEL_M + dx, side - dy)])}]
    cons = [("onramp", "merge", 0, 0), ("diverge", "offramp", 0, 0)]
    for i in range(lanes):  # lane i of the carriageway is lane i + 1 beside an auxiliary lane
        cons += [("main0", "merge", i, i + 1), ("merge", "main1", i + 1, i),
                 ("main1", "diverge", i, i + 1), ("diverge", "main2", i + 1, i)]
    connections = [{"from": a, "to": b, "fromLane": str(i), "toLane": str(j)} for a, b, i, j in cons]
    _convert(folder, nodes, edges, connections, shapes)
    names = tuple(e for e, *_ in main)
    return Layout(folder / "road.net.xml", names, tuple(xs[a] for _, a, _, _ in main), (0, 1, 0, 1, 0),
                  lanes, length, ramp=("onramp", *names[1:]), exit=(*names[:4], "offramp"))


def _box(x: float, lanes: int) -> str:
    """A junction's outline: 2 m long, across the carriageway and its auxiliary lane."""
    w = -LANE_WIDTH_M * (lanes + 1)
    return _points([(x - 1.0, 0.0), (x + 1.0, 0.0), (x + 1.0, w), (x - 1.0, w)])


def _points(points: list[tuple[float, float]]) -> str:
    return " ".join(f"{x:.4f},{y:.4f}" for x, y in points)


def _convert(folder: Path, nodes: list, edges: list, connections: list | None = None,
             shapes: dict[str, str] | None = None) -> None:
    """Write node, edge (and connection) files and build road.net.xml with netconvert; shapes: custom
    junction outlines by node id."""
    nod, edg, con = folder / "road.nod.xml", folder / "road.edg.xml", folder / "road.con.xml"
    shapes = shapes or {}
    write_xml(nod, "nodes", [("node", {"id": i, "x": f"{x:.4f}", "y": f"{y:.4f}",
                                       **({"shape": shapes[i]} if i in shapes else {})}) for i, x, y in nodes])
    write_xml(edg, "edges", [("edge", e) for e in edges])
    inputs, args = [nod, edg], ["--node-files", nod.name, "--edge-files", edg.name]
    if connections:
        write_xml(con, "connections", [("connection", c) for c in connections])
        inputs.append(con)
        args += ["--connection-files", con.name]
    _cached("netconvert", [*args, *NETCONVERT_OPTIONS], inputs, folder / "road.net.xml")


def _generate(net: Path, options: list[str]) -> None:
    net.parent.mkdir(parents=True, exist_ok=True)
    _cached("netgenerate", [*options, "--no-warnings"], [], net)


def _cached(tool: str, args: list[str], inputs: list[Path], out: Path) -> None:
    """Build ``out`` with ``tool args -o out`` (run in out's folder, where the inputs are), or copy it
    from the cache."""
    binary = binary_path(tool)
    stat = os.stat(binary)
    key = hashlib.sha256(b"\0".join([*(p.read_bytes() for p in inputs), " ".join(args).encode(),
                                     f"{binary} {stat.st_size} {stat.st_mtime_ns}".encode()])).hexdigest()
    cached = _cache_dir() / f"{key}.net.xml"
    if cached.is_file():
        shutil.copyfile(cached, out)
        return
    # relative names, so that the header the tool writes into the network names no folder
    proc = subprocess.run([binary, *args, "-o", out.name], cwd=out.parent, capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        raise RuntimeError(f"{tool} failed in {out.parent}: {proc.stderr.strip()}")
    try:  # a unique name renamed into place: concurrent runs never see a partial file
        cached.parent.mkdir(parents=True, exist_ok=True)
        partial = cached.with_name(f"{key}.{os.getpid()}.partial")
        shutil.copyfile(out, partial)
        os.replace(partial, cached)
    except OSError:  # no writable cache: every run builds its network
        pass


def _cache_dir() -> Path:
    """The folder of cached road networks."""
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "v2x-cosim" / "sumo-net"


def sumo_home() -> Path | None:
    """SUMO_HOME of the eclipse-sumo package, or None without it."""
    try:
        import sumo
    except ImportError:
        return None
    return Path(sumo.SUMO_HOME)


def binary_path(name: str) -> str:
    """Path of a SUMO program: the eclipse-sumo package's bin, else PATH."""
    home = sumo_home()
    if home is not None and (home / "bin" / name).is_file():
        return str(home / "bin" / name)
    found = shutil.which(name)
    if found is None:
        raise FileNotFoundError(f"SUMO program {name!r} not found: pip install 'eclipse-sumo>=1.20' "
                                f"(it ships netconvert and sumo-gui) or put SUMO's bin on PATH")
    return found
