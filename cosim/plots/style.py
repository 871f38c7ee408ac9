"""What every figure shares: the rc style, vehicle colours, plain-number tick labels, text colour
for contrast with a cell, and saving a figure as PNG."""
from __future__ import annotations

import functools
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
from matplotlib import colormaps
from matplotlib.colors import to_rgb
from matplotlib.transforms import ScaledTranslation
from matplotlib.ticker import FixedLocator, FuncFormatter, LogLocator, NullFormatter

# Okabe & Ito's colour-blind-safe palette (black last: it is the annotation colour)
PALETTE = ["#0072B2", "#E69F00", "#009E73", "#D55E00", "#CC79A7", "#56B4E9", "#F0E442", "#000000"]
MARKERS = "osD^v<>p"
"""Series markers, in order (figures read in black and white too)."""
DODGE_PT = 6.0
"""Sideways shift between neighbouring series of a dodged plot, points."""
MAX_LEGEND = 10
"""Up to this many vehicles get palette colours and a legend; more get a colour ramp and a bar."""
DPI = 120

STYLE = {
    "figure.dpi": DPI, "savefig.dpi": DPI, "font.size": 9, "axes.titlesize": 10,
    "figure.titlesize": 11, "figure.titleweight": "bold", "legend.fontsize": 7.5,
    "axes.grid": True, "grid.alpha": 0.3, "axes.axisbelow": True,
    "axes.prop_cycle": plt.cycler(color=PALETTE),
    "axes.formatter.useoffset": False, "axes.formatter.limits": (-4, 6),
    "axes.formatter.use_mathtext": False,
    "lines.linewidth": 1.2, "image.cmap": "viridis", "figure.constrained_layout.use": True,
}


def styled(draw):
    """Run a figure function under STYLE (the caller's rcParams stay as they were)."""
    @functools.wraps(draw)
    def wrapper(*args, **kwargs):
        with plt.rc_context(STYLE):
            return draw(*args, **kwargs)
    return wrapper


def vehicle_colours(ids: list[str]) -> dict[str, tuple]:
    """One colour per vehicle, the same in every figure of a run: the palette for a few vehicles,
    a ramp (front to back) for many."""
    if len(ids) <= MAX_LEGEND:
        return {v: to_rgb(PALETTE[i % (len(PALETTE) - 1)]) for i, v in enumerate(ids)}
    ramp = colormaps["viridis"]
    return {v: ramp(i / max(1, len(ids) - 1))[:3] for i, v in enumerate(ids)}


def vehicle_key(fig, ax, ids: list[str], colours: dict[str, tuple], **legend) -> None:
    """The legend of ``ax`` (vehicles named in it when there are few); for many vehicles also a
    colour bar of their place, front to back."""
    if not ids:
        return
    handles, _ = ax.get_legend_handles_labels()
    if handles:
        ax.legend(**{"ncol": 2 if len(handles) > 5 else 1, **legend})
    if len(ids) > MAX_LEGEND:
        mappable = plt.cm.ScalarMappable(cmap="viridis", norm=plt.Normalize(1, len(ids)))
        bar = fig.colorbar(mappable, ax=ax, pad=0.01)
        bar.set_label(f"vehicle place (1 = {ids[0]}, {len(ids)} = {ids[-1]})")


def plain_log_axis(axis, ticks=None) -> None:
    """Log-scale ``axis`` (ax.xaxis / ax.yaxis) labelled with plain numbers (2, 8, 16; never
    2×10⁰); ``ticks`` fixes where the labels go."""
    axis.set_major_locator(FixedLocator(list(ticks)) if ticks is not None else LogLocator(subs=(1, 2, 5)))
    axis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
    axis.set_minor_formatter(NullFormatter())


def name_ticks(axis, names: list[str], most: int = 25) -> None:
    """Ticks at positions 0..n-1 labelled with ``names``: all of them up to ``most``, else every
    k-th so that at most ``most`` show."""
    step = max(1, -(-len(names) // most))
    axis.set_ticks(range(0, len(names), step), names[::step])


def dodged(ax, k: int, n: int, x, y, yerr=None, **style):
    """Series ``k`` of ``n`` (``ax.errorbar`` with ``yerr``, else ``ax.plot``) drawn shifted sideways
    by DODGE_PT per neighbour on any axis scale, so that series with equal values stay apart (the
    figure says so); the axes' limits count the points where they are."""
    shift = (k - (n - 1) / 2) * DODGE_PT / 72.0
    moved = ax.transData + ScaledTranslation(shift, 0.0, ax.figure.dpi_scale_trans)
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    if yerr is None:
        drawn = ax.plot(x, y, transform=moved, **style)
        spread = np.zeros_like(y)
    else:
        drawn = ax.errorbar(x, y, yerr=yerr, transform=moved, **style)
        spread = np.asarray(yerr, dtype=float)
    points = np.column_stack([np.r_[x, x], np.r_[y - spread, y + spread]])
    ax.update_datalim(points[np.isfinite(points).all(axis=1)])
    ax.autoscale_view()
    return drawn


def signed_sqrt(x):
    return np.sign(x) * np.sqrt(np.abs(x))


def signed_square(y):
    return np.sign(y) * np.square(y)


def sqrt_axis(ax, which: str, ticks) -> None:
    """A square-root scale on axis ``which`` ("x" or "y") with plain labels at ``ticks`` (for
    values from 0 over decades, such as delays)."""
    getattr(ax, f"set_{which}scale")("function", functions=(signed_sqrt, signed_square))
    ticks = sorted(ticks)
    getattr(ax, f"set_{which}ticks")(ticks, [f"{t:g}" for t in ticks])


def no_data(ax, why: str) -> None:
    """An empty panel that says why it is empty."""
    ax.text(0.5, 0.5, why, ha="center", va="center", transform=ax.transAxes, color="0.35", wrap=True)
    ax.set_xticks([])
    ax.set_yticks([])
    ax.grid(False)


def save(fig, path: Path) -> Path:
    """Write ``fig`` to ``path`` (PNG) and close it."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    return path
