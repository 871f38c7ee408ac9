"""``cosim study delay_sweep``: extra one-way delay x loss between the network and the controllers.

Three sweeps, every swept key a column of runs.parquet under its dotted name:

* ``fixed``: the paper scenario, constant delay (0 to 1000 ms) x Bernoulli loss (0 to 0.9);
* ``random``: the same with exponential delay (same means) and bursty Gilbert–Elliott loss
  (mean burst BURST_LENGTH messages);
* ``emergency``: the leader's emergency stop to standstill (``emergency_stop``) with both
  ``automaton.emergency`` variants, "paper" (Delta E as printed) and "stopping" (corrected),
  under delay and loss;
* ``budget``: constant delay with the standard 100 ms road-safety budget.

The first three lift the delivery budget to SWEEP_BUDGET_S, so that a late message still reaches
the controller and the sweep measures what its age does to alpha_T; under the standard budget
(the ``budget`` sweep) every message later than 100 ms is dropped and vehicle 5 falls back to
alpha_T = 1.

Figures: heatmaps (delay x loss) of vehicle 5's alpha_T error, first-brake time and the least
gap; line plots with 95 % CI over seeds; the emergency stop's least gap and collisions against
delay, a panel per Delta E variant.
"""
from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from cosim.plots.cells import heatmap
from cosim.plots.style import MARKERS, PALETTE, dodged, sqrt_axis, styled
from experiments.grid import SweepSpec
from experiments.studies.common import (fmt, mean_ci, md_table, ok, run_config, run_specs, save, values,
                                        write_report)

BURST_LENGTH = 10.0
"""Mean loss burst of the Gilbert–Elliott sweep, messages (allows mean loss up to 0.909)."""
SWEEP_BUDGET_S = 5.0
"""Road-safety delivery budget of the delay sweeps, s (above any swept delay)."""
DELAY = "network.impairment.delay_s"
LOSS = "network.impairment.loss_rate"
METRICS = {  # column -> (label, digits)
    "vehicles.v5.alpha_t_rmse_vs_oracle": ("v5 alpha_T RMSE vs oracle", 3),
    "vehicles.v5.alpha_t_max_error_vs_oracle": ("v5 alpha_T max error", 3),
    "vehicles.v5.knowledge_age_mean_s": ("v5 mean knowledge age [s]", 2),
    "vehicles.v5.first_brake_s": ("v5 first brake [s]", 1),
    "min_gap_m": ("least gap [m]", 1),
    "min_ttc_s": ("least TTC [s]", 1),
    "q45_s": ("v5 time in q4+q5 [s]", 1),
    "max_decel_mps2": ("peak deceleration [m/s²]", 2),
    "max_jerk_mps3": ("peak jerk [m/s³]", 1),
    "collisions": ("collisions", 0),
}


def specs(quick: bool) -> list[SweepSpec]:
    delays = [0.0, 0.2, 1.0] if quick else [0.0, 0.05, 0.1, 0.2, 0.5, 1.0]
    losses = [0.0, 0.5, 0.9] if quick else [0.0, 0.1, 0.3, 0.5, 0.7, 0.9]
    seeds = (1,) if quick else (1, 2, 3)
    fixed = {"network.impairment.delay_model": "constant", "network.impairment.loss_model": "bernoulli"}
    random = {"network.impairment.delay_model": "exponential", "network.impairment.loss_model": "gilbert_elliott",
              "network.impairment.burst_length": BURST_LENGTH}
    lifted = {"network.budget.road_safety_s": SWEEP_BUDGET_S}
    return [
        SweepSpec("paper", seeds, {**fixed, **lifted}, {DELAY: delays, LOSS: losses}, name="fixed"),
        SweepSpec("paper", seeds, {**random, **lifted}, {DELAY: delays[1:] if quick else delays,
                                                         LOSS: losses[1:] if quick else losses}, name="random"),
        SweepSpec("emergency_stop", seeds, {**fixed, **lifted},
                  {"automaton.emergency": ["paper", "stopping"], DELAY: [delays[0], delays[-1]] if quick else delays,
                   LOSS: [0.0, 0.9] if quick else [0.0, 0.5, 0.9]}, name="emergency"),
        SweepSpec("paper", seeds, {**fixed, LOSS: 0.0}, {DELAY: [0.05, 0.2] if quick else [0.05, 0.1, 0.2, 0.5, 1.0]},
                  name="budget"),
    ]


def _derive(rows: list[dict]) -> None:
    """Add the across-vehicle figures: least TTC, peak deceleration and jerk over the followers,
    vehicle 5's time in q4 and q5."""
    for r in rows:
        followers = list(dict.fromkeys(k.split(".")[1] for k in r if k.startswith("vehicles.")))[1:]
        pick = lambda name: [r.get(f"vehicles.{v}.{name}") for v in followers]  # noqa: E731
        finite = lambda xs: [x for x in xs if x is not None]  # noqa: E731
        r["min_ttc_s"] = min(finite(pick("min_ttc_s")), default=None)
        r["max_decel_mps2"] = max(finite(pick("max_decel_mps2")), default=None)
        r["max_jerk_mps3"] = max(finite(pick("max_jerk_mps3")), default=None)
        q4, q5 = r.get("vehicles.v5.time_in_mode_s.q4"), r.get("vehicles.v5.time_in_mode_s.q5")
        r["q45_s"] = q4 + q5 if q4 is not None and q5 is not None else None


def _grid(rows: list[dict], column: str, delays: list, losses: list) -> np.ndarray:
    return np.array([[mean_ci(values(ok(rows, **{DELAY.replace(".", "__"): d, LOSS.replace(".", "__"): p}),
                                     column))[0] for p in losses] for d in delays])


@styled
def _heatmaps(out: Path, rows: list[dict], sweep: str) -> str | None:
    """Vehicle 5's alpha_T RMSE and first brake and the least gap over delay x loss (mean over
    seeds), on numeric axes: loss linear, delay on a square-root scale (0 to 1000 ms)."""
    sel = [r for r in rows if r["sweep"] == sweep]
    if not sel:
        return None
    delays, losses = sorted({r[DELAY] for r in sel}), sorted({r[LOSS] for r in sel})
    shown = (("vehicles.v5.alpha_t_rmse_vs_oracle", "viridis", ".3f"), ("vehicles.v5.first_brake_s", "cividis", ".1f"),
             ("min_gap_m", "viridis", ".1f"))
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.8))
    for ax, (column, cmap, spec) in zip(axes, shown):
        mesh = heatmap(ax, losses, [1e3 * d for d in delays], _grid(sel, column, delays, losses), spec=spec,
                       sqrt_y=True, cmap=cmap)
        ax.set(xlabel="loss rate p", ylabel="extra delay d [ms] (square-root scale)", title=METRICS[column][0])
        fig.colorbar(mesh, ax=ax, label=METRICS[column][0])
    model = "constant delay, Bernoulli loss" if sweep == "fixed" else \
        f"exponential delay, Gilbert–Elliott loss (mean burst {BURST_LENGTH:g})"
    fig.suptitle(f"Paper scenario, {model}: mean over seeds")
    return save(fig, out, f"heatmap_{sweep}")


@styled
def _lines(out: Path, rows: list[dict]) -> str:
    """Vehicle 5's alpha_T RMSE, first brake and the least TTC against delay (at the least loss)
    and against loss (at the least delay), both impairment models, mean ± 95 % CI."""
    shown = ("vehicles.v5.alpha_t_rmse_vs_oracle", "vehicles.v5.first_brake_s", "min_ttc_s")
    fig, axes = plt.subplots(2, 3, figsize=(15, 8))
    for sweep, style in (("fixed", "o-"), ("random", "s--")):
        sel = [r for r in rows if r["sweep"] == sweep]
        for row_axes, along, at in ((axes[0], DELAY, LOSS), (axes[1], LOSS, DELAY)):
            base = min((r[at] for r in sel), default=None)
            xs = sorted({r[along] for r in sel if r[at] == base})
            scale = 1e3 if along == DELAY else 1.0
            for ax, column in zip(row_axes, shown):
                stats = [mean_ci(values([r for r in ok(sel) if r[along] == x and r[at] == base], column)) for x in xs]
                if not stats:
                    continue
                m, h = np.array(stats).T
                held = f"d = {1e3 * base:g} ms" if at == DELAY else f"p = {base:g}"
                ax.errorbar(np.array(xs) * scale, m, yerr=np.nan_to_num(h), fmt=style, capsize=3,
                            label=f"{sweep} ({held})")
    delays_ms = sorted({1e3 * r[DELAY] for r in rows if r["sweep"] in ("fixed", "random")})
    for ax, column in zip(axes[0], shown):
        ax.set(xlabel="extra delay d [ms] (square-root scale)", ylabel=METRICS[column][0],
               title=f"{METRICS[column][0]} against delay")
        if delays_ms:
            sqrt_axis(ax, "x", delays_ms)
    for ax, column in zip(axes[1], shown):
        ax.set(xlabel="loss rate p", ylabel=METRICS[column][0], title=f"{METRICS[column][0]} against loss")
    for ax in axes.flat:
        if ax.get_legend_handles_labels()[0]:
            ax.legend()
    fig.suptitle("Paper scenario: fixed (constant delay, Bernoulli loss) and random (exponential delay, "
                 "Gilbert–Elliott loss); mean ± 95 % CI over seeds")
    return save(fig, out, "lines")


VARIANTS = (("paper", "printed Delta E"), ("stopping", "corrected Delta E (stopping distance)"))


@styled
def _emergency_figure(out: Path, sel: list[dict], l0: float | None) -> str:
    """Per Delta E variant (columns): the least gap (top, with L0 when the runs' config gives it)
    and the collisions (bottom) against delay, one series per loss rate, shifted sideways by a few
    percent of the delay span so that equal values stay apart."""
    fig, axes = plt.subplots(2, 2, figsize=(13, 7.5), sharex=True, sharey="row")
    losses = sorted({r[LOSS] for r in sel})
    delays_ms = sorted({1e3 * r[DELAY] for r in sel})
    for col, (variant, title) in enumerate(VARIANTS):
        v = [r for r in ok(sel) if r["automaton.emergency"] == variant]
        for k, p in enumerate(losses):
            pts = sorted({r[DELAY] for r in v if r[LOSS] == p})
            for row, column in ((0, "min_gap_m"), (1, "collisions")):
                stats = [mean_ci(values([r for r in v if r[DELAY] == d and r[LOSS] == p], column)) for d in pts]
                if not stats:
                    continue
                m, h = np.array(stats).T
                dodged(axes[row, col], k, len(losses), np.array(pts) * 1e3, m, yerr=np.nan_to_num(h), capsize=3,
                       marker=MARKERS[k % len(MARKERS)], color=PALETTE[k % len(PALETTE)], label=f"loss p = {p:g}")
        if l0 is not None:
            axes[0, col].axhline(l0, color="#C00000", ls="--", lw=1.0, label=f"L0 = {l0:g} m (x1 = s_n)")
        axes[0, col].axhline(0.0, color="black", lw=0.8)
        axes[0, col].set(title=f"{title}: least gap", ylabel="least gap in the platoon [m]")
        axes[1, col].set(title=f"{title}: collisions", xlabel="extra delay d [ms] (square-root scale)",
                         ylabel="collisions per run")
        sqrt_axis(axes[1, col], "x", delays_ms)
        axes[0, col].legend()
    fig.suptitle("Leader emergency stop to standstill: mean ± 95 % CI over seeds (series shifted sideways)")
    return save(fig, out, "emergency")


def _emergency(out: Path, rows: list[dict]) -> tuple[str | None, list[str], str]:
    sel = [r for r in rows if r["sweep"] == "emergency"]
    if not sel:
        return None, [], ""
    body, lines = [], []
    for variant, _ in VARIANTS:
        v = [r for r in ok(sel) if r["automaton.emergency"] == variant]
        crashed = sum(1 for r in v if (r["collisions"] or 0) > 0)
        gaps = values(v, "min_gap_m")
        lines.append(f"- `automaton.emergency = \"{variant}\"`: collisions in **{crashed} of {len(v)}** runs; "
                     f"least gap {np.nanmin(gaps):.2f} m" if v else f"- {variant}: no successful runs")
        for p in sorted({r[LOSS] for r in v}):
            for d in sorted({r[DELAY] for r in v}):
                group = [r for r in v if r[DELAY] == d and r[LOSS] == p]
                body.append([variant, f"{1e3 * d:g}", f"{p:g}", len(group),
                             fmt(*mean_ci(values(group, "collisions")), digits=1),
                             fmt(*mean_ci(values(group, "min_gap_m")), digits=2),
                             fmt(*mean_ci(values(group, "min_ttc_s")), digits=2)])
    table = md_table(["emergency", "delay [ms]", "loss", "runs", "collisions", "least gap [m]", "least TTC [s]"], body)
    l0 = run_config(out, ok(sel)[0] if ok(sel) else sel[0]).get("automaton", {}).get("min_gap")
    return _emergency_figure(out, sel, l0), lines, table


def run(out: Path, quick: bool = False, workers: int | None = None, scheduler: str | None = None,
        quiet: bool = False) -> Path:
    out = Path(out)
    rows = run_specs(out, specs(quick), workers, scheduler, quiet)
    _derive(rows)
    figures = [f for f in (_heatmaps(out, rows, "fixed"), _heatmaps(out, rows, "random"), _lines(out, rows)) if f]
    sections = []
    for sweep, title in (("fixed", "Constant delay, Bernoulli loss"),
                         ("random", f"Exponential delay, Gilbert–Elliott loss (mean burst {BURST_LENGTH:g})"),
                         ("budget", "Constant delay under the standard 100 ms road-safety budget")):
        sel = ok([r for r in rows if r["sweep"] == sweep])
        if not sel:
            continue
        groups = sorted({(r[DELAY], r[LOSS]) for r in sel})
        body = [[f"{1e3 * d:g}", f"{p:g}"] + [fmt(*mean_ci(values([r for r in sel if (r[DELAY], r[LOSS]) == (d, p)], c)),
                                                  digits=METRICS[c][1]) for c in METRICS] for d, p in groups]
        extra = ("\n\nBudget drops: " + ", ".join(f"{1e3 * d:g} ms: {fmt(*mean_ci(values([r for r in sel if r[DELAY] == d], 'network.budget_violations')), digits=0)}"
                                                for d, _ in groups)) if sweep == "budget" else ""
        sections.append(f"## {title} (paper scenario)\n\n" + md_table(
            ["delay [ms]", "loss"] + [label for label, _ in METRICS.values()], body) + extra)
    fig, lines, table = _emergency(out, rows)
    if fig:
        figures.append(fig)
        sections.append("## Leader emergency stop to standstill\n\n" + "\n".join(lines) + "\n\n" + table +
                        "\n\nThe gap and its rate come from on-board sensing, which the V2X impairments do not"
                        " touch: delay and loss move alpha_T (and so T_R, T_S, T_D), never Delta E.")
    sections.append("Mean ± 95 % CI over seeds; least gap and TTC over all followers. Knowledge older than"
                    " `vdt.staleness_s` (1 s by default) is dropped, so a constant delay of 1 s or more leaves"
                    " vehicle 5 without V2X knowledge: alpha_T = 1, as with VDT off (knowledge age –)."
                    "\n\n## Figures\n\n"
                    + "\n".join(f"![{f}]({f})" for f in figures))
    return write_report(out, "Delay and loss sweep", sections, rows)
