"""Typed messages between the orchestrator and the controller hosts (MessagePack via msgspec).

The same structs travel over zenoh and are handed over directly by the in-process transport, so
both transports see identical values (floats are carried as IEEE doubles).
"""
from __future__ import annotations

import msgspec


class Report(msgspec.Struct, array_like=True, frozen=True):
    """A vehicle's state beacon: ``vehicles.StateReport`` on the wire (s, m, m/s)."""

    source: str
    serial: int
    t_gen_s: float
    x_m: float
    v_mps: float


class Delivery(msgspec.Struct, array_like=True, frozen=True):
    """A report the network delivered to the vehicle at ``t_rx_s``."""

    report: Report
    t_rx_s: float


class Sense(msgspec.Struct, array_like=True, frozen=True):
    """On-board sensing (``vehicles.Sensing``)."""

    t_s: float
    x_m: float
    v_mps: float
    gap_m: float | None
    rel_speed_mps: float | None


class Tick(msgspec.Struct, array_like=True, frozen=True):
    """Step k for one vehicle: its sensing at t_k, the V2X deliveries of (t_{k-1}, t_k] and the
    ground truth of every vehicle (for the oracle alpha_T only)."""

    step: int
    vehicle: str
    sensing: Sense
    deliveries: list[Delivery]
    truth: list[Report]


class Beacon(msgspec.Struct, array_like=True, frozen=True):
    """A beacon to broadcast ``offset_s`` after the start of the step, ``size_bytes`` long."""

    offset_s: float
    size_bytes: int
    report: Report


class Reply(msgspec.Struct, array_like=True, frozen=True):
    """A controller's answer to a tick: its command, what it used, and its beacons."""

    step: int
    vehicle: str
    u_mps2: float
    mode: int
    alpha_t: float
    alpha_t_oracle: float
    v_n: float
    n_ahead: int
    knowledge_age_s: float
    guarded: bool
    accepted: int  # deliveries that were news to it
    beacons: list[Beacon]


_encoder = msgspec.msgpack.Encoder()
encode = _encoder.encode
decode_ticks = msgspec.msgpack.Decoder(list[Tick]).decode
decode_replies = msgspec.msgpack.Decoder(list[Reply]).decode
DecodeError = msgspec.DecodeError
