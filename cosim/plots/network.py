"""The network panel of a run: delivery ratio per link, delivery delay distribution, age of
information per vehicle over time (``aoi`` table) and channel busy ratio over time (``channel``
table). A panel whose trace is absent says so instead of deriving it."""
from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

from cosim.plots.data import RunData
from cosim.plots.cells import annotate_cells
from cosim.plots.style import (MAX_LEGEND, name_ticks, no_data, plain_log_axis, save, styled, vehicle_colours,
                               vehicle_key)

MAX_ANNOTATED = 12
"""Links matrices up to this many rows and columns get their values written in the cells."""


def _missing_messages(run: RunData) -> str | None:
    """Why the panel has no message rows, or None if it has some."""
    if run.messages is not None and run.messages.num_rows:
        return None
    level = run.config.get("trace", {}).get("level")
    pdr = run.summary.get("network", {}).get("pdr")
    tail = f"; PDR in summary.json: {pdr:.3f}" if isinstance(pdr, (int, float)) else ""
    if level == "summary":
        return f"no message rows (trace level \"{level}\"){tail}"
    return f"no messages in this run{tail}"


def _of_kind(run: RunData, kind: str) -> pa.Table:
    return run.messages.filter(pc.equal(run.messages["kind"], kind))


def link_delivery(run: RunData) -> tuple[list[str], list[str], np.ndarray]:
    """(sources, receivers, ratio): ratio[i, j] = WSMs of source i delivered at receiver j / WSMs
    source i generated; NaN on the diagonal. Sources and receivers in the run's vehicle order."""
    generated = {r["source_vehicle"]: r["kind_count"] for r in _of_kind(run, "generated")
                 .group_by("source_vehicle").aggregate([("kind", "count")]).to_pylist() if r["source_vehicle"]}
    delivered = [r for r in _of_kind(run, "delivered").group_by(["source_vehicle", "vehicle"])
                 .aggregate([("kind", "count")]).to_pylist() if r["source_vehicle"] in generated and r["vehicle"]]
    order = {v: i for i, v in enumerate(dict.fromkeys([*run.ids, *generated, *(r["vehicle"] for r in delivered)]))}
    sources = sorted(generated, key=order.__getitem__)
    receivers = sorted({r["vehicle"] for r in delivered} | set(run.ids), key=order.__getitem__)
    si, ri = {s: i for i, s in enumerate(sources)}, {r: j for j, r in enumerate(receivers)}
    ratio = np.zeros((len(sources), len(receivers)))
    for r in delivered:
        ratio[si[r["source_vehicle"]], ri[r["vehicle"]]] = r["kind_count"] / generated[r["source_vehicle"]]
    for s in sources:
        if s in ri:
            ratio[si[s], ri[s]] = np.nan
    return sources, receivers, ratio


def draw_link_delivery(ax, run: RunData) -> None:
    why = _missing_messages(run)
    sources, receivers, ratio = link_delivery(run) if why is None else ([], [], None)
    if why is None and not sources:
        level = run.config.get("trace", {}).get("level")
        why = "no generated rows in messages.parquet" + (f" (trace level \"{level}\")" if level else "")
    if why is not None:
        no_data(ax, why)
        ax.set_title("delivery ratio per link")
        return
    x, y = np.arange(len(receivers)), np.arange(len(sources))
    mesh = ax.pcolormesh(np.arange(len(receivers) + 1) - 0.5, np.arange(len(sources) + 1) - 0.5,
                         np.ma.masked_invalid(ratio), vmin=0.0, vmax=1.0, cmap="viridis")
    ax.set_facecolor("0.9")
    if len(sources) <= MAX_ANNOTATED and len(receivers) <= MAX_ANNOTATED:
        annotate_cells(ax, x, y, ratio, mesh, spec=".2f")
    name_ticks(ax.xaxis, receivers)
    name_ticks(ax.yaxis, sources)
    ax.set_ylim(len(sources) - 0.5, -0.5)
    ax.grid(False)
    ax.figure.colorbar(mesh, ax=ax, label="delivered / generated")
    ax.set(xlabel="receiver", ylabel="source", title="delivery ratio per link (source → receiver)")


def draw_delay(ax, run: RunData) -> None:
    """Distribution (ECDF) of the generation-to-delivery delay of every delivered WSM, ms."""
    why = _missing_messages(run)
    d_ms = np.array([])
    if why is None:
        delay = _of_kind(run, "delivered")["delay_s"].cast(pa.float64()).to_numpy()
        d_ms = np.sort(delay[np.isfinite(delay)]) * 1e3
        why = None if d_ms.size else "no WSM delivered"
    ax.set_title("delivery delay (generation to delivery)")
    if why is not None:
        no_data(ax, why)
        return
    share = np.arange(1, d_ms.size + 1) / d_ms.size
    ax.step(d_ms, share, where="post", color="#0072B2", label=f"{d_ms.size} deliveries")
    for q, style in ((50, ":"), (95, "--"), (99, "-.")):
        v = float(np.percentile(d_ms, q))
        ax.axvline(v, color="0.3", ls=style, lw=0.9, label=f"p{q} = {v:.3g} ms")
    if d_ms[0] > 0 and d_ms[-1] / d_ms[0] > 4:
        ax.set_xscale("log")
        plain_log_axis(ax.xaxis)
    ax.set(xlabel="delay [ms]", ylabel="share of deliveries ≤ delay", ylim=(0, 1.02))
    ax.legend(loc="lower right")


def draw_aoi(ax, run: RunData, colours: dict) -> None:
    """Age of the newest report of the first vehicle (the platoon's leader) at each other vehicle,
    over time (the aoi table; null before a vehicle has any report)."""
    ax.set_title("age of information")
    source = run.ids[0] if run.ids else None
    aoi = run.aoi_of(source) if source else None
    if aoi is None:
        no_data(ax, "no aoi table in this run")
        return
    receivers = [v for v in dict.fromkeys([*run.ids, *aoi["vehicle"].tolist()]) if v not in (None, source)]
    shown = 0
    for vid in receivers:
        rows = aoi["vehicle"] == vid
        if not rows.any():
            continue
        order = np.argsort(aoi["t_s"][rows], kind="stable")
        ax.plot(aoi["t_s"][rows][order], aoi["aoi_s"][rows][order], lw=0.8, color=colours.get(vid, "0.4"),
                label=vid if len(receivers) <= MAX_LEGEND else None)
        shown += 1
    if not shown:
        no_data(ax, f"the aoi table has no rows about {source}'s reports")
        return
    ax.set(xlabel="t [s]", ylabel=f"AoI of {source}'s newest report [s]", ylim=(0, None),
           title=f"age of information of {source}'s reports at each vehicle")


def draw_busy(ax, run: RunData, colours: dict) -> None:
    """Channel busy ratio per node and second."""
    ch = run.channel
    ax.set_title("channel busy ratio")
    if ch is None or not ch["t_s"].size:
        no_data(ax, "no channel table in this run")
        return
    labels = np.array([v if isinstance(v, str) else f"node {n:g}" for v, n in zip(ch["vehicle"], ch["node"])],
                      dtype=object)
    present = set(labels.tolist())
    names = list(dict.fromkeys([*(v for v in run.ids if v in present), *labels.tolist()]))
    for name in names:
        rows = labels == name
        order = np.argsort(ch["t_s"][rows], kind="stable")
        ax.plot(ch["t_s"][rows][order], ch["busy_ratio"][rows][order], lw=1.0, color=colours.get(name, "0.4"),
                label=name if len(names) <= MAX_LEGEND else None)
    ax.set(xlabel="t [s]", ylabel="busy ratio (per second)", ylim=(0, None),
           title="channel busy ratio at each node")


@styled
def network_figure(run: RunData, path: Path) -> Path:
    colours = vehicle_colours(run.ids)
    fig, axes = plt.subplots(2, 2, figsize=(12, 8.5))
    draw_link_delivery(axes[0, 0], run)
    draw_delay(axes[0, 1], run)
    draw_aoi(axes[1, 0], run, colours)
    draw_busy(axes[1, 1], run, colours)
    for ax in (axes[1, 0], axes[1, 1]):
        if ax.lines:
            vehicle_key(fig, ax, run.ids, colours, loc="upper right")
    fig.suptitle(f"{run.name}: network")
    return save(fig, path)
