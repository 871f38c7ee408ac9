"""The network model between the vehicles, advanced one co-simulation step at a time."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import simpy

from netmodel.config import NetworkConfig
from netmodel.network import Network
from netmodel.phy import call_at
from netmodel.trace import Trace
from netmodel.wsmp import PSID_BSM


@dataclass(frozen=True, slots=True)
class Send:
    """A message a node generates ``offset_s`` into the step, stamped ``generated_s`` (its
    content's generation time, s): its size on the air (octets), the content handed to the
    receivers, and its WSMP and channel-access settings."""

    node: int
    offset_s: float
    generated_s: float
    size_bytes: int
    content: object
    psid: int = PSID_BSM
    msg_class: str = "road_safety"
    access_category: str | None = None
    relay: bool = True


@dataclass(frozen=True, slots=True)
class Arrival:
    """A message the network delivered to a node: its content, source node and WSM serial, when
    (s) and after how many transmissions."""

    content: object
    source: int
    serial: int
    t_rx_s: float
    hops: int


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
        self._inbox: list[list[Arrival]] = [[] for _ in self.ids]

    def _coords(self, x_m: np.ndarray) -> np.ndarray:
        if self._ring_radius_m is None:
            return np.c_[x_m, np.zeros_like(x_m)]
        theta = x_m / self._ring_radius_m
        return self._ring_radius_m * np.c_[np.cos(theta), np.sin(theta)]

    def _on_deliver(self, node: int, wsm, t_s: float) -> None:
        self._inbox[node].append(Arrival(wsm.content, wsm.source, wsm.serial, t_s, wsm.hop_count + 1))

    def _send_at(self, s: Send, t_s: float) -> None:
        """Hand ``s`` to its node's network layer at t_s (s): a bare scheduled callback, not a
        SimPy process per message (which takes two more events, its start and its end). A time
        a rounding error before now (the step's start computed two ways) is now."""
        delay = t_s - self.env.now
        call_at(self.env, 0.0 if -1e-9 < delay < 0.0 else delay, lambda _ev: self.net.send(
            s.node, s.size_bytes, psid=s.psid, generated_s=s.generated_s, access_category=s.access_category,
            message_class=s.msg_class, content=s.content))

    def advance(self, t_s: float, step_s: float, x_m: np.ndarray, v_mps: np.ndarray,
                sends: list[Send]) -> list[list[Arrival]]:
        """Generate ``sends`` at their times in [t_s, t_s + step_s), run the network to
        t_s + step_s, and return each node's arrivals of the step."""
        self.net.set_positions(self._coords(np.asarray(x_m) + np.asarray(v_mps) * step_s / 2))
        for s in sends:
            self._send_at(s, t_s + s.offset_s)
        self.env.run(until=t_s + step_s)
        inbox, self._inbox = self._inbox, [[] for _ in self.ids]
        return inbox

    def busy_ratio(self) -> np.ndarray:
        """Per-vehicle share of the time so far that the channel was busy (RX, CCA or own TX)."""
        return np.asarray(self.net.busy_ratio()[1])
