"""Per-step barrier time of the lockstep loop: zenoh agent processes vs in-process controllers.

    python bench/barrier.py [--steps 1000] [--agents 5 20] [--per-process 1]

A platoon at constant speed; every beacon a vehicle sends is delivered to all the others at the
next step, so the payloads have a realistic size. The barrier time is from publishing the ticks
to the last reply (zenoh) or the time of the controller calls (inproc): the difference is the
bus overhead. Process start is the time ``start()`` takes.
"""
from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

from cosim.host import BeaconConfig, HostConfig
from cosim.messages import Delivery, Report, Sense, Tick
from cosim.transport import InprocTransport, ZenohTransport, group_vehicles
from vehicles import AutomatonParams, VdtParams

STEP_S = 0.1


def run(transport, n: int, steps: int) -> None:
    ids = [f"v{i + 1}" for i in range(n)]
    inbox: dict[str, list[Delivery]] = {vid: [] for vid in ids}
    for k in range(steps):
        t = k * STEP_S
        x = [1000.0 + 20.0 * t - 40.0 * i for i in range(n)]
        truth = [Report(vid, k, t, x[i], 20.0) for i, vid in enumerate(ids)]
        ticks = [Tick(k, vid, Sense(t, x[i], 20.0, 35.0 if i else None, 0.0 if i else None),
                      inbox[vid], truth) for i, vid in enumerate(ids)]
        sent = [(r.vehicle, b.report) for r in transport.step(ticks) for b in r.beacons]
        inbox = {vid: [Delivery(rep, rep.t_gen_s + 0.002) for src, rep in sent if src != vid]
                 for vid in ids}


def measure(kind: str, n: int, steps: int, per_process: int) -> tuple[float, list[float]]:
    """(start time s, barrier time of each step s)."""
    cfg = HostConfig(AutomatonParams(), VdtParams(), STEP_S, BeaconConfig(), 1)
    entries = [(f"v{i + 1}", i, cfg) for i in range(n)]
    with tempfile.TemporaryDirectory() as work:
        transport = (InprocTransport(entries) if kind == "inproc" else
                     ZenohTransport(f"bench{n}", group_vehicles(entries, per_process), Path(work)))
        t0 = time.perf_counter()
        with transport:
            started = time.perf_counter() - t0
            run(transport, n, steps)
        return started, transport.wall_barrier_s


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--agents", type=int, nargs="+", default=[5, 20], help="vehicles")
    ap.add_argument("--per-process", type=int, default=1, help="vehicles per agent process")
    args = ap.parse_args()
    print(f"{'transport':>9} {'vehicles':>8} {'procs':>5} {'start s':>7} {'median ms':>9}"
          f" {'p99 ms':>7}")
    for n in args.agents:
        for kind in ("zenoh", "inproc"):
            started, wall = measure(kind, n, args.steps, args.per_process)
            w = sorted(wall)
            procs = -(-n // args.per_process) if kind == "zenoh" else 0
            print(f"{kind:>9} {n:>8} {procs:>5} {started:>7.2f} {statistics.median(w) * 1e3:>9.3f}"
                  f" {w[int(0.99 * (len(w) - 1))] * 1e3:>7.3f}")


if __name__ == "__main__":
    main()
