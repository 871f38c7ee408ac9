"""The network model between the vehicles, advanced one co-simulation step at a time."""
from __future__ import annotations

import numpy as np
import simpy

from cosim.messages import Beacon, Delivery
from netmodel.config import NetworkConfig
from netmodel.network import Network
from netmodel.trace import Trace


class V2xLink:
    """One netmodel ``Network`` whose nodes are the vehicles (node i = vehicle ``ids[i]``).

    Positions on a straight road are (x, 0); on a ring of circumference L they lie on the circle.
    During a step the network uses each vehicle's position extrapolated with its speed to the
    middle of the step (a vehicle moves 3.6 m in 0.1 s at 36 m/s).
    """

    def __init__(self, config: NetworkConfig, ids: list[str], road_kind: str, road_length_m: float,
                 seed: int) -> None:
        self.ids = list(ids)
        self.index = {vid: i for i, vid in enumerate(self.ids)}
        self.env = simpy.Environment()
        self.trace = Trace()
        self._ring_radius_m = road_length_m / (2 * np.pi) if road_kind == "ring" else None
        self.net = Network(self.env, config, self._coords(np.zeros(len(ids))), seed=seed,
                           trace=self.trace, on_deliver=self._on_deliver)
        self._inbox: list[list[Delivery]] = [[] for _ in self.ids]

    def _coords(self, x_m: np.ndarray) -> np.ndarray:
        if self._ring_radius_m is None:
            return np.c_[x_m, np.zeros_like(x_m)]
        theta = x_m / self._ring_radius_m
        return self._ring_radius_m * np.c_[np.cos(theta), np.sin(theta)]

    def _on_deliver(self, node: int, wsm, t_s: float) -> None:
        self._inbox[node].append(Delivery(wsm.content, t_s))

    def _send_at(self, node: int, beacon: Beacon, t_s: float) -> None:
        """Hand ``beacon`` to node ``node`` at t_s (s): a timeout with a callback, not a SimPy
        process per beacon (which takes two more events, its start and its end)."""
        timeout = self.env.timeout(t_s - self.env.now)
        timeout.callbacks.append(lambda _: self.net.send(node, beacon.size_bytes, generated_s=beacon.report.t_gen_s,
                                                          content=beacon.report))

    def advance(self, t_s: float, step_s: float, x_m: np.ndarray, v_mps: np.ndarray,
                beacons: list[tuple[str, Beacon]]) -> list[list[Delivery]]:
        """Send ``beacons`` (vehicle id, beacon) at their times in [t_s, t_s + step_s), run the
        network to t_s + step_s, and return each vehicle's deliveries of the step."""
        self.net.set_positions(self._coords(np.asarray(x_m) + np.asarray(v_mps) * step_s / 2))
        for vid, b in beacons:
            self._send_at(self.index[vid], b, t_s + b.offset_s)
        self.env.run(until=t_s + step_s)
        inbox, self._inbox = self._inbox, [[] for _ in self.ids]
        return inbox

    def busy_ratio(self) -> np.ndarray:
        """Per-vehicle share of the time so far that the channel was busy (RX, CCA or own TX)."""
        return np.asarray(self.net.busy_ratio()[1])
