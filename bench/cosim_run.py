"""Wall time of whole co-simulation runs (`cosim run` without plots), as a Markdown table.

    python bench/cosim_run.py [--repeat 3]

Rows: the paper scenario (5 vehicles, 150 s, step 0.1 s) over zenoh with one agent process per
vehicle (process start included) and in-process; 200 vehicles with 10 Hz beacons in-process.
Also the per-step barrier time of the zenoh transport and the share of the loop spent in the
network model.

The packages' bytecode is compiled first (as a pip install does), so that agent processes do not
compile the sources at every start where PYTHONDONTWRITEBYTECODE is set.
"""
from __future__ import annotations

import argparse
import compileall
import statistics
import tempfile
import time
from pathlib import Path

from cosim import scenario as sc
from cosim import orchestrator
from cosim.v2x import V2xLink

CASES = [
    ("paper, zenoh, 5 agent processes", "paper", ["transport.kind=zenoh"]),
    ("paper, inproc", "paper", ["transport.kind=inproc"]),
    ("200 vehicles, 10 Hz beacons, inproc", "long_road", ["transport.kind=inproc"]),
]


def _timed_advance(times: list[float]):
    original = V2xLink.advance

    def advance(self, *args, **kwargs):
        t0 = time.perf_counter()
        try:
            return original(self, *args, **kwargs)
        finally:
            times.append(time.perf_counter() - t0)

    return original, advance


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeat", type=int, default=1)
    args = ap.parse_args(argv)
    root = Path(__file__).resolve().parents[1]
    for package in ("cosim", "vehicles", "netmodel"):
        compileall.compile_dir(root / package, quiet=1)
    print("| case | simulated s | wall s (median) | x real time | wall s (best) | x real time (best) "
          "| network model share |")
    print("|---|---|---|---|---|---|---|")
    for label, name, overrides in CASES:
        walls, shares = [], []
        for _ in range(args.repeat):
            s = sc.load(name, overrides)
            net_times: list[float] = []
            original, patched = _timed_advance(net_times)
            V2xLink.advance = patched
            try:
                with tempfile.TemporaryDirectory() as tmp:
                    t0 = time.perf_counter()
                    summary = orchestrator.run(s, Path(tmp), quiet=True)
                    wall = time.perf_counter() - t0
            finally:
                V2xLink.advance = original
            assert summary["status"] == "ok", summary["error"]
            walls.append(wall)
            shares.append(sum(net_times) / wall)
        w, best = statistics.median(walls), min(walls)
        print(f"| {label} | {s.run.duration_s:g} | {w:.2f} | {s.run.duration_s / w:.1f} | {best:.2f} | "
              f"{s.run.duration_s / best:.1f} | {100 * statistics.median(shares):.0f} % |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
