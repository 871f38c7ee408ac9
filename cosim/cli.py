"""The ``cosim`` command line: run a scenario, list the built-in ones, draw figures, network
experiments. Bad input is a one-line error naming the key and exit status 2."""
from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace
from importlib.metadata import entry_points
from pathlib import Path

from cosim import netexp, provenance
from vehicles import AutomatonParams

EXIT_BAD_INPUT, EXIT_FAILED, EXIT_INTERRUPTED = 2, 1, 130
COMMAND_PLUGINS = "cosim.commands"
"""Entry-point group of packages that add subcommands: each entry is a ``register(subparsers)``
that adds its parsers with a ``func`` default, as ``cosim.netexp.register`` does."""


def _default_out(name: str) -> Path:
    """``runs/<name>-<time>`` (a new folder: ``-2``, ``-3`` ... if the second is taken)."""
    base = Path("runs") / f"{name}-{time.strftime('%Y%m%d-%H%M%S')}"
    out, k = base, 1
    while out.exists():
        k += 1
        out = base.with_name(f"{base.name}-{k}")
    return out


def _fmt(x, unit: str = "", digits: int = 1) -> str:
    return "–" if x is None else f"{x:.{digits}f}{unit}"


def summary_line(out: Path, s: dict) -> str:
    """One line: status, folder, time, collisions, least gap, PDR, budget drops, first brakes."""
    net = s.get("network") or {}
    brakes = ", ".join(f"{k} {_fmt(x.get('first_brake_s'), ' s') if x.get('first_brake_s') is not None else 'never'}"
                       for k, x in (s.get("vehicles") or {}).items())
    budget = net.get("budget_dropped_share")
    return (f"{s['status']}: {out} ({_fmt(s.get('simulated_s'))} s simulated in {_fmt(s.get('wall_time_s'))} s)"
            f"; collisions {int(s.get('collisions') or 0)}, least gap {_fmt(s.get('min_gap_m'), ' m')}"
            f", PDR {_fmt(net.get('pdr'), digits=3)}, dropped by budget {_fmt(None if budget is None else 100 * budget, ' %')}"
            f"; first brake: {brakes or '–'}")


def _run(args: argparse.Namespace) -> int:
    from cosim import scenario as sc

    overrides = list(args.set or [])
    if args.transport:
        overrides.append(f"transport.kind={args.transport}")
    scenario = sc.load(args.scenario, overrides, seed=args.seed)
    if args.external:
        scenario = sc.with_external(scenario, [v for v in args.external.split(",") if v])
    from cosim.orchestrator import run

    out = args.out or _default_out(scenario.name)
    summary = run(scenario, out, gui=args.gui, quiet=args.quiet, overwrite=args.overwrite)
    if summary["status"] == "ok" and not args.no_plots:
        from cosim.plots.run import plot_run

        plot_run(out)
    for warning in summary.get("warnings") or []:
        print(f"cosim: warning: {warning}", file=sys.stderr)
    if not args.quiet or summary["status"] != "ok":
        print(summary_line(out, summary))
    if summary["status"] == "failed":
        print(f"cosim: run failed: {summary['error']}", file=sys.stderr)
        return EXIT_FAILED
    return EXIT_INTERRUPTED if summary["status"] == "interrupted" else 0


def _status(args: argparse.Namespace) -> int:
    from cosim import results

    print(results.status(args.folder).line())
    return 0


def _scenarios(args: argparse.Namespace) -> int:
    from cosim import scenario as sc

    width = max(map(len, sc.builtin_names()))
    for name in sc.builtin_names():
        s = sc.load(name)
        print(f"{name:<{width}} {len(s.vehicles):>4} vehicles, {s.run.duration_s:g} s, road {s.road.kind} "
              f"{s.road.length_m:g} m, transport {s.transport.kind}")
    return 0


def _plot(args: argparse.Namespace) -> int:
    if args.target == "domains":
        from cosim.plots.domains import plot_domains

        params = replace(AutomatonParams(), emergency=args.emergency)
        print(f"wrote {plot_domains(args.out or Path('domains.png'), params, args.v_lead, args.alpha_t, args.x1_max)}")
        return 0
    from cosim.plots.run import plot_run

    for path in plot_run(Path(args.target)):
        print(f"wrote {path}")
    return 0


class _Version(argparse.Action):
    """``--version``: the versions are looked up (git, package metadata) only when asked."""

    def __init__(self, option_strings, dest, **kwargs):
        super().__init__(option_strings, dest, nargs=0, **kwargs)

    def __call__(self, parser, namespace, values, option_string=None):
        print(provenance.version_line())
        parser.exit()


class _Parser(argparse.ArgumentParser):
    """Usage errors as one line (``cosim: error: ...``) and exit status 2, like every bad input."""

    def error(self, message: str):
        self.exit(EXIT_BAD_INPUT, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="cosim", description=__doc__)
    parser.add_argument("--version", action=_Version, help="print the versions of cosim and its parts, then exit")
    sub = parser.add_subparsers(dest="command", required=True)

    run = sub.add_parser("run", help="run a scenario (default: the paper's)")
    run.add_argument("scenario", nargs="?", default="paper", help="a TOML file or a built-in name")
    run.add_argument("--out", type=Path, help="results folder (default runs/<name>-<time>)")
    run.add_argument("--seed", type=int, help="overrides run.seed")
    run.add_argument("--transport", choices=["zenoh", "inproc"], help="overrides transport.kind")
    run.add_argument("--set", action="append", metavar="TABLE.KEY=VALUE",
                     help="override a scenario value (repeatable), e.g. --set vdt.enabled=false")
    run.add_argument("--quiet", action="store_true", help="no progress bar or summary line")
    run.add_argument("--gui", action="store_true", help="run in sumo-gui (needs a display)")
    run.add_argument("--no-plots", action="store_true", help="skip plots/*.png (draw them later: cosim plot DIR)")
    run.add_argument("--external", metavar="V1,V2", help="vehicles whose agents someone else starts "
                     "(the run prints the endpoint and each secret file, and waits for them)")
    run.add_argument("--overwrite", action="store_true",
                     help="replace the results already in --out (never another kind of folder)")
    run.set_defaults(func=_run)

    status = sub.add_parser("status", help="the status of a results folder: running, ok, failed, interrupted, crashed")
    status.add_argument("folder", type=Path)
    status.set_defaults(func=_status)

    scen = sub.add_parser("scenarios", help="list the built-in scenarios")
    scen.set_defaults(func=_scenarios)

    plot = sub.add_parser("plot", help="draw figures: 'domains' (the paper's Figure 2) or a results folder")
    plot.add_argument("target", help="'domains', or a results folder to re-draw its plots/")
    plot.add_argument("--out", type=Path, help="PNG file for 'domains' (default domains.png)")
    plot.add_argument("--v-lead", type=float, default=18.0, help="domains: leader speed x3, m/s")
    plot.add_argument("--alpha-t", type=float, default=1.0, help="domains: time-headway factor alpha_T")
    plot.add_argument("--x1-max", type=float, default=320.0, help="domains: top of the x1 axis, m")
    plot.add_argument("--emergency", choices=["paper", "stopping"], default="paper",
                      help="domains: Delta E as printed, or the corrected stopping-distance variant")
    plot.set_defaults(func=_plot)

    netexp.register(sub)
    for plugin in entry_points(group=COMMAND_PLUGINS):  # e.g. experiments' sweep and study
        try:
            plugin.load()(sub)
        except Exception as err:  # noqa: BLE001 - a broken plugin must not take `cosim run` down
            print(f"cosim: warning: commands of {plugin.value} not loaded: {err}", file=sys.stderr)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except ValueError as err:  # invalid scenario or parameters: a clear message, no traceback
        print(f"cosim: error: {err}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except OSError as err:  # the machine: permissions, a full disk, limits
        from cosim.orchestrator import os_error

        print(f"cosim: error: {os_error(err)}", file=sys.stderr)
        return EXIT_FAILED
    except KeyboardInterrupt:
        return EXIT_INTERRUPTED


if __name__ == "__main__":
    sys.exit(main())
