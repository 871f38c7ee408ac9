"""How long a sweep spec takes to resolve before its first run: one grid of the paper scenario
(``vdt.gamma`` x seeds), resolved and hashed as ``cosim sweep`` does, as a Markdown table.

    python bench/grid_resolution.py                      # 1000 points x 1 and x 10 seeds
    python bench/grid_resolution.py --points 5000 --seeds 1 5

Each grid point is resolved (``cosim.scenario.from_table``) once for all its seeds; every run
then costs its config's TOML text and hash.
"""
from __future__ import annotations

import argparse
import time

from experiments.grid import spec_from_table, tasks


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--points", type=int, default=1000, help="grid points (values of vdt.gamma)")
    parser.add_argument("--seeds", type=int, nargs="+", default=[1, 10], help="seeds per point")
    args = parser.parse_args()
    print("| points | seeds | runs | resolve [s] | per run [ms] |")
    print("|---|---|---|---|---|")
    for seeds in args.seeds:
        spec = spec_from_table({"seeds": {"start": 1, "stop": seeds},
                                "grid": {"vdt.gamma": {"start": 1.0, "stop": 50.0, "num": args.points}}},
                               max_runs=args.points * seeds)
        t0 = time.perf_counter()
        runs = tasks(spec, max_runs=args.points * seeds)
        wall = time.perf_counter() - t0
        print(f"| {args.points} | {seeds} | {len(runs)} | {wall:.1f} | {1e3 * wall / len(runs):.2f} |", flush=True)


if __name__ == "__main__":
    main()
