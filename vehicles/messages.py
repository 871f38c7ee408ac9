"""What a controller receives over V2X and what it asks to send (application payloads, no I/O)."""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class StateReport:
    """What a vehicle says of itself in a state beacon.

    Attributes:
        source: id of the vehicle that generated it.
        serial: per-source serial number.
        t_gen_s: generation timestamp, s.
        x_m: position of its front bumper along its own route (GPS), m.
        v_mps: speed, m/s.
        a_mps2: measured (applied) acceleration, m/s^2; None if not carried.
        u_mps2: its last commanded acceleration, m/s^2; None if not carried.
        pos_x_m, pos_y_m: network (Cartesian) position of its front bumper, m.
        heading_deg: heading, degrees; 0 = north (+y), clockwise (SUMO's and ETSI CAM's convention).
    """

    source: str
    serial: int
    t_gen_s: float
    x_m: float
    v_mps: float
    a_mps2: float | None = None
    u_mps2: float | None = None
    pos_x_m: float | None = None
    pos_y_m: float | None = None
    heading_deg: float | None = None


@dataclass(frozen=True)
class AppMessage:
    """An application message with an opaque payload.

    Attributes:
        source: id of the vehicle that generated it.
        serial: per-source serial number.
        t_gen_s: generation timestamp, s.
        psid: provider service identifier (WSMP).
        msg_class: ``"road_safety"`` or ``"traffic_efficiency"``.
        payload: the application's bytes.
    """

    source: str
    serial: int
    t_gen_s: float
    psid: int
    msg_class: str
    payload: bytes


@dataclass(frozen=True)
class Received:
    """One delivered message, as a controller's ``receive`` gets it.

    Attributes:
        message: a :class:`StateReport` (or any object with its attributes) or an
            :class:`AppMessage`.
        t_rx_s: when the network delivered it, s.
        hops: transmissions it took (1: heard directly).
        along_m: state reports only: where the sender was at generation, as a distance along the
            receiver's route in the receiver's x_m frame, m; None if the sender was not on the
            receiver's remaining route. For a sender on the same route it is the report's x_m.
    """

    message: StateReport | AppMessage
    t_rx_s: float
    hops: int
    along_m: float | None = None


@dataclass(frozen=True)
class Outgoing:
    """An application message a controller asks to send (carried by ``Command.messages``).

    Attributes:
        psid: provider service identifier (WSMP).
        payload: the application's bytes.
        msg_class: ``"road_safety"`` or ``"traffic_efficiency"`` (picks the delay budget).
        access_category: ``"AC_VO"``, ``"AC_VI"``, ``"AC_BE"`` or ``"AC_BK"``; None: the
            scenario's ``network.mac.access_category``.
        relay: whether relays forward it.
        offset_s: when in [t, t + step) it is generated, s after the step's start.
    """

    psid: int
    payload: bytes
    msg_class: str = "road_safety"
    access_category: str | None = None
    relay: bool = True
    offset_s: float = 0.0
