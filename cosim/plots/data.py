"""A results folder as the figures read it: per-vehicle columns as numpy (nulls and absent
columns as NaN), the network traces, the summary and the resolved scenario."""
from __future__ import annotations

import json
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from cosim.results import trace_files

MESSAGE_COLUMNS = ["kind", "source_vehicle", "vehicle", "delay_s"]
MESSAGE_KINDS = {"generated", "delivered"}
"""The rows of messages.parquet the figures read (the network panel's delivery and delay)."""


def columns(table: pa.Table | None) -> dict[str, np.ndarray] | None:
    """A table's columns as numpy: numbers and booleans as float64 with NaN for null, strings as
    object arrays with None for null; None for no table."""
    if table is None:
        return None
    out = {}
    for name in table.column_names:
        col = table.column(name)
        if pa.types.is_integer(col.type) or pa.types.is_floating(col.type) or pa.types.is_boolean(col.type):
            out[name] = col.cast(pa.float64()).to_numpy()
        else:  # strings through their dictionary: one Python object per distinct value
            codes = col.combine_chunks().dictionary_encode()
            names = np.array([*codes.dictionary.to_pylist(), None], dtype=object)
            out[name] = names[codes.indices.fill_null(-1).to_numpy()]
    return out


def read_rows(folder: Path, name: str, wanted: list[str] | None = None, filters=None) -> pa.Table | None:
    """The columns ``wanted`` (those the trace has; all if None) of trace ``name``, in either
    layout, keeping the rows that pass the Parquet ``filters``; None if the trace was never written."""
    files = trace_files(folder, name)
    if not files:
        return None
    have = pa.unify_schemas([pq.read_schema(f) for f in files]).names
    keep = [c for c in wanted if c in have] if wanted else None
    if filters and not all(f[0] in have for f in filters):
        return None
    tables = [pq.read_table(f, columns=keep, filters=filters) for f in files]
    return tables[0] if len(tables) == 1 else pa.concat_tables(tables, promote_options="default")


def _json(path: Path) -> dict:
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        return {}
    return data if isinstance(data, dict) else {}


def _toml(path: Path) -> dict:
    try:
        with open(path, "rb") as f:
            return tomllib.load(f)
    except (OSError, tomllib.TOMLDecodeError):
        return {}


@dataclass
class RunData:
    """What a run folder holds; ``vehicles`` is per vehicle id (scenario order) and column,
    ``messages`` the generated and delivered rows of the network trace."""

    folder: Path
    summary: dict = field(default_factory=dict)
    config: dict = field(default_factory=dict)
    vehicles: dict[str, dict[str, np.ndarray]] = field(default_factory=dict)
    messages: pa.Table | None = None
    channel: dict[str, np.ndarray] | None = None

    def column(self, vid: str, name: str) -> np.ndarray:
        """Column ``name`` of vehicle ``vid``; all NaN if the trace has no such column."""
        rows = self.vehicles[vid]
        return rows[name] if name in rows else np.full(rows["t_s"].size, np.nan)

    def has_values(self, vid: str, name: str) -> bool:
        """Whether vehicle ``vid`` has any non-null value in column ``name``."""
        col = self.column(vid, name)
        return bool(np.isfinite(col).any()) if col.dtype.kind == "f" else any(v is not None for v in col)

    def aoi_of(self, source: str) -> dict[str, np.ndarray] | None:
        """The aoi table's rows about reports of ``source`` (None if the run has no aoi table)."""
        if not trace_files(self.folder, "aoi"):
            return None
        return columns(read_rows(self.folder, "aoi", filters=[("source", "=", source)]))

    @property
    def ids(self) -> list[str]:
        return list(self.vehicles)

    @property
    def length_m(self) -> float:
        """Vehicle length L (x1 = gap + L), m."""
        return float(self.config.get("automaton", {}).get("length", 5.0))

    @property
    def min_gap_m(self) -> float:
        """L0, the gap at the collision distance s_n = L + L0, m."""
        return float(self.config.get("automaton", {}).get("min_gap", 2.5))

    @property
    def s_n_m(self) -> float:
        return self.length_m + self.min_gap_m

    @property
    def name(self) -> str:
        return str(self.summary.get("scenario") or self.config.get("name") or self.folder.name)


def _per_vehicle(table: pa.Table, order: list[str]) -> dict[str, dict[str, np.ndarray]]:
    """The vehicle rows split by vehicle (ids in ``order`` first, then as they appear), by time."""
    codes = table.column("vehicle").combine_chunks().dictionary_encode()
    names = codes.dictionary.to_pylist()
    index = codes.indices.fill_null(-1).to_numpy()
    cols = columns(table.drop_columns(["vehicle"]))
    by_vehicle = np.lexsort((cols["t_s"], index))  # vehicle code, then time
    bounds = np.searchsorted(index[by_vehicle], np.arange(len(names) + 1))
    rows = {}
    for code, vid in enumerate(names):
        pick = by_vehicle[bounds[code]:bounds[code + 1]]
        rows[vid] = {"vehicle": np.full(pick.size, vid, dtype=object), **{k: v[pick] for k, v in cols.items()}}
    return {vid: rows[vid] for vid in dict.fromkeys([*(v for v in order if v in rows), *names])}


def load_run(folder: Path) -> RunData:
    """Read a results folder (either trace layout; missing files give empty parts)."""
    folder = Path(folder)
    run = RunData(folder, _json(folder / "summary.json"), _toml(folder / "config.toml"))
    table = read_rows(folder, "vehicles")
    if table is not None and table.num_rows:
        run.vehicles = _per_vehicle(table, list(run.summary.get("vehicles", {})))
    run.messages = read_rows(folder, "messages", MESSAGE_COLUMNS, [("kind", "in", MESSAGE_KINDS)])
    run.channel = columns(read_rows(folder, "channel"))
    return run
