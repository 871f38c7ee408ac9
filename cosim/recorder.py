"""The traces of a run: vehicles and messages, written as parts at least every simulated second
(``cosim.parquet.PartWriter``) and merged into one Parquet file each when the run closes.

A run killed at any moment leaves every part it renamed into place readable, and loses at most
the rows of the last simulated second; missing values are Parquet nulls.
"""
from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np
import pyarrow as pa

from cosim.parquet import PartWriter, names_at, numbers_array, optional_array, strings
from netmodel.trace import COLUMNS as TRACE_COLUMNS
from netmodel.trace import Kind, Reason, Trace

FLUSH_EVERY_S = 1.0
"""Simulated time between two parts of a trace at most, s."""

VEHICLE_SCHEMA = pa.schema([
    ("t_s", pa.float64()), ("vehicle", pa.string()), ("x_m", pa.float64()), ("v_mps", pa.float64()),
    ("a_mps2", pa.float64()), ("u_mps2", pa.float64()), ("gap_m", pa.float64()),
    ("rel_speed_mps", pa.float64()), ("mode", pa.int8()), ("alpha_t", pa.float64()),
    ("alpha_t_oracle", pa.float64()), ("v_n", pa.float64()), ("n_ahead", pa.int32()),
    ("knowledge_age_s", pa.float64()), ("guarded", pa.bool_()), ("deliveries", pa.int32()),
    ("accepted", pa.int32()), ("controller", pa.string()), ("degraded", pa.bool_()),
])
"""One row per vehicle and step: state at t_s (SUMO), the command held over [t_s, t_s + step)
(u as commanded, a as SUMO applied it), what the controller used, the V2X deliveries it got."""

HANDED_OVER = "handed_over"
"""Extra kind in messages.parquet: a delivered message handed to the controller at a step."""
_FLOAT_COLUMNS = ("time_s", "rx_power_dbm", "sinr_db", "delay_s")
_INT_COLUMNS = ("node", "source", "serial", "sender", "hops")
_KIND_NAMES = strings([k.name.lower() for k in Kind] + [HANDED_OVER])
_REASON_NAMES = strings([r.name.lower() for r in Reason])


def message_schema() -> pa.Schema:
    fields = [(c, pa.string() if c in ("kind", "reason") else pa.int64() if c in _INT_COLUMNS else pa.float64())
              for c in TRACE_COLUMNS]
    return pa.schema(fields + [("vehicle", pa.string()), ("source_vehicle", pa.string()),
                               ("sender_vehicle", pa.string())])


AOI_SCHEMA = pa.schema([("t_s", pa.float64()), ("vehicle", pa.string()), ("source", pa.string()),
                        ("aoi_s", pa.float64())])
"""Age of information, one row per step, vehicle and source it has heard: t_s minus the generation
time of the newest report from ``source`` that ``vehicle`` holds at t_s (s)."""


class _Table:
    """The rows of one trace gathered between two parts; None (or NaN) is a null."""

    def __init__(self, writer: PartWriter) -> None:
        self.writer = writer
        self.rows: dict[str, list] = {f.name: [] for f in writer.schema}

    def add(self, rows: dict[str, list]) -> None:
        for k, v in rows.items():
            self.rows[k].extend(v)

    def flush(self) -> None:
        rows, self.rows = self.rows, {k: [] for k in self.rows}
        out = {}
        for f in self.writer.schema:
            if f.type == pa.string():
                out[f.name] = strings(rows[f.name])
            elif pa.types.is_floating(f.type):
                out[f.name] = numbers_array(np.array(rows[f.name], dtype=float), f.type)
            else:
                out[f.name] = optional_array(rows[f.name], f.type)
        self.writer.write(out)

    def close(self, merge: bool) -> None:
        self.writer.close(merge)


class Recorder:
    """Writes one run's traces into ``out``: vehicles, messages (the network's trace and the
    hand-overs), aoi; ``names[i]`` is the id of network node i (``name_node`` adds nodes that
    appear later)."""

    def __init__(self, out: Path, names: list[str], trace: Trace, step_s: float) -> None:
        self.out, self.trace = Path(out), trace
        self.names: list[str] = list(names)
        self.tables = {"vehicles": _Table(PartWriter(self.out, "vehicles", VEHICLE_SCHEMA)),
                       "aoi": _Table(PartWriter(self.out, "aoi", AOI_SCHEMA))}
        self.messages = PartWriter(self.out, "messages", message_schema())
        self.flush_steps = max(1, int(FLUSH_EVERY_S / step_s + 1e-9))
        self._handed: dict[str, list] = {c: [] for c in ("time_s", "node", "source", "serial", "delay_s")}
        self._steps = 0
        self.closed = False

    def name_node(self, node: int, vehicle_id: str) -> None:
        """Network node ``node`` (the next index) is ``vehicle_id``."""
        if node != len(self.names):
            raise ValueError(f"node {node}: nodes are named in order, the next is {len(self.names)}")
        self.names.append(vehicle_id)

    def step(self, rows: dict[str, dict[str, list]], handed: dict[str, list]) -> None:
        """Add one step's rows of each table (``rows["vehicles"]``, ...) and its handed-over
        deliveries; a part of every trace each ``flush_steps`` steps."""
        for name, table_rows in rows.items():
            self.tables[name].add(table_rows)
        for k, v in handed.items():
            self._handed[k].extend(v)
        self._steps += 1
        if self._steps % self.flush_steps == 0:
            self.flush()

    def _handed_columns(self) -> dict[str, np.ndarray]:
        """The handed-over deliveries as trace columns."""
        n = len(self._handed["time_s"])
        cols = {c: np.full(n, np.nan) if c in _FLOAT_COLUMNS else np.full(n, -1, np.int64)
                for c in TRACE_COLUMNS}
        cols["reason"] = np.zeros(n, np.int64)
        cols["kind"] = np.full(n, len(Kind), np.int64)  # (the name after the netmodel kinds)
        for c, v in self._handed.items():
            cols[c] = np.asarray(v, dtype=cols[c].dtype)
        self._handed = {k: [] for k in self._handed}
        return cols

    def flush(self) -> None:
        """Write the rows gathered since the last flush as one part of each trace."""
        for table in self.tables.values():
            table.flush()
        trace, handed = self.trace.drain(), self._handed_columns()
        data = {c: np.concatenate([trace[c], handed[c]]) for c in TRACE_COLUMNS}
        order = np.argsort(data["time_s"], kind="stable")
        data = {c: v[order] for c, v in data.items()}
        msg = {f.name: numbers_array(data[f.name], f.type, missing=-1)
               for f in self.messages.schema if f.type != pa.string()}
        msg["kind"] = names_at(_KIND_NAMES, data["kind"])
        msg["reason"] = names_at(_REASON_NAMES, np.where(data["reason"] == 0, -1, data["reason"]))
        names = strings(self.names)
        for col, name in (("node", "vehicle"), ("source", "source_vehicle"), ("sender", "sender_vehicle")):
            msg[name] = names_at(names, data[col])
        self.messages.write(msg)

    def close(self, merge: bool = True) -> None:
        """Flush what is left; with ``merge``, each trace becomes one Parquet file (safe twice)."""
        if self.closed:
            return
        self.closed = True
        try:
            self.flush()
        finally:
            for table in self.tables.values():
                table.close(merge)
            self.messages.close(merge)


def write_json(path: Path, data: dict) -> None:
    """JSON with NaN and infinities written as null, under a hidden name first, then renamed."""
    def clean(v):
        if isinstance(v, float) and not math.isfinite(v):
            return None
        if isinstance(v, dict):
            return {k: clean(x) for k, x in v.items()}
        if isinstance(v, (list, tuple)):
            return [clean(x) for x in v]
        if isinstance(v, np.generic):
            return clean(v.item())
        return v

    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        tmp.write_text(json.dumps(clean(data), indent=2) + "\n")
        tmp.replace(path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
