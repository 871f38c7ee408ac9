"""Agreement of the netmodel radio with ns-3 3.44 (experiments A and B with the NIST model), as tables.

    python bench/ns3_agreement.py            # A: max |dPDR| per configuration; B: 10 runs per configuration
    python bench/ns3_agreement.py --runs 5 --skip-a
    python bench/ns3_agreement.py --skip-b --svg plots/   # also one SVG per A curve: ours over ns-3's

Same comparisons as tests/netmodel/test_ns3_pdr_distance.py and test_ns3_load.py, printed.
"""

from __future__ import annotations

import argparse
import csv
from collections import defaultdict
from pathlib import Path

import numpy as np

from netmodel.config import NetworkConfig
from netmodel.link import expected_pdr
from netmodel.scenarios import ns3_network_table, run_load, summarize_load

DATA = Path(__file__).resolve().parents[1] / "tests" / "data" / "ns3"


def config(loss, phy, tx=20.0):
    return NetworkConfig.from_dict(ns3_network_table(loss, phy, tx))


def read(name):
    with open(DATA / name, newline="") as f:
        return list(csv.DictReader(f))


def svg_plot(path: Path, title: str, curves: list[tuple[str, str, np.ndarray, np.ndarray, bool]]) -> None:
    """A minimal SVG line chart of PDR against distance; curves = (label, colour, x_m, pdr, as_points)."""
    w, h, m = 640, 400, 50
    x_min = min(float(c[2].min()) for c in curves)
    x_max = max(float(c[2].max()) for c in curves)
    sx = lambda x: m + (w - 2 * m) * (x - x_min) / (x_max - x_min)  # noqa: E731
    sy = lambda y: h - m - (h - 2 * m) * y  # noqa: E731
    out = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" font-family="sans-serif" font-size="12">',
           f'<rect width="{w}" height="{h}" fill="white"/>',
           f'<text x="{w / 2}" y="20" text-anchor="middle">{title}</text>',
           f'<line x1="{m}" y1="{h - m}" x2="{w - m}" y2="{h - m}" stroke="black"/>',
           f'<line x1="{m}" y1="{m}" x2="{m}" y2="{h - m}" stroke="black"/>',
           f'<text x="{w / 2}" y="{h - 12}" text-anchor="middle">distance [m]</text>',
           f'<text x="14" y="{h / 2}" transform="rotate(-90 14 {h / 2})" text-anchor="middle">PDR</text>']
    for y in (0, 0.5, 1):
        out.append(f'<text x="{m - 6}" y="{sy(y) + 4}" text-anchor="end">{y:g}</text>')
    for x in np.linspace(x_min, x_max, 6):
        out.append(f'<text x="{sx(x)}" y="{h - m + 16}" text-anchor="middle">{x:.0f}</text>')
    for k, (label, colour, xs, ys, points) in enumerate(curves):
        if points:
            out += [f'<circle cx="{sx(x):.1f}" cy="{sy(y):.1f}" r="3" fill="{colour}"/>' for x, y in zip(xs, ys)]
        else:
            pts = " ".join(f"{sx(x):.1f},{sy(y):.1f}" for x, y in zip(xs, ys))
            out.append(f'<polyline points="{pts}" fill="none" stroke="{colour}" stroke-width="2"/>')
        out.append(f'<text x="{w - m - 150}" y="{m + 16 * k}" fill="{colour}">{label}</text>')
    path.write_text("\n".join(out + ["</svg>"]) + "\n")


def table_a(svg_dir: Path | None = None):
    curves = defaultdict(list)
    for name in ("A/pdr_vs_distance.csv", "A/pdr_vs_distance_fine.csv"):
        for r in read(name):
            if r["error_model"] == "nist":
                curves[r["model"], r["phy"], float(r["txpower_dbm"]), name[2:]].append(
                    (float(r["distance_m"]), float(r["pdr"])))
    print("| model | phy | tx dBm | grid | max abs dPDR | at m |\n|---|---|---|---|---|---|")
    for (loss, phy, tx, grid), pts in sorted(curves.items()):
        d, ref = np.array(sorted(pts)).T
        ours = expected_pdr(config(loss, phy, tx), d, 300, rng=np.random.default_rng(3))
        err = np.abs(ours - ref)
        print(f"| {loss} | {phy} | {tx:g} | {grid} | {err.max():.3f} | {d[err.argmax()]:g} |")
        if svg_dir is not None:
            svg_dir.mkdir(parents=True, exist_ok=True)
            fine = np.linspace(d.min(), d.max(), 400)
            curve = expected_pdr(config(loss, phy, tx), fine, 300, rng=np.random.default_rng(3))
            svg_plot(svg_dir / f"pdr_{loss}_{phy}_{tx:g}dBm_{grid[:-4]}.svg",
                     f"{loss}, {phy}, {tx:g} dBm, NIST: model (line) over ns-3 3.44 (dots)",
                     [("netmodel", "#1f77b4", fine, curve, False), ("ns-3 3.44", "#d62728", d, ref, True)])


def table_b(runs):
    print("| phy | spacing m | N | max abs dPDR | delay mean us (ours/ns-3) | delay p95 us | busy ratio | "
          "access mean us |\n|---|---|---|---|---|---|---|---|")
    for phy in ("default", "nopd"):
        for sp in (25.0, 50.0):
            for n in (20, 50):
                key = lambda r: r["phy"] == phy and float(r["spacing_m"]) == sp and int(r["n"]) == n  # noqa: E731
                s = summarize_load([run_load(config("logdistance", phy), n, sp, 10.0, 10.0, 300, seed=k + 1)
                                    for k in range(runs)], {"phy": phy, "topology": "line", "n": n, "spacing_m": sp},
                                   "0.1-10")
                ref_bins = {float(r["bin_lo_m"]): float(r["pdr"]) for r in read("B_nist/load_pdr_bins.csv") if key(r)}
                dpdr = max(abs(b["pdr"] - ref_bins[b["bin_lo_m"]]) for b in s.pdr_bins)

                def pair(metric, stat):
                    ours = next(r for r in s.delay if r["metric"] == metric and r["bin_lo_m"] == "")[stat]
                    ref = float(next(r for r in read("B_nist/load_delay.csv")
                                     if key(r) and r["metric"] == metric and r["bin_lo_m"] == "")[stat])
                    return f"{ours:.1f}/{ref:.1f} ({100 * (ours / ref - 1):+.1f} %)"

                ours_cbr = s.cbr[0]["cbr_rx_cca_mean_middle_half"]
                ref_cbr = float(next(r for r in read("B_nist/load_cbr.csv") if key(r))["cbr_rx_cca_mean_middle_half"])
                delay = "delay_enqueue_to_rx_end"
                print(f"| {phy} | {sp:g} | {n} | {dpdr:.3f} | {pair(delay, 'mean_us')} | {pair(delay, 'p95_us')} | "
                      f"{ours_cbr:.4f}/{ref_cbr:.4f} ({100 * (ours_cbr / ref_cbr - 1):+.1f} %) | "
                      f"{pair('access_delay_enqueue_to_phy_tx_start', 'mean_us')} |", flush=True)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--runs", type=int, default=10, help="model runs pooled per B configuration")
    ap.add_argument("--skip-a", action="store_true")
    ap.add_argument("--skip-b", action="store_true")
    ap.add_argument("--svg", type=Path, help="folder for one comparison plot per A curve")
    args = ap.parse_args(argv)
    if not args.skip_a:
        table_a(args.svg)
    if not args.skip_b:
        table_b(args.runs)


if __name__ == "__main__":
    main()
