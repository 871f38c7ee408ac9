"""String-stability gains of the ACC and CACC laws: |Gamma(j w)| = |a_i / a_{i-1}| in steady state.

Vehicle model G(s) = 1 / (s^2 (tau s + 1)) from commanded acceleration to position (actuator lag
tau). With K = kp + kd s, H = 1 + h s and the V2X delay D = e^(-theta s) of the predecessor's
command (Ploeg et al. 2011):

    CACC:  Gamma = (G K + D) / (H (1 + G K))
    ACC:   Gamma = G K / (1 + G (K + kp h s))

(the ACC's u_i = kp (q_{i-1} - q_i - h v_i) + kd (v_{i-1} - v_i) with q = G u and v = s G u).
A platoon is string-stable when the peak over frequency is at most 1. ``docs/controllers.md``
derives the effective delay theta of the co-simulation (:func:`effective_delay`).
"""
from __future__ import annotations

from typing import Callable

import numpy as np

from vehicles.acc import AccParams
from vehicles.cacc import CaccParams


def _lagged_double_integrator(s, tau_s: float):
    return s * s * (tau_s * s + 1.0)  # 1 / G(s)


def cacc_gain(omega_rps, params: CaccParams, tau_s: float, theta_s: float = 0.0):
    """|Gamma(j w)| of the CACC at angular frequencies ``omega_rps`` (rad/s), delay ``theta_s`` (s)."""
    s = 1j * np.asarray(omega_rps, dtype=float)
    k = params.kp + params.kd * s
    g_inv = _lagged_double_integrator(s, tau_s)
    d = np.exp(-theta_s * s)
    return np.abs((k + d * g_inv) / ((1.0 + params.h_s * s) * (g_inv + k)))


def acc_gain(omega_rps, params: AccParams, tau_s: float):
    """|Gamma(j w)| of the ACC's following law at angular frequencies ``omega_rps`` (rad/s)."""
    s = 1j * np.asarray(omega_rps, dtype=float)
    k = params.kp + params.kd * s
    return np.abs(k / (_lagged_double_integrator(s, tau_s) + k + params.kp * params.h_s * s))


def peak(gain: Callable[[np.ndarray], np.ndarray], omega_min_rps: float = 1e-3,
         omega_max_rps: float = 1e2) -> tuple[float, float]:
    """(w, |Gamma|) at the largest gain over [omega_min, omega_max] (log grid, then refined)."""
    lo, hi = np.log10(omega_min_rps), np.log10(omega_max_rps)
    for _ in range(3):
        w = np.logspace(lo, hi, 2001)
        g = gain(w)
        i = int(np.argmax(g))
        lo, hi = np.log10(w[max(i - 1, 0)]), np.log10(w[min(i + 1, w.size - 1)])
    return float(w[i]), float(g[i])


def effective_delay(network_delay_s: float, beacon_period_s: float, step_s: float,
                    air_time_s: float = 0.0) -> float:
    """theta (s) of the co-simulation: d + d_air + T_b / 2 + T / 2.

    Beacons every ``beacon_period_s`` at a random phase carry the command of the step in which they
    are generated, arrive ``network_delay_s + air_time_s`` later and are handed over at the next
    step boundary (steps of ``step_s``). Exact in the mean when T_b is a multiple of T.
    """
    return network_delay_s + air_time_s + 0.5 * beacon_period_s + 0.5 * step_s
