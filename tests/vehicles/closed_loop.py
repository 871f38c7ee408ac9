"""A follower behind a leader in closed loop, for the safety and convergence tests.

The same code runs one case on floats or many cases on numpy arrays (the vehicles API takes
both). The follower's command is held over each controller step; the plant advances in
``substeps`` exact pieces per step, with the leader's acceleration constant on each piece.
"""
from __future__ import annotations

import numpy as np

from vehicles import AutomatonParams, advance, control, sampled_control


def run_pair(x1, v_l, v_f, params: AutomatonParams, step_s: float, duration_s: float,
             leader_accel, alpha_t=lambda t: 1.0, guard: bool = True, substeps: int = 1,
             on_step=None, stop_at_rest: bool = True):
    """Simulate; return (smallest x1 - s_n seen at any piece boundary, final x1, v_l, v_f).

    ``leader_accel(t, v_l)`` and ``alpha_t(t)`` give the leader's acceleration (m/s^2) and the
    follower's alpha_T at time t; ``on_step(t, x1, x2, x3)`` is called at every sample.
    """
    h = step_s / substeps
    margin = x1 - params.s_n
    t = 0.0
    for _ in range(int(round(duration_s / step_s))):
        x2, x3 = v_l - v_f, v_l
        if on_step is not None:
            on_step(t, x1, x2, x3)
        if guard:
            u, _, _ = sampled_control(x1, x2, x3, params, alpha_t(t), step_s)
        else:
            u, _ = control(x1, x2, x3, params, alpha_t(t))
        for _ in range(substeps):
            d_l, v_l = advance(v_l, leader_accel(t, v_l), h, params.v_max)
            d_f, v_f = advance(v_f, u, h, params.v_max)
            x1 = x1 + d_l - d_f
            margin = np.minimum(margin, x1 - params.s_n)
            t += h
        if stop_at_rest and np.all((v_l == 0) & (v_f == 0)):
            break
    return margin, x1, v_l, v_f
