"""The backward rule with headings, messages that relays must not forward, application messages with
their own PSID, class and access category through relays, and a node's own echoes."""
from collections import Counter

import numpy as np
import pytest
import simpy

from netmodel.config import NetworkConfig
from netmodel.network import Network, heading_units
from netmodel.trace import Kind, Reason

from .test_messaging import check_conservation


def make(xy, relay=None, seed=1, range_m=750.0, **tables):
    table = {"propagation": {"model": "disk", "range_m": range_m}, "relay": relay or {}, **tables}
    env = simpy.Environment()
    xy = np.asarray(xy, float)
    net = Network(env, NetworkConfig.from_dict(table), xy if xy.ndim == 2 else np.c_[xy, np.zeros_like(xy)],
                  seed=seed)
    return env, net


def beacon(env, net, node, count, interval_s=0.1, **kw):
    def gen():
        for _ in range(count):
            net.send(node, 300, **kw)
            yield env.timeout(interval_s)
    env.process(gen())


def events(net, kind):
    c = net.trace.columns()
    sel = c["kind"] == kind
    return {k: v[sel] for k, v in c.items()}


def forwarders(net, source):
    f = events(net, Kind.FORWARDED)
    return Counter(f["node"][f["source"] == source].tolist())


def test_heading_units_are_exact_on_the_axes_and_sin_cos_elsewhere():
    h = np.array([0.0, 90.0, 180.0, 270.0, 30.0, -45.0, 123.4, np.nan])
    u = heading_units(h)
    assert u[:4].tolist() == [[0.0, 1.0], [1.0, 0.0], [0.0, -1.0], [-1.0, 0.0]]
    r = np.radians(h[4:7])
    assert np.array_equal(u[4:7], np.c_[np.sin(r), np.cos(r)])  # (no component near 0 there)
    assert np.isnan(u[7]).all()


def test_backward_follows_the_sources_heading_on_a_2d_layout():
    # source at the origin heading north (0 deg); relays 400 m south (behind), north (ahead),
    # east (abeam: (relay - source) . h = 0, not behind), and south-west (behind); 500 m range
    xy = [[0, 0], [0, -400], [0, 400], [400, 0], [-250, -250]]
    env, net = make(xy, relay={"policy": "flooding", "direction": "backward"}, range_m=500.0)
    net.set_positions(xy, headings_deg=[0.0, 0.0, 0.0, 0.0, 0.0])
    beacon(env, net, 0, 5)
    env.run()
    assert forwarders(net, 0) == {1: 5, 4: 5}
    # the same layout turned by 90 deg clockwise with the headings: the same relays
    turned = [[y, -x] for x, y in xy]
    env, net = make(turned, relay={"policy": "flooding", "direction": "backward"}, range_m=500.0)
    net.set_positions(turned, headings_deg=[90.0] * 5)
    beacon(env, net, 0, 5)
    env.run()
    assert forwarders(net, 0) == {1: 5, 4: 5}


def test_a_source_without_a_heading_is_not_restricted():
    xy = [[0, 0], [0, -400], [0, 400], [400, 0]]
    env, net = make(xy, relay={"policy": "flooding", "direction": "backward"}, range_m=500.0)
    net.set_positions(xy, headings_deg=[np.nan, 0.0, 0.0, 0.0])  # node 0: an RSU
    beacon(env, net, 0, 3)
    beacon(env, net, 1, 3)  # a vehicle heading north, 400 m south of the RSU: nobody behind it
    env.run()
    assert forwarders(net, 0) == {1: 3, 2: 3, 3: 3}
    assert forwarders(net, 1) == {}


@pytest.mark.parametrize("seed", range(4))
def test_the_heading_rule_under_the_default_heading_is_the_x_comparison(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(6, 15))
    xy = np.c_[np.sort(rng.uniform(0, 3000, n)), rng.uniform(-10, 10, n)]
    sources = rng.choice(n, 3, replace=False).tolist()
    relay = {"policy": ["flooding", "distance"][seed % 2], "direction": "backward"}
    runs = []
    for headings in (None, np.full(n, 90.0)):
        env, net = make(xy, relay=relay, seed=seed)
        if headings is not None:
            net.set_positions(xy, headings_deg=headings)
        for src in sources:
            beacon(env, net, src, 5, interval_s=0.05)
        env.run()
        runs.append(net.trace.columns())
    default, explicit = runs
    assert all(np.array_equal(default[k], explicit[k], equal_nan=True) for k in default)
    fwd = default["kind"] == Kind.FORWARDED
    x = xy[:, 0]
    assert np.all(x[default["source"][fwd]] > x[default["node"][fwd]])  # relays behind the source only
    if relay["policy"] == "flooding":  # every first copy behind its source, with hops left, forwarded
        first = (default["kind"] == Kind.DELIVERED) & (x[default["source"]] > x[default["node"]]) & \
            (default["hops"] < net.config.relay.max_hops)
        key = lambda sel: set(zip(*(default[c][sel].tolist() for c in ("node", "source", "serial"))))  # noqa: E731
        assert first.sum() > 0 and key(first) <= key(fwd)


def test_relays_never_forward_a_message_sent_with_relay_false():
    env, net = make([0.0, 500.0, 1000.0, 1500.0], relay={"policy": "flooding"})
    beacon(env, net, 0, 10, relay=False)
    beacon(env, net, 0, 10, interval_s=0.1)
    env.run()
    d = events(net, Kind.DELIVERED)
    once = d["serial"] % 2 == 0  # (the two beacon processes alternate: even serials are relay=False)
    assert Counter(d["node"][once].tolist()) == {1: 10}
    assert Counter(d["node"][~once].tolist()) == {1: 10, 2: 10, 3: 10}
    f = events(net, Kind.FORWARDED)
    assert f["serial"].size == 30 and np.all(f["serial"] % 2 == 1)  # 3 relays x 10 relayable messages


def test_an_application_message_with_its_own_psid_class_and_access_category_goes_through_relays():
    # 5 nodes 500 m apart, flooding with 40 ms per relay: a road-safety message is over its
    # 100 ms budget at node 4 (4 hops), a traffic-efficiency one (500 ms) is not
    relay = {"policy": "flooding", "processing_delay_s": 0.04, "assessment_delay_s": 0.0}
    env, net = make([0.0, 500.0, 1000.0, 1500.0, 2000.0], relay=relay,
                    impairment={"delay_model": "constant", "delay_s": 0.002})
    got, air = [], []
    net.messaging.on_deliver = lambda node, wsm, t: got.append((node, wsm, t))
    net.listen(on_air=lambda t, node, wsm, psdu, rate, power, ac: air.append((node, wsm.psid, ac, psdu)))
    join = {"type": "join_request", "platoon": 7}
    sent = net.send(0, 120, psid=0x4001, message_class="traffic_efficiency", access_category="AC_BE",
                    content=join)
    net.send(0, 120, psid=0x4001, access_category="AC_BE", content=join)  # road safety
    env.run()
    assert sent.psid == 0x4001 and sent.header_bytes == 1 + 1 + 2 + 1  # N-header, TPID, 2-octet PSID, length
    te = [(node, wsm) for node, wsm, _ in got if wsm.message_class == "traffic_efficiency"]
    assert sorted(node for node, _ in te) == [1, 2, 3, 4]
    assert all(w.content is join and w.psid == 0x4001 and w.serial == sent.serial for _, w in te)
    assert {w.hop_count for node, w in te if node == 4} == {3}  # (hop_count: relays passed)
    c = net.trace.columns()
    mine = c["source"] == 0
    assert set(c["psid"][mine]) == {0x4001}
    late = events(net, Kind.BUDGET_DROPPED)
    assert late["node"].tolist() == [4] and late["msg_class"].tolist() == [0]  # the road-safety copy
    d = events(net, Kind.DELIVERED)
    assert np.all(d["delay_s"] > 0.002)  # the impairment's delay on top
    assert sorted(Counter(d["msg_class"].tolist()).items()) == [(0, 3), (1, 4)]
    assert len(events(net, Kind.DUPLICATE_DROPPED)["node"]) > 0
    assert {(psid, ac) for _, psid, ac, _ in air} == {(0x4001, "AC_BE")}  # relayed copies keep the AC
    assert {psdu for *_, psdu in air} == {26 + 8 + 5 + 120 + 4}
    assert check_conservation(net) > 0
    names = net.trace.to_arrow().column("msg_class").to_pylist()
    assert set(names) == {"road_safety", "traffic_efficiency"}


def test_a_node_hearing_its_own_message_counts_it_as_own_echo():
    env, net = make([0.0, 500.0, 1000.0, 1500.0], relay={"policy": "flooding"})
    beacon(env, net, 0, 10)
    beacon(env, net, 3, 10)
    env.run()
    dup = events(net, Kind.DUPLICATE_DROPPED)
    own = dup["node"] == dup["source"]
    assert own.sum() == 20  # each source hears its neighbour forward each of its messages
    assert set(dup["reason"][own]) == {Reason.OWN_ECHO} and set(dup["reason"][~own]) == {Reason.NONE}
    assert net.trace.count(Kind.DUPLICATE_DROPPED, Reason.OWN_ECHO) == 20
    assert net.trace.count(Kind.DUPLICATE_DROPPED, Reason.NONE) == (~own).sum()
    reasons = net.trace.to_arrow().column("reason").to_pylist()
    assert reasons.count("own_echo") == 20
