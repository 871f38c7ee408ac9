"""The controller interface: on-board sensing in, a command out, deliveries taken in between.

Every built-in controller (:class:`vehicles.Controller`, :class:`vehicles.Acc`,
:class:`vehicles.Cacc`, :class:`vehicles.OpenLoop`) and every user controller satisfies
:class:`VehicleController`. ``docs/controllers.md`` describes the contract.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

from vehicles.automaton import Mode
from vehicles.messages import Outgoing, Received


@dataclass(frozen=True)
class Sensing:
    """On-board sensing at one sample time.

    Attributes:
        t_s: time, s.
        x_m: own front-bumper position along the own route (GPS), m.
        v_mps: own speed, m/s.
        gap_m: bumper-to-bumper distance to the vehicle ahead (radar), m; None if none in range.
        rel_speed_mps: speed of the vehicle ahead minus own speed (x2), m/s; None if none.
        a_mps2: own measured acceleration, applied over the last step, m/s^2; None if unknown.
        leader: id of the vehicle sensed ahead; None if none in range.
    """

    t_s: float
    x_m: float
    v_mps: float
    gap_m: float | None = None
    rel_speed_mps: float | None = None
    a_mps2: float | None = None
    leader: str | None = None


@dataclass(frozen=True)
class Command:
    """A controller's output for one sample; only ``u_mps2`` is required.

    Attributes:
        u_mps2: commanded acceleration over the next step, m/s^2.
        mode: automaton mode.
        alpha_t: time-headway factor used (automaton).
        v_n: variation coefficient that drove alpha_T (automaton).
        n_ahead: number of vehicles ahead it knew of (automaton).
        knowledge_age_s: age of the oldest knowledge of a vehicle ahead that it used, s (NaN if none).
        guarded: True if the sampling guard replaced the automaton's command by -a_max.
        degraded: True while a CACC runs on its ACC fallback.
        messages: application messages to send in the next step.
    """

    u_mps2: float
    mode: Mode | None = None
    alpha_t: float | None = None
    v_n: float | None = None
    n_ahead: int | None = None
    knowledge_age_s: float | None = None
    guarded: bool | None = None
    degraded: bool | None = None
    messages: tuple[Outgoing, ...] = ()


@runtime_checkable
class VehicleController(Protocol):
    """What the co-simulator calls, once per step: every delivery of the step, then ``step``."""

    def receive(self, delivery: Received) -> bool:
        """Take one delivered message; True if it was news to the controller."""

    def step(self, sensing: Sensing) -> Command:
        """The command for the step that starts at ``sensing.t_s``."""
