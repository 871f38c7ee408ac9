"""The checks every reply passes before the orchestrator uses it (both transports alike).

An authenticated reply that breaks a rule is a fault of its agent: the run ends as ``failed``
with a ``ReplyError`` naming the vehicle, the field and the value (never as bad input).
"""
from __future__ import annotations

import math

from cosim import messages as wire
from netmodel.config import ACCESS_CATEGORIES
from netmodel.wsmp import MESSAGE_CLASSES, PSID_MAX, WSM_MAX_LENGTH_BYTES

U_LIMIT_MPS2 = 50.0
"""A command outside [-U_LIMIT_MPS2, U_LIMIT_MPS2] is a fault of the controller, not clipped."""
SNAP_S = 1e-9
"""An offset this close outside [0, step) is moved onto the boundary, not refused."""
MAX_MESSAGES = 64
"""Application messages one vehicle may send in one step."""
MAX_PAYLOAD_BYTES = WSM_MAX_LENGTH_BYTES - 18
"""Largest application payload: WsmMaxLength less the largest WSMP header (18 octets)."""
MAX_REPLY_BYTES = 8 << 20
"""Largest sealed reply taken from the bus at all."""


class ReplyError(RuntimeError):
    """A reply that breaks the protocol; names the vehicle (or agent), the field and the value."""


def _fail(who: str, field: str, value, allowed: str):
    raise ReplyError(f"{who}: {field} = {value!r}: {allowed}")


def _finite(who: str, field: str, value, lo: float, hi: float, optional: bool = True) -> None:
    if value is None and optional:
        return
    if not (isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
            and lo <= value <= hi):
        _fail(who, field, value, f"must be a finite number in [{lo:g}, {hi:g}]" + (" or nil" if optional else ""))


def check(reply: wire.Reply, expected: dict[int, wire.VehicleTick], ids: list[str], step_s: float,
          agent: str) -> list[wire.VehicleReply]:
    """The vehicle replies of ``reply`` in the order of ``expected`` (vehicle index -> its tick),
    offsets snapped; ReplyError on the first rule broken."""
    got: dict[int, wire.VehicleReply] = {}
    for r in reply.vehicles:
        if r.vehicle not in expected:
            _fail(f"agent {agent}", "vehicle", r.vehicle, f"must be one of the vehicles of its tick {sorted(expected)}")
        if r.vehicle in got:
            _fail(f"agent {agent}", "vehicle", r.vehicle, "answered twice in one reply")
        got[r.vehicle] = _vehicle(r, ids[r.vehicle], len(expected[r.vehicle].deliveries), step_s)
    missing = [ids[i] for i in expected if i not in got]
    if missing:
        _fail(f"agent {agent}", "vehicles", [ids[i] for i in got], f"must answer for every vehicle of its tick (missing {missing})")
    return [got[i] for i in expected]


def _vehicle(r: wire.VehicleReply, vid: str, n_deliveries: int, step_s: float) -> wire.VehicleReply:
    who = f"vehicle {vid}"
    if not (isinstance(r.u_mps2, float) and math.isfinite(r.u_mps2) and abs(r.u_mps2) <= U_LIMIT_MPS2):
        _fail(who, "u_mps2", r.u_mps2, f"must be finite within [-{U_LIMIT_MPS2:g}, {U_LIMIT_MPS2:g}] m/s²")
    if r.mode is not None and not 1 <= r.mode <= 6:
        _fail(who, "mode", r.mode, "must be 1..6 (q1..q6) or nil")
    _finite(who, "alpha_t", r.alpha_t, 0.0, 100.0)
    _finite(who, "v_n", r.v_n, 0.0, 1e6)
    if r.n_ahead is not None and not 0 <= r.n_ahead <= 10**7:
        _fail(who, "n_ahead", r.n_ahead, "must be an integer >= 0 or nil")
    _finite(who, "knowledge_age_s", r.knowledge_age_s, 0.0, 1e9)
    if not 0 <= r.accepted <= n_deliveries:
        _fail(who, "accepted", r.accepted, f"must be in [0, {n_deliveries}] (the deliveries of its tick)")
    if len(r.messages) > MAX_MESSAGES:
        _fail(who, "messages", f"{len(r.messages)} messages", f"at most {MAX_MESSAGES} per step")
    messages = [_outgoing(m, who, step_s) for m in r.messages]
    return r if messages == r.messages else wire.VehicleReply(
        r.vehicle, r.u_mps2, r.mode, r.alpha_t, r.v_n, r.n_ahead, r.knowledge_age_s, r.guarded, r.degraded,
        r.accepted, messages)


def _outgoing(m: wire.Outgoing, who: str, step_s: float) -> wire.Outgoing:
    offset = m.offset_s
    if isinstance(offset, float) and math.isfinite(offset):
        if -SNAP_S <= offset < 0.0:
            offset = 0.0
        elif step_s <= offset <= step_s + SNAP_S:
            offset = math.nextafter(step_s, 0.0)
    if not (isinstance(offset, float) and 0.0 <= offset < step_s):
        _fail(who, "messages.offset_s", m.offset_s, f"must be in [0, {step_s:g}) s (the step)")
    if not 0 <= m.psid <= PSID_MAX:
        _fail(who, "messages.psid", m.psid, f"must be in 0..{PSID_MAX}")
    if m.msg_class not in MESSAGE_CLASSES:
        _fail(who, "messages.msg_class", m.msg_class, f"must be one of {', '.join(MESSAGE_CLASSES)}")
    if m.access_category is not None and m.access_category not in ACCESS_CATEGORIES:
        _fail(who, "messages.access_category", m.access_category, f"must be one of {', '.join(ACCESS_CATEGORIES)} or nil")
    if len(m.payload) > MAX_PAYLOAD_BYTES:
        _fail(who, "messages.payload", f"{len(m.payload)} octets", f"at most {MAX_PAYLOAD_BYTES} octets")
    return m if offset == m.offset_s else wire.Outgoing(offset, m.psid, m.msg_class, m.access_category, m.relay,
                                                        m.payload)
