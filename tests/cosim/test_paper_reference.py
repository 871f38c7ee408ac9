"""The paper scenario reproduces its reference traces (tests/data/paper_reference, made at commit
bf3a363): every column of vehicles.parquet and messages.parquet that existed then, and every
summary value but the wall-clock ones. Sanctioned changes are applied to the reference first:
missing values are Parquet nulls (NaN, -1 and "" were written before), a vehicle hearing its
own message echoed by a relay is a ``duplicate_dropped`` row with reason ``own_echo``, and the
summary's ``transport`` is a table (its ``kind`` the former value, beside the reply counters)."""
from __future__ import annotations

import json
import math
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from cosim import results
from cosim import scenario as sc
from cosim.orchestrator import run

REFERENCE = Path(__file__).parent.parent / "data" / "paper_reference"
TOLERANCE = 1e-9
"""Float columns may differ by this much: positions and gaps now come from SUMO's API."""
MISSING_INT = ("node", "source", "serial", "sender", "hops")
WALL_CLOCK = ("wall_time_s", "real_time_factor")
SORT = ("t_s", "time_s", "vehicle", "kind", "node", "source", "serial", "sender", "hops", "reason")


def _normalised(cols: dict[str, list], name: str) -> dict[str, list]:
    """Missing values as None, own echoes with reason own_echo (on both sides: the reference
    was written before either change)."""
    for c, v in cols.items():
        if c in MISSING_INT and name == "messages":
            cols[c] = [None if x == -1 else x for x in v]
        elif v and isinstance(v[0], float):
            cols[c] = [None if x is None or math.isnan(x) else x for x in v]
        elif v and isinstance(v[0], str):
            cols[c] = [None if x == "" else x for x in v]
    if name == "messages":
        for i, kind in enumerate(cols["kind"]):
            if kind == "duplicate_dropped" and cols["node"][i] == cols["source"][i]:
                cols["reason"][i] = "own_echo"
    return cols


def _rows(cols: dict[str, list], names: list[str]) -> list[tuple]:
    keys = [c for c in SORT if c in names]
    rows = list(zip(*(cols[c] for c in names)))
    index = [names.index(k) for k in keys]
    return sorted(rows, key=lambda r: tuple((r[i] is None, r[i] if r[i] is not None else 0) for i in index))


def _same(ref: list[tuple], got: list[tuple], names: list[str], what: str) -> None:
    assert len(ref) == len(got), f"{what}: {len(got)} rows, reference {len(ref)}"
    for r, g in zip(ref, got):
        for name, a, b in zip(names, r, g):
            if isinstance(a, float) and isinstance(b, float):
                assert abs(a - b) <= TOLERANCE, f"{what}.{name}: {b!r} against {a!r} in row {r}"
            else:
                assert a == b, f"{what}.{name}: {b!r} against {a!r} in row {r}"


def _close(ref, got, path: str) -> None:
    if isinstance(ref, dict):
        for k, v in ref.items():
            if k not in WALL_CLOCK:
                assert k in got, f"summary key {path}{k} is gone"
                _close(v, got[k], f"{path}{k}.")
    elif isinstance(ref, float) and isinstance(got, float):
        assert abs(ref - got) <= TOLERANCE, f"summary {path}: {got!r} against {ref!r}"
    else:
        assert ref == got, f"summary {path}: {got!r} against {ref!r}"


@pytest.fixture(scope="module")
def paper_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("paper") / "run"
    summary = run(sc.load("paper", ["transport.kind=inproc"]), out, quiet=True)
    assert summary["status"] == "ok", summary.get("error")
    return out


@pytest.mark.parametrize("name", ["vehicles", "messages"])
def test_traces_match_the_reference(paper_run, name):
    ref = _normalised(pq.read_table(REFERENCE / f"{name}.parquet").to_pydict(), name)
    names = list(ref)
    table = results.read_table(paper_run, name, columns=names)
    assert table is not None, f"no {name} trace"
    got = _normalised(table.to_pydict(), name)
    _same(_rows(ref, names), _rows(got, names), names, name)


def test_summary_matches_the_reference(paper_run):
    ref = json.loads((REFERENCE / "summary.json").read_text())
    got = results.read_summary(paper_run)
    assert got["transport"]["kind"] == ref.pop("transport")  # now a table, with the reply counters
    if "own_echo_dropped" in got["network"]:  # own echoes are no longer duplicates
        assert got["network"]["own_echo_dropped"] == _own_echoes() > 0
        ref["network"]["duplicates_suppressed"] -= _own_echoes()
    _close(ref, got, "")


def _own_echoes() -> int:
    cols = pq.read_table(REFERENCE / "messages.parquet", columns=["kind", "node", "source"]).to_pydict()
    return sum(k == "duplicate_dropped" and n == s for k, n, s in zip(cols["kind"], cols["node"], cols["source"]))
