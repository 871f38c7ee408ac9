"""Hand-checkable summary metrics."""
import numpy as np

from cosim.summary import _leader_to_tail, min_ttc_s, reacceleration_s


def test_min_ttc_counts_only_samples_that_close_in():
    gap = np.array([100.0, 50.0, 3.0, np.nan, 12.0])
    rel = np.array([-10.0, -2.0, 1.0, -5.0, -1.0])  # x2 = v_ahead - v
    assert min_ttc_s(gap, rel) == 10.0  # 100/10 = 10 < 50/2 = 25, 12/1 = 12; the NaN gap and x2 > 0 are ignored
    assert min_ttc_s(gap, np.abs(rel)) is None
    assert min_ttc_s(np.array([-1.0]), np.array([-3.0])) == 0.0  # overlapping: no time left


def test_leader_to_tail_reads_the_leaders_wsms_at_the_last_vehicle():
    kind = np.array(["generated", "generated", "delivered", "delivered", "delivered", "delivered"], dtype=object)
    source = np.array([0, 0, 0, 0, 1, 0])
    node = np.array([0, 0, 2, 2, 2, 1])
    delay = np.array([np.nan, np.nan, 0.004, 0.006, 0.001, 0.001])
    hops = np.array([-1, -1, 2, 3, 1, 1])
    out = _leader_to_tail(kind, source, node, delay, hops, leader=0, tail=2)
    assert out["delivered_ratio"] == 1.0 and (out["hops_min"], out["hops_max"], out["hops_mean"]) == (2, 3, 2.5)
    assert np.isclose(out["delay_ms"]["p50"], 5.0) and np.isclose(out["delay_ms"]["max"], 6.0)


def test_reacceleration_ignores_chatter_that_gains_little_speed():
    t = np.arange(6.0)
    u = np.array([-1.0, 0.5, -1.0, 0.5, 0.5, 0.5])
    v = np.array([10.0, 10.2, 10.0, 10.5, 11.0, 11.6])
    assert reacceleration_s(t, u, v, after_s=0.0) == 3.0
