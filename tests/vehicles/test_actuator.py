import math
import struct

import numpy as np
import pytest

from vehicles import ActuatorLag, VehicleLimits


@pytest.mark.parametrize("u", [0.0, -0.0, 1.0, -2.5, 0.1 + 0.2, 1e-300, -3.0000000000000004])
def test_tau_zero_applies_the_command_itself_bit_for_bit(u):
    lag = ActuatorLag(0.0, 0.1)
    for _ in range(3):
        a = lag.apply(u)
        assert struct.pack("<d", a) == struct.pack("<d", u)
    assert lag.a_mps2 == u


def test_one_step_by_hand():
    lag = ActuatorLag(0.5, 0.1)
    # a(t) = 1 - e^(-t/0.5): mean over 0.1 s = 1 - 5 (1 - e^(-0.2)); a(0.1) = 1 - e^(-0.2)
    assert lag.apply(1.0) == pytest.approx(1 - 5 * (1 - math.exp(-0.2)), rel=1e-12)
    assert lag.a_mps2 == pytest.approx(1 - math.exp(-0.2), rel=1e-12)
    assert lag.apply(1.0) == pytest.approx(1 - math.exp(-0.2) * 5 * (1 - math.exp(-0.2)), rel=1e-12)


def test_speed_at_every_step_boundary_is_the_lagged_systems():
    tau, step = 0.3, 0.1
    rng = np.random.default_rng(3)
    commands = rng.uniform(-3, 3, 40)
    lag = ActuatorLag(tau, step)
    v_steps = np.cumsum([lag.apply(float(u)) * step for u in commands])
    # the ODE a' = (u - a) / tau integrated finely with each command held over its step
    n = 1000
    h, a, v, v_fine = step / n, 0.0, 0.0, []
    for u in commands:
        for _ in range(n):
            a_next = u + (a - u) * math.exp(-h / tau)
            v += (a + a_next) / 2 * h
            a = a_next
        v_fine.append(v)
    np.testing.assert_allclose(v_steps, v_fine, atol=1e-6)


@pytest.mark.parametrize("tau, step, name", [(-0.1, 0.1, "tau_s"), (math.nan, 0.1, "tau_s"),
                                              (0.1, 0.0, "step_s")])
def test_lag_rejects_bad_arguments(tau, step, name):
    with pytest.raises(ValueError, match=f"^{name} = "):
        ActuatorLag(tau, step)


def test_limits_bound_and_keep_speed():
    lim = VehicleLimits(3.0, 36.0)
    assert (lim.bound(5.0), lim.bound(-5.0), lim.bound(1.5)) == (3.0, -3.0, 1.5)
    assert lim.keep_speed(-2.0, 0.1, 0.1) == pytest.approx(-1.0)   # stops exactly at 0
    assert lim.keep_speed(1.0, 35.95, 0.1) == pytest.approx(0.5)   # reaches exactly v_max
    assert lim.keep_speed(0.7, 20.0, 0.1) == 0.7
    with pytest.raises(ValueError, match="^a_max_mps2 = 0"):
        VehicleLimits(0, 36.0)
    with pytest.raises(ValueError, match="^v_max_mps = inf"):
        VehicleLimits(3.0, math.inf)
