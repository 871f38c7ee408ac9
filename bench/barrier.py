"""Per-step barrier time of the lockstep loop: zenoh agent processes vs in-process controllers.

    python bench/barrier.py [--steps 1000] [--agents 5 20] [--per-process 1]

A platoon at constant speed; every vehicle's state report is delivered to all the others at the
next step, so the ticks have a realistic size. The barrier time is from publishing the ticks to
the last reply (zenoh) or the time of the controller calls (inproc): the difference is the bus
overhead (encoding, sealing, zenoh, the agents' decoding and checks). Process start is the time
``start()`` takes (agents spawned, joined and ready).
"""
from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from dataclasses import asdict
from pathlib import Path

from cosim import messages as wire
from cosim.transport import InprocTransport, ZenohTransport, group_vehicles
from vehicles import AutomatonParams, VdtParams

STEP_S = 0.1


def run(transport, n: int, steps: int) -> None:
    inbox: list[list[wire.Delivery]] = [[] for _ in range(n)]
    for k in range(steps):
        t = k * STEP_S
        x = [1000.0 + 20.0 * t - 40.0 * i for i in range(n)]
        ticks = [wire.VehicleTick(i, wire.Sensing(t, x[i], 20.0, 35.0 if i else None, 0.0 if i else None, 0.0,
                                                  f"v{i}" if i else None), inbox[i]) for i in range(n)]
        replies = transport.step(k, t, ticks)
        reports = [wire.StateReport(f"v{i + 1}", k, t, x[i], 20.0, 0.0, r.u_mps2, None, None, None)
                   for i, r in enumerate(replies)]
        inbox = [[wire.Delivery(t + 0.002, 1, rep.x_m, rep, None) for j, rep in enumerate(reports) if j != i]
                 for i in range(n)]


def measure(kind: str, n: int, steps: int, per_process: int) -> tuple[float, list[float]]:
    """(start time s, barrier time of each step s)."""
    params = {"automaton": asdict(AutomatonParams()), "vdt": asdict(VdtParams())}
    configs = [wire.VehicleConfig(i, f"v{i + 1}", "automaton", params) for i in range(n)]
    with tempfile.TemporaryDirectory() as work:
        transport = (InprocTransport(configs, STEP_S) if kind == "inproc" else
                     ZenohTransport(f"bench{n}", group_vehicles(configs, per_process), Path(work), STEP_S))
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
