"""Cost of the SUMO adapter per step on the highway with about 1000 background vehicles.

10 km, 3 lanes, fill 100 veh/km, 5400 veh/h at the start and 600 veh/h on the ramp, 8 controlled
vehicles in lane 0 following their leader, 30 % of the background vehicles tracked (their state
read every step, as the V2X-equipped ones are), each controlled vehicle mapping the tracked
positions onto its route every step, a snapshot of all background vehicles every second. Once
with SUMO's default action step for the background types and once with 1 s.

    python bench/sumo_adapter.py [--steps 600] [--repeat 3]

Prints a table of CPU milliseconds per step (process time; medians over the repeats): SUMO's
step (inside ``simulationStep``), the adapter's own work in ``step`` (commands, events, the
controlled vehicles' state), ``tracked()``, the ``along`` mappings, and ``snapshot()`` per call.
"""
from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from cosim import sumo  # noqa: E402

VTYPE = sumo.VehicleType(length_m=4.5, min_gap_m=2.0, a_max_mps2=5.0, v_max_mps=36.0)


class Clock:
    """Accumulated process time of the calls it wraps."""

    def __init__(self, fn):
        self.fn, self.total = fn, 0.0

    def __call__(self, *args):
        t = time.process_time()
        try:
            return self.fn(*args)
        finally:
            self.total += time.process_time() - t


def run(folder: Path, steps: int, action_step_s: float | None) -> dict[str, float]:
    road = sumo.Road("highway", 10000.0, lanes=3)
    traffic = sumo.Traffic(flow_vph=5400.0, ramp_flow_vph=600.0, fill_veh_per_km=100.0,
                           action_step_s=action_step_s, until_s=steps * 0.1 + 10)
    vehicles = [sumo.VehicleStart(f"v{i + 1}", 3000.0 - 40.0 * i, 30.0) for i in range(8)]
    rng = np.random.default_rng(1)
    sumo_step = Clock(sumo.libsumo.simulationStep)
    sumo.libsumo.simulationStep = sumo_step
    try:
        with sumo.Simulation(folder, road, VTYPE, vehicles, 0.1, seed=1, traffic=traffic) as sim:
            start_vehicles = len(sim.events.background_departed)
            sim.track([v for v in sim.events.background_departed if rng.random() < 0.3])
            sumo_step.total = 0.0
            step, tracked, along, snapshot = (Clock(f) for f in (sim.step, sim.tracked, sim.along, sim.snapshot))
            snapshots = 0
            for k in range(steps):
                t = sim.truth()
                gap = np.nan_to_num(t.gap_m, nan=200.0)
                u = np.clip(0.2 * (gap - 2.0 - 1.2 * t.v_mps) + 0.7 * np.nan_to_num(t.rel_speed_mps), -5.0, 2.0)
                events = step(np.nan_to_num(u))
                sim.track([v for v in events.background_departed if rng.random() < 0.3])
                state = tracked()
                for i in np.flatnonzero(sim.truth().present).tolist():
                    along(i, state.edge_code, state.lane_pos_m)
                if k % 10 == 9:
                    snapshot()
                    snapshots += 1
            end_vehicles = len(sim.snapshot().vehicle)
            n_tracked = len(state.ids)
    finally:
        sumo.libsumo.simulationStep = sumo_step.fn
    ms = 1000.0 / steps
    return {"sumo step": sumo_step.total * ms, "adapter step": (step.total - sumo_step.total) * ms,
            "tracked()": tracked.total * ms, "along (8 vehicles)": along.total * ms,
            "snapshot() per call": snapshot.total * 1000.0 / snapshots,
            "background vehicles (start / end)": (start_vehicles, end_vehicles), "tracked at the end": n_tracked}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=600)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        for label, action in (("action step = step", None), ("action step 1 s", 1.0)):
            runs = [run(Path(tmp) / f"{label}-{r}", args.steps, action) for r in range(args.repeat)]
            results[label] = runs
    labels = list(results)
    print(f"| ms of CPU per step ({args.steps} steps of 0.1 s, median of {args.repeat}) | " + " | ".join(labels) + " |")
    print("|---|" + "---|" * len(labels))
    for key in results[labels[0]][0]:
        cells = []
        for label in labels:
            values = [r[key] for r in results[label]]
            cells.append(str(values[0]) if isinstance(values[0], (tuple, int)) else f"{statistics.median(values):.2f}")
        print(f"| {key} | " + " | ".join(cells) + " |")
    for label in labels:
        r = results[label]
        own = statistics.median([x["adapter step"] + x["tracked()"] + x["along (8 vehicles)"] + x["snapshot() per call"] / 10
                                 for x in r])
        total = own + statistics.median([x["sumo step"] for x in r])
        print(f"{label}: adapter {own:.2f} ms + SUMO = {total:.2f} ms per step, "
              f"{total * 10 / 1000:.3f} s per simulated second")


if __name__ == "__main__":
    main()
