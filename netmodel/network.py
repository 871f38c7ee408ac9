"""A simulated 802.11p/WSMP network on a SimPy environment: channel, PHYs, EDCA MACs, trace.

Usage::

    env = simpy.Environment()
    net = Network(env, NetworkConfig.from_dict(table), positions_m, seed=1)
    net.send(node=0, payload_bytes=300)           # a WSM generated now
    env.run(until=1.0)
    net.trace.write_parquet("messages.parquet")

Randomness comes from one ``numpy.random.Generator`` per network (``seed`` or ``rng``); the PHY and
MAC take their U[0, 1) numbers from it in blocks (``netmodel.uniform``).
"""

from __future__ import annotations

import numpy as np

from . import airtime, frames
from .channel import Channel
from .config import NetworkConfig
from .mac import Mac
from .messaging import Messaging
from .phy import PhyLayer, PhyParams
from .propagation import Disk, fading_from_config, path_loss_from_config
from .trace import Kind, Reason, Trace
from .uniform import UniformStream
from .wsmp import PSID_BSM, SerialCounter, Wsm


class Network:
    """Nodes at 2-D positions (m) sharing one 802.11p channel."""

    def __init__(self, env, config: NetworkConfig, positions_m, seed=None, rng=None, trace: Trace | None = None,
                 on_deliver=None, busy_window_s=(0.0, np.inf)):
        self.env, self.config = env, config
        self.rng = rng if rng is not None else np.random.default_rng(seed)
        self.trace = trace if trace is not None else Trace()
        radio = config.radio
        self.rate = airtime.rate(radio.data_rate_mbps)
        path_loss = path_loss_from_config(config.propagation, radio.frequency_hz)
        self.channel = Channel(positions_m, path_loss, fading_from_config(config.propagation),
                               radio.rx_sensitivity_dbm, radio.tx_power_dbm)
        n = self.channel.n
        uniform = UniformStream(self.rng)  # the PHY's and MAC's draws
        self.phy = PhyLayer(env, n, PhyParams.from_config(radio), self.trace, uniform,
                            busy_window_s, ideal=isinstance(path_loss, Disk), reach_m=self.channel.reach_m)
        self.mac = Mac(env, n, config.mac, config.profile, self.phy, self.trace, uniform,
                       self._transmit, None)  # (delivers to the messaging layer, set below)
        self.phy.mac = self.mac
        self.phy.links_cached = self.channel.fading is None
        self.serials = SerialCounter()
        relay_rng, impairment_rng = self.rng.spawn(2)  # the radio's random stream stays the same
        self.messaging = Messaging(self, config.relay, config.budget, config.impairment, relay_rng,
                                   impairment_rng, on_deliver)
        self.mac.deliver = self.messaging.received

    @property
    def n(self) -> int:
        return self.channel.n

    def set_positions(self, positions_m) -> None:
        """Move the nodes; the number of nodes is fixed."""
        if len(np.asarray(positions_m).reshape(-1, 2)) != self.n:
            raise ValueError(f"expected positions of {self.n} nodes")
        self.channel.set_positions(positions_m)

    def send(self, node: int, payload_bytes: int, psid: int = PSID_BSM, hop_count: int = 0,
             generated_s: float | None = None, access_category: str | None = None,
             message_class: str = "road_safety", content=None) -> Wsm:
        """Generate a WSM at ``node`` now and queue it for broadcast; returns the WSM.

        ``content`` is opaque application data handed to the receivers with the WSM."""
        radio = self.config.radio
        wsm = Wsm(source=node, serial=self.serials.next(node),
                  generated_s=self.env.now if generated_s is None else generated_s,
                  payload_bytes=payload_bytes, psid=psid, channel=radio.channel,
                  data_rate_mbps=radio.data_rate_mbps, tx_power_dbm=radio.tx_power_dbm, hop_count=hop_count,
                  message_class=message_class, content=content)
        self.trace.event(Kind.GENERATED, self.env.now, node, node, wsm.serial)
        self.messaging.originated(node, wsm)
        self.enqueue(node, wsm, access_category)
        return wsm

    def enqueue(self, node: int, wsm: Wsm, access_category: str | None = None) -> None:
        """Queue ``wsm`` (an original or a relayed copy) at ``node``'s MAC for broadcast."""
        mac = self.config.mac
        msdu = wsm.wire_bytes if mac.wsmp_header else wsm.payload_bytes
        self.mac.stations[node].enqueue(access_category or mac.access_category, wsm, frames.psdu_bytes(msdu))

    def _transmit(self, node, pending, at_once=False):
        wsm, now = pending.wsm, self.env.now
        idx, rx_dbm, _dist, weak_idx, weak_dbm = self.channel.links(node, wsm.tx_power_dbm, self.rng)
        self.trace.event(Kind.TX_START, now, node, wsm.source, wsm.serial, delay_s=now - pending.enqueued_s,
                         sender=node, hops=wsm.hop_count + 1)
        if weak_idx.size:
            self.trace.events(Kind.RX_FAILED, now, weak_idx, wsm.source, wsm.serial, weak_dbm,
                              reason=Reason.BELOW_SENSITIVITY, sender=node, hops=wsm.hop_count + 1)
        pos = self.channel.positions_m
        self.phy.transmit(node, wsm, self.rate, pending.psdu_bytes, (idx, rx_dbm),
                          (pos.item(node, 0), pos.item(node, 1)), at_once)

    def busy_ratio(self):
        """Per-node (RX + CCA busy, including own TX) shares of the busy window, up to now."""
        return self.phy.busy_ratio()
