import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vehicles import (AppMessage, AutomatonParams, Controller, Mode, Received, Sensing, StateReport,
                      VdtParams, advance, control)

P = AutomatonParams()


def report(src, t, x, v, serial=0):
    return StateReport(src, serial, t, x, v)


def delivery(src, t, x, v, serial=0, along="x"):
    """A report delivered at its generation time; along_m is its x_m unless given."""
    return Received(report(src, t, x, v, serial), t, 1, x if along == "x" else along)


def make(**kw):
    return Controller("v3", kw.pop("params", P), kw.pop("vdt", VdtParams()), 0.1, **kw)


def test_knowledge_keeps_newest_and_ignores_old_repeated_and_own():
    c = make()
    assert c.receive(delivery("v1", 1.0, 500, 30))
    assert not c.receive(delivery("v1", 1.0, 501, 31))   # repeated timestamp
    assert not c.receive(delivery("v1", 0.9, 499, 29))   # older
    assert c.receive(delivery("v1", 1.1, 503, 30, 1))    # newer replaces
    assert not c.receive(delivery("v3", 1.2, 0, 0))      # own report
    assert not c.receive(Received(AppMessage("v1", 9, 1.3, 32, "road_safety", b"x"), 1.3, 1))
    assert c.knowledge["v1"].message.t_gen_s == 1.1 and set(c.knowledge) == {"v1"}


def test_stale_knowledge_is_dropped_and_only_vehicles_ahead_count():
    c = make(vdt=VdtParams(staleness_s=0.5))
    c.receive(delivery("v1", 0.0, 400.0, 30.0))
    c.receive(delivery("v2", 0.6, 300.0, 20.0))
    c.receive(delivery("v4", 0.6, 150.0, 25.0))  # behind us
    c.receive(delivery("v5", 0.6, 900.0, 25.0, along=None))  # not on our route: never ahead
    cmd = c.step(Sensing(0.7, 200.0, 25.0, 92.5, -5.0))
    assert set(c.knowledge) == {"v2", "v4", "v5"}  # v1 is 0.7 s old > 0.5 s
    assert cmd.n_ahead == 1
    assert cmd.knowledge_age_s == pytest.approx(0.1)
    assert cmd.v_n == 0.0


def test_ahead_is_decided_on_along_m_not_on_the_senders_x_m():
    c = make()
    # the sender's own x_m frame says 100 m (behind), but along our route it is 50 m ahead
    c.receive(Received(report("v1", 0.0, 100.0, 20.0), 0.0, 2, 250.0))
    c.receive(Received(report("v2", 0.0, 900.0, 20.0), 0.0, 1, 150.0))  # the reverse
    cmd = c.step(Sensing(0.5, 200.0, 20.0))  # v1 extrapolated: 260 m; v2: 160 m
    assert cmd.n_ahead == 1 and cmd.knowledge_age_s == 0.5


def test_command_uses_sensing_as_the_paper_state():
    start = AutomatonParams(c_r=0.1, c_s=0.1, t_d=4.0)  # PARAMETERS.md start values
    c = make(params=start, vdt=VdtParams(enabled=False))
    s = Sensing(0.0, 100.0, 24.0, gap_m=75.0, rel_speed_mps=-4.0)  # x1 = 75 + 5 = 80
    cmd = c.step(s)
    assert (cmd.u_mps2, cmd.mode) == control(80.0, -4.0, 20.0, start)
    assert cmd.mode is Mode.Q2 and cmd.alpha_t == 1.0 and math.isnan(cmd.knowledge_age_s)


def test_alone_it_drives_as_the_leader_towards_its_target_speed():
    c = make(target_speed=lambda t: 33.0 if t < 30 else 18.0)
    assert c.step(Sensing(0.0, 0.0, 30.0)).u_mps2 == pytest.approx(0.3 * 3.0)
    cmd = c.step(Sensing(30.0, 900.0, 33.0))
    assert cmd.mode is Mode.Q1 and cmd.u_mps2 == -3.0  # 0.3*(18-33) saturated
    assert make().step(Sensing(0.0, 0.0, 36.0)).u_mps2 == 0.0  # v_des = v_max


def test_oracle_replaces_knowledge_with_ground_truth():
    c = make()
    c.receive(delivery("v9", 0.0, 900.0, 10.0))
    c.know_truth([report("v1", 5.0, 400.0, 30.0), report("v2", 5.0, 300.0, 20.0),
                  report("v3", 5.0, 200.0, 25.0)])
    assert set(c.knowledge) == {"v1", "v2"}
    cmd = c.step(Sensing(5.0, 200.0, 25.0, 95.0, -5.0))
    assert cmd.n_ahead == 2 and cmd.v_n == pytest.approx(0.2) and cmd.knowledge_age_s == 0.0


def test_alpha_t_moves_with_what_it_knows():
    c = make()
    for k in range(30):
        t = 0.1 * k
        c.know_truth([report("v1", t, 400.0, 30.0), report("v2", t, 300.0, 20.0)])
        cmd = c.step(Sensing(t, 200.0, 35.0, 95.0, -15.0))
    assert cmd.alpha_t > 1.2  # faster than the mean ahead: larger headways


def test_rejects_a_g_too_small_for_alpha_t_max():
    with pytest.raises(ValueError, match="^g = 500"):
        make(vdt=VdtParams(alpha_t_max=4.0))
    with pytest.raises(ValueError, match="step_s"):
        Controller("v1", P, VdtParams(), 0.0)


STOP = AutomatonParams(emergency="stopping")


@settings(max_examples=200, deadline=None)
@given(v_l=st.floats(0, 36), v_f=st.floats(0, 36), extra=st.floats(0, 100),
       accels=st.lists(st.one_of(st.just(-3.0), st.floats(-3, 3)), min_size=1, max_size=8),
       v_other=st.lists(st.floats(0, 36), min_size=1, max_size=8),
       step_s=st.sampled_from([0.1, 0.01]))
def test_controller_keeps_s_n_at_its_own_step(v_l, v_f, extra, accels, v_other, step_s):
    """The hosted controller (VDT on, alpha_T driven by a third vehicle's speed) behind a leader
    with arbitrary bounded accelerations never gets closer than s_n."""
    c = Controller("f", STOP, VdtParams(gamma=4.0, alpha_t_0=0.2), step_s)
    x_f = 0.0
    e = v_f**2 / 6 - v_l**2 / 6 if v_f > v_l else 0.0
    x_l = x_f + STOP.s_n + e + extra  # front-bumper positions: x1 = x_l - x_f >= Delta E
    t, sub = 0.0, 4
    for k in range(int(8.0 / step_s)):
        c.know_truth([report("l", t, x_l, v_l), report("o", t, x_l + 300, v_other[k % len(v_other)])])
        cmd = c.step(Sensing(t, x_f, v_f, x_l - x_f - STOP.length, v_l - v_f))
        d = accels[int(t) % len(accels)]
        for _ in range(sub):
            dl, v_l = advance(v_l, d, step_s / sub, STOP.v_max)
            df, v_f = advance(v_f, cmd.u_mps2, step_s / sub, STOP.v_max)
            x_l, x_f = x_l + dl, x_f + df
            assert x_l - x_f >= STOP.s_n - 1e-6
        t += step_s
