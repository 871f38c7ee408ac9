"""The figures of one run, drawn from its results folder into ``plots/``: gaps, speeds,
accelerations, the mode timeline, alpha_T against its oracle, the phase portraits and the
network panel (``cosim.plots.network``). Each ``draw_*`` fills one axes (the studies reuse them),
each ``*_figure`` writes one PNG."""
from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.lines import Line2D
from matplotlib.patches import Patch

from cosim.plots.data import RunData, load_run
from cosim.plots.domains import MODE_COLOURS, MODE_NAMES
from cosim.plots.network import network_figure
from cosim.plots.style import MAX_LEGEND, name_ticks, no_data, save, styled, vehicle_colours, vehicle_key

SMOOTH_S = 1.0
"""Window of the moving mean drawn over the applied acceleration, s."""
MAX_PANELS = 8
"""Most vehicles given an acceleration panel of their own; more: evenly spaced ones are shown."""
MAX_COLLISION_LABELS = 10
ZOOM_M = 10.0
"""A gap within this of L0 adds a zoomed panel to the gaps figure, m."""
MAX_MODES_HEIGHT_IN = 9.0
"""Height of the mode timeline for many vehicles (rows get thinner), inches."""
DEGRADED_COLOUR = "#D55E00"
CONTROLLER_COLOURS = ["#bdbdbd", "#8c8c8c", "#d9d9d9", "#6e6e6e"]


def step_s(t_s: np.ndarray) -> float:
    """The run's step (median spacing of the times), s; 0.1 for fewer than two samples."""
    return float(np.median(np.diff(t_s))) if t_s.size > 1 else 0.1


def segments(t_s: np.ndarray, values: np.ndarray):
    """``(value, starts s, widths s)`` of the maximal runs of equal values (a sample lasts until the
    next one, the last one a step); NaN and None samples belong to no run."""
    if not t_s.size:
        return
    ends = np.append(t_s[1:], t_s[-1] + step_s(t_s))
    keys = np.array(["" if v is None or (isinstance(v, float) and np.isnan(v)) else str(v) for v in values])
    change = np.flatnonzero(keys[1:] != keys[:-1]) + 1
    first, last = np.append(0, change), np.append(change, keys.size) - 1
    for key in dict.fromkeys(keys[first]):
        if key == "":
            continue
        pick = keys[first] == key
        value = values[first[pick][0]]
        yield value, t_s[first[pick]], ends[last[pick]] - t_s[first[pick]]


def moving_mean(x: np.ndarray, window: int) -> np.ndarray:
    """Centred moving mean over ``window`` samples, ignoring NaN (NaN where the window has none)."""
    window = min(window, x.size)
    if window <= 1:
        return x.astype(float)
    finite = np.isfinite(x)
    kernel = np.ones(window)
    total = np.convolve(np.where(finite, x, 0.0), kernel, mode="same")
    count = np.convolve(finite.astype(float), kernel, mode="same")
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(count > 0, total / count, np.nan)


def _at(t_s: np.ndarray, y: np.ndarray, when: float) -> float:
    """``y`` at the last sample not after ``when`` (NaN before the first)."""
    k = int(np.searchsorted(t_s, when, side="right")) - 1
    return float(y[k]) if 0 <= k < y.size else np.nan


def with_gap(run: RunData) -> list[str]:
    """The vehicles that sensed a vehicle ahead at some step."""
    return [v for v in run.ids if run.has_values(v, "gap_m")]


def mark_collisions(ax, run: RunData, column: str) -> None:
    """A cross at each of summary.json's ``collision_events`` on the collider's ``column`` curve
    (at 0 where it has no value then), labelled collider → victim."""
    events = [e for e in run.summary.get("collision_events") or [] if isinstance(e, dict)]
    for i, e in enumerate(events):
        vid, t = e.get("collider"), e.get("t_s")
        if t is None:
            continue
        y = _at(run.vehicles[vid]["t_s"], run.column(vid, column), t) if vid in run.vehicles else np.nan
        y = y if np.isfinite(y) else 0.0
        ax.plot([t], [y], marker="X", ms=9, color="#C00000", mec="white", mew=0.8, ls="none", zorder=5,
                label="collision" if i == 0 else None)
        if i < MAX_COLLISION_LABELS:
            ax.annotate(f"{vid}→{e.get('victim')}", (t, y), xytext=(4, 6), textcoords="offset points",
                        fontsize=7, color="#C00000")


def draw_gaps(ax, run: RunData, colours: dict) -> None:
    """Bumper-to-bumper gap of every vehicle with one ahead, the collision line and the collisions."""
    ids = with_gap(run)
    if not ids:
        no_data(ax, "no vehicle had one ahead in sensing range")
        return
    for vid in ids:
        ax.plot(run.vehicles[vid]["t_s"], run.column(vid, "gap_m"), color=colours[vid],
                label=vid if len(run.ids) <= MAX_LEGEND else None)
    ax.axhline(run.min_gap_m, color="#C00000", ls="--", lw=1.0,
               label=f"x1 = s_n = L + L0 = {run.s_n_m:g} m (gap L0 = {run.min_gap_m:g} m)")
    lowest = min(float(np.nanmin(run.column(v, "gap_m"))) for v in ids)
    if lowest < run.min_gap_m:
        ax.axhline(0.0, color="black", lw=0.8)
    mark_collisions(ax, run, "gap_m")
    ax.set(xlabel="t [s]", ylabel="gap to the vehicle ahead, x1 − L [m]")


def draw_speeds(ax, run: RunData, colours: dict) -> None:
    for vid in run.ids:
        ax.plot(run.vehicles[vid]["t_s"], run.column(vid, "v_mps"), color=colours[vid],
                label=vid if len(run.ids) <= MAX_LEGEND else None)
    mark_collisions(ax, run, "v_mps")
    ax.set(xlabel="t [s]", ylabel="speed v [m/s]")


def draw_phase(ax, run: RunData, colours: dict) -> None:
    """(x2, x1) of every vehicle with one ahead: x2 = v_ahead − v, x1 = gap + L (the automaton's
    state, the axes of the domains figure), with the collision distance s_n; o start, ■ end."""
    ids = with_gap(run)
    if not ids:
        no_data(ax, "no vehicle had one ahead in sensing range")
        return
    for vid in ids:
        x2, x1 = run.column(vid, "rel_speed_mps"), run.column(vid, "gap_m") + run.length_m
        ax.plot(x2, x1, color=colours[vid], lw=1.0, label=vid if len(run.ids) <= MAX_LEGEND else None)
        ok = np.flatnonzero(np.isfinite(x2) & np.isfinite(x1))
        if ok.size:
            ax.plot(x2[ok[0]], x1[ok[0]], "o", color=colours[vid], ms=4)
            ax.plot(x2[ok[-1]], x1[ok[-1]], "s", color=colours[vid], ms=4)
    ax.axhline(run.s_n_m, color="#C00000", ls="--", lw=1.0, label=f"s_n = {run.s_n_m:g} m")
    ax.axvline(0.0, color="black", lw=0.6)
    ax.set(xlabel="x2 = v_ahead − v [m/s]", ylabel="x1 = gap + L [m]")


@styled
def gaps_figure(run: RunData, path: Path) -> Path:
    """Gaps over time; if one comes within ZOOM_M of L0, a second panel zooms in there."""
    colours = vehicle_colours(run.ids)
    gaps = [run.column(v, "gap_m") for v in with_gap(run)]
    lowest = min((float(np.nanmin(g)) for g in gaps), default=np.inf)
    close = lowest < run.min_gap_m + ZOOM_M
    fig, axes = plt.subplots(2 if close else 1, 1, figsize=(9, 7 if close else 4.5), sharex=True, squeeze=False,
                             height_ratios=(3, 2) if close else None)
    draw_gaps(axes[0, 0], run, colours)
    vehicle_key(fig, axes[0, 0], run.ids, colours, loc="best")
    if close:
        draw_gaps(axes[1, 0], run, colours)
        axes[1, 0].set_ylim(lowest - 1.0, run.min_gap_m + ZOOM_M)
        axes[1, 0].set_title(f"near the collision distance (gap below L0 + {ZOOM_M:g} m)")
        axes[0, 0].set_xlabel("")
    fig.suptitle(f"{run.name}: gaps, collision distance s_n and collisions")
    return save(fig, path)


@styled
def speeds_figure(run: RunData, path: Path) -> Path:
    colours = vehicle_colours(run.ids)
    fig, ax = plt.subplots(figsize=(9, 4.5))
    draw_speeds(ax, run, colours)
    vehicle_key(fig, ax, run.ids, colours, loc="best")
    ax.set_title(f"{run.name}: speeds")
    return save(fig, path)


@styled
def phase_figure(run: RunData, path: Path) -> Path:
    colours = vehicle_colours(run.ids)
    fig, ax = plt.subplots(figsize=(7, 6))
    draw_phase(ax, run, colours)
    vehicle_key(fig, ax, run.ids, colours, loc="best")
    ax.set_title(f"{run.name}: phase portraits (x2, x1), o start, ■ end")
    return save(fig, path)


def shown_vehicles(ids: list[str], most: int = MAX_PANELS) -> list[str]:
    """All of ``ids`` if they are at most ``most``, else ``most`` evenly spaced ones (first and last
    among them)."""
    if len(ids) <= most:
        return list(ids)
    return [ids[k] for k in np.unique(np.linspace(0, len(ids) - 1, most).round().astype(int))]


def _label(run: RunData, vid: str) -> str:
    kinds = [c for c in dict.fromkeys(run.column(vid, "controller").tolist()) if isinstance(c, str)]
    return f"{vid} ({', '.join(kinds)})" if kinds else vid


@styled
def accelerations_figure(run: RunData, path: Path) -> Path:
    """One panel per vehicle: the command u as given (thin steps), the applied a, and a's 1 s
    moving mean (bold) that shows what the chatter of u between modes averages to."""
    ids = shown_vehicles(run.ids)
    colours = vehicle_colours(run.ids)
    fig, axes = plt.subplots(max(1, len(ids)), 1, figsize=(9, 1.6 + 1.35 * max(1, len(ids))), sharex=True,
                             sharey=True, squeeze=False)
    for ax, vid in zip(axes[:, 0], ids):
        t = run.vehicles[vid]["t_s"]
        a = run.column(vid, "a_mps2")
        ax.step(t, run.column(vid, "u_mps2"), where="post", color="0.55", lw=0.6, label="u commanded")
        ax.plot(t, a, color=colours[vid], lw=0.7, alpha=0.55, label="a applied")
        ax.plot(t, moving_mean(a, round(SMOOTH_S / step_s(t))), color=colours[vid], lw=2.0,
                label=f"a applied, {SMOOTH_S:g} s moving mean")
        ax.axhline(0.0, color="black", lw=0.5)
        ax.set_ylabel(f"{_label(run, vid)}\n[m/s²]")
    if not ids:
        no_data(axes[0, 0], "no vehicle rows")
    else:
        fig.legend(*axes[0, 0].get_legend_handles_labels(), loc="outside lower center", ncol=3)
    axes[-1, 0].set_xlabel("t [s]")
    note = "" if len(ids) == len(run.ids) else f" ({len(ids)} of {len(run.ids)} vehicles, evenly spaced)"
    fig.suptitle(f"{run.name}: accelerations, commanded u and applied a{note}")
    return save(fig, path)


@styled
def modes_figure(run: RunData, path: Path) -> Path:
    """One row per vehicle: automaton rows coloured by mode q1..q6; rows without a mode (ACC,
    CACC, user controllers) by controller, with the time it ran degraded (CACC on its ACC fallback)."""
    ids = run.ids
    fig, ax = plt.subplots(figsize=(9, min(MAX_MODES_HEIGHT_IN, 0.35 * max(1, len(ids)) + 1.9)))
    controllers: dict[str, str] = {}
    degraded_seen = False
    for row, vid in enumerate(ids):
        t = run.vehicles[vid]["t_s"]
        mode = run.column(vid, "mode")
        for m, start, width in segments(t, mode):
            ax.broken_barh(list(zip(start, width)), (row - 0.4, 0.8), color=MODE_COLOURS[int(m) - 1], lw=0)
        other = np.where(np.isfinite(mode), None, run.column(vid, "controller"))
        for name, start, width in segments(t, other.astype(object)):
            colour = controllers.setdefault(name, CONTROLLER_COLOURS[len(controllers) % len(CONTROLLER_COLOURS)])
            ax.broken_barh(list(zip(start, width)), (row - 0.4, 0.8), color=colour, lw=0)
        degraded = run.column(vid, "degraded")
        for flag, start, width in segments(t, np.where(degraded == 1.0, 1.0, np.nan)):
            degraded_seen = True
            ax.broken_barh(list(zip(start, width)), (row - 0.15, 0.3), color=DEGRADED_COLOUR, lw=0)
    if not ids:
        no_data(ax, "no vehicle rows")
    name_ticks(ax.yaxis, ids)
    ax.set_ylim(len(ids) - 0.5, -0.5)
    ax.grid(axis="y", visible=False)
    handles = [Patch(color=MODE_COLOURS[m - 1], label=MODE_NAMES[m - 1]) for m in range(1, 7)]
    handles += [Patch(color=c, label=f"controller {n} (no mode)") for n, c in controllers.items()]
    if degraded_seen:
        handles.append(Patch(color=DEGRADED_COLOUR, label="degraded (ACC fallback)"))
    fig.legend(handles=handles, loc="outside lower center", ncol=4)
    ax.set(xlabel="t [s]", title=f"{run.name}: mode timeline")
    return save(fig, path)


def _knows_ahead(run: RunData, vid: str) -> bool:
    n = run.column(vid, "n_ahead")
    return run.has_values(vid, "alpha_t") and (not np.isfinite(n).any() or bool(np.nanmax(n) > 0))


@styled
def alpha_t_figure(run: RunData, path: Path) -> Path:
    """alpha_T from V2X knowledge (solid) and from the true speeds (dashed) of every vehicle that
    knew of one ahead, and their difference in its own panel."""
    ids = [v for v in run.ids if _knows_ahead(run, v)]
    colours = vehicle_colours(run.ids)
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(9, 6), sharex=True, height_ratios=(3, 2))
    if not ids:
        no_data(top, "no alpha_T: no automaton vehicle knew of one ahead")
        no_data(bottom, "")
    for vid in ids:
        t = run.vehicles[vid]["t_s"]
        v2x, oracle = run.column(vid, "alpha_t"), run.column(vid, "alpha_t_oracle")
        label = vid if len(run.ids) <= MAX_LEGEND else None
        top.plot(t, v2x, color=colours[vid], label=label)
        top.plot(t, oracle, color=colours[vid], ls="--", lw=1.0)
        bottom.plot(t, v2x - oracle, color=colours[vid], lw=1.0)
    if ids:
        styles = [Line2D([], [], color="black", label="from V2X"),
                  Line2D([], [], color="black", ls="--", lw=1.0, label="oracle (true speeds)")]
        if len(run.ids) <= MAX_LEGEND:
            top.add_artist(top.legend(loc="upper left", ncol=2))
        else:
            vehicle_key(fig, top, run.ids, colours)
        top.legend(handles=styles, loc="upper right")
        bottom.axhline(0.0, color="black", lw=0.6)
    top.set(ylabel="alpha_T")
    bottom.set(xlabel="t [s]", ylabel="alpha_T − alpha_T oracle")
    fig.suptitle(f"{run.name}: time-headway factor alpha_T from V2X against the oracle")
    return save(fig, path)


FIGURES = {
    "gaps": gaps_figure, "speeds": speeds_figure, "accelerations": accelerations_figure,
    "modes": modes_figure, "alpha_t": alpha_t_figure, "phase": phase_figure, "network": network_figure,
}
"""PNG name -> figure function, in the order of the report."""


def plot_run(folder: Path) -> list[Path]:
    """Write every figure of FIGURES into ``folder/plots/``; the PNG paths. ValueError if the folder
    has no vehicle rows (no vehicles.parquet or vehicles.parts/)."""
    run = load_run(folder)
    if not run.vehicles:
        raise ValueError(f"run folder {folder}: no vehicle rows (vehicles.parquet or vehicles.parts/)")
    out = Path(folder) / "plots"
    return [draw(run, out / f"{name}.png") for name, draw in FIGURES.items()]
