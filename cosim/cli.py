"""The ``cosim`` command line."""
from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

from cosim import netexp
from vehicles import AutomatonParams


def _plot_domains(args: argparse.Namespace) -> int:
    from cosim.plots.domains import plot_domains

    params = replace(AutomatonParams(), emergency=args.emergency)
    out = plot_domains(args.out, params, args.v_lead, args.alpha_t, args.x1_max)
    print(f"wrote {out}")
    return 0


def _add_plot(sub: argparse._SubParsersAction) -> None:
    plot = sub.add_parser("plot", help="draw figures")
    figures = plot.add_subparsers(dest="figure", required=True)
    dom = figures.add_parser("domains", help="the paper's Figure 2: domains q1..q6 in (x2, x1)")
    dom.add_argument("--out", type=Path, default=Path("domains.png"), help="PNG file to write")
    dom.add_argument("--v-lead", type=float, default=18.0, help="leader speed x3, m/s")
    dom.add_argument("--alpha-t", type=float, default=1.0, help="time-headway factor alpha_T")
    dom.add_argument("--x1-max", type=float, default=320.0, help="top of the x1 axis, m")
    dom.add_argument("--emergency", choices=["paper", "stopping"], default="paper",
                     help="Delta E as printed, or the corrected stopping-distance variant")
    dom.set_defaults(func=_plot_domains)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="cosim", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    _add_plot(sub)
    netexp.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except ValueError as err:  # invalid parameters: a clear message, no traceback
        print(f"cosim: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
