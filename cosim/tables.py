"""The tables of a scenario file other than the vehicles and the network, each a frozen dataclass
validated on construction, and the one way every table is read from TOML (``build``).

Every problem is a ``ScenarioError`` of one line: ``<table>.<key> = <value>: <what is allowed>``.
"""
from __future__ import annotations

import functools
import math
import re
import types
import typing
from dataclasses import dataclass, field, fields

from cosim import bus
from vehicles import AccParams, CaccParams

NAME_PATTERN = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]{0,63}")
"""Scenario names, vehicle and RSU ids: letters, digits, '.', '_' and '-', at most 64 characters,
starting with a letter or digit (a name becomes a folder name; an id goes into file names)."""
NAME_RULE = "must be 1-64 letters, digits, '.', '_' or '-', starting with a letter or digit"
USER_CLASS = re.compile(r"[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)*:[A-Za-z_][A-Za-z0-9_]*")
"""A user's controller class: ``package.module:Class``."""
SEED_MAX = 2**31 - 1
"""The largest seed SUMO takes (a signed 32-bit integer)."""


class ScenarioError(ValueError):
    """Invalid scenario: the message names the key, the value and what is allowed."""


def check(ok: bool, key: str, value, allowed: str) -> None:
    """ScenarioError ``key = value: allowed`` unless ``ok``."""
    if not ok:
        raise ScenarioError(f"{key} = {value!r}: {allowed}")


def is_finite(x) -> bool:
    """A finite int or float (not a bool)."""
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


def safe_name(text: str) -> str:
    """``text`` with every character outside NAME_PATTERN replaced by '_' (for file stems)."""
    out = re.sub(r"[^A-Za-z0-9._-]", "_", text)[:64]
    return out if out and out[0].isalnum() else f"s{out}"[:64]


def _convert(key: str, value, hint):
    """Check a TOML value against a dataclass field type (an int given for a float is accepted)."""
    origin = typing.get_origin(hint)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(hint) if a is not type(None)]
        return None if value is None else _convert(key, value, args[0])
    if hint is bool:
        check(isinstance(value, bool), key, value, "must be true or false")
    elif hint is int:
        check(isinstance(value, int) and not isinstance(value, bool), key, value, "must be an integer")
    elif hint is float:
        check(is_finite(value), key, value, "must be a finite number")
        value = float(value)
    elif hint is str or origin is typing.Literal:
        check(isinstance(value, str), key, value, "must be a string")
    elif origin in (tuple, list):
        check(isinstance(value, (list, tuple)), key, value, "must be a list")
        item = typing.get_args(hint)[0] if typing.get_args(hint) else None
        value = tuple(_convert(f"{key}[{i}]", v, item) if item not in (None, Ellipsis) else v
                      for i, v in enumerate(value))
    return value


@functools.cache
def _hints(cls) -> dict:
    """The resolved field types of a dataclass (resolving them is most of the cost of ``build``)."""
    return typing.get_type_hints(cls)


def build(cls, prefix: str, table):
    """A dataclass ``cls`` from a TOML table: unknown keys, wrong types and violated
    constraints are ``ScenarioError``s naming ``prefix.key``."""
    table = {} if table is None else table
    check(isinstance(table, dict), prefix, table, "must be a table")
    hints = _hints(cls)
    names = [f.name for f in fields(cls) if f.init]
    unknown = sorted(set(table) - set(names))
    if unknown:
        raise ScenarioError(f"{prefix}.{unknown[0]}: unknown key; allowed: {', '.join(names)}")
    values = {k: _convert(f"{prefix}.{k}", v, hints[k]) for k, v in table.items()}
    try:
        return cls(**values)
    except ScenarioError as err:
        raise ScenarioError(f"{prefix}.{err}") from None
    except ValueError as err:  # the dataclass's own validation: "field = value violates ..."
        raise ScenarioError(f"{prefix}.{err}") from None


@dataclass(frozen=True)
class RunConfig:
    """``[run]``: simulated time and step (s), seed, and whether a collision ends the run."""

    duration_s: float = 150.0
    step_s: float = 0.1
    seed: int = 1
    stop_on_collision: bool = False

    def __post_init__(self):
        check(self.duration_s > 0, "duration_s", self.duration_s, "must be > 0")
        check(0 < self.step_s <= 1.0, "step_s", self.step_s, "must be in (0, 1] s")
        check(self.duration_s >= self.step_s, "duration_s", self.duration_s, "must be >= step_s")
        check(0 <= self.seed <= SEED_MAX, "seed", self.seed, f"must be in [0, {SEED_MAX}] (SUMO's --seed)")


ROAD_KINDS = ("straight", "ring", "highway", "grid", "sumo")
ROADS_BY_X = ("straight", "ring", "highway")
"""Roads on which x_m places a vehicle (position along the road); on the others a vehicle drives a route."""
ROAD_FILES = ("config_file", "net_file", "route_files", "additional_files")
"""Keys of ``[road]`` that name input files."""


@dataclass(frozen=True)
class RoadConfig:
    """``[road]``: a built-in road of ``length_m`` metres with ``lanes`` per direction (straight,
    ring, highway with an on- and an off-ramp, grid of ``junctions`` x ``junctions`` junctions
    ``block_m`` apart), or the user's SUMO files (kind ``sumo``: ``config_file``, or ``net_file``
    with ``route_files`` and ``additional_files``; ``sumo_args`` go last). ``speed_limit_mps``
    0: the vehicles' v_max (13.89 m/s on the grid). Paths as given; the scenario resolves them."""

    kind: str = "straight"
    length_m: float = 8000.0
    lanes: int = 1
    speed_limit_mps: float = 0.0
    junctions: int = 5
    block_m: float = 200.0
    config_file: str = ""
    net_file: str = ""
    route_files: tuple[str, ...] = ()
    additional_files: tuple[str, ...] = ()
    sumo_args: tuple[str, ...] = ()

    def __post_init__(self):
        check(self.kind in ROAD_KINDS, "kind", self.kind, f"must be one of {', '.join(map(repr, ROAD_KINDS))}")
        check(self.length_m > 0, "length_m", self.length_m, "must be > 0")
        check(1 <= self.lanes <= 6, "lanes", self.lanes, "must be in 1..6")
        check(self.speed_limit_mps >= 0, "speed_limit_mps", self.speed_limit_mps, "must be > 0 (0: v_max)")
        for key in ("route_files", "additional_files", "sumo_args"):
            check(all(isinstance(x, str) and x for x in getattr(self, key)), key, list(getattr(self, key)),
                  "must be a list of non-empty strings")
        if self.kind == "sumo":
            check(bool(self.config_file) != bool(self.net_file), "config_file", self.config_file,
                  "kind = 'sumo' needs exactly one of config_file and net_file")
        else:
            for key in (*ROAD_FILES, "sumo_args"):
                check(not getattr(self, key), key, getattr(self, key), f"only with kind = 'sumo', not {self.kind!r}")


@dataclass(frozen=True)
class SensingConfig:
    """``[sensing]``: range of the on-board radar, m (the paper's Delta_max = 500 m)."""

    range_m: float = 500.0

    def __post_init__(self):
        check(0 < self.range_m <= 10_000, "range_m", self.range_m, "must be in (0, 10000] m")


@dataclass(frozen=True)
class TransportConfig:
    """``[transport]``: ``zenoh`` (agent processes) or ``inproc``; a zenoh router ``endpoint``
    for agents on other hosts; vehicles per agent process (0: one per vehicle up to 20 vehicles,
    else 8 processes); the barrier's reply time-out and the wait for external agents, s."""

    kind: str = "zenoh"
    endpoint: str = ""
    agents_per_process: int = 0
    reply_timeout_s: float = 5.0
    join_timeout_s: float = 60.0

    def __post_init__(self):
        check(self.kind in ("zenoh", "inproc"), "kind", self.kind, "must be 'zenoh' or 'inproc'")
        check(self.agents_per_process >= 0, "agents_per_process", self.agents_per_process,
              "must be >= 0 (0 = automatic)")
        check(0 < self.reply_timeout_s <= 3600, "reply_timeout_s", self.reply_timeout_s, "must be in (0, 3600] s")
        check(0 < self.join_timeout_s <= 86400, "join_timeout_s", self.join_timeout_s, "must be in (0, 86400] s")
        if self.endpoint:
            try:
                bus.check_endpoint(self.endpoint, "endpoint")
            except bus.BusError as err:
                raise ScenarioError(str(err)) from None


@dataclass(frozen=True)
class VehicleDynamics:
    """``[vehicle]``: the first-order lag tau between a command and the applied acceleration,
    a' = (u - a) / tau, for every controller (s; 0: applied as commanded)."""

    actuator_lag_s: float = 0.0

    def __post_init__(self):
        check(0 <= self.actuator_lag_s <= 10, "actuator_lag_s", self.actuator_lag_s, "must be in [0, 10] s")


@dataclass(frozen=True)
class TrafficConfig:
    """``[traffic]``: background traffic that SUMO drives. Generated: ``flow_vph`` vehicles per hour
    entering at the road's start (straight, highway), ``ramp_flow_vph`` at the highway's on-ramp,
    ``random_trips_vph`` random trips (grid, sumo), ``fill_veh_per_km`` vehicles per km (all lanes)
    placed at t = 0 (straight, ring, highway); ``vtypes`` their mix (``{id, share}``; SUMO's vehicle
    classes of those names unless the user's files define the types); ``action_step_s`` how often
    their drivers decide (0: every step). ``v2x_share``: the share of background vehicles that are
    equipped (they beacon, receive and relay; drawn from the run seed). ``record_every_s``: the
    interval of traffic.parquet, s."""

    flow_vph: float = 0.0
    ramp_flow_vph: float = 0.0
    random_trips_vph: float = 0.0
    fill_veh_per_km: float = 0.0
    vtypes: tuple[dict, ...] = ({"id": "passenger", "share": 0.9}, {"id": "truck", "share": 0.1})
    action_step_s: float = 0.0
    v2x_share: float = 0.0
    record_every_s: float = 1.0

    def __post_init__(self):
        for key in ("flow_vph", "ramp_flow_vph", "random_trips_vph"):
            check(0 <= getattr(self, key) <= 100_000, key, getattr(self, key), "must be in [0, 100000] vehicles/h")
        check(0 <= self.fill_veh_per_km <= 1000, "fill_veh_per_km", self.fill_veh_per_km, "must be in [0, 1000]")
        check(0 <= self.action_step_s <= 10, "action_step_s", self.action_step_s, "must be in [0, 10] s (0: every step)")
        check(0 <= self.v2x_share <= 1, "v2x_share", self.v2x_share, "must be in [0, 1]")
        check(0 < self.record_every_s <= 3600, "record_every_s", self.record_every_s, "must be in (0, 3600] s")
        for i, t in enumerate(self.vtypes):
            check(isinstance(t, dict) and set(t) == {"id", "share"} and isinstance(t["id"], str) and t["id"]
                  and is_finite(t["share"]) and t["share"] > 0, f"vtypes[{i}]", t,
                  "must be {id = \"<SUMO vehicle type or class>\", share = <> 0>}")
        total = sum(t["share"] for t in self.vtypes)
        check(bool(self.vtypes) and abs(total - 1.0) <= 1e-9, "vtypes", list(self.vtypes), "the shares must sum to 1")

    @property
    def active(self) -> bool:
        """Whether any traffic is generated."""
        return any((self.flow_vph, self.ramp_flow_vph, self.random_trips_vph, self.fill_veh_per_km))


TRACE_LEVELS = ("events", "deliveries", "summary")


@dataclass(frozen=True)
class TraceConfig:
    """``[trace]``: what messages.parquet holds (``events``: every network event; ``deliveries``:
    the network layer's verdicts and the hand-overs; ``summary``: no message rows, counts in
    summary.json only) and whether ``frames.pcap`` is written (``pcap``: one record per
    transmission, as on the air)."""

    level: str = "events"
    pcap: bool = False

    def __post_init__(self):
        check(self.level in TRACE_LEVELS, "level", self.level, f"must be one of {', '.join(map(repr, TRACE_LEVELS))}")


@dataclass(frozen=True)
class RsuConfig:
    """``[[rsus]]``: a static network node at (x_m, y_m) in the network's coordinates (m) that
    receives and relays (under ``[network.relay]``); ``tx_power_dbm`` (absent: the radio's)."""

    id: str
    x_m: float
    y_m: float
    tx_power_dbm: float | None = None

    def __post_init__(self):
        check(NAME_PATTERN.fullmatch(self.id) is not None, "id", self.id, NAME_RULE)
        check(self.tx_power_dbm is None or -20 <= self.tx_power_dbm <= 44.8, "tx_power_dbm", self.tx_power_dbm,
              "must be in [-20, 44.8] dBm")


@dataclass(frozen=True)
class Controllers:
    """``[controllers]``: the ACC's and the CACC's parameters, and the table of each user class
    (``[controllers."package.module:Class"]``, handed to it as it is)."""

    acc: AccParams = AccParams()
    cacc: CaccParams = CaccParams()
    user: dict = field(default_factory=dict)

    def table(self, name: str) -> dict:
        return dict(self.user.get(name, {}))


def controllers(table) -> Controllers:
    """``[controllers]`` of a scenario."""
    table = {} if table is None else table
    check(isinstance(table, dict), "controllers", table, "must be a table")
    user = {}
    for name, sub in table.items():
        if name in ("acc", "cacc"):
            continue
        check(USER_CLASS.fullmatch(name) is not None, f"controllers.{name}", "...",
              "must be acc, cacc or a user's class 'package.module:Class' (a quoted key)")
        check(isinstance(sub, dict), f"controllers.{name}", sub, "must be a table")
        user[name] = sub
    return Controllers(build(AccParams, "controllers.acc", table.get("acc")),
                       build(CaccParams, "controllers.cacc", table.get("cacc")), user)


def rsus(items) -> tuple[RsuConfig, ...]:
    """``[[rsus]]`` of a scenario (ids unique)."""
    items = [] if items is None else items
    check(isinstance(items, list), "rsus", items, "must be [[rsus]] tables")
    out, seen = [], set()
    for i, item in enumerate(items):
        rsu = build(RsuConfig, f"rsus[{i}]", item)
        check(rsu.id not in seen, f"rsus[{i}].id", rsu.id, "must be unique")
        seen.add(rsu.id)
        out.append(rsu)
    return tuple(out)
