"""A platoon behind a sinusoidal leader with the co-simulation's timing, in pure Python.

What it models (as ``cosim`` runs a platoon):

* steps of T: at t_k every vehicle gets its sensing (gap, relative speed, own speed, the
  acceleration applied over the last step, the id of the vehicle ahead) and the deliveries handed
  at t_k, and commands u_k held over [t_k, t_k + T);
* the actuator lag (``vehicles.ActuatorLag``) turns u_k into the acceleration applied over the
  step, and the plant moves with it as SUMO's ballistic update does: v' = v + a T,
  x' = x + (v + v') T / 2;
* beacons every T_b from a random phase in [0, T_b) per vehicle, each carrying the command of
  the step in which it is generated; a beacon generated at t_g arrives at t_g + d + d_air and is
  handed over at the first step boundary at or after that (deliveries of (t_{k-1}, t_k] at t_k).

``ideal=True`` replaces the network by same-step delivery (theta = 0): vehicles are stepped front
to back and each hands its new command to the vehicle behind before that one steps.

``python -m tests.vehicles.platoon_timing`` prints the table of ``docs/controllers.md``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from vehicles import (Acc, AccParams, ActuatorLag, Cacc, CaccParams, OpenLoop, Received, Sensing,
                      StateReport, VehicleLimits)
from vehicles.string_stability import acc_gain, cacc_gain, effective_delay, peak

LENGTH_M = 5.0
LIMITS = VehicleLimits(a_max_mps2=3.0, v_max_mps=36.0)


@dataclass(frozen=True)
class Timing:
    """Step T, beacon period T_b, network delay d and air time d_air, s; ``ideal``: theta = 0."""

    step_s: float = 0.1
    beacon_period_s: float = 0.1
    delay_s: float = 0.0
    air_time_s: float = 0.0004
    ideal: bool = False

    @property
    def theta_s(self) -> float:
        if self.ideal:
            return 0.0
        return effective_delay(self.delay_s, self.beacon_period_s, self.step_s, self.air_time_s)


@dataclass(frozen=True)
class Result:
    """Fundamental amplitudes of the applied accelerations (m/s^2), leader first, and what they give."""

    omega_rps: float
    amplitudes: np.ndarray

    @property
    def ratios(self) -> np.ndarray:
        """|a_i| / |a_{i-1}| for each follower."""
        return self.amplitudes[1:] / self.amplitudes[:-1]

    @property
    def per_vehicle(self) -> float:
        """(|a_last| / |a_leader|)^(1 / followers)."""
        return float((self.amplitudes[-1] / self.amplitudes[0]) ** (1.0 / (self.amplitudes.size - 1)))


def _follower(law: str, vid: str, params, step_s: float):
    if law == "cacc":
        return Cacc(vid, params, LIMITS, step_s)
    return Acc(vid, params, LIMITS)


def run_platoon(law: str, params, tau_s: float, timing: Timing, period_steps: int,
                n_vehicles: int = 8, amplitude_mps2: float = 0.2, v0_mps: float = 20.0,
                warmup_s: float = 90.0, periods: int = 6, seed: int = 1) -> Result:
    """Simulate ``law`` ("cacc" or "acc", gains ``params``) behind a leader accelerating
    A sin(2 pi t / P), P = ``period_steps`` steps; amplitudes over ``periods`` whole periods
    after ``warmup_s``."""
    T = timing.step_s
    ids = [f"v{i}" for i in range(n_vehicles)]
    ctrls = [OpenLoop(ids[0], LIMITS, T, accel_sine=[amplitude_mps2, period_steps * T])]
    ctrls += [_follower(law, vid, params, T) for vid in ids[1:]]
    lags = [ActuatorLag(tau_s, T) for _ in ids]
    gap0 = params.standstill_m + params.h_s * v0_mps
    x = [-(gap0 + LENGTH_M) * i for i in range(n_vehicles)]
    v = [v0_mps] * n_vehicles
    a = [0.0] * n_vehicles
    rng = np.random.default_rng(seed)
    next_beacon = [float(rng.uniform(0.0, timing.beacon_period_s)) for _ in ids]
    serial = [0] * n_vehicles
    inbox: dict[int, list[tuple[int, Received]]] = {}  # step -> (receiver, delivery)
    start = int(round(warmup_s / T))
    n_steps = start + periods * period_steps
    applied = np.empty((n_steps, n_vehicles))
    for k in range(n_steps):
        t = k * T
        for i, d in inbox.pop(k, []):
            ctrls[i].receive(d)
        u = [0.0] * n_vehicles
        for i, ctrl in enumerate(ctrls):
            if i == 0:
                sensing = Sensing(t, x[0], v[0], a_mps2=a[0])
            else:
                sensing = Sensing(t, x[i], v[i], x[i - 1] - x[i] - LENGTH_M, v[i - 1] - v[i],
                                  a[i], ids[i - 1])
            u[i] = ctrl.step(sensing).u_mps2
            if timing.ideal and i + 1 < n_vehicles:
                report = StateReport(ids[i], k, t, x[i], v[i], a[i], u[i])
                ctrls[i + 1].receive(Received(report, t, 1, x[i]))
        if not timing.ideal:
            _beacons(k, T, timing, ids, x, v, a, u, next_beacon, serial, inbox)
        for i in range(n_vehicles):
            a[i] = lags[i].apply(u[i])
            v_next = min(max(v[i] + a[i] * T, 0.0), LIMITS.v_max_mps)
            x[i] += (v[i] + v_next) * T / 2
            v[i] = v_next
        applied[k] = a
    omega = 2.0 * math.pi / (period_steps * T)
    t_mid = (np.arange(start, n_steps) + 0.5) * T
    phasor = np.exp(-1j * omega * t_mid)
    amplitudes = 2.0 * np.abs(phasor @ applied[start:]) / t_mid.size
    return Result(omega, amplitudes)


def _beacons(k, T, timing, ids, x, v, a, u, next_beacon, serial, inbox):
    """The beacons generated in [t_k, t_k + T), broadcast to every other vehicle."""
    t = k * T
    for j, vid in enumerate(ids):
        while next_beacon[j] < t + T:
            t_gen = next_beacon[j]
            offset = max(t_gen - t, 0.0)
            report = StateReport(vid, serial[j], t_gen, x[j] + v[j] * offset, v[j], a[j], u[j])
            t_rx = t_gen + timing.delay_s + timing.air_time_s
            handed = math.ceil(t_rx / T - 1e-9)  # the first step boundary at or after t_rx
            for i in range(len(ids)):
                if i != j:
                    inbox.setdefault(handed, []).append((i, Received(report, t_rx, 1, report.x_m)))
            serial[j] += 1
            next_beacon[j] += timing.beacon_period_s


def near_peak(gain, step_s: float) -> int:
    """A leader period (in steps) at the peak frequency of ``gain``."""
    w, _ = peak(gain)
    return max(2, round(2.0 * math.pi / w / step_s))


CHECKED_TIMINGS = [Timing(delay_s=d) for d in (0.0, 0.1, 0.2, 0.3)] + [
    Timing(step_s=0.05, delay_s=0.1), Timing(beacon_period_s=0.2, delay_s=0.1)]
"""The timings of the check in ``docs/controllers.md`` (CACC defaults, tau 0.1 s)."""


def main() -> None:
    tau, cacc = 0.1, CaccParams()
    print(f"CACC {cacc}, tau {tau} s, 8 vehicles, leader 0.2 m/s^2 sine at the peak frequency")
    print("| T s | T_b s | d s | theta s | w rad/s | predicted | measured per vehicle | consecutive ratios |")
    for timing in CHECKED_TIMINGS:
        gain = lambda w: cacc_gain(w, cacc, tau, timing.theta_s)
        r = run_platoon("cacc", cacc, tau, timing, near_peak(gain, timing.step_s))
        print(f"| {timing.step_s:g} | {timing.beacon_period_s:g} | {timing.delay_s:g} | "
              f"{timing.theta_s:.4f} | {r.omega_rps:.3f} | {float(gain(r.omega_rps)):.4f} | "
              f"{r.per_vehicle:.4f} | {r.ratios.min():.4f} to {r.ratios.max():.4f} |")
    ideal, acc05 = Timing(ideal=True), AccParams(h_s=0.5)
    for name, law, params, gain in (
            ("CACC, no delay", "cacc", cacc, lambda w: cacc_gain(w, cacc, tau)),
            ("ACC h 0.5 s", "acc", acc05, lambda w: acc_gain(w, acc05, tau))):
        w_peak, g_peak = peak(gain)
        print(f"{name}: peak {g_peak:.4f} at {w_peak:.3f} rad/s")
        for n in (400, 200, 120, 60, 20):
            r = run_platoon(law, params, tau, ideal, n)
            print(f"  w {r.omega_rps:.3f} rad/s: predicted {float(gain(r.omega_rps)):.4f}, "
                  f"measured {r.per_vehicle:.4f}")


if __name__ == "__main__":
    main()
