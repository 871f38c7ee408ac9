"""``cosim study relay_topology``: how far the leader's state travels along a spread-out platoon.

The ``relay_line`` scenario (every vehicle beaconing at 10 Hz) over spacing x radio x forwarding
policy x number of vehicles; the radio is the disk model at several ranges (``disk``) or a
physical model (``physical``). Per run, of the leader's WSMs at the last vehicle: delivery
ratio, hops, end-to-end delay percentiles; and duplicates suppressed, budget violations and the
channel busy ratio. The paper's worst case, 5 vehicles 500 m apart with a 750 m range, is in the
quick grid too.
"""
from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
from matplotlib.ticker import MaxNLocator

from cosim.plots.style import MARKERS, PALETTE, dodged, styled
from experiments.grid import SweepSpec
from experiments.studies.common import fmt, mean_ci, md_table, ok, run_specs, save, values, write_report

SPACING, RANGE, POLICY, N = "platoon.spacing_m", "network.propagation.range_m", "network.relay.policy", "platoon.n"
MODEL = "network.propagation.model"
TAIL = "network.leader_to_tail"
WORST_CASE = {SPACING: 500.0, RANGE: 750.0, N: 5}
WORST_CASE_LIMIT_MS = 80.0
"""The paper: the leader's state reaches vehicle 5 in 4 hops within 80 ms."""


def specs(quick: bool) -> list[SweepSpec]:
    fixed = {"run.duration_s": 10.0}
    policies = ["none", "flooding", "distance"]
    if quick:
        return [SweepSpec("relay_line", (1,), {**fixed, MODEL: "disk", N: 5},
                          {SPACING: [100.0, 500.0], RANGE: [750.0], POLICY: policies}, name="disk"),
                SweepSpec("relay_line", (1,), {**fixed, N: 5, POLICY: "distance"},
                          {SPACING: [100.0, 500.0], MODEL: ["two-ray-interference"]}, name="physical")]
    return [SweepSpec("relay_line", (1, 2), {**fixed, MODEL: "disk"},
                      {SPACING: [100.0, 300.0, 500.0, 700.0], RANGE: [300.0, 750.0, 1500.0], POLICY: policies,
                       N: [5, 10]}, name="disk"),
            SweepSpec("relay_line", (1, 2), fixed,
                      {SPACING: [100.0, 300.0, 500.0, 700.0], MODEL: ["two-ray-interference", "friis"],
                       POLICY: policies, N: [5, 10]}, name="physical")]


COLUMNS = {  # column -> (label, digits)
    f"{TAIL}.delivered_ratio": ("leader→last delivered", 3),
    f"{TAIL}.hops_max": ("hops (max)", 0),
    f"{TAIL}.delay_ms.p50": ("delay p50 [ms]", 1),
    f"{TAIL}.delay_ms.p95": ("delay p95 [ms]", 1),
    f"{TAIL}.delay_ms.max": ("delay max [ms]", 1),
    "network.transmissions": ("transmissions", 0),
    "network.duplicates_suppressed": ("duplicates suppressed", 0),
    "network.budget_violations": ("budget violations", 0),
    "network.busy_ratio_mean": ("busy ratio", 4),
}


def _radio(r: dict) -> str:
    return f"disk {r[RANGE]:g} m" if r[MODEL] == "disk" else r[MODEL]


@styled
def _figure(out: Path, rows: list[dict]) -> str:
    """One row of panels per radio (delivery, hops, p95 delay against spacing); colour = policy,
    line style = number of vehicles."""
    shown = (f"{TAIL}.delivered_ratio", f"{TAIL}.hops_max", f"{TAIL}.delay_ms.p95")
    radios = sorted({_radio(r) for r in rows})
    sizes = sorted({r[N] for r in rows})
    fig, axes = plt.subplots(len(radios), 3, figsize=(15, 3.4 * len(radios) + 0.6), squeeze=False)
    series = [(p, c, n, s) for p, c in (("none", "0.5"), ("flooding", PALETTE[0]), ("distance", PALETTE[3]))
              for n, s in zip(sizes, ("-", "--", ":", "-."))]
    for row_axes, radio in zip(axes, radios):
        for k, (policy, colour, n, style) in enumerate(series):
            sel = [r for r in rows if _radio(r) == radio and r[POLICY] == policy and r[N] == n]
            xs = sorted({r[SPACING] for r in sel})
            for ax, column in zip(row_axes, shown):
                m = [mean_ci(values([r for r in sel if r[SPACING] == x], column))[0] for x in xs]
                dodged(ax, k, len(series), xs, m, color=colour, ls=style, marker=MARKERS[k % len(MARKERS)], ms=4,
                       label=f"{policy}, n={n}")
        for ax, column in zip(row_axes, shown):
            ax.set(title=f"{radio}: {COLUMNS[column][0]}", xlabel="spacing (front to front) [m]",
                   ylabel=COLUMNS[column][0])
        row_axes[0].set_ylim(-0.05, 1.05)
        row_axes[1].yaxis.set_major_locator(MaxNLocator(integer=True))
        row_axes[2].axhline(WORST_CASE_LIMIT_MS, color="black", lw=0.8, ls=":", label="80 ms (the paper's bound)")
    axes[0][0].legend()
    axes[0][2].legend()
    fig.suptitle("Leader's WSMs at the last vehicle against spacing: colour = relay policy, line style = "
                 "vehicles (mean over seeds; series shifted sideways)")
    return save(fig, out, "relay")


def run(out: Path, quick: bool = False, workers: int | None = None, scheduler: str | None = None,
        quiet: bool = False) -> Path:
    out = Path(out)
    rows = run_specs(out, specs(quick), workers, scheduler, quiet)
    good = ok(rows)
    for r in good:
        r.setdefault(RANGE, None)
    keys = sorted({(r["sweep"], r[N], r[SPACING], _radio(r), r[POLICY]) for r in good})
    body = []
    for sweep, n, spacing, radio, policy in keys:
        sel = [r for r in good if (r["sweep"], r[N], r[SPACING], _radio(r), r[POLICY]) == (sweep, n, spacing, radio, policy)]
        body.append([n, f"{spacing:g}", radio, policy, len(sel)] +
                    [fmt(*mean_ci(values(sel, c)), digits=d) for c, (_, d) in COLUMNS.items()])
    worst = [r for r in good if r["sweep"] == "disk" and all(r.get(k) == v for k, v in WORST_CASE.items())
             and r[POLICY] != "none"]
    lines = []
    for r in worst:
        hops, p95, top = r[f"{TAIL}.hops_max"], r[f"{TAIL}.delay_ms.p95"], r[f"{TAIL}.delay_ms.max"]
        if top is None:
            lines.append(f"- {r[POLICY]} (seed {r['seed']}): no WSM of the leader reached vehicle 5: **does not hold**")
            continue
        holds = hops == 4 and top < WORST_CASE_LIMIT_MS
        lines.append(f"- {r[POLICY]} (seed {r['seed']}): {r[f'{TAIL}.delivered_ratio']:.3f} of the leader's WSMs reach"
                     f" vehicle 5 in {r[f'{TAIL}.hops_min']}–{hops} hops, delay p95 {p95:.1f} ms, max {top:.1f} ms: "
                     + ("**holds** (4 hops, < 80 ms)" if holds else "**does not hold**"))
    no_relay = [r for r in good if r["sweep"] == "disk" and all(r.get(k) == v for k, v in WORST_CASE.items())
                and r[POLICY] == "none"]
    lines += [f"- without relays (seed {r['seed']}): {r[f'{TAIL}.delivered_ratio']:.3f} delivered" for r in no_relay]
    sections = [
        "## The paper's worst case: 5 vehicles 500 m apart, 750 m disk range\n\n" + "\n".join(lines),
        "## All runs (of the leader's WSMs at the last vehicle)\n\n" + md_table(
            ["n", "spacing [m]", "radio", "policy", "runs"] + [label for label, _ in COLUMNS.values()], body)
        + "\n\nMean ± 95 % CI over seeds; every vehicle beacons 300 B at 10 Hz for 10 s.",
        "## Figures\n\n" + (f"![relay.png]({_figure(out, good)})" if good else ""),
    ]
    return write_report(out, "Relay topology", sections, rows)
