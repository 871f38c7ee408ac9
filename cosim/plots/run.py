"""The figures of a results folder, drawn from its vehicles.parquet into ``plots/``."""
from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pyarrow.parquet as pq

from cosim.plots.domains import MODE_COLOURS


def _per_vehicle(path: Path) -> dict[str, dict[str, np.ndarray]]:
    cols = {k: np.asarray(v) for k, v in pq.read_table(path).to_pydict().items()}
    order = list(dict.fromkeys(cols["vehicle"].tolist()))  # front to back, as recorded
    return {vid: {k: v[cols["vehicle"] == vid] for k, v in cols.items()} for vid in order}


def _lines(vehicles, out: Path, name: str, column: str, ylabel: str, title: str) -> Path:
    fig, ax = plt.subplots(figsize=(9, 4.5), dpi=110)
    for vid, r in vehicles.items():
        ax.plot(r["t_s"], r[column], lw=1.2, label=vid)
    ax.set_xlabel("t [s]")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(alpha=0.3)
    if len(vehicles) <= 12:
        ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    path = out / f"{name}.png"
    fig.savefig(path)
    plt.close(fig)
    return path


def _length_m(run_dir: Path) -> float:
    """Vehicle length L of the run (x1 = gap + L), from its config.toml."""
    import tomllib

    with open(run_dir / "config.toml", "rb") as f:
        return float(tomllib.load(f)["automaton"]["length"])


def _mode_runs(t_s: np.ndarray, mode: np.ndarray):
    """(mode, starts s, widths s) of the maximal runs of one mode; a step lasts until the next row."""
    step = float(np.median(np.diff(t_s))) if len(t_s) > 1 else 0.1
    ends = np.append(t_s[1:], t_s[-1] + step) if len(t_s) else t_s
    change = np.flatnonzero(np.diff(mode)) + 1
    first, last = np.append(0, change), np.append(change, len(mode)) - 1
    for m in np.unique(mode):
        pick = mode[first] == m
        yield int(m), t_s[first[pick]], ends[last[pick]] - t_s[first[pick]]


def plot_run(run_dir: Path) -> list[Path]:
    """Write gaps, speeds, accelerations, alpha_T against its oracle, the mode timeline and the
    (x2, x1) phase portraits of a results folder; returns the PNG paths."""
    run_dir = Path(run_dir)
    src = run_dir / "vehicles.parquet"
    if not src.exists():
        raise ValueError(f"run folder {run_dir}: no vehicles.parquet")
    vehicles = _per_vehicle(src)
    out = run_dir / "plots"
    out.mkdir(exist_ok=True)
    followers = {k: v for k, v in list(vehicles.items())[1:]}
    paths = [
        _lines(followers, out, "gaps", "gap_m", "gap to the vehicle ahead [m]", "Separations"),
        _lines(vehicles, out, "speeds", "v_mps", "speed [m/s]", "Speeds"),
        _lines(vehicles, out, "accelerations", "a_mps2", "acceleration applied [m/s²]", "Accelerations"),
    ]
    fig, ax = plt.subplots(figsize=(9, 4.5), dpi=110)
    for i, (vid, r) in enumerate(followers.items()):
        c = f"C{i % 10}"
        ax.plot(r["t_s"], r["alpha_t"], color=c, lw=1.2, label=f"{vid} (V2X)")
        ax.plot(r["t_s"], r["alpha_t_oracle"], color=c, lw=1.0, ls="--", label=f"{vid} (oracle)")
    ax.set(xlabel="t [s]", ylabel="alpha_T", title="alpha_T from V2X knowledge against the oracle")
    ax.grid(alpha=0.3)
    if len(followers) <= 8:
        ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    paths.append(out / "alpha_t.png")
    fig.savefig(paths[-1])
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(9, 0.4 * len(vehicles) + 1.5), dpi=110)
    for row, (vid, r) in enumerate(vehicles.items()):
        for mode, start_s, width_s in _mode_runs(r["t_s"], r["mode"].astype(int)):
            ax.broken_barh(list(zip(start_s, width_s)), (row - 0.4, 0.8), color=MODE_COLOURS[mode - 1],
                           linewidth=0)
    ax.set_yticks(range(len(vehicles)), list(vehicles))
    ax.invert_yaxis()
    ax.set(xlabel="t [s]", title="Mode timeline (q1 blue, q2 green, q3 yellow, q4 cyan, q5 red, q6 grey)")
    fig.tight_layout()
    paths.append(out / "modes.png")
    fig.savefig(paths[-1])
    plt.close(fig)

    length_m = _length_m(run_dir)
    fig, ax = plt.subplots(figsize=(7, 6), dpi=110)
    for vid, r in followers.items():
        ax.plot(r["rel_speed_mps"], r["gap_m"] + length_m, lw=1.0, label=vid)
    ax.set(xlabel="x2 = v_ahead − v [m/s]", ylabel="x1 = gap + L [m]", title="Phase portraits (x2, x1)")
    ax.grid(alpha=0.3)
    if len(followers) <= 12:
        ax.legend(fontsize=7)
    fig.tight_layout()
    paths.append(out / "phase.png")
    fig.savefig(paths[-1])
    plt.close(fig)
    return paths
