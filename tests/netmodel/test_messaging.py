"""Relays, duplicate discovery, budgets and impairments on small hand-checkable topologies, and
conservation of every decoded copy on random topologies."""
from collections import Counter, defaultdict

import numpy as np
import pytest
import simpy

from netmodel.config import NetworkConfig
from netmodel.network import Network
from netmodel.trace import Kind

VERDICTS = (Kind.DELIVERED, Kind.LOST, Kind.BUDGET_DROPPED, Kind.STALE_DROPPED, Kind.DUPLICATE_DROPPED)


def make(positions_x, relay=None, budget=None, impairment=None, range_m=750.0, seed=1, propagation=None):
    table = {"propagation": propagation or {"model": "disk", "range_m": range_m},
             "relay": relay or {}, "budget": budget or {}, "impairment": impairment or {}}
    env = simpy.Environment()
    x = np.asarray(positions_x, float)
    net = Network(env, NetworkConfig.from_dict(table), np.c_[x, np.zeros_like(x)], seed=seed)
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


LINE = [0.0, 500.0, 1000.0, 1500.0, 2000.0]


def test_flooding_carries_the_message_4_hops_once_each_within_budget():
    env, net = make(LINE, relay={"policy": "flooding"})
    beacon(env, net, 0, 100)
    env.run()
    d = events(net, Kind.DELIVERED)
    per_node = Counter(d["node"].tolist())
    assert per_node == {1: 100, 2: 100, 3: 100, 4: 100}  # each message delivered once per node
    last = d["node"] == 4
    assert set(d["hops"][last]) == {4}
    assert d["delay_s"][last].max() < 0.080  # the paper's worst case: 4 relays below 80 ms
    assert not len(events(net, Kind.BUDGET_DROPPED)["node"])
    assert len(events(net, Kind.DUPLICATE_DROPPED)["node"]) > 0  # e.g. node 0 hears node 1


def test_without_relays_the_message_never_reaches_beyond_one_hop():
    env, net = make(LINE, relay={"policy": "none"})
    beacon(env, net, 0, 20)
    env.run()
    assert Counter(events(net, Kind.DELIVERED)["node"].tolist()) == {1: 20}


def test_a_replayed_copy_with_an_old_timestamp_is_stale():
    env, net = make(LINE[:3], relay={"policy": "flooding", "dedup_window_s": 0.5})
    captured = []
    net.messaging.on_deliver = lambda node, wsm, t: captured.append(wsm) if node == 1 else None
    beacon(env, net, 0, 1)
    env.run(until=1.0)
    assert len(captured) == 1
    net.enqueue(1, captured[0])  # node 1 replays the same WSM 1 s after its generation
    env.run(until=2.0)
    stale = events(net, Kind.STALE_DROPPED)
    assert sorted(stale["node"].tolist()) == [0, 2] and set(stale["source"]) == {0}
    assert Counter(events(net, Kind.DELIVERED)["node"].tolist()) == {1: 1, 2: 1}


def test_distance_policy_needs_fewer_transmissions_for_the_same_delivery():
    x = np.arange(13) * 250.0  # every node hears three neighbours on each side
    result = {}
    for policy in ("flooding", "distance"):
        env, net = make(x, relay={"policy": policy})
        beacon(env, net, 0, 20)
        env.run()
        delivered = Counter(events(net, Kind.DELIVERED)["node"].tolist())
        result[policy] = (len(events(net, Kind.TX_START)["node"]), delivered)
    assert result["distance"][1] == result["flooding"][1] == {n: 20 for n in range(1, 13)}
    assert result["distance"][0] < 0.5 * result["flooding"][0]  # 5 instead of 13 per message


def test_hop_limit_and_direction():
    env, net = make(LINE, relay={"policy": "flooding", "max_hops": 2})
    beacon(env, net, 0, 5)
    env.run()
    assert Counter(events(net, Kind.DELIVERED)["node"].tolist()) == {1: 5, 2: 5}
    # backward: relays forward only messages whose source is ahead of them
    env, net = make(LINE, relay={"policy": "flooding", "direction": "backward"})
    beacon(env, net, 4, 5)  # the front vehicle: carried back to the last one
    beacon(env, net, 0, 5)  # the last vehicle: nobody behind it to relay for
    env.run()
    d = events(net, Kind.DELIVERED)
    assert Counter(d["node"][d["source"] == 4].tolist()) == {0: 5, 1: 5, 2: 5, 3: 5}
    assert Counter(d["node"][d["source"] == 0].tolist()) == {1: 5}


def test_budget_drops_messages_that_arrive_too_late():
    relay = {"policy": "flooding", "processing_delay_s": 0.04, "assessment_delay_s": 0.0}
    env, net = make(LINE, relay=relay)
    beacon(env, net, 0, 10)                                    # road safety: 100 ms
    beacon(env, net, 0, 10, message_class="traffic_efficiency")  # 500 ms
    env.run()
    late = events(net, Kind.BUDGET_DROPPED)
    # three relays of 40 ms each: node 3 gets it after 80 ms, node 4 after 120 ms
    assert set(late["node"]) == {4} and np.all(late["delay_s"] > 0.1) and len(late["node"]) == 10
    d = events(net, Kind.DELIVERED)
    assert Counter(d["node"].tolist())[4] == 10  # the traffic-efficiency copies


def test_impairment_delay_and_loss():
    env, net = make([0.0, 100.0], impairment={"delay_model": "constant", "delay_s": 0.05})
    beacon(env, net, 0, 10)
    env.run()
    delay = events(net, Kind.DELIVERED)["delay_s"]
    assert len(delay) == 10 and np.all((delay > 0.05) & (delay < 0.051))
    env, net = make([0.0, 100.0], impairment={"loss_rate": 0.5})
    beacon(env, net, 0, 400)
    env.run()
    lost, got = len(events(net, Kind.LOST)["node"]), len(events(net, Kind.DELIVERED)["node"])
    assert lost + got == 400 and 150 < lost < 250


def check_conservation(net):
    c = net.trace.columns()
    rx_ok, verdicts, pair_rx = Counter(), defaultdict(list), set()
    for kind, node, src, ser in zip(c["kind"], c["node"], c["source"], c["serial"]):
        key = (int(node), int(src), int(ser))
        if kind == Kind.RX_OK:
            rx_ok[key] += 1
        if kind in (Kind.RX_OK, Kind.RX_FAILED):
            pair_rx.add(key)
        if kind in VERDICTS:
            verdicts[key].append(Kind(kind))
    forwards = Counter(zip(c["node"][c["kind"] == Kind.FORWARDED].tolist(),
                           c["source"][c["kind"] == Kind.FORWARDED].tolist(),
                           c["serial"][c["kind"] == Kind.FORWARDED].tolist()))
    assert all(v == 1 for v in forwards.values()), "a node forwarded a message twice"
    for key in pair_rx | set(verdicts):
        v = verdicts.get(key, [])
        assert len(v) == rx_ok[key], f"{key}: {rx_ok[key]} decoded copies, verdicts {v}"
        node, src, _ = key
        terminal = [k for k in v if k in (Kind.DELIVERED, Kind.LOST, Kind.BUDGET_DROPPED)]
        if node == src:
            assert not terminal, f"{key}: the source received its own message"
        else:  # exactly one outcome: delivered / lost / over budget, stale, or not received
            assert len(terminal) == 1 or set(v) <= {Kind.STALE_DROPPED}, f"{key}: {v}"
    return len(pair_rx)


@pytest.mark.parametrize("seed", range(12))
def test_every_pair_ends_in_exactly_one_outcome_on_random_topologies(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(4, 25))
    x = np.sort(rng.uniform(0, 3000, n))
    propagation = [{"model": "disk", "range_m": float(rng.uniform(300, 1000))},
                   {"model": "log-distance", "exponent": 2.0, "fading": "nakagami"},
                   {"model": "friis"}][seed % 3]
    relay = {"policy": ["none", "flooding", "distance"][seed % 3 if seed < 6 else (seed // 3) % 3],
             "max_hops": int(rng.integers(1, 8)), "dedup_window_s": float(rng.uniform(0.05, 1.0)),
             "processing_delay_s": float(rng.uniform(0, 0.02)), "direction": ["any", "backward"][seed % 2]}
    impairment = {"delay_model": ["constant", "uniform", "exponential"][seed % 3],
                  "delay_s": float(rng.uniform(0, 0.1)),
                  "loss_model": ["bernoulli", "gilbert_elliott"][seed % 2],
                  "loss_rate": float(rng.uniform(0, 0.4)), "burst_length": 3.0}
    env, net = make(x, relay=relay, impairment=impairment, propagation=propagation, seed=seed,
                    budget={"road_safety_s": 0.05})
    for src in rng.choice(n, size=min(n, 4), replace=False):
        beacon(env, net, int(src), 15, interval_s=float(rng.uniform(0.005, 0.1)))
    env.run()
    assert check_conservation(net) > 0


def test_one_hop_verdicts_by_age():
    env, net = make([0.0, 100.0, 200.0])
    env.run(until=5.0)
    net.send(0, 300, generated_s=4.95)  # 50 ms old: delivered
    net.send(0, 300, generated_s=4.8)   # 200 ms old: over the 100 ms road-safety budget
    net.send(0, 300, generated_s=4.8, message_class="traffic_efficiency")  # within 500 ms
    net.send(0, 300, generated_s=3.0)   # older than the 1 s dedup window: stale
    env.run()
    kinds = [Kind(k) for k, n in zip(net.trace.columns()["kind"], net.trace.columns()["node"])
             if k in VERDICTS and n == 2]
    assert kinds == [Kind.DELIVERED, Kind.BUDGET_DROPPED, Kind.DELIVERED, Kind.STALE_DROPPED]
