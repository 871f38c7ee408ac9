"""Hand-computed thresholds and control laws (PARAMETERS.md start values: a_max 3, lambda 2,
c_r = c_s = 0.1, c_c 15, T_D 4, s_n 7.5, v_des 36, G 500, alpha1 0.3, alpha2 0.2, alpha4 1,
eps 0.2)."""
import numpy as np
import pytest

from vehicles import AutomatonParams, Mode, classify, control, thresholds

P = AutomatonParams(c_r=0.1, c_s=0.1, t_d=4.0)
STOP = AutomatonParams(c_r=0.1, c_s=0.1, t_d=4.0, emergency="stopping")
approx = lambda x: pytest.approx(x, abs=1e-9)


def test_leader_faster_branch():
    # x2 = +2, x3 = 20: v_f = 18, T_R = 6 s, T_S = 12 s; no emergency term
    t = thresholds(50.0, 2.0, 20.0, P)
    assert t == (approx(7.5), approx(7.5 + 0.1 * 6 * 20), approx(7.5 + 0.1 * 12 * 20),
                 approx(31.5), approx(31.5))
    assert thresholds(50.0, 2.0, 20.0, STOP) == t  # the variants differ only for x2 <= 0


def test_follower_faster_branch_printed():
    # x2 = -4, x3 = 20: v_f = 24, T_R = 8 s, T_S = 16 s, 1/2 a_max T_E^2 = 16/6
    e = 7.5 + 16 / 6
    t = thresholds(50.0, -4.0, 20.0, P)
    assert t.E == approx(e)
    assert t.R == approx(e + 16.0)
    assert t.S == approx(e + 32.0)
    assert t.D == approx(7.5 + 4 * 24)
    assert t.C == approx(7.5 + 32.0 + 15 * 2)


def test_follower_faster_branch_stopping_variant():
    e = 7.5 + (24**2 - 20**2) / 6
    t = thresholds(50.0, -4.0, 20.0, STOP)
    assert (t.E, t.R, t.S) == (approx(e), approx(e + 16), approx(e + 32))
    assert (t.D, t.C) == (approx(103.5), approx(69.5))


def test_alpha_t_scales_r_s_d_c_but_never_e():
    t = thresholds(50.0, -4.0, 20.0, P, alpha_t=0.5)
    e = 7.5 + 16 / 6
    assert t == (approx(e), approx(e + 8), approx(e + 16), approx(7.5 + 0.5 * 96),
                 approx(7.5 + 16 + 30))


@pytest.mark.parametrize("x1, x2, x3, mode, u", [
    (200.0, -2.0, 30.0, Mode.Q1, 0.3 * (36 - 32)),              # x2 < 0, above max(D, S)
    (100.0, 2.0, 34.0, Mode.Q1, 0.3 * (36 - 32)),               # x2 > 0, above S
    (300.0, -4.0, 12.0, Mode.Q1, 3.0),                          # g1 = 0.3*20 = 6 saturated
    (80.0, -4.0, 20.0, Mode.Q2, 0.2 * (36 - 4) * 24 / (500 - 80)),  # C = 69.5 < x1 <= D = 103.5
    (60.0, -4.0, 20.0, Mode.Q3, 0.0),                           # S < x1 < min(D, C)
    (25.0, 2.0, 20.0, Mode.Q3, 0.0),                            # x2 > 0, R < x1 <= S
    (35.0, -4.0, 20.0, Mode.Q4, -176 / (2 * (35 + 7.5 + 0.1 * 2 * 400 / 3))),
    (30.0, -0.5, 20.0, Mode.Q4, -0.2),                          # first term -0.158 > -eps
    (20.0, -4.0, 20.0, Mode.Q5, -3.0),                          # E <= x1 <= R
    (15.0, 2.0, 20.0, Mode.Q5, -3.0),
    (9.0, -4.0, 20.0, Mode.Q6, -3.0),                           # x1 < E = 10.17
])
def test_control_laws_by_hand(x1, x2, x3, mode, u):
    got_u, got_mode = control(x1, x2, x3, P)
    assert got_mode is mode
    assert got_u == approx(u)
    assert classify(x1, x2, x3, P) is mode


def test_equilibrium_has_zero_command():
    # x2 = 0 inside [Delta R, Delta S]: g4 = min(0, eps*sign(0)) = 0; the edge x1 = Delta R is q4
    t = thresholds(0.0, 0.0, 33.0, P)
    assert control((t.R + t.S) / 2, 0.0, 33.0, P) == (approx(0.0), Mode.Q4)
    assert control(t.R, 0.0, 33.0, P) == (approx(0.0), Mode.Q4)
    assert classify(t.S + 1, 0.0, 33.0, P) is Mode.Q1  # x2 = 0 above S is free driving


def test_arrays_broadcast_and_match_scalars():
    rng = np.random.default_rng(1)
    x1 = rng.uniform(7.5, 500, (40, 3))
    x2 = rng.uniform(-36, 36, (40, 1))
    x3 = rng.uniform(0, 36, 3)
    alpha = rng.uniform(0.2, 2.0, (40, 3))
    u, mode = control(x1, x2, x3, P, alpha)
    t = thresholds(x1, x2, x3, P, alpha)
    assert u.shape == mode.shape == x1.shape == t.E.shape == t.D.shape
    assert mode.dtype == np.int8
    assert np.array_equal(classify(x1, x2, x3, P, alpha), mode)
    for i, j in [(0, 0), (5, 2), (39, 1)]:
        su, sm = control(float(x1[i, j]), float(x2[i, 0]), float(x3[j]), P, float(alpha[i, j]))
        assert (su, int(sm)) == (approx(u[i, j]), mode[i, j])


# parameters that keep every factor distinct: a_max 2, lambda 3, c_r 0.1, c_s 0.3, c_c 10, T_D 3
Q = AutomatonParams(a_max=2.0, lam=3.0, c_r=0.1, c_s=0.3, c_c=10.0, t_d=3.0, eps=0.1, alpha4=0.5)


def test_distinct_factors_leader_faster():
    # x2 = +2, x3 = 20: v_f = 18, T_R = 9 s, T_S = 27 s
    t = thresholds(0.0, 2.0, 20.0, Q)
    assert t == (approx(7.5), approx(7.5 + 0.1 * 9 * 20), approx(7.5 + 0.3 * 27 * 20),
                 approx(169.5), approx(169.5))


def test_distinct_factors_follower_faster():
    # x2 = -4, x3 = 20: v_f = 24, T_R = 12 s, T_S = 36 s, x2^2/(2 a_max) = 4
    t = thresholds(0.0, -4.0, 20.0, Q, alpha_t=1.5)
    assert t == (approx(11.5), approx(11.5 + 0.1 * 18 * 20), approx(11.5 + 0.3 * 54 * 20),
                 approx(7.5 + 1.5 * 3 * 24), approx(7.5 + 0.3 * 54 * 20 + 20))
    # g4 with the printed denominator x1 + s_n + c_s lambda x3^2 / a_max (not scaled by alpha_T)
    u, mode = control(100.0, -4.0, 20.0, Q, alpha_t=1.5)
    assert mode is Mode.Q4
    assert u == approx(-0.5 * 176 / (2 * (100 + 7.5 + 0.3 * 3 * 400 / 2)))
