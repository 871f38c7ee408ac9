"""The example messages of the golden files in tests/data/protocol/ (one of each message type).

    python -m tests.protocol_examples     # (re)writes the golden files from these examples

Each example ``NAME`` gives ``NAME.msgpack`` (its MessagePack body as on the wire) and
``NAME.json`` (the same decoded: ``wire`` exactly as the arrays on the wire, ``named`` with the
field names; bytes as base64). ``sealed_tick.bin`` is the tick sealed for its key expression
under the key in ``sealed_tick.json``.
"""
from __future__ import annotations

import base64
import json
from pathlib import Path

import msgspec

from cosim import bus
from cosim import messages as wire

GOLDEN = Path(__file__).parent / "data" / "protocol"
SEAL_KEY = bytes(range(32))
SEAL_KEY_EXPR = "cosim/0123456789abcdef0123456789abcdef/tick/a0"

_ACC = {"acc": {"h_s": 1.2, "kp": 0.2, "kd": 0.7, "standstill_m": 2.0, "kv": 1.0},
        "limits": {"a_max_mps2": 3.0, "v_max_mps": 36.0}, "speed_schedule": [[0.0, 33.0], [30.0, 18.0]]}
_REPORT = wire.StateReport("v1", 41, 4.1234, 1137.25, 33.0, -0.5, -0.25, 1137.25, -1.6, 90.0)

EXAMPLES = {
    "hello": wire.Hello(1, "e4", "5f2c9a0b17d3e688", ["v5"]),
    "join_reply": wire.JoinReply(1, True, None, wire.Config(1, "paper-1a2b3c4d5e", 0.1, [
        wire.VehicleConfig(4, "v5", "acc", _ACC)])),
    "join_refused": wire.JoinReply(1, False, "agent e4 speaks protocol 2; this run speaks 1", None),
    "tick": wire.Tick(42, 4.2, [wire.VehicleTick(4, wire.Sensing(4.2, 640.5, 36.0, 131.25, -3.0, 0.0, "v4"), [
        wire.Delivery(4.1251, 1, 1137.25, _REPORT, None),
        wire.Delivery(4.1667, 2, None, None, wire.AppMessage("v1", 0, 4.11, 0x8001, "traffic_efficiency",
                                                               b"welcome v5"))])]),
    "reply": wire.Reply(42, "5f2c9a0b17d3e688", [wire.VehicleReply(
        4, -0.8125, None, None, None, None, None, None, False, 2,
        [wire.Outgoing(0.01, 0x8001, "traffic_efficiency", "AC_BE", False, b"join? v5")])]),
    "reply_automaton": wire.Reply(7, "00aa11bb22cc33dd", [wire.VehicleReply(
        1, 0.3, 3, 1.25, 0.05, 3, 0.1, False, None, 4, [])]),
    "stop": wire.Stop("end of run"),
}
DECODERS = {"hello": wire.Hello, "join_reply": wire.JoinReply, "join_refused": wire.JoinReply, "tick": wire.Tick,
            "reply": wire.Reply, "reply_automaton": wire.Reply, "stop": wire.Stop}


def _bytes_to_b64(value):
    if isinstance(value, bytes):
        return {"base64": base64.b64encode(value).decode()}
    if isinstance(value, list):
        return [_bytes_to_b64(v) for v in value]
    if isinstance(value, dict):
        return {k: _bytes_to_b64(v) for k, v in value.items()}
    return value


def b64_to_bytes(value):
    """The inverse of the JSON files' bytes notation ``{"base64": ...}``."""
    if isinstance(value, dict) and set(value) == {"base64"}:
        return base64.b64decode(value["base64"])
    if isinstance(value, list):
        return [b64_to_bytes(v) for v in value]
    if isinstance(value, dict):
        return {k: b64_to_bytes(v) for k, v in value.items()}
    return value


def named(msg):
    """A message as nested objects with field names (bytes as base64)."""
    if isinstance(msg, msgspec.Struct):
        return {f: named(getattr(msg, f)) for f in msg.__struct_fields__}
    if isinstance(msg, list):
        return [named(v) for v in msg]
    if isinstance(msg, dict):
        return {k: named(v) for k, v in msg.items()}
    return _bytes_to_b64(msg)


def write() -> None:
    GOLDEN.mkdir(parents=True, exist_ok=True)
    for name, msg in EXAMPLES.items():
        body = wire.encode(msg)
        (GOLDEN / f"{name}.msgpack").write_bytes(body)
        doc = {"type": type(msg).__name__, "wire": _bytes_to_b64(msgspec.to_builtins(msg)), "named": named(msg)}
        (GOLDEN / f"{name}.json").write_text(json.dumps(doc, indent=2) + "\n")
    sealed = bus.seal(SEAL_KEY, SEAL_KEY_EXPR, wire.encode(EXAMPLES["tick"]))
    (GOLDEN / "sealed_tick.bin").write_bytes(sealed)
    (GOLDEN / "sealed_tick.json").write_text(json.dumps(
        {"key_hex": SEAL_KEY.hex(), "key_expr": SEAL_KEY_EXPR, "body": "tick.msgpack",
         "tag_hex": sealed[:bus.TAG_BYTES].hex()}, indent=2) + "\n")


if __name__ == "__main__":
    write()
