"""The domains of q1..q6 as the paper writes them (set by set) against classify()."""
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from vehicles import AutomatonParams, classify, thresholds

VARIANTS = [AutomatonParams(), AutomatonParams(emergency="stopping")]


def paper_domains(x1, x2, x3, p, alpha):
    """Membership of each state in Dom(q1)..Dom(q6), written literally from Section 2."""
    E, R, S, D, C = thresholds(x1, x2, x3, p, alpha)
    m, n, pp = np.maximum(D, S), np.maximum(S, C), np.minimum(D, C)
    edge = (x2 == 0) & (x1 == R)
    return np.stack([
        ((x1 > S) & (x2 >= 0)) | ((x1 > m) & (x2 < 0)),
        (x2 < 0) & (n < x1) & (x1 <= D),
        ((x2 <= 0) & (S < x1) & (x1 < pp)) | ((x2 > 0) & (R < x1) & (x1 <= S)),
        ((x2 <= 0) & (R < x1) & (x1 <= S)) | edge,
        (E <= x1) & (x1 <= R) & ~edge,
        x1 < E,
    ])


def on_boundary(x1, x2, x3, p, alpha, tol=1e-9):
    t = thresholds(x1, x2, x3, p, alpha)
    return (x2 == 0) | np.any([np.abs(x1 - th) < tol for th in t], axis=0)


def check(x1, x2, x3, p, alpha):
    member = paper_domains(x1, x2, x3, p, alpha)
    count = member.sum(axis=0)
    mode = classify(x1, x2, x3, p, alpha)
    interior = ~on_boundary(x1, x2, x3, p, alpha)
    assert np.all(count[interior] == 1), "domains overlap or leave a hole off the boundaries"
    assert np.all(member[mode - 1, np.arange(mode.size)] | (count == 0)), \
        "classify() picked a domain the state is not in"


def test_partition_of_sigma_on_many_random_states():
    rng = np.random.default_rng(7)
    n = 200_000
    for p in VARIANTS:
        x1 = rng.uniform(p.s_n, 500.0, n)
        x2 = rng.uniform(-p.v_max, p.v_max, n)
        x3 = rng.uniform(0.0, p.v_max, n)
        alpha = rng.uniform(0.2, 2.0, n)
        check(x1, x2, x3, p, alpha)
        # every mode occurs: the sampling is not degenerate
        assert set(np.unique(classify(x1, x2, x3, p, alpha))) == {1, 2, 3, 4, 5, 6}


@settings(max_examples=2000, deadline=None)
@given(st.floats(7.5, 500), st.floats(-36, 36), st.floats(0, 36), st.floats(0.2, 2.0),
       st.sampled_from(VARIANTS))
def test_partition_property(x1, x2, x3, alpha, p):
    check(np.array([x1]), np.array([x2]), np.array([x3]), p, np.array([alpha]))


@settings(max_examples=2000, deadline=None)
@given(st.floats(0.01, 36), st.floats(0.01, 36), st.floats(0.05, 2.0), st.sampled_from(VARIANTS))
def test_e_below_r_below_s(v_lead, v_own, alpha, p):
    # the paper claims Delta E < Delta R < Delta S: true whenever both speeds and alpha_T are > 0
    t = thresholds(0.0, v_lead - v_own, v_lead, p, alpha)
    assert t.E < t.R < t.S
