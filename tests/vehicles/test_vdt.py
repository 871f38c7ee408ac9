import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vehicles import Vdt, VdtParams, variation_coefficient


def test_variation_coefficient_by_hand():
    v_n, mean = variation_coefficient([30.0, 20.0, 10.0])
    assert mean == 20.0
    assert v_n == pytest.approx(math.sqrt(200 / 3) / 20)
    assert variation_coefficient([]) == (0.0, 0.0)
    assert variation_coefficient([0.0, 0.0]) == (0.0, 0.0)
    assert variation_coefficient([25.0])[0] == 0.0


def test_exact_step_by_hand():
    vdt = Vdt(VdtParams(gamma=2.0, alpha_t_max=2.0))
    speeds = [30.0, 20.0, 10.0]
    b = 2.0 * math.sqrt(200 / 3) / 20  # own 25 > mean 20: sign +1
    assert vdt.update(0.0, 25.0, speeds).alpha_t == 1.0
    s = vdt.update(1.0, 25.0, speeds)
    assert s.z == pytest.approx(b * (1 - math.exp(-1)))
    assert s.alpha_t == pytest.approx(1 + b * (1 - math.exp(-1)))
    assert s.v_n == pytest.approx(b / 2)


def test_rises_when_faster_falls_when_slower():
    ahead = [30.0, 24.0, 18.0]  # mean 24
    wide = VdtParams(gamma=2.0, alpha_t_max=2.0, alpha_t_0=0.2)  # bounds not reached in 5 s
    up, down = Vdt(wide), Vdt(wide)
    a_up = [up.update(0.1 * k, 28.0, ahead).alpha_t for k in range(50)]
    a_down = [down.update(0.1 * k, 20.0, ahead).alpha_t for k in range(50)]
    assert np.all(np.diff(a_up) > 0) and a_up[-1] > 1.3
    assert np.all(np.diff(a_down) < 0) and a_down[-1] < 0.7


def test_saturates_at_its_bounds():
    p = VdtParams(gamma=20.0, alpha_t_max=1.5, alpha_t_0=0.4)
    hi, lo = Vdt(p), Vdt(p)
    for k in range(100):
        a_hi = hi.update(0.1 * k, 40.0, [30.0, 10.0]).alpha_t
        a_lo = lo.update(0.1 * k, 5.0, [30.0, 10.0]).alpha_t
    assert a_hi == 1.5 and a_lo == 0.4
    assert hi.z > 0.5  # z itself is not clipped; only alpha_T = 1 + sat(z) is


def test_nobody_ahead_or_disabled_gives_one():
    assert Vdt(VdtParams()).update(0.0, 30.0, []).alpha_t == 1.0
    off = Vdt(VdtParams(enabled=False))
    assert all(off.update(0.1 * k, 36.0, [30.0, 10.0]).alpha_t == 1.0 for k in range(30))
    alone = Vdt(VdtParams())
    alone.update(0.0, 36.0, [30.0, 10.0])
    assert alone.update(5.0, 36.0, []).alpha_t == 1.0


def test_include_self_counts_own_speed():
    plain, local = Vdt(VdtParams()), Vdt(VdtParams(include_self=True))
    assert plain.update(0.0, 30.0, [20.0]).v_n == 0.0
    assert local.update(0.0, 30.0, [20.0]).v_n == pytest.approx(0.2)


def test_time_must_not_go_back():
    vdt = Vdt(VdtParams())
    vdt.update(1.0, 20.0, [20.0])
    with pytest.raises(ValueError, match="before the previous update"):
        vdt.update(0.5, 20.0, [20.0])


speeds = st.lists(st.floats(0.0, 36.0), min_size=0, max_size=6)


@settings(max_examples=300, deadline=None)
@given(st.lists(st.tuples(st.floats(0.01, 2.0), st.floats(0.0, 36.0), speeds), min_size=1,
                max_size=20), st.floats(0.0, 10.0))
def test_alpha_in_bounds_and_exact_matches_fine_euler(steps, gamma):
    p = VdtParams(gamma=gamma)
    vdt = Vdt(p)
    t, z_euler, b = 0.0, 0.0, 0.0
    for h, own, ahead in steps:
        s = vdt.update(t, own, ahead)
        assert p.alpha_t_0 <= s.alpha_t <= p.alpha_t_max
        assert s.z == pytest.approx(z_euler, abs=2e-3 * max(1.0, gamma))
        v_n, mean = variation_coefficient(ahead)
        b = gamma * v_n * np.sign(own - mean) if ahead else 0.0
        n = int(h / 1e-4)
        for _ in range(n):  # explicit Euler at 0.1 ms over the held input
            z_euler += 1e-4 * (-z_euler + b)
        t += n * 1e-4
