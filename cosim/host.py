"""Hosting one vehicle's controller: a wire configuration makes the controller, a tick in gives a
reply out. The agent processes and the in-process transport both use it, so both behave alike.

Controllers by name (``VehicleConfig.controller``): ``automaton`` (``vehicles.Controller``),
``acc``, ``cacc``, ``open_loop``, or ``package.module:Class``, a user's class constructed as
``Class(vehicle_id, params, step_s)`` with its parameter table; docs/protocol.md lists each
controller's parameter table.
"""
from __future__ import annotations

import bisect
import importlib
import math
from dataclasses import dataclass

from cosim import messages as wire
from vehicles import (Acc, AccParams, AppMessage, AutomatonParams, Cacc, CaccParams, Controller, OpenLoop,
                      Received, Sensing, StateReport, VdtParams, VehicleController, VehicleLimits)

BUILTIN_CONTROLLERS = ("automaton", "acc", "cacc", "open_loop")


class ControllerError(RuntimeError):
    """A controller could not be made or failed; the message names the vehicle."""


@dataclass(frozen=True)
class SpeedSchedule:
    """Piecewise-constant target speed: ``speeds_mps[i]`` from ``times_s[i]`` on (s, m/s)."""

    times_s: tuple[float, ...]
    speeds_mps: tuple[float, ...]

    def __call__(self, t_s: float) -> float:
        i = bisect.bisect_right(self.times_s, t_s) - 1
        return self.speeds_mps[max(i, 0)]

    @classmethod
    def of(cls, pairs) -> SpeedSchedule | None:
        """From ``[[t_s, v_mps], ...]`` (None: None)."""
        return None if pairs is None else cls(tuple(float(t) for t, _ in pairs), tuple(float(v) for _, v in pairs))


def user_class(name: str):
    """The class ``package.module:Class``; ValueError naming it if it cannot be imported."""
    module, _, attr = name.partition(":")
    try:
        cls = getattr(importlib.import_module(module), attr)
    except (ImportError, AttributeError, ValueError) as err:
        raise ValueError(f"controller = {name!r}: cannot import it ({type(err).__name__}: {err}); "
                         f"give a built-in ({', '.join(BUILTIN_CONTROLLERS)}) or 'package.module:Class' "
                         "importable here") from None
    if not isinstance(cls, type):
        raise ValueError(f"controller = {name!r}: not a class")
    return cls


def make_controller(cfg: wire.VehicleConfig, step_s: float) -> VehicleController:
    """The controller of ``cfg`` (its parameter table as docs/protocol.md gives it)."""
    p, vid = cfg.params, cfg.id
    limits = VehicleLimits(**p["limits"]) if "limits" in p else None
    target = SpeedSchedule.of(p.get("speed_schedule"))
    if cfg.controller == "automaton":
        return Controller(vid, AutomatonParams(**p["automaton"]), VdtParams(**p["vdt"]), step_s, target_speed=target)
    if cfg.controller == "acc":
        return Acc(vid, AccParams(**p["acc"]), limits, target_speed=target)
    if cfg.controller == "cacc":
        return Cacc(vid, CaccParams(**p["cacc"]), limits, step_s, fallback=AccParams(**p["acc"]), target_speed=target)
    if cfg.controller == "open_loop":
        return OpenLoop(vid, limits, step_s, accel_schedule=p.get("accel_schedule"), accel_sine=p.get("accel_sine"))
    controller = user_class(cfg.controller)(vid, dict(p), step_s)
    if not isinstance(controller, VehicleController):
        raise ValueError(f"controller = {cfg.controller!r}: its objects have no receive(delivery) and "
                         "step(sensing) (vehicles.VehicleController)")
    return controller


def _optional(x) -> float | None:
    """A float, None for None or NaN (the wire's nil)."""
    return None if x is None or (isinstance(x, float) and math.isnan(x)) else float(x)


def _received(d: wire.Delivery) -> Received:
    if d.report is not None:
        r = d.report
        message = StateReport(r.source, r.serial, r.t_gen_s, r.x_m, r.v_mps, r.a_mps2, r.u_mps2,
                              r.pos_x_m, r.pos_y_m, r.heading_deg)
    else:
        a = d.app
        message = AppMessage(a.source, a.serial, a.t_gen_s, a.psid, a.msg_class, a.payload)
    return Received(message, d.t_rx_s, d.hops, d.along_m)


class VehicleHost:
    """One vehicle's controller behind the wire messages."""

    def __init__(self, cfg: wire.VehicleConfig, step_s: float) -> None:
        self.cfg = cfg
        try:
            self.controller = make_controller(cfg, step_s)
        except ValueError as err:
            raise ValueError(f"vehicle {cfg.id}: {err}") from None
        except Exception as err:  # noqa: BLE001 - a user's constructor: name the vehicle
            raise ControllerError(f"vehicle {cfg.id}: controller {cfg.controller} could not be made: "
                                  f"{type(err).__name__}: {err}") from None

    def handle(self, tick: wire.VehicleTick) -> wire.VehicleReply:
        """The reply to one vehicle's tick; ControllerError naming the vehicle if its controller raises."""
        try:
            accepted = sum(bool(self.controller.receive(_received(d))) for d in tick.deliveries)
            s = tick.sensing
            cmd = self.controller.step(Sensing(s.t_s, s.x_m, s.v_mps, s.gap_m, s.rel_speed_mps, s.a_mps2, s.leader))
            return wire.VehicleReply(
                tick.vehicle, float(cmd.u_mps2), None if cmd.mode is None else int(cmd.mode), _optional(cmd.alpha_t),
                _optional(cmd.v_n), None if cmd.n_ahead is None else int(cmd.n_ahead),
                _optional(cmd.knowledge_age_s), None if cmd.guarded is None else bool(cmd.guarded),
                None if cmd.degraded is None else bool(cmd.degraded), accepted,
                [wire.Outgoing(float(m.offset_s), int(m.psid), m.msg_class, m.access_category, bool(m.relay),
                               bytes(m.payload)) for m in cmd.messages])
        except Exception as err:  # noqa: BLE001 - any error of a controller ends the run, naming the vehicle
            raise ControllerError(f"vehicle {self.cfg.id}: controller {self.cfg.controller} raised "
                                  f"{type(err).__name__}: {err}") from None
