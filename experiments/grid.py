"""Sweep specifications: a scenario, seeds, fixed overrides and a grid of dotted scenario keys,
expanded into one resolved, validated scenario per run, named by the hash of its config.

A spec (TOML)::

    scenario = "paper"              # a built-in name, or a scenario file (relative to the spec)
    seeds = [1, 2, 3]               # or {start = 1, stop = 10} (inclusive)
    [set]                           # fixed overrides, the keys of ``cosim run --set``
    "run.duration_s" = 60
    [grid]                          # every combination of these, times every seed
    "vdt.enabled" = [true, false]
    "network.impairment.delay_s" = {start = 0.0, stop = 0.2, step = 0.05}   # or num = 5

Runs use ``transport.kind = "inproc"`` unless the spec sets it.
"""
from __future__ import annotations

import hashlib
import itertools
import math
from dataclasses import dataclass, field
from pathlib import Path

from cosim import scenario as sc

SPEC_KEYS = ("name", "scenario", "seeds", "set", "grid")


class SpecError(ValueError):
    """An invalid sweep specification (the message names the key, the value and what is allowed)."""


@dataclass(frozen=True)
class SweepSpec:
    """What to run: ``scenario`` (name or path), ``seeds``, ``fixed`` and ``grid`` overrides keyed
    by dotted scenario keys (grid values are the lists to combine)."""
    scenario: str
    seeds: tuple[int, ...] = (1,)
    fixed: dict = field(default_factory=dict)
    grid: dict = field(default_factory=dict)
    name: str = "sweep"


@dataclass(frozen=True)
class RunTask:
    """One run of the spec named ``sweep``: ``params`` are the spec's fixed and grid values of this
    run (dotted keys), ``config`` the resolved scenario as TOML, ``run_id`` the first 16 hex digits
    of its SHA-256."""
    run_id: str
    seed: int
    params: dict
    config: str
    sweep: str = "sweep"


RANGE_KEYS = {"start", "stop", "step", "num"}


def _number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _values(label: str, value) -> list:
    """A grid entry ``label``: a non-empty list, or a range table {start, stop, step|num} (stop
    inclusive; values rounded to 12 digits, integers if start, stop and step are)."""
    if isinstance(value, list):
        if not value:
            raise SpecError(f"{label} = []: needs at least one value")
        return value
    if not isinstance(value, dict):
        raise SpecError(f"{label} = {value!r}: expected a list or a range table {{start, stop, step|num}}")
    if set(value) - RANGE_KEYS or not {"start", "stop"} <= set(value) or ("step" in value) == ("num" in value):
        raise SpecError(f"{label} = {value!r}: a range needs start, stop and one of step or num")
    start, stop = value["start"], value["stop"]
    if not (_number(start) and _number(stop)):
        raise SpecError(f"{label}: start and stop must be numbers, got {start!r}, {stop!r}")
    if "num" in value:
        num = value["num"]
        if not isinstance(num, int) or isinstance(num, bool) or num < 1:
            raise SpecError(f"{label}.num = {num!r}: must be an integer >= 1")
        out = [round(start + (stop - start) * i / (num - 1), 12) for i in range(num)] if num > 1 else [start]
        return [int(v) for v in out] if all(isinstance(v, int) for v in (start, stop)) and all(
            float(v).is_integer() for v in out) else out
    step = value["step"]
    if not _number(step) or step <= 0 or stop < start:
        raise SpecError(f"{label}: step = {step!r} must be > 0 with stop >= start")
    count = int(math.floor((stop - start) / step + 1e-9)) + 1
    ints = all(isinstance(v, int) for v in (start, stop, step))
    return [start + i * step if ints else round(start + i * step, 12) for i in range(count)]


def _seeds(value) -> tuple[int, ...]:
    if isinstance(value, dict):
        value = _values("seeds", {**value, "step": value.get("step", 1)} if "num" not in value else value)
    ok = isinstance(value, list) and value and all(isinstance(s, int) and not isinstance(s, bool) for s in value)
    if not ok:
        raise SpecError(f"seeds = {value!r}: expected a non-empty list of integers or {{start, stop}}")
    if len(set(value)) != len(value):
        raise SpecError(f"seeds = {value!r}: seeds must be distinct")
    return tuple(value)


def _dotted_table(section: str, value, ranges: bool) -> dict:
    """``[set]`` or ``[grid]`` as {dotted key: value}: quoted keys (``"run.duration_s" = 60``) and
    bare dotted keys or sub-tables (``run.duration_s = 60``, TOML's nested tables) alike; in the
    grid (``ranges``) a table of range keys only is a range, not a sub-table."""
    if value is None:
        return {}
    if not isinstance(value, dict):
        raise SpecError(f"{section} = {value!r}: expected a table of \"dotted.key\" = value")
    out = {}
    for key, v in value.items():
        if not all(key.split(".")):
            raise SpecError(f"{section}.{key!r}: expected a dotted scenario key such as \"run.duration_s\"")
        if isinstance(v, dict) and not (ranges and v and set(v) <= RANGE_KEYS):
            out.update({f"{key}.{k}": x for k, x in _dotted_table(f"{section}.{key}", v, ranges).items()})
        else:
            out[key] = v
    return out


def spec_from_table(table: dict, base_dir: Path = Path(".")) -> SweepSpec:
    """Validate a parsed spec; a scenario path is taken relative to ``base_dir``."""
    unknown = sorted(set(table) - set(SPEC_KEYS))
    if unknown:
        raise SpecError(f"{unknown[0]}: unknown key; allowed: {', '.join(SPEC_KEYS)}")
    scenario = table.get("scenario", "paper")
    if not isinstance(scenario, str) or not scenario:
        raise SpecError(f"scenario = {scenario!r}: expected a built-in name or a scenario file")
    if Path(scenario).suffix and not Path(scenario).is_absolute():
        scenario = str(base_dir / scenario)
    grid = _dotted_table("grid", table.get("grid"), ranges=True)
    fixed = _dotted_table("set", table.get("set"), ranges=False)
    both = sorted(set(grid) & set(fixed))
    if both:
        raise SpecError(f"grid.{both[0]}: also in [set]; a key is either fixed or swept")
    if "run.seed" in grid or "run.seed" in fixed:
        raise SpecError("run.seed: give seeds = [...] instead")
    name = table.get("name", "sweep")
    if not isinstance(name, str):
        raise SpecError(f"name = {name!r}: expected a string")
    return SweepSpec(scenario, _seeds(table.get("seeds", [1])), fixed,
                     {k: _values(f"grid.{k}", v) for k, v in grid.items()}, name)


def load_spec(path: str | Path) -> SweepSpec:
    """Read and validate a spec file."""
    path = Path(path)
    return spec_from_table(sc.read_toml(path, "sweep spec", SpecError), path.parent)


def tasks(spec: SweepSpec) -> list[RunTask]:
    """Every grid point times every seed, resolved and validated before anything runs; a point
    that makes the scenario invalid is an error naming the point."""
    base, name = sc.read_table(spec.scenario)
    keys = list(spec.grid)
    out = []
    for combo in itertools.product(*(spec.grid[k] for k in keys)):
        point = dict(zip(keys, combo))
        for seed in spec.seeds:
            params = {**spec.fixed, **point}
            values = {"transport.kind": "inproc", **params, "run.seed": seed}
            try:
                scenario = sc.from_table(sc.set_values(base, values), name)
            except ValueError as err:
                where = ", ".join(f"{k} = {v!r}" for k, v in point.items()) or "the fixed settings"
                raise SpecError(f"grid point {where}: {err}") from None
            config = sc.to_toml(scenario.table)
            out.append(RunTask(hashlib.sha256(config.encode()).hexdigest()[:16], seed, params, config, spec.name))
    return out
