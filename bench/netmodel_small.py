"""Cost per frame of the netmodel radio in a small network driven like the co-simulator does it.

Five nodes on a straight road as in the paper scenario (four at 33 m/s 40 m apart, one 500 m
behind at 36 m/s), two-ray-interference propagation, distance-based relaying backwards, full
trace; steps of 0.1 s, each moving the nodes (new link budgets) and sending one 300 B beacon per
node at a jittered offset, for 150 s (about 14,000 frames with the relayed copies).

    python bench/netmodel_small.py [--repeat 3] [--duration 150]

Prints the frames, the wall time of the best run and the time per frame.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import simpy

from netmodel.config import NetworkConfig
from netmodel.network import Network
from netmodel.trace import Kind, Trace

CONFIG = {"propagation": {"model": "two-ray-interference"}, "relay": {"policy": "distance", "direction": "backward"}}
STEP_S = 0.1


def run(duration_s: float) -> tuple[float, int]:
    """(wall s spent in the network model, frames sent) of one run."""
    env = simpy.Environment()
    x = np.array([1000.0, 960.0, 920.0, 880.0, 380.0])
    v = np.array([33.0, 33.0, 33.0, 33.0, 36.0])
    net = Network(env, NetworkConfig.from_dict(CONFIG), np.c_[x, np.zeros(5)], seed=1, trace=Trace())
    jitter = np.random.default_rng(5)

    def send_at(node, t_s):
        yield env.timeout(t_s - env.now)
        net.send(node, 300)

    wall, steps = 0.0, round(duration_s / STEP_S)
    for k in range(steps):
        t_s = k * STEP_S
        t0 = time.perf_counter()
        net.set_positions(np.c_[x + v * STEP_S / 2, np.zeros(5)])
        for node in range(5):
            env.process(send_at(node, t_s + 0.01 * node + jitter.uniform(0.0, 0.005)))
        env.run(until=t_s + STEP_S)
        wall += time.perf_counter() - t0
        x = x + v * STEP_S
    return wall, int(np.count_nonzero(net.trace.columns()["kind"] == Kind.TX_START))


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--duration", type=float, default=150.0, help="simulated s")
    args = ap.parse_args(argv)
    wall, frames = min(run(args.duration) for _ in range(args.repeat))
    print(f"{frames} frames, {wall:.2f} s, {1e6 * wall / frames:.0f} us per frame")


if __name__ == "__main__":
    main()
