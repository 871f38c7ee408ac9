"""What the studies share: running their sweeps into one folder, statistics over seeds,
Markdown tables and figures."""
from __future__ import annotations

import math
import tomllib
from pathlib import Path

import numpy as np

from cosim import results
from cosim.plots import style
from cosim.report import write_study_report
from experiments.grid import MAX_RUNS, SweepSpec, check_size, tasks
from experiments.sweep import run_sweep

T95 = {1: 12.706, 2: 4.303, 3: 3.182, 4: 2.776, 5: 2.571, 6: 2.447, 7: 2.365, 8: 2.306, 9: 2.262,
       10: 2.228, 15: 2.131, 20: 2.086, 30: 2.042}
"""Two-sided 95 % Student t quantiles by degrees of freedom (larger: the nearest smaller entry)."""


def run_specs(out: Path, specs: list[SweepSpec], workers: int | None, scheduler: str | None,
              quiet: bool, max_runs: int = MAX_RUNS) -> list[dict]:
    """Every run of ``specs`` (resumable) into ``out``; the rows of their runs in ``out/runs.parquet``."""
    check_size(specs, max_runs)
    all_tasks = [t for s in specs for t in tasks(s, max_runs, quiet)]
    return run_sweep(all_tasks, out, workers=workers, scheduler=scheduler, quiet=quiet)


def ok(rows: list[dict], **where) -> list[dict]:
    """The successful rows whose columns equal ``where`` (keys with dots spelled with __)."""
    want = {k.replace("__", "."): v for k, v in where.items()}
    return [r for r in rows if r["status"] == "ok" and all(r.get(k) == v for k, v in want.items())]


def values(rows: list[dict], column: str) -> np.ndarray:
    """A column as floats (None -> NaN)."""
    return np.array([np.nan if r.get(column) is None else float(r[column]) for r in rows], dtype=float)


def mean_ci(x) -> tuple[float, float]:
    """Mean and 95 % confidence half-width (Student t) of the finite values; (NaN, NaN) if none."""
    x = np.asarray(x, dtype=float)
    x = x[np.isfinite(x)]
    if not x.size:
        return math.nan, math.nan
    if x.size == 1:
        return float(x[0]), math.nan
    dof = x.size - 1
    t = T95[max(k for k in T95 if k <= dof)]
    return float(x.mean()), float(t * x.std(ddof=1) / math.sqrt(x.size))


def fmt(mean: float, half: float = math.nan, digits: int = 1) -> str:
    """``mean ± half`` (or ``mean``; ``–`` for NaN)."""
    if not math.isfinite(mean):
        return "–"
    return f"{mean:.{digits}f} ± {half:.{digits}f}" if math.isfinite(half) else f"{mean:.{digits}f}"


def md_table(header: list[str], body: list[list]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in body]
    return "\n".join(lines)


def vehicles_table(out: Path, row: dict) -> dict[str, dict[str, np.ndarray]]:
    """The vehicles trace of one run (either layout), per vehicle (front to back)."""
    cols = {k: np.asarray(v) for k, v in results.read_table(Path(out) / "runs" / row["run_id"], "vehicles")
            .to_pydict().items()}
    order = list(dict.fromkeys(cols["vehicle"].tolist()))
    return {vid: {k: v[cols["vehicle"] == vid] for k, v in cols.items()} for vid in order}


def run_config(out: Path, row: dict) -> dict:
    """The resolved scenario (config.toml) of one run; {} if it has none."""
    try:
        with open(run_folder(out, row) / "config.toml", "rb") as f:
            return tomllib.load(f)
    except FileNotFoundError:
        return {}


def run_folder(out: Path, row: dict) -> Path:
    return Path(out) / "runs" / row["run_id"]


def save(fig, out: Path, name: str) -> str:
    """Save ``fig`` as out/name.png and close it; returns the file name (for report links)."""
    return style.save(fig, Path(out) / f"{name}.png").name


def write_report(out: Path, title: str, sections: list[str], rows: list[dict]) -> Path:
    """out/report.md: the title, the run count, then the sections; and from it out/report.html
    (figures embedded, its path returned) and the sweep's out/index.html."""
    failed = [r for r in rows if r["status"] != "ok"]
    head = [f"# {title}", "", f"{len(rows)} runs ({len(failed)} failed), table `runs.parquet`; "
            f"each run's folder is `runs/<run_id>/`."]
    if failed:
        head += ["", "Failed runs:"] + [f"- `{r['run_id']}` ({r['sweep']}): {r['error']}" for r in failed[:20]]
    path = Path(out) / "report.md"
    path.write_text("\n\n".join(["\n".join(head), *sections]) + "\n")
    return write_study_report(out)

