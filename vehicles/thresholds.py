"""The space-headway thresholds Delta E, R, S, D, C of the automaton (paper, Section 2).

State of follower n+1: x1 = p_n - p_{n+1} (m), x2 = v_n - v_{n+1} (m/s), x3 = v_n (m/s), so the
follower's own speed is x3 - x2. alpha_T scales T_R, T_S and T_D (Section 3); Delta E never.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from vehicles.backend import SCALAR, pick
from vehicles.params import AutomatonParams


class Thresholds(NamedTuple):
    """Delta E, R, S, D, C in m (floats, or arrays of the broadcast shape of the state)."""

    E: object
    R: object
    S: object
    D: object
    C: object


def emergency_term(x2, x3, params: AutomatonParams, xp):
    """The distance added to Delta E, R, S when x2 <= 0, m.

    ``"paper"``: 1/2 a_max T_E^2 = x2^2 / (2 a_max), the distance to cancel the speed difference
    behind a leader that keeps its speed. ``"stopping"``: (v_f^2 - v_l^2) / (2 a_max), the
    difference of the two stopping distances when both vehicles brake at a_max to standstill.
    """
    if params.emergency == "paper":
        term = x2 * x2 / (2.0 * params.a_max)
    else:
        v_f = x3 - x2
        term = (v_f * v_f - x3 * x3) / (2.0 * params.a_max)
    return xp.where(x2 <= 0, term, 0.0)


def compute(x2, x3, params: AutomatonParams, alpha_t, xp) -> Thresholds:
    """Thresholds on backend ``xp`` (see :mod:`vehicles.backend`); they do not depend on x1."""
    s_n = params.s_n
    v_f = abs(x3 - x2)  # |x3 - x2|, the follower's speed
    t_r = alpha_t * v_f / params.a_max
    t_s = alpha_t * params.lam * v_f / params.a_max
    term = emergency_term(x2, x3, params, xp)
    e = s_n + term
    r = s_n + params.c_r * t_r * x3 + term
    s = s_n + params.c_s * t_s * x3 + term
    d = xp.where(x2 > 0, s, s_n + alpha_t * params.t_d * (x3 - x2))
    c = s_n + params.c_s * t_s * x3 + xp.where(
        x2 <= 0, params.c_c * xp.sqrt(xp.maximum(-x2, 0.0)), 0.0)
    return Thresholds(e, r, s, d, c)


def thresholds(x1, x2, x3, params: AutomatonParams, alpha_t=1.0) -> Thresholds:
    """Delta E, R, S, D, C at the state (x1, x2, x3) with time-headway factor ``alpha_t``.

    Scalars give floats; arrays broadcast. x1 does not enter the formulas but sets the shape.
    """
    xp, (x1, x2, x3, alpha_t) = pick(x1, x2, x3, alpha_t)
    t = compute(x2, x3, params, alpha_t, xp)
    if xp is SCALAR:
        return t
    return Thresholds(*np.broadcast_arrays(*t, x1)[:-1])
