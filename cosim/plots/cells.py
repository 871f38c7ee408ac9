"""Heatmaps on numeric axes: cells centred on the swept values, their values written in the colour
that contrasts with the cell."""
from __future__ import annotations

import numpy as np
from matplotlib.colors import to_rgb

from cosim.plots.style import signed_sqrt, signed_square, sqrt_axis


def text_colour(rgba) -> str:
    """Black or white, whichever contrasts more with a cell of colour ``rgba`` (WCAG luminance)."""
    rgb = np.asarray(to_rgb(rgba))
    linear = np.where(rgb <= 0.04045, rgb / 12.92, ((rgb + 0.055) / 1.055) ** 2.4)
    luminance = float(linear @ [0.2126, 0.7152, 0.0722])
    return "black" if (luminance + 0.05) / 0.05 >= 1.05 / (luminance + 0.05) else "white"


def annotate_cells(ax, x_centres, y_centres, values: np.ndarray, mesh, spec: str = ".3g") -> None:
    """Write each cell's value (``–`` where NaN) in the colour that contrasts with the cell."""
    for (i, j), v in np.ndenumerate(values):
        finite = np.isfinite(v)
        ax.text(x_centres[j], y_centres[i], format(v, spec) if finite else "–", ha="center", va="center",
                fontsize=7, color=text_colour(mesh.cmap(mesh.norm(v))) if finite else "black")


def edges(centres) -> np.ndarray:
    """Cell edges around sorted ``centres``: midpoints, the outer ones mirrored (one cell: ±0.5)."""
    c = np.asarray(centres, dtype=float)
    if c.size == 1:
        return np.array([c[0] - 0.5, c[0] + 0.5])
    mid = (c[1:] + c[:-1]) / 2
    return np.concatenate([[c[0] - (mid[0] - c[0])], mid, [c[-1] + (c[-1] - mid[-1])]])


def heatmap(ax, xs, ys, values: np.ndarray, spec: str = ".3g", sqrt_y: bool = False, **mesh_args):
    """``values[i, j]`` at (``xs[j]``, ``ys[i]``) as cells on numeric axes, ticks at the values;
    ``sqrt_y``: a square-root y axis (for values spread from 0 over decades, such as delays).
    Returns the mesh (for a colour bar)."""
    xs, ys = np.asarray(xs, dtype=float), np.asarray(ys, dtype=float)
    y_edges = signed_square(edges(signed_sqrt(ys))) if sqrt_y else edges(ys)
    mesh = ax.pcolormesh(edges(xs), y_edges, np.ma.masked_invalid(values), **mesh_args)
    ax.set_facecolor("0.88")
    ax.set_xticks(xs, [f"{x:g}" for x in xs])
    if sqrt_y:
        sqrt_axis(ax, "y", ys)
    else:
        ax.set_yticks(ys, [f"{y:g}" for y in ys])
    ax.set_xlim(edges(xs)[0], edges(xs)[-1])
    ax.set_ylim(y_edges[0], y_edges[-1])
    ax.grid(False)
    annotate_cells(ax, xs, ys, values, mesh, spec)
    return mesh
