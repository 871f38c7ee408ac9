"""The messages of the agent protocol (``docs/protocol.md``), as MessagePack via msgspec.

Every struct travels as a MessagePack array of its fields in the order declared here (msgspec
``array_like``); an optional field is ``nil`` when absent; a list is an array; ``payload`` fields
are MessagePack ``bin``; floats are float 64, integers any MessagePack integer. The in-process
transport hands the same structs over without encoding, so both transports see identical values.
"""
from __future__ import annotations

import msgspec

PROTOCOL_VERSION = 1
"""Exchanged at the handshake: an agent of another version is refused (``JoinReply.reason``)."""


class _Wire(msgspec.Struct, array_like=True, frozen=True, forbid_unknown_fields=True):
    pass


class Hello(_Wire):
    """Agent -> orchestrator, the payload of the join query: who asks to take part."""

    protocol: int
    agent: str            # the agent name of its secret file (key chunk, e.g. "a0", "e4")
    session: str          # a random hex string the agent draws at start; its replies carry it
    vehicles: list[str]   # the vehicle ids it offers to host ([] for a built-in agent: it hosts what it is given)


class VehicleConfig(_Wire):
    """One hosted vehicle: its place in the scenario, its id, its controller and its parameters."""

    index: int
    id: str
    controller: str       # "automaton", "acc", "cacc", "open_loop", or "package.module:Class"
    params: dict          # the controller's parameter table (docs/protocol.md lists each)


class Config(_Wire):
    """Orchestrator -> agent: what it hosts and the step."""

    protocol: int
    run_id: str
    step_s: float
    vehicles: list[VehicleConfig]


class JoinReply(_Wire):
    """Orchestrator -> agent, the reply to the join query: a Config, or why not."""

    protocol: int
    ok: bool
    reason: str | None
    config: Config | None


class StateReport(_Wire):
    """A state beacon's content (``vehicles.StateReport``): s, m, m/s, m/s², degrees."""

    source: str
    serial: int
    t_gen_s: float
    x_m: float
    v_mps: float
    a_mps2: float | None
    u_mps2: float | None
    pos_x_m: float | None
    pos_y_m: float | None
    heading_deg: float | None


class AppMessage(_Wire):
    """An application message as delivered (``vehicles.AppMessage``)."""

    source: str
    serial: int
    t_gen_s: float
    psid: int
    msg_class: str
    payload: bytes


class Delivery(_Wire):
    """A message the network delivered at ``t_rx_s`` after ``hops`` transmissions; exactly one of
    ``report`` and ``app`` is set. ``along_m``: for a report, the sender's position at generation
    along the receiver's route (its x_m frame), nil if not on the receiver's remaining route."""

    t_rx_s: float
    hops: int
    along_m: float | None
    report: StateReport | None
    app: AppMessage | None


class Sensing(_Wire):
    """On-board sensing of one vehicle at t_s (``vehicles.Sensing``)."""

    t_s: float
    x_m: float
    v_mps: float
    gap_m: float | None
    rel_speed_mps: float | None
    a_mps2: float | None
    leader: str | None


class VehicleTick(_Wire):
    """One hosted vehicle's step: its sensing and the deliveries of the last step."""

    vehicle: int
    sensing: Sensing
    deliveries: list[Delivery]


class Tick(_Wire):
    """Orchestrator -> agent: step k at t_s for every hosted vehicle on the road."""

    step: int
    t_s: float
    vehicles: list[VehicleTick]


class Outgoing(_Wire):
    """An application message to send ``offset_s`` into the step (``vehicles.Outgoing``)."""

    offset_s: float
    psid: int
    msg_class: str
    access_category: str | None
    relay: bool
    payload: bytes


class VehicleReply(_Wire):
    """One vehicle's answer: its command, what its controller reports (nil: not applicable),
    how many deliveries were news, and its application messages."""

    vehicle: int
    u_mps2: float
    mode: int | None
    alpha_t: float | None
    v_n: float | None
    n_ahead: int | None
    knowledge_age_s: float | None
    guarded: bool | None
    degraded: bool | None
    accepted: int
    messages: list[Outgoing]


class Reply(_Wire):
    """Agent -> orchestrator: the answers of every vehicle of a tick, from the session that joined."""

    step: int
    session: str
    vehicles: list[VehicleReply]


class Stop(_Wire):
    """Orchestrator -> agent: the run ends; the agent exits with status 0."""

    reason: str


_encoder = msgspec.msgpack.Encoder()
encode = _encoder.encode
DecodeError = msgspec.DecodeError
decode_hello = msgspec.msgpack.Decoder(Hello).decode
decode_join_reply = msgspec.msgpack.Decoder(JoinReply).decode
decode_tick = msgspec.msgpack.Decoder(Tick).decode
decode_reply = msgspec.msgpack.Decoder(Reply).decode
decode_stop = msgspec.msgpack.Decoder(Stop).decode
