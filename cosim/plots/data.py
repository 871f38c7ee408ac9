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

from cosim.results import read_table, trace_files

MESSAGE_COLUMNS = ["kind", "time_s", "vehicle", "source_vehicle", "delay_s"]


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


def _read(folder: Path, name: str, wanted: list[str] | None = None) -> dict[str, np.ndarray] | None:
    files = trace_files(folder, name)
    if not files:
        return None
    have = set(pa.unify_schemas([pq.read_schema(f) for f in files]).names)
    return columns(read_table(folder, name, columns=[c for c in wanted if c in have] if wanted else None))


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
    """What a run folder holds; ``vehicles`` is per vehicle id (scenario order) and column."""

    folder: Path
    summary: dict = field(default_factory=dict)
    config: dict = field(default_factory=dict)
    vehicles: dict[str, dict[str, np.ndarray]] = field(default_factory=dict)
    messages: dict[str, np.ndarray] | None = None
    aoi: dict[str, np.ndarray] | None = None
    channel: dict[str, np.ndarray] | None = None

    def column(self, vid: str, name: str) -> np.ndarray:
        """Column ``name`` of vehicle ``vid``; all NaN if the trace has no such column."""
        rows = self.vehicles[vid]
        return rows[name] if name in rows else np.full(rows["t_s"].size, np.nan)

    def has_values(self, vid: str, name: str) -> bool:
        """Whether vehicle ``vid`` has any non-null value in column ``name``."""
        col = self.column(vid, name)
        return bool(np.isfinite(col).any()) if col.dtype.kind == "f" else any(v is not None for v in col)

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


def load_run(folder: Path) -> RunData:
    """Read a results folder (either trace layout; missing files give empty parts)."""
    folder = Path(folder)
    run = RunData(folder, _json(folder / "summary.json"), _toml(folder / "config.toml"))
    cols = _read(folder, "vehicles")
    if cols and cols["t_s"].size:
        ids = list(dict.fromkeys([*run.summary.get("vehicles", {}), *cols["vehicle"].tolist()]))
        for vid in ids:
            pick = cols["vehicle"] == vid
            if pick.any():
                order = np.argsort(cols["t_s"][pick], kind="stable")
                run.vehicles[vid] = {k: v[pick][order] for k, v in cols.items()}
    run.messages = _read(folder, "messages", MESSAGE_COLUMNS)
    run.aoi = _read(folder, "aoi")
    run.channel = _read(folder, "channel")
    return run
