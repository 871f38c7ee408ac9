"""The results folder of a run: config.toml, vehicles.parquet, messages.parquet, summary.json.

Parquet files are written in row groups as the run goes (every ``flush_steps`` steps) and
closed on every exit path, so a failed or interrupted run keeps what it produced.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from netmodel.trace import COLUMNS as TRACE_COLUMNS
from netmodel.trace import Kind, Reason, Trace

VEHICLE_SCHEMA = pa.schema([
    ("t_s", pa.float64()), ("vehicle", pa.string()), ("x_m", pa.float64()), ("v_mps", pa.float64()),
    ("a_mps2", pa.float64()), ("u_mps2", pa.float64()), ("gap_m", pa.float64()),
    ("rel_speed_mps", pa.float64()), ("mode", pa.int8()), ("alpha_t", pa.float64()),
    ("alpha_t_oracle", pa.float64()), ("v_n", pa.float64()), ("n_ahead", pa.int32()),
    ("knowledge_age_s", pa.float64()), ("guarded", pa.bool_()), ("deliveries", pa.int32()),
    ("accepted", pa.int32()),
])
"""One row per vehicle and step: state at t_s (SUMO), the command held over [t_s, t_s + step)
(u as commanded, a as SUMO applied it), what the controller used, the V2X deliveries it got."""

HANDED_OVER = "handed_over"
"""Extra kind in messages.parquet: a delivered message handed to the controller at a step."""
_KIND_NAMES = np.array([k.name.lower() for k in Kind] + [HANDED_OVER], dtype=object)
_REASON_NAMES = np.array([r.name.lower() if r else "" for r in Reason], dtype=object)
_FLOAT_COLUMNS = ("time_s", "rx_power_dbm", "sinr_db", "delay_s")


class ParquetSink:
    """A Parquet file written one row group at a time."""

    def __init__(self, path: Path, schema: pa.Schema) -> None:
        self.path, self.schema = path, schema
        self._writer = pq.ParquetWriter(path, schema)

    def write(self, columns: dict) -> None:
        table = pa.table(columns, schema=self.schema)
        if table.num_rows:
            self._writer.write_table(table)

    @property
    def closed(self) -> bool:
        return self._writer is None

    def close(self) -> None:
        if self._writer is not None:
            self._writer.close()
            self._writer = None


def _message_schema() -> pa.Schema:
    ints = ("node", "source", "serial", "sender", "hops")
    fields = [(c, pa.string() if c in ("kind", "reason") else pa.int64() if c in ints else pa.float64())
              for c in TRACE_COLUMNS]
    return pa.schema(fields + [("vehicle", pa.string()), ("source_vehicle", pa.string()),
                               ("sender_vehicle", pa.string())])


class Recorder:
    """Writes one run's tables; ``ids[i]`` is the vehicle of network node i."""

    def __init__(self, out: Path, ids: list[str], trace: Trace, flush_steps: int = 50) -> None:
        self.out, self.ids, self.trace = out, list(ids), trace
        self._names = np.array(self.ids + [""], dtype=object)  # index -1 -> ""
        self.vehicles = ParquetSink(out / "vehicles.parquet", VEHICLE_SCHEMA)
        self.messages = ParquetSink(out / "messages.parquet", _message_schema())
        self.flush_steps = flush_steps
        self._rows: dict[str, list] = {f.name: [] for f in VEHICLE_SCHEMA}
        self._handed: dict[str, list] = {c: [] for c in ("time_s", "node", "source", "serial", "delay_s")}
        self._steps = 0

    def step(self, rows: dict[str, list], handed: dict[str, list]) -> None:
        """Add one step's vehicle rows and handed-over deliveries; flush every ``flush_steps``."""
        for k, v in rows.items():
            self._rows[k].extend(v)
        for k, v in handed.items():
            self._handed[k].extend(v)
        self._steps += 1
        if self._steps % self.flush_steps == 0:
            self.flush()

    def _handed_columns(self) -> dict[str, np.ndarray]:
        """The handed-over deliveries as trace columns (kind -1 stands for ``handed_over``)."""
        n = len(self._handed["time_s"])
        cols = {c: np.full(n, np.nan) if c in _FLOAT_COLUMNS else np.full(n, -1, np.int64)
                for c in TRACE_COLUMNS}
        cols["reason"] = np.zeros(n, np.int64)
        for c, v in self._handed.items():
            cols[c] = np.asarray(v, dtype=cols[c].dtype)
        self._handed = {k: [] for k in self._handed}
        return cols

    def flush(self) -> None:
        """Write the rows gathered since the last flush."""
        self.vehicles.write(self._rows)
        self._rows = {k: [] for k in self._rows}
        trace, handed = self.trace.drain(), self._handed_columns()
        data = {c: np.concatenate([trace[c], handed[c]]) for c in TRACE_COLUMNS}
        order = np.argsort(data["time_s"], kind="stable")
        data = {c: v[order] for c, v in data.items()}
        data["kind"] = _KIND_NAMES[data["kind"]]
        data["reason"] = _REASON_NAMES[data["reason"]]
        for col, name in (("node", "vehicle"), ("source", "source_vehicle"), ("sender", "sender_vehicle")):
            data[name] = self._names[data[col]]
        self.messages.write(data)

    def close(self) -> None:
        """Flush what is left and close both files (safe to call twice)."""
        if not self.vehicles.closed:
            self.flush()
        self.vehicles.close()
        self.messages.close()


def write_json(path: Path, data: dict) -> None:
    """JSON with NaN and infinities written as null."""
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

    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(clean(data), indent=2) + "\n")
    tmp.replace(path)
