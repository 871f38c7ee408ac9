"""``cosim study load``: channel load from the platoon's own beacons and what it does to alpha_T.

The ``long_road`` scenario (a platoon of n vehicles in one lane, the leader slowing down and
speeding up again) over n x beacon rate x payload, physical radio (the scenario's defaults).
Per run: channel busy ratio (mean and max over vehicles), PDR, delivery delay percentiles,
and the followers' alpha_T RMSE against the oracle (mean and worst).
"""
from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from cosim.plots.style import MARKERS, dodged, styled
from experiments.grid import SweepSpec
from experiments.studies.common import fmt, mean_ci, md_table, ok, run_specs, save, values, write_report

N, RATE, SIZE = "platoon.n", "beacon.rate_hz", "beacon.size_bytes"
COLUMNS = {  # column -> (label, digits)
    "network.busy_ratio_mean": ("busy ratio (mean)", 3),
    "network.busy_ratio_max": ("busy ratio (max)", 3),
    "network.pdr": ("PDR (all pairs)", 3),
    "network.delay_ms.p50": ("delay p50 [ms]", 2),
    "network.delay_ms.p95": ("delay p95 [ms]", 2),
    "alpha_rmse_mean": ("alpha_T RMSE (mean over followers)", 4),
    "alpha_rmse_max": ("alpha_T RMSE (worst follower)", 4),
    "real_time_factor": ("× real time", 1),
}


def specs(quick: bool) -> list[SweepSpec]:
    if quick:
        return [SweepSpec("long_road", (1,), {"run.duration_s": 30.0, SIZE: 300},
                          {N: [10, 40], RATE: [10.0, 20.0]}, name="load")]
    return [SweepSpec("long_road", (1,), {"run.duration_s": 60.0},
                      {N: [25, 50, 100, 200], RATE: [2.0, 10.0, 20.0], SIZE: [100, 300, 800]}, name="load")]


def _derive(rows: list[dict]) -> None:
    for r in rows:
        per_vehicle = [v for k, v in r.items() if k.startswith("vehicles.") and k.endswith(".alpha_t_rmse_vs_oracle")]
        rmse = [v for v in per_vehicle[1:] if v is not None]  # front to back: the leader first
        r["alpha_rmse_mean"] = float(np.mean(rmse)) if rmse else None
        r["alpha_rmse_max"] = float(np.max(rmse)) if rmse else None


@styled
def _figure(out: Path, rows: list[dict]) -> str:
    """Busy ratio, PDR and the followers' alpha_T RMSE against the number of vehicles, one line per
    beacon rate and payload."""
    shown = ("network.busy_ratio_mean", "network.pdr", "alpha_rmse_mean")
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.8))
    series = sorted({(r[RATE], r[SIZE]) for r in rows})
    for k, (rate, size) in enumerate(series):
        sel = [r for r in rows if (r[RATE], r[SIZE]) == (rate, size)]
        ns = sorted({r[N] for r in sel})
        for ax, column in zip(axes, shown):
            dodged(ax, k, len(series), ns, [mean_ci(values([r for r in sel if r[N] == n], column))[0] for n in ns],
                   marker=MARKERS[k % len(MARKERS)], label=f"{rate:g} Hz, {size} B")
    for ax, column in zip(axes, shown):
        ax.set(xlabel="vehicles n", ylabel=COLUMNS[column][0], title=f"{COLUMNS[column][0]} against n")
    axes[0].legend()
    fig.suptitle("Channel load of the long_road platoon: one line per beacon rate and payload (mean over seeds; "
                 "series shifted sideways)")
    return save(fig, out, "load")


def run(out: Path, quick: bool = False, workers: int | None = None, scheduler: str | None = None,
        quiet: bool = False) -> Path:
    out = Path(out)
    rows = run_specs(out, specs(quick), workers, scheduler, quiet)
    _derive(rows)
    good = ok(rows)
    body = []
    for n, rate, size in sorted({(r[N], r[RATE], r[SIZE]) for r in good}):
        sel = [r for r in good if (r[N], r[RATE], r[SIZE]) == (n, rate, size)]
        body.append([n, f"{rate:g}", size, len(sel)] + [fmt(*mean_ci(values(sel, c)), digits=d)
                                                        for c, (_, d) in COLUMNS.items()])
    spread = []
    for n in sorted({r[N] for r in good}):
        rmse = values([r for r in good if r[N] == n], "alpha_rmse_mean")
        spread.append(f"{n} vehicles: {np.nanmin(rmse):.4f}–{np.nanmax(rmse):.4f}")
    sections = [
        "## Load against delivery and alpha_T\n\n"
        "Mean alpha_T RMSE of the followers over every rate and payload, by platoon size: "
        + "; ".join(spread) + ". A follower knows only the vehicles ahead that it hears (the scenario"
        " has no relays) while the oracle uses all of them, so the platoon's length, not the load,"
        " sets most of the error where the spread across rates and payloads is small.\n\n" + md_table(
            ["vehicles", "rate [Hz]", "payload [B]", "runs"] + [label for label, _ in COLUMNS.values()], body)
        + "\n\nPDR over all (generated beacon, other vehicle) pairs, so it falls with the platoon's length"
          " as well as with load; the busy ratio counts RX, CCA-busy and own TX time.",
        "## Figures\n\n" + (f"![load.png]({_figure(out, good)})" if good else ""),
    ]
    return write_report(out, "Channel load", sections, rows)
