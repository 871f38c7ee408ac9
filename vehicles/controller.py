"""The per-vehicle controller that the co-simulator hosts: knowledge, alpha_T and the automaton.

No I/O: the host hands it received state reports and on-board sensing and applies its command.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Callable, Iterable

from vehicles.automaton import Mode, control
from vehicles.params import AutomatonParams
from vehicles.sampled import sampled_control
from vehicles.vdt import Vdt, VdtParams


@dataclass(frozen=True)
class StateReport:
    """What a vehicle says of itself in a V2X beacon (application payload).

    Attributes:
        source: id of the vehicle that generated it.
        serial: per-source serial number.
        t_gen_s: generation timestamp, s.
        x_m: position of its front bumper along the road (GPS), m.
        v_mps: speed, m/s.
    """

    source: str
    serial: int
    t_gen_s: float
    x_m: float
    v_mps: float


@dataclass(frozen=True)
class Sensing:
    """On-board sensing at one sample time.

    Attributes:
        t_s: time, s.
        x_m: own front-bumper position along the road (GPS), m.
        v_mps: own speed, m/s.
        gap_m: bumper-to-bumper distance to the vehicle ahead (radar), m; None if none in range.
        rel_speed_mps: speed of the vehicle ahead minus own speed (x2), m/s; None if none.
    """

    t_s: float
    x_m: float
    v_mps: float
    gap_m: float | None = None
    rel_speed_mps: float | None = None


@dataclass(frozen=True)
class Command:
    """A controller's output for one sample.

    Attributes:
        u_mps2: commanded acceleration, m/s^2.
        mode: automaton mode.
        alpha_t: time-headway factor used.
        v_n: variation coefficient that drove alpha_T.
        n_ahead: number of vehicles ahead it knew of.
        knowledge_age_s: age of the oldest knowledge of a vehicle ahead that it used, s (NaN if none).
        guarded: True if the sampling guard replaced the automaton's command by -a_max.
    """

    u_mps2: float
    mode: Mode
    alpha_t: float
    v_n: float
    n_ahead: int
    knowledge_age_s: float
    guarded: bool


class Controller:
    """One vehicle's controller, sampled every ``step_s`` seconds.

    It keeps the newest state report of every other vehicle (by generation timestamp; older or
    repeated reports are ignored; reports older than ``vdt.staleness_s`` are forgotten), computes
    alpha_T from the speeds of the vehicles ahead, and runs the automaton on its own sensing.
    With nobody sensed ahead it drives as the paper's leader: a vehicle ahead at infinity with
    speed v_max. ``target_speed`` (t -> m/s), if given, replaces v_des (a leader's schedule).
    ``guard`` enables the one-step-ahead safety guard of :mod:`vehicles.sampled`.
    """

    def __init__(self, vehicle_id: str, params: AutomatonParams, vdt: VdtParams, step_s: float,
                 target_speed: Callable[[float], float] | None = None, guard: bool = True) -> None:
        if not step_s > 0:
            raise ValueError(f"step_s = {step_s!r} violates step_s > 0")
        params.check_g(vdt.alpha_t_max)
        self.vehicle_id = vehicle_id
        self.params = params
        self.step_s = step_s
        self.guard = guard
        self._vdt = Vdt(vdt)
        self._staleness_s = vdt.staleness_s
        self._target_speed = target_speed
        self._params_at: dict[float, AutomatonParams] = {params.v_des: params}
        self.knowledge: dict[str, StateReport] = {}
        self._oldest_s = math.inf  # a lower bound of the generation times known

    def receive(self, report: StateReport) -> bool:
        """Take a received report; True if it is news (newer than what was known of its source).

        Any object with the attributes of :class:`StateReport` will do (e.g. a wire message)."""
        if report.source == self.vehicle_id:
            return False
        known = self.knowledge.get(report.source)
        if known is not None and report.t_gen_s <= known.t_gen_s:
            return False
        self.knowledge[report.source] = report
        self._oldest_s = min(self._oldest_s, report.t_gen_s)
        return True

    def know_truth(self, reports: Iterable[StateReport]) -> None:
        """Replace all knowledge by ground truth (the oracle that experiments compare against)."""
        self.knowledge = {r.source: r for r in reports if r.source != self.vehicle_id}
        self._oldest_s = min((r.t_gen_s for r in self.knowledge.values()), default=math.inf)

    def _params(self, t_s: float) -> AutomatonParams:
        if self._target_speed is None:
            return self.params
        v = min(max(self._target_speed(t_s), 0.0), self.params.v_max)
        if v not in self._params_at:
            self._params_at[v] = replace(self.params, v_des=max(v, 1e-9))
        return self._params_at[v]

    def step(self, sensing: Sensing) -> Command:
        """The command for this sample."""
        t = sensing.t_s
        if t - self._oldest_s > self._staleness_s:  # something may be stale: forget it
            self.knowledge = {s: r for s, r in self.knowledge.items()
                              if t - r.t_gen_s <= self._staleness_s}
            self._oldest_s = min((r.t_gen_s for r in self.knowledge.values()), default=math.inf)
        ahead = [r for r in self.knowledge.values()
                 if r.x_m + r.v_mps * (t - r.t_gen_s) > sensing.x_m]
        vdt = self._vdt.update(t, sensing.v_mps, [r.v_mps for r in ahead])
        age = max((t - r.t_gen_s for r in ahead), default=math.nan)
        p = self._params(t)
        if sensing.gap_m is None:
            x1, x2, x3 = math.inf, p.v_max - sensing.v_mps, p.v_max
        else:
            x1 = sensing.gap_m + p.length
            x2 = sensing.rel_speed_mps
            x3 = sensing.v_mps + x2
        if self.guard:
            u, mode, guarded = sampled_control(x1, x2, x3, p, vdt.alpha_t, self.step_s)
        else:
            (u, mode), guarded = control(x1, x2, x3, p, vdt.alpha_t), False
        return Command(u, mode, vdt.alpha_t, vdt.v_n, len(ahead), age, guarded)
