"""Parallel efficiency of the sweep runner: the same sweep of the paper scenario (inproc
transport) on 1 worker and on all cores, each into a fresh folder, as a Markdown table.

    python bench/sweep_scaling.py                  # 40 runs: 20 seeds x VDT on/off, 150 s each
    python bench/sweep_scaling.py --seeds 4 --duration 30

Speed-up = wall(1 worker) / wall(N workers); runs per hour at N workers. Each run is a fresh
``cosim run`` process (interpreter and libsumo start included), as in any sweep.
"""
from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

from experiments.grid import SweepSpec, tasks
from experiments.sweep import run_sweep


def main() -> None:
    cores = len(os.sched_getaffinity(0))
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=int, default=20, help="seeds per VDT setting (runs = 2 x seeds)")
    parser.add_argument("--duration", type=float, default=150.0, help="simulated s per run")
    parser.add_argument("--workers", type=int, nargs="+", default=sorted({1, cores}))
    args = parser.parse_args()
    spec = SweepSpec("paper", tuple(range(1, args.seeds + 1)), {"run.duration_s": args.duration},
                     {"vdt.enabled": [True, False]}, name="bench")
    runs = tasks(spec)
    walls = {}
    for workers in args.workers:
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            rows = run_sweep(runs, Path(tmp), workers=workers, quiet=True)
            walls[workers] = time.perf_counter() - t0
            failed = sum(r["status"] != "ok" for r in rows)
        print(f"{workers} worker(s): {len(rows)} runs in {walls[workers]:.1f} s ({failed} failed)", flush=True)
    base = walls[min(walls)]
    print(f"\n{len(runs)} runs of the paper scenario, {args.duration:g} s simulated each, inproc, {cores} cores\n")
    print("| workers | wall [s] | speed-up | runs per hour |")
    print("|---|---|---|---|")
    for workers, wall in walls.items():
        print(f"| {workers} | {wall:.1f} | {base / wall:.2f} | {3600 * len(runs) / wall:.0f} |")


if __name__ == "__main__":
    main()
