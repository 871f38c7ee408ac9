"""A hostile zenoh client for the protocol's security tests (run as its own process).

    python -m tests.cosim.attacker --connect ENDPOINT [--mode client|peer] --seconds S [--secret-file F]

It subscribes to everything it can see, learns the run's key token from the keys, and for
``--seconds``: replays every reply it sees onto the other agents' reply keys, forges replies
(random tags; well-formed bodies sealed with a wrong key), forges stops and ticks, floods
garbage, and toggles a liveliness token named like an agent's. With ``--secret-file`` (an
insider holding an agent's secret) it also sends a sealed reply from another session. It prints
one JSON line: what it saw and sent, or ``{"connected": false}`` when zenoh refused it.
"""
from __future__ import annotations

import argparse
import json
import os
import re
import sys
import threading
import time

import zenoh

from cosim import bus
from cosim import messages as wire


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--connect", required=True)
    ap.add_argument("--mode", default="client")
    ap.add_argument("--seconds", type=float, default=5.0)
    ap.add_argument("--secret-file")
    args = ap.parse_args()
    secret = bus.Secret.read(args.secret_file) if args.secret_file else None
    try:
        session = zenoh.open(bus.zenoh_config(None, [args.connect], mode=args.mode,
                                              password=secret.password if secret else ""))
    except zenoh.ZError:
        print(json.dumps({"connected": False}))
        return 0
    seen: dict[str, bytes] = {}
    tokens: set[str] = set()
    lock = threading.Lock()

    def on_any(sample):
        key = str(sample.key_expr)
        m = re.match(r"cosim/([0-9a-f]{32})/", key)
        with lock:
            if m:
                tokens.add(m.group(1))
            seen[key] = sample.payload.to_bytes()

    session.declare_subscriber("**", on_any)
    sent = {"replayed": 0, "forged_replies": 0, "forged_stops": 0, "forged_ticks": 0, "garbage": 0,
            "liveliness_toggles": 0, "insider_replies": 0}
    deadline = time.monotonic() + args.seconds
    while time.monotonic() < deadline:
        with lock:
            snapshot, runs = dict(seen), set(tokens)
        for run in runs:
            agents = sorted({k.rsplit("/", 1)[1] for k in snapshot if k.startswith(f"cosim/{run}/reply/")})
            for key, payload in snapshot.items():
                if key.startswith(f"cosim/{run}/reply/"):
                    for other in agents:
                        session.put(bus.reply_key(run, other), payload)  # replay onto another vehicle's key
                        sent["replayed"] += 1
                    try:
                        genuine = wire.decode_reply(payload[bus.TAG_BYTES:])
                        forged = wire.Reply(genuine.step, genuine.session, [
                            wire.VehicleReply(r.vehicle, float("nan"), None, None, None, None, None, None, None, 0, [])
                            for r in genuine.vehicles])
                        session.put(key, bus.seal(os.urandom(32), key, wire.encode(forged)))
                        session.put(key, os.urandom(16) + wire.encode(forged))
                        sent["forged_replies"] += 2
                    except wire.DecodeError:
                        pass
            for agent in agents:
                session.put(bus.stop_key(run, agent), bus.seal(os.urandom(32), bus.stop_key(run, agent),
                                                               wire.encode(wire.Stop("forged"))))
                session.put(bus.tick_key(run, agent), os.urandom(64))
                session.put(bus.reply_key(run, agent), os.urandom(200))
                sent["forged_stops"] += 1
                sent["forged_ticks"] += 1
                sent["garbage"] += 1
                token = session.liveliness().declare_token(bus.alive_key(run, agent))
                token.undeclare()  # a DELETE for the agent's key, from another session
                sent["liveliness_toggles"] += 1
            if secret is not None and secret.run == run:
                key = bus.reply_key(run, secret.agent)
                for k, payload in snapshot.items():
                    if k.startswith(f"cosim/{run}/tick/{secret.agent}"):
                        body = bus.unseal(secret.key_bytes, k, payload)
                        if body is not None:
                            tick = wire.decode_tick(body)
                            reply = wire.Reply(tick.step + 1, "another-session", [
                                wire.VehicleReply(v.vehicle, 0.0, None, None, None, None, None, None, None, 0, [])
                                for v in tick.vehicles])
                            session.put(key, bus.seal(secret.key_bytes, key, wire.encode(reply)))
                            sent["insider_replies"] += 1
        time.sleep(0.02)
    with lock:
        out = {"connected": True, "runs_seen": len(tokens), "keys_seen": len(seen), **sent}
    session.close()
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
