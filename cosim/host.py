"""Hosting of one vehicle's controller: a tick in, a reply out. Used by the agent processes and by
the in-process transport alike, so that both behave identically."""
from __future__ import annotations

import bisect
import math
from dataclasses import dataclass

import msgspec
import numpy as np

from cosim.messages import Beacon, Reply, Report, Tick
from vehicles import AutomatonParams, Controller, Sensing, Vdt, VdtParams
from vehicles.validation import require


@dataclass(frozen=True)
class SpeedSchedule:
    """Piecewise-constant target speed: ``speeds_mps[i]`` from ``times_s[i]`` on (s, m/s)."""

    times_s: tuple[float, ...]
    speeds_mps: tuple[float, ...]

    def __call__(self, t_s: float) -> float:
        i = bisect.bisect_right(self.times_s, t_s) - 1
        return self.speeds_mps[max(i, 0)]


@dataclass(frozen=True)
class BeaconConfig:
    """Periodic state beacons: ``rate_hz`` (0: none), ``size_bytes``, random ``jitter_s`` added to
    each period (uniform in [-jitter_s, jitter_s]); the first comes at a random phase."""

    rate_hz: float = 10.0
    size_bytes: int = 300
    jitter_s: float = 0.0

    def __post_init__(self):
        require(0 <= self.rate_hz <= 1000, "rate_hz", self.rate_hz, "must be in [0, 1000] Hz")
        require(0 <= self.size_bytes <= 1300, "size_bytes", self.size_bytes, "must be in [0, 1300] octets")
        require(0 <= self.jitter_s and (self.rate_hz == 0 or self.jitter_s < 0.5 / self.rate_hz),
                "jitter_s", self.jitter_s, "must be >= 0 and below half the beacon period")


@dataclass(frozen=True)
class HostConfig:
    """Everything a host needs to run one vehicle's controller."""

    params: AutomatonParams
    vdt: VdtParams
    step_s: float
    beacon: BeaconConfig
    seed: int
    schedule: SpeedSchedule | None = None


class VehicleHost:
    """One vehicle's controller, the VDT of its oracle (fed ground truth) and its beacon schedule.

    ``index`` (the vehicle's place in the scenario) seeds its beacon phase and jitter, so the
    same run gives the same beacons whichever process hosts the vehicle.
    """

    def __init__(self, vehicle_id: str, index: int, cfg: HostConfig) -> None:
        self.vehicle_id = vehicle_id
        self.cfg = cfg
        self.controller = Controller(vehicle_id, cfg.params, cfg.vdt, cfg.step_s, target_speed=cfg.schedule)
        self.oracle = Vdt(cfg.vdt)  # alpha_T from the true speeds of the vehicles ahead
        self._rng = np.random.default_rng([cfg.seed, index])
        rate = cfg.beacon.rate_hz
        self._period_s = 1.0 / rate if rate > 0 else math.inf
        self._next_beacon_s = float(self._rng.uniform(0.0, self._period_s)) if rate > 0 else math.inf
        self._serial = 0

    def handle(self, tick: Tick) -> Reply:
        s = tick.sensing
        # a Report has the attributes of vehicles.StateReport: the controller takes it as it is
        accepted = sum(self.controller.receive(d.report) for d in tick.deliveries)
        sensing = Sensing(s.t_s, s.x_m, s.v_mps, s.gap_m, s.rel_speed_mps)
        cmd = self.controller.step(sensing)
        oracle = self.oracle.update(s.t_s, s.v_mps, [r.v_mps for r in tick.truth
                                                     if r.source != self.vehicle_id and r.x_m > s.x_m])
        return Reply(tick.step, self.vehicle_id, float(cmd.u_mps2), int(cmd.mode), cmd.alpha_t,
                     oracle.alpha_t, cmd.v_n, cmd.n_ahead, cmd.knowledge_age_s, bool(cmd.guarded),
                     accepted, self._beacons(s))

    def _beacons(self, s) -> list[Beacon]:
        """The beacons generated in [t, t + step): position extrapolated with the own speed."""
        out = []
        end = s.t_s + self.cfg.step_s
        while self._next_beacon_s < end:
            offset = max(self._next_beacon_s - s.t_s, 0.0)
            out.append(Beacon(offset, self.cfg.beacon.size_bytes,
                              Report(self.vehicle_id, self._serial, s.t_s + offset,
                                     s.x_m + s.v_mps * offset, s.v_mps)))
            self._serial += 1
            jitter = self.cfg.beacon.jitter_s
            self._next_beacon_s += self._period_s + (
                float(self._rng.uniform(-jitter, jitter)) if jitter > 0 else 0.0)
        return out


HostEntry = tuple[str, int, HostConfig]
"""(vehicle id, index in the scenario, its host configuration)."""


def encode_hosts(entries: list[HostEntry]) -> bytes:
    """The host configurations of an agent process, as MessagePack (validated again on decoding)."""
    return msgspec.msgpack.encode(entries)


def decode_hosts(data: bytes) -> list[HostEntry]:
    return msgspec.msgpack.decode(data, type=list[HostEntry])
