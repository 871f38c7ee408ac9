"""The string-stability transfer functions by hand, and checked against a platoon simulated with
the co-simulation's timing (tests/vehicles/platoon_timing.py)."""
import math

import numpy as np
import pytest

from vehicles import AccParams, CaccParams
from vehicles.string_stability import acc_gain, cacc_gain, effective_delay, peak
from tests.vehicles.platoon_timing import CHECKED_TIMINGS, Timing, near_peak, run_platoon

TAU = 0.1
CACC = CaccParams()      # h 0.5 s, kp 0.2, kd 0.7
ACC05 = AccParams(h_s=0.5)


def test_gains_by_hand_at_one_rad_per_s():
    # s = j: 1/G = s^2 (0.1 s + 1) = -1 - 0.1j, K = 0.2 + 0.7j, H = 1 + 0.5j
    # CACC, theta 0: |K + 1/G| / (|H| |1/G + K|) = 1 / |H|
    assert float(cacc_gain(1.0, CACC, TAU)) == pytest.approx(1 / math.sqrt(1.25), rel=1e-12)
    # ACC: |K| / |1/G + K + kp h s| = |0.2 + 0.7j| / |-0.8 + 0.7j|
    assert float(acc_gain(1.0, ACC05, TAU)) == pytest.approx(math.sqrt(0.53 / 1.13), rel=1e-12)
    # CACC with theta = pi/2 s: D = e^(-j pi/2) = -j
    num = abs(0.2 + 0.7j + -1j * (-1 - 0.1j))
    den = abs(1 + 0.5j) * abs(-0.8 + 0.6j)
    assert float(cacc_gain(1.0, CACC, TAU, math.pi / 2)) == pytest.approx(num / den, rel=1e-12)


def test_no_delay_cacc_is_string_stable_and_acc_with_the_same_gap_is_not():
    w, g = peak(lambda w: cacc_gain(w, CACC, TAU))
    assert g <= 1.0 and w == pytest.approx(1e-3)        # |Gamma| falls from 1 at w -> 0
    w, g = peak(lambda w: acc_gain(w, ACC05, TAU))
    assert (w, g) == (pytest.approx(0.307, abs=1e-3), pytest.approx(1.1089, abs=1e-4))
    # a delay makes the CACC string-unstable: theta 0.1 s already peaks above 1
    assert peak(lambda w: cacc_gain(w, CACC, TAU, 0.1))[1] == pytest.approx(1.00549, abs=1e-5)


def test_acc_is_string_stable_from_the_low_frequency_bound_on():
    # |Gamma|^2 <= 1 near w = 0 needs 2 kd h + kp h^2 >= 2: h >= 1.2169 s for kp 0.2, kd 0.7
    h_min = (-1.4 + math.sqrt(1.4**2 + 4 * 0.2 * 2)) / (2 * 0.2)
    assert peak(lambda w: acc_gain(w, AccParams(h_s=h_min + 1e-3), TAU))[1] <= 1.0
    assert peak(lambda w: acc_gain(w, AccParams(h_s=h_min - 1e-3), TAU))[1] > 1.0
    assert peak(lambda w: acc_gain(w, AccParams(), TAU))[1] == pytest.approx(1.00015, abs=1e-5)


def test_effective_delay():
    assert effective_delay(0.0, 0.1, 0.1) == pytest.approx(0.1)
    assert effective_delay(0.2, 0.1, 0.05, air_time_s=0.0004) == pytest.approx(0.2754)  # 0.2 + 0.0004 + 0.05 + 0.025


@pytest.mark.parametrize("timing", CHECKED_TIMINGS, ids=lambda t: f"T{t.step_s}-Tb{t.beacon_period_s}-d{t.delay_s}")
def test_measured_cacc_gain_matches_the_transfer_function_near_its_peak(timing):
    gain = lambda w: cacc_gain(w, CACC, TAU, timing.theta_s)
    r = run_platoon("cacc", CACC, TAU, timing, near_peak(gain, timing.step_s))
    predicted = float(gain(r.omega_rps))
    assert r.per_vehicle == pytest.approx(predicted, rel=0.05)
    assert r.ratios == pytest.approx(predicted, rel=0.05)
    # the derived theta predicts far better than the network delay alone
    naive = float(cacc_gain(r.omega_rps, CACC, TAU, timing.delay_s))
    assert abs(r.per_vehicle - predicted) < abs(r.per_vehicle - naive) / 3


@pytest.mark.parametrize("period_steps", [400, 200, 120, 60, 20])
def test_measured_gains_without_delay(period_steps):
    """No delay (same-step delivery): CACC h 0.5 s below 1 at every frequency, ACC h 0.5 s above
    1 near its peak (0.31 rad/s, 200 steps); both within 5 % of their transfer functions."""
    ideal = Timing(ideal=True)
    cacc = run_platoon("cacc", CACC, TAU, ideal, period_steps)
    acc = run_platoon("acc", ACC05, TAU, ideal, period_steps)
    w = cacc.omega_rps
    assert cacc.per_vehicle < 1.0 and np.all(cacc.ratios < 1.0)
    assert cacc.per_vehicle == pytest.approx(float(cacc_gain(w, CACC, TAU)), rel=0.05)
    assert acc.per_vehicle == pytest.approx(float(acc_gain(w, ACC05, TAU)), rel=0.05)
    if period_steps == 200:
        assert acc.per_vehicle > 1.1
