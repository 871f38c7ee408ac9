"""The automaton run by a sampled controller: a command held for one step of ``step_s`` seconds.

In continuous time the follower brakes the instant it enters Dom(q5). Sampled, it may enter one
step late, after holding an acceleration while the leader brakes: up to |x2|*step of margin lost.
The guard below classifies one step ahead: it predicts the state at the next sample under the
command held and the worst leader (braking at a_max to standstill) and brakes at a_max now
(mode q5) if that state would be closer than Delta E.

Why the worst leader and the end of the step suffice: with M = x1 - Delta E (``"stopping"``),
dM/dt = v_l (1 + d/a_max) - v_f (1 + u/a_max) for x2 <= 0 and dM/dt = x2 for x2 > 0. M is
smallest for d = -a_max at every instant; then x2 only falls, so M rises and then falls over the
step and its minimum is at an end. Braking at a_max keeps M from falling (the paper's invariance
argument), so M >= 0, i.e. x1 >= s_n, holds at all times.
"""
from __future__ import annotations

import numpy as np

from vehicles.automaton import Mode, control
from vehicles.backend import SCALAR, pick
from vehicles.kinematics import advance
from vehicles.params import AutomatonParams
from vehicles.thresholds import emergency_term


def sampled_control(x1, x2, x3, params: AutomatonParams, alpha_t, step_s: float):
    """(u, mode, guarded): :func:`control` with the one-step-ahead safety guard.

    ``guarded`` is True where the guard overrode the automaton's command with -a_max (mode q5).
    """
    u, mode = control(x1, x2, x3, params, alpha_t)
    xp, (x1, x2, x3, u) = pick(x1, x2, x3, u)
    a = params.a_max
    d_lead, v_lead = advance(x3, -a, step_s, params.v_max)
    d_own, v_own = advance(x3 - x2, u, step_s, params.v_max)
    x1_next = x1 + d_lead - d_own
    x2_next = v_lead - v_own
    unsafe = x1_next < params.s_n + emergency_term(x2_next, v_lead, params, xp)
    guarded = unsafe & (u > -a)
    if xp is SCALAR:
        return (-a, Mode.Q5, True) if guarded else (u, mode, False)
    guarded = np.asarray(guarded)
    return (np.where(guarded, -a, u), np.where(guarded, np.int8(Mode.Q5), mode).astype(np.int8),
            guarded)
