"""Scenario geometry and the statistics definitions of the ns-3 harness."""

import pytest

from netmodel.config import NetworkConfig
from netmodel.scenarios import bin_index, positions_m, run_load, summarize_load


def test_topologies():
    assert positions_m(3, 25.0).tolist() == [[0, 0], [25, 0], [50, 0]]
    assert positions_m(5, 10.0, "lanes4").tolist() == [[0, 0], [10, 4], [20, 8], [30, 12], [40, 0]]
    with pytest.raises(ValueError, match="topology"):
        positions_m(3, 25.0, "ring")


def test_bins_are_left_open_50_m():
    # ns3_80211p_ref.cc BinOf: (0, 50] -> 0, (50, 100] -> 1
    assert bin_index([0.0, 25.0, 50.0, 50.5, 100.0, 101.0]).tolist() == [0, 0, 0, 1, 1, 2]


def test_load_statistics_on_a_small_line():
    cfg = NetworkConfig.from_dict({"profile": "ns3-3.44"})
    runs = [run_load(cfg, 4, 25.0, 1.0, 10.0, 300, seed=s) for s in (1, 2)]
    s = summarize_load(runs, {"phy": "default", "topology": "line", "n": 4, "spacing_m": 25.0}, "0.1-1")
    # ordered pairs summed over the 2 runs, as the harness does: 25 and 50 m (10 per run), 75 m (2)
    assert [(b["bin_lo_m"], b["pairs"]) for b in s.pdr_bins] == [(0.0, 20), (50.0, 4)]
    assert all(b["sent"] == b["pairs"] * 10 for b in s.pdr_bins)
    assert s.pdr_bins[1]["pdr"] == 0.0  # 75 m: -82.9 dBm, below the -82 dBm preamble threshold
    airtime = next(r for r in s.delay if r["metric"].startswith("rx_end_minus_tx_start"))
    assert airtime["mean_us"] == pytest.approx(496.0)
    cbr = s.cbr[0]
    assert cbr["generated"] == cbr["transmitted"] == 80
    # a middle node hears 2-3 neighbours' 496 us frames 10 times per s and sends its own
    assert 0.0 < cbr["cbr_rx_cca_mean_middle_half"] < cbr["cbr_incl_own_tx_mean_middle_half"] < 0.03
    assert cbr["cbr_incl_own_tx_mean_middle_half"] - cbr["cbr_rx_cca_mean_middle_half"] == pytest.approx(
        10 * 496e-6 * (1 - 0.1) / 0.9, rel=0.02)


def test_setup_frozen_freezes_once_and_hands_back():
    import gc

    from netmodel.longrun import setup_frozen

    assert gc.get_freeze_count() == 0
    with setup_frozen():
        frozen = gc.get_freeze_count()
        assert frozen > 0
        with setup_frozen():  # nested: the outer block's freeze stays
            assert gc.get_freeze_count() == frozen
        assert gc.get_freeze_count() == frozen
    assert gc.get_freeze_count() == 0
