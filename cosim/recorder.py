"""The results folder of a run: config.toml, vehicles.parquet, messages.parquet, summary.json.

Parquet files are written in row groups as the run goes (every ``flush_steps`` steps) and
closed on every exit path, so a failed or interrupted run keeps what it produced. Numeric
columns go between numpy and Arrow through their buffers (``numbers_array``, ``numbers_of``):
``pa.array`` and ``Array.to_numpy`` import pandas (0.3 s) to look for pandas types.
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
_FLOAT_COLUMNS = ("time_s", "rx_power_dbm", "sinr_db", "delay_s")


def numbers_array(values, type_: pa.DataType) -> pa.Array:
    """A numeric or boolean Arrow array without nulls (NaN stays a value), from numpy's buffer."""
    if pa.types.is_boolean(type_):
        data = np.packbits(np.asarray(values, dtype=bool), bitorder="little")
    else:
        data = np.ascontiguousarray(values, dtype=type_.to_pandas_dtype())
    return pa.Array.from_buffers(type_, len(values), [None, pa.py_buffer(data)])


def numbers_of(array: pa.Array) -> np.ndarray:
    """A numeric or boolean Arrow array without nulls as numpy, from its buffer (read-only)."""
    if array.null_count:
        raise ValueError(f"numbers_of: {array.null_count} nulls in a {array.type} array")
    start, stop = array.offset, array.offset + len(array)
    data = np.frombuffer(array.buffers()[1], dtype=np.uint8 if array.type == pa.bool_() else
                         array.type.to_pandas_dtype())
    if array.type == pa.bool_():
        return np.unpackbits(data, bitorder="little", count=stop)[start:].astype(bool)
    return data[start:stop]


def _strings(strings: list[str]) -> pa.Array:
    """A string Arrow array from its offsets and UTF-8 data."""
    raw = [s.encode() for s in strings]
    offsets = np.r_[0, np.cumsum([len(b) for b in raw])].astype(np.int32)
    return pa.Array.from_buffers(pa.string(), len(raw), [None, pa.py_buffer(offsets), pa.py_buffer(b"".join(raw))])


def _names(names: pa.Array, codes) -> pa.Array:
    """``names[codes]`` as a string array; code -1 is the last name (as in numpy indexing).

    Offsets and bytes gathered with numpy: ``Array.take`` imports pyarrow.compute (30 ms).
    """
    codes = np.asarray(codes, dtype=np.int64) % len(names)
    offsets = np.frombuffer(names.buffers()[1], np.int32)[names.offset:names.offset + len(names) + 1]
    data = np.frombuffer(names.buffers()[2] or b"", np.uint8)
    starts, lengths = offsets[codes], np.diff(offsets)[codes]
    out_offsets = np.r_[0, np.cumsum(lengths)].astype(np.int32)
    index = np.arange(out_offsets[-1]) + np.repeat(starts - out_offsets[:-1], lengths)
    return pa.Array.from_buffers(pa.string(), len(codes),
                                 [None, pa.py_buffer(out_offsets), pa.py_buffer(data[index])])


_KIND_NAMES = _strings([k.name.lower() for k in Kind] + [HANDED_OVER])
_REASON_NAMES = _strings([r.name.lower() if r else "" for r in Reason])


class ParquetSink:
    """A Parquet file written one row group at a time; dictionary encoding for all but the float
    columns (their values hardly repeat: 17 % faster writes and 3-8 % smaller files)."""

    def __init__(self, path: Path, schema: pa.Schema) -> None:
        self.path, self.schema = path, schema
        self._writer = pq.ParquetWriter(path, schema, use_dictionary=[
            f.name for f in schema if not pa.types.is_floating(f.type)])

    def write(self, columns: dict[str, pa.Array]) -> None:
        """One row group of the schema's columns (Arrow arrays of equal length; none: nothing)."""
        table = pa.Table.from_arrays([columns[f.name] for f in self.schema], schema=self.schema)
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
        self._index = {vid: i for i, vid in enumerate(self.ids)}
        self._names = _strings(self.ids + [""])  # node -1 -> ""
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
        rows = {f.name: numbers_array(self._rows[f.name], f.type) for f in VEHICLE_SCHEMA if f.type != pa.string()}
        rows["vehicle"] = _names(self._names, [self._index[v] for v in self._rows["vehicle"]])
        self.vehicles.write(rows)
        self._rows = {k: [] for k in self._rows}
        trace, handed = self.trace.drain(), self._handed_columns()
        data = {c: np.concatenate([trace[c], handed[c]]) for c in TRACE_COLUMNS}
        order = np.argsort(data["time_s"], kind="stable")
        data = {c: v[order] for c, v in data.items()}
        out = {f.name: numbers_array(data[f.name], f.type) for f in self.messages.schema if f.type != pa.string()}
        out["kind"] = _names(_KIND_NAMES, data["kind"])
        out["reason"] = _names(_REASON_NAMES, data["reason"])
        for col, name in (("node", "vehicle"), ("source", "source_vehicle"), ("sender", "sender_vehicle")):
            out[name] = _names(self._names, data[col])
        self.messages.write(out)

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
