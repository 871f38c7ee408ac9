"""Exact longitudinal kinematics over one step with a constant acceleration.

A vehicle's speed stays in [0, v_cap]: it neither reverses nor exceeds its top speed, as in SUMO.
"""
from __future__ import annotations

from vehicles.backend import pick


def advance(v, a, h: float, v_cap: float):
    """Distance travelled (m) and final speed (m/s) over ``h`` s from speed ``v`` (m/s) at ``a`` (m/s^2).

    Scalars give floats; arrays broadcast.
    """
    xp, (v, a) = pick(v, a)
    tiny = 1e-300
    t_bound = xp.where(a > 0, (v_cap - v) / xp.maximum(a, tiny),
                       xp.where(a < 0, v / xp.maximum(-a, tiny), h))
    t1 = xp.clip(t_bound, 0.0, h)
    v_bound = xp.where(a > 0, v_cap, 0.0)
    dx = v * t1 + 0.5 * a * t1 * t1 + v_bound * (h - t1)
    v_end = xp.where(t1 < h, v_bound, xp.clip(v + a * h, 0.0, v_cap))
    return dx, v_end
