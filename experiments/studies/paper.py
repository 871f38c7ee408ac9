"""``cosim study paper``: the paper's scenario (Iovine et al., Section 5) through SUMO and the
802.11p model, with and without VDT, over seeds; and the sensitivity of the anticipation to gamma.

Figures: separations, speeds and (x2, x1) phase portraits with VDT on and off (first seed);
vehicle 5's first-brake and re-acceleration times against gamma. Report: the table of vehicle
5's first-brake and re-acceleration times, speed oscillations (number, size), collisions and
minimum gap, VDT on against off, as mean ± 95 % CI over seeds.
"""
from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from cosim.plots.data import load_run
from cosim.plots.run import draw_gaps, draw_phase, draw_speeds
from cosim.plots.style import plain_log_axis, styled, vehicle_colours
from experiments.grid import SweepSpec
from experiments.ideal_platoon import oscillations
from experiments.studies.common import (fmt, mean_ci, md_table, ok, run_folder, run_specs, save, values, vehicles_table,
                                        write_report)

GAMMAS = (1.0, 2.0, 4.0, 8.0, 16.0)
QUICK_GAMMAS = (2.0, 8.0)


def specs(quick: bool) -> list[SweepSpec]:
    seeds = (1,) if quick else (1, 2, 3, 4, 5)
    return [SweepSpec("paper", seeds, {}, {"vdt.enabled": [True, False]}, name="vdt"),
            SweepSpec("paper", seeds[:3], {"vdt.enabled": True},
                      {"vdt.gamma": list(QUICK_GAMMAS if quick else GAMMAS)}, name="gamma")]


def _oscillations(out: Path, rows: list[dict]) -> dict[str, tuple[int, float]]:
    """Per run: (speed reversals summed over the followers, summed swing size m/s)."""
    found = {}
    for r in rows:
        vehicles = vehicles_table(out, r)
        step = float(np.median(np.diff(next(iter(vehicles.values()))["t_s"])))
        per = [oscillations(v["v_mps"], step) for v in list(vehicles.values())[1:]]
        found[r["run_id"]] = (sum(p[0] for p in per), sum(p[1] for p in per))
    return found


@styled
def _portrait_figures(out: Path, on: Path, off: Path) -> list[str]:
    """Gaps, speeds and phase portraits of one run with VDT and one without, side by side, drawn as
    the run's own figures are (the same axes and quantities)."""
    runs = (("VDT on", load_run(on)), ("VDT off", load_run(off)))
    names = []
    for draw, name, what in ((draw_gaps, "separations", "gaps to the vehicle ahead"), (draw_speeds, "speeds", "speeds"),
                             (draw_phase, "phase", "phase portraits (x2, x1)")):
        fig, axes = plt.subplots(1, 2, figsize=(13, 5), sharex=True, sharey=True)
        for ax, (title, run) in zip(axes, runs):
            draw(ax, run, vehicle_colours(run.ids))
            ax.set_title(title)
        axes[0].legend()
        axes[1].set_ylabel("")
        fig.suptitle(f"Paper scenario, seed {runs[0][1].summary.get('seed', '–')}: {what}, VDT on and off")
        names.append(save(fig, out, name))
    return names


@styled
def _gamma_figure(out: Path, rows: list[dict]) -> str:
    gammas = sorted({r["vdt.gamma"] for r in rows})
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for column, label in (("vehicles.v5.first_brake_s", "first brake"), ("vehicles.v5.reaccel_s", "re-acceleration")):
        stats = [mean_ci(values([r for r in rows if r["vdt.gamma"] == g], column)) for g in gammas]
        m, h = np.array(stats).T
        ax.errorbar(gammas, m, yerr=np.nan_to_num(h), marker="o", capsize=3, label=label)
    ax.set_xscale("log")
    plain_log_axis(ax.xaxis, gammas)
    ax.set(xlabel="gamma (log scale)", ylabel="time of vehicle 5's event [s]",
           title="Vehicle 5's first brake and re-acceleration against gamma (VDT on; mean ± 95 % CI)")
    ax.legend()
    return save(fig, out, "gamma")


def run(out: Path, quick: bool = False, workers: int | None = None, scheduler: str | None = None,
        quiet: bool = False) -> Path:
    out = Path(out)
    rows = run_specs(out, specs(quick), workers, scheduler, quiet)
    vdt = [r for r in rows if r["sweep"] == "vdt"]
    osc = _oscillations(out, ok(vdt))
    table, stats = [], {}
    for enabled in (True, False):
        sel = ok(vdt, vdt__enabled=enabled)
        cells = {c: mean_ci(values(sel, c)) for c in ("vehicles.v5.first_brake_s", "vehicles.v5.reaccel_s",
                                                      "collisions", "min_gap_m")}
        cells["osc_n"] = mean_ci([osc[r["run_id"]][0] for r in sel])
        cells["osc_amp"] = mean_ci([osc[r["run_id"]][1] for r in sel])
        stats[enabled] = cells
        table.append(["on" if enabled else "off", len(sel), fmt(*cells["vehicles.v5.first_brake_s"]),
                      fmt(*cells["vehicles.v5.reaccel_s"]), fmt(*cells["osc_n"], digits=0),
                      fmt(*cells["osc_amp"], digits=2), fmt(*cells["collisions"], digits=0),
                      fmt(*cells["min_gap_m"])])
    on_b, off_b = stats[True]["vehicles.v5.first_brake_s"][0], stats[False]["vehicles.v5.first_brake_s"][0]
    on_r, off_r = stats[True]["vehicles.v5.reaccel_s"][0], stats[False]["vehicles.v5.reaccel_s"][0]
    if not (np.isfinite(on_b) and np.isfinite(off_b)):
        first = "- no successful run (or no braking) on one side: no comparison of the first brake"
    elif on_b < off_b:
        first = f"- VDT makes vehicle 5 brake **{off_b - on_b:.1f} s earlier** ({on_b:.1f} s against {off_b:.1f} s)"
    else:
        first = f"- VDT does **not** make vehicle 5 brake earlier ({on_b:.1f} s against {off_b:.1f} s)"
    verdict = [first,
               f"- re-acceleration {on_r:.1f} s with VDT, {off_r:.1f} s without (the paper: before and after 100 s)",
               f"- collisions: {stats[True]['collisions'][0]:.0f} with VDT, {stats[False]['collisions'][0]:.0f} without"]
    figures = []
    first = {e: ok(vdt, vdt__enabled=e) for e in (True, False)}
    if first[True] and first[False]:
        figures = _portrait_figures(out, run_folder(out, first[True][0]), run_folder(out, first[False][0]))
    gamma_rows = ok([r for r in rows if r["sweep"] == "gamma"])
    if gamma_rows:
        figures.append(_gamma_figure(out, gamma_rows))
    gamma_table = []
    for g in sorted({r["vdt.gamma"] for r in gamma_rows}):
        sel = [r for r in gamma_rows if r["vdt.gamma"] == g]
        gamma_table.append([g, len(sel), fmt(*mean_ci(values(sel, "vehicles.v5.first_brake_s"))),
                            fmt(*mean_ci(values(sel, "vehicles.v5.reaccel_s"))),
                            fmt(*mean_ci(values(sel, "vehicles.v5.alpha_t_rmse_vs_oracle")), digits=4)])
    sections = [
        "## VDT on against off (vehicle 5)\n\n" + "\n".join(verdict) + "\n\n" + md_table(
            ["VDT", "runs", "first brake [s]", "re-acceleration [s]", "speed reversals (v2..v5)",
             "small swings (v2..v5) [m/s]", "collisions", "min gap [m]"], table)
        + "\n\nMean ± 95 % CI over seeds. Oscillations: reversals of each follower's 1 s-averaged speed"
          " (0.1 m/s hysteresis) and the summed size of its swings other than the slow-down and speed-up.",
        "## Sensitivity to gamma (VDT on)\n\n" + md_table(
            ["gamma", "runs", "first brake [s]", "re-acceleration [s]", "alpha_T RMSE vs oracle"], gamma_table),
        "## Figures\n\n" + "\n".join(f"![{f}]({f})" for f in figures),
    ]
    return write_report(out, "Paper reproduction: VDT on and off", sections, rows)
