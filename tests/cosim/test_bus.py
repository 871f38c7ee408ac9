"""The bus helpers, and one real agent process driven by hand over a real zenoh session."""
from __future__ import annotations

import json
import queue
import socket
import subprocess
import sys
import threading
import time
from types import SimpleNamespace

import pytest
import zenoh

from cosim import bus
from cosim.host import BeaconConfig, HostConfig, encode_hosts
from cosim.messages import Sense, Tick, decode_replies, encode
from vehicles import AutomatonParams, VdtParams

RUN = "bustest"


def test_free_port_is_bindable():
    with socket.socket() as s:
        s.bind(("127.0.0.1", bus.free_port()))


def test_config_is_a_quiet_peer():
    cfg = bus.zenoh_config("tcp/127.0.0.1:7447", ["tcp/127.0.0.1:7448"])
    get = lambda c, key: json.loads(c.get_json(key))  # noqa: E731
    assert get(cfg, "mode") == "peer"
    assert get(cfg, "scouting/multicast/enabled") is False
    assert get(cfg, "listen/endpoints") == ["tcp/127.0.0.1:7447"]
    assert get(cfg, "connect/endpoints") == ["tcp/127.0.0.1:7448"]
    assert get(bus.zenoh_config(), "listen/endpoints") == []


def test_keys_are_per_run():
    keys = [bus.tick_key("r1", "a0"), bus.reply_key("r1", "a0"), bus.alive_key("r1", "a0"),
            bus.alive_key("r1", bus.ORCHESTRATOR), bus.stop_key("r1")]
    assert len(set(keys)) == len(keys) and all(k.startswith("cosim/r1/") for k in keys)
    assert bus.tick_key("r2", "a0") != bus.tick_key("r1", "a0")
    assert bus.key_leaf(bus.reply_key("r1", "a7")) == "a7"


def tick(step: int, vehicle: str) -> Tick:
    return Tick(step, vehicle, Sense(step * 0.1, 0.0, 20.0, 30.0, 0.0), [], [])


@pytest.fixture
def orchestrator(tmp_path):
    """A hand-made orchestrator session with one agent process hosting v1 and v2."""
    endpoint = f"tcp/127.0.0.1:{bus.free_port()}"
    session = zenoh.open(bus.zenoh_config(listen=endpoint))
    replies: queue.SimpleQueue[bytes] = queue.SimpleQueue()
    up = threading.Event()
    decls = [session.liveliness().declare_token(bus.alive_key(RUN, bus.ORCHESTRATOR)),
             session.declare_subscriber(bus.reply_key(RUN, "a0"),
                                        lambda s: replies.put(s.payload.to_bytes())),
             session.liveliness().declare_subscriber(bus.alive_key(RUN, "a0"),
                                                     lambda s: up.set(), history=True)]
    cfg = HostConfig(AutomatonParams(), VdtParams(), 0.1, BeaconConfig(), 3)
    hosts = tmp_path / "a0.hosts"
    hosts.write_bytes(encode_hosts([("v1", 0, cfg), ("v2", 1, cfg)]))
    proc = subprocess.Popen([sys.executable, "-m", "cosim.agent", "--run-id", RUN, "--agent", "a0",
                             "--connect", endpoint, "--hosts", str(hosts)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert up.wait(30), "agent did not come up"
        yield SimpleNamespace(session=session, replies=replies, proc=proc, decls=decls)
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.communicate()
        session.close()


def test_malformed_payloads_are_counted_and_dropped(orchestrator):
    o = orchestrator
    put = lambda payload: o.session.put(bus.tick_key(RUN, "a0"), payload)  # noqa: E731
    answered = lambda: [r.step for r in decode_replies(o.replies.get(timeout=5))]  # noqa: E731
    put(b"\x00 not msgpack")
    put(encode([tick(0, "v1"), tick(0, "v9")]))  # a vehicle it does not host
    put(encode([tick(0, "v1")]))  # one of its vehicles missing
    put(encode([tick(0, "v1"), tick(1, "v2")]))  # two steps in one message
    put(encode([tick(0, "v2"), tick(0, "v1")]))
    assert answered() == [0, 0]
    put(encode([tick(0, "v1"), tick(0, "v2")]))  # step 0 again
    put(encode([tick(1, "v1"), tick(1, "v2")]))
    assert answered() == [1, 1]  # the repeated step 0 got no answer
    o.session.put(bus.stop_key(RUN), b"")
    out, err = o.proc.communicate(timeout=5)
    assert o.proc.returncode == 0 and out == ""
    assert "dropped 5 malformed" in err


def test_agent_exits_when_the_orchestrator_goes(orchestrator):
    o = orchestrator
    o.session.put(bus.tick_key(RUN, "a0"), encode([tick(0, "v1"), tick(0, "v2")]))
    o.replies.get(timeout=5)
    t0 = time.monotonic()
    o.session.close()  # no stop message: as if the orchestrator had died
    o.proc.wait(timeout=5)
    assert time.monotonic() - t0 < 2.0
    assert o.proc.returncode == 1 and "orchestrator" in o.proc.stderr.read()
