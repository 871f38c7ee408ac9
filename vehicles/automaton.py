"""Modes q1..q6, their domains and the control laws g1..g5 of the automaton (paper, Section 2).

Scalars in give a float and a :class:`Mode` out; arrays broadcast and give arrays (modes as int8).

Two decisions where the printed text needs one (see ``docs/automaton.md``):

* g2 is implemented as printed: alpha2 (v_des + x2) (x3 - x2) / (G - x1) is never negative in
  Dom(q2), an acceleration that fades as the gap closes, not a braking law.
* g4 as printed collapses to -eps in Dom(q4) (its first term is never negative there). We use the
  reading that matches the text, a deceleration alpha4 (v_f^2 - v_l^2) / (2 (x1 + s_n +
  c_s lambda x3^2 / a_max)) with the printed denominator (not scaled by alpha_T), and the min with
  eps sign(x2) as printed.

q6 has no law in the paper; it brakes at -a_max like q5.
"""
from __future__ import annotations

from enum import IntEnum

import numpy as np

from vehicles.backend import SCALAR, pick
from vehicles.params import AutomatonParams
from vehicles.thresholds import compute as compute_thresholds


class Mode(IntEnum):
    """Discrete states of the automaton."""

    Q1 = 1  # free driving
    Q2 = 2  # following I
    Q3 = 3  # following II (no action)
    Q4 = 4  # closing in
    Q5 = 5  # danger (brake at a_max)
    Q6 = 6  # unsafe


def _modes(x1, x2, t, xp):
    """Mode index of each state, given its thresholds ``t``.

    The domains as printed overlap on the plane x2 = 0 (q1 and q3 for x1 > Delta S) and leave
    out the measure-zero sets x1 = Delta D <= Delta C and x1 = Delta C <= Delta D (x2 < 0).
    Here q1 takes x2 = 0 (so that d = 0 leads to X_e, Proposition 2) and q3 takes the gaps.
    """
    above_s = xp.where(x2 >= 0, 1, xp.where(x1 > t.D, 1, xp.where(x1 > t.C, 2, 3)))
    mode = xp.where(x1 > t.S, above_s, xp.where(x2 > 0, 3, 4))
    mode = xp.where((x1 > t.R) | ((x2 == 0) & (x1 == t.R)), mode, 5)
    return xp.where(x1 < t.E, 6, mode)


def _laws(x1, x2, x3, mode, p: AutomatonParams, xp):
    """Command u (m/s^2) of each state in its mode, saturated to [-a_max, a_max]."""
    v_f = x3 - x2
    g1 = p.alpha1 * (p.v_des - v_f)
    g2 = p.alpha2 * (p.v_des + x2) * v_f / xp.maximum(p.g - x1, 1e-9)
    g4 = xp.minimum(
        -p.alpha4 * (v_f * v_f - x3 * x3) / (2.0 * (x1 + p.s_n + p.c_s * p.lam * x3 * x3 / p.a_max)),
        p.eps * xp.sign(x2),
    )
    u = xp.where(mode == 1, g1, xp.where(mode == 2, g2, xp.where(mode == 3, 0.0,
                 xp.where(mode == 4, g4, -p.a_max))))
    return xp.clip(u, -p.a_max, p.a_max)


def _evaluate(x1, x2, x3, params, alpha_t):
    xp, (x1, x2, x3, alpha_t) = pick(x1, x2, x3, alpha_t)
    t = compute_thresholds(x2, x3, params, alpha_t, xp)
    return xp, x1, x2, x3, _modes(x1, x2, t, xp)


def _out_mode(mode, xp):
    if xp is SCALAR:
        return Mode(mode)
    return np.asarray(mode, dtype=np.int8)


def classify(x1, x2, x3, params: AutomatonParams, alpha_t=1.0):
    """Mode q1..q6 of the state (x1 m, x2 m/s, x3 m/s) at time-headway factor ``alpha_t``."""
    xp, x1, _, _, mode = _evaluate(x1, x2, x3, params, alpha_t)
    if xp is not SCALAR:
        mode = np.broadcast_to(mode, np.broadcast_shapes(np.shape(mode), np.shape(x1)))
    return _out_mode(mode, xp)


def control(x1, x2, x3, params: AutomatonParams, alpha_t=1.0):
    """(u, mode): the automaton's command (m/s^2, saturated to [-a_max, a_max]) and its mode."""
    xp, x1, x2, x3, mode = _evaluate(x1, x2, x3, params, alpha_t)
    u = _laws(x1, x2, x3, mode, params, xp)
    if xp is not SCALAR:
        u, mode = np.broadcast_arrays(u, mode)
        u = np.array(u, dtype=float)
    return (u, _out_mode(mode, xp))
