"""``cosim sweep`` and ``cosim study``, added to the ``cosim`` command through the
``cosim.commands`` entry point (cosim itself never imports experiments)."""
from __future__ import annotations

import argparse
import signal
from collections import Counter
from pathlib import Path

from experiments.grid import MAX_RUNS
from experiments.studies import STUDIES, study


def _interrupt_on_signals() -> None:
    """SIGTERM and SIGHUP (a closed terminal or SSH session) stop the sweep as Ctrl-C does."""
    def handler(signum, frame):
        raise KeyboardInterrupt

    for sig in (signal.SIGTERM, signal.SIGHUP):
        signal.signal(sig, handler)


def _report(rows: list[dict], out: Path) -> int:
    counts = Counter(r["status"] for r in rows)
    others = ", ".join(f"{n} {status}" for status, n in counts.items() if status not in ("ok", "failed"))
    print(f"{len(rows)} runs, {counts['ok']} ok, {counts['failed']} failed" + (f", {others}" if others else "")
          + f": {out / 'runs.parquet'}")
    for r in [r for r in rows if r["status"] != "ok"][:5]:
        print(f"  {r['run_id']} (index {r['index']}): {r['status']}: {r['error']}")
    return 1 if len(rows) > counts["ok"] else 0


def _sweep(args: argparse.Namespace) -> int:
    from experiments.grid import load_spec, tasks
    from experiments.sweep import run_sweep

    _interrupt_on_signals()
    spec = load_spec(args.spec, args.max_runs)
    all_tasks = tasks(spec, args.max_runs, quiet=args.quiet)
    rows = run_sweep(all_tasks, args.out, workers=args.workers, scheduler=args.scheduler, quiet=args.quiet,
                     specs={spec.name: Path(args.spec).read_bytes()})
    return _report(rows, args.out)


def _study(args: argparse.Namespace) -> int:
    import pyarrow.parquet as pq

    _interrupt_on_signals()
    report = study(args.name).run(args.out, quick=args.quick, workers=args.workers, scheduler=args.scheduler,
                                  quiet=args.quiet)
    print(f"wrote {report}")
    return _report(pq.read_table(args.out / "runs.parquet").to_pylist(), args.out)


def _workers(text: str) -> int:
    n = int(text)
    if n < 1:
        raise argparse.ArgumentTypeError(f"--workers {text}: must be >= 1")
    return n


def _max_runs(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        n = 0
    if n < 1:
        raise argparse.ArgumentTypeError(f"--max-runs {text}: must be an integer >= 1")
    return n


def _add_execution(p: argparse.ArgumentParser) -> None:
    where = p.add_mutually_exclusive_group()
    where.add_argument("--workers", type=_workers, help="parallel runs on this machine (default: all cores)")
    where.add_argument("--scheduler", metavar="tcp://HOST:PORT", help="run on this Dask scheduler instead")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def register(sub) -> None:
    """Add ``sweep`` and ``study`` to the ``cosim`` subparsers ``sub``."""
    sweep = sub.add_parser("sweep", help="run a grid of scenario overrides x seeds into DIR/runs.parquet")
    sweep.add_argument("spec", help="sweep spec (TOML: scenario, seeds, [set], [grid])")
    sweep.add_argument("--out", type=Path, required=True, help="sweep folder (rerun it to resume)")
    sweep.add_argument("--max-runs", type=_max_runs, default=MAX_RUNS,
                       help=f"refuse a spec that expands to more runs (default {MAX_RUNS:,})")
    _add_execution(sweep)
    sweep.set_defaults(func=_sweep)

    studies = sub.add_parser("study", help="run a study and write its report: " + ", ".join(STUDIES))
    studies.add_argument("name", choices=list(STUDIES))
    studies.add_argument("--out", type=Path, required=True, help="study folder (rerun it to resume)")
    studies.add_argument("--quick", action="store_true", help="a small grid of the same study (minutes)")
    _add_execution(studies)
    studies.set_defaults(func=_study)
