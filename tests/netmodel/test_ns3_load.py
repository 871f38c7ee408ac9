"""Agreement with ns-3 3.44, experiment B with the NIST error model (results/B_nist).

N nodes on a line, 10 Hz beacons of 300 B, 10 s, log-distance 20 dBm, both PHY variants:
PDR per 50 m bin within 0.05, mean and p95 delivery delay within 10 %, channel busy ratio
(RX + CCA, middle half of the nodes) within 10 %. The reference pools 5 runs; the model pools
``RUNS`` runs, so that its own sampling noise (start offsets decide which links collide for the
whole run) stays well below the tolerances.

With ``nopd`` at 25 m about 7 % of the frames find the medium busy, so the p95 of the delivery
delay sits on the knee between "sent at once" and "waited for a frame" and a 5-run figure mostly
tells which start offsets clashed: ns-3's own runs 6-35 give 566-657 us in pools of 5 where its
runs 1-5 (the reference) give 912 us. That statistic is compared with 30 ns-3 runs
(tests/data/ns3/B_nist_30runs) and 90 model runs: the model's own pools of 30 runs spread as
widely (seeds 1-30, 31-60, ..., 121-150: 564, 718, 636, 711, 568 us; 90 runs: 654 us).
"""

import pytest

from netmodel.config import NetworkConfig
from netmodel.scenarios import ns3_network_table as network_table
from netmodel.scenarios import run_load, summarize_load

from .ns3_reference import rows

RUNS = 10
CONFIGS = [(phy, sp, n) for phy in ("default", "nopd") for sp in (25.0, 50.0) for n in (20, 50)]


KNEE_RUNS = 90


def reference(name, phy, sp, n, folder="B_nist"):
    return [r for r in rows(f"{folder}/{name}") if r["phy"] == phy and float(r["spacing_m"]) == sp and int(r["n"]) == n]


def overall(delay_rows, metric):
    return next(r for r in delay_rows if r["metric"] == metric and r["bin_lo_m"] == "")


@pytest.fixture(scope="module")
def summaries():
    cache = {}

    def get(phy, sp, n, runs=RUNS):
        if (phy, sp, n, runs) not in cache:
            cfg = NetworkConfig.from_dict(network_table("logdistance", phy))
            done = [run_load(cfg, n, sp, 10.0, 10.0, 300, seed=seed) for seed in range(1, runs + 1)]
            cache[phy, sp, n, runs] = summarize_load(
                done, {"phy": phy, "topology": "line", "n": n, "spacing_m": sp}, "0.1-10")
        return cache[phy, sp, n, runs]

    return get


def ids(c):
    return f"{c[0]}-{c[1]:g}m-N{c[2]}"


@pytest.mark.slow
@pytest.mark.parametrize("config", CONFIGS, ids=ids)
def test_pdr_per_bin(summaries, config):
    ours = {b["bin_lo_m"]: b["pdr"] for b in summaries(*config).pdr_bins}
    ref = {float(r["bin_lo_m"]): float(r["pdr"]) for r in reference("load_pdr_bins.csv", *config)}
    assert ours.keys() == ref.keys()
    worst = max(ref, key=lambda k: abs(ours[k] - ref[k]))
    assert abs(ours[worst] - ref[worst]) <= 0.05, f"bin {worst} m: {ours[worst]:.3f} vs {ref[worst]:.3f}"


@pytest.mark.slow
@pytest.mark.parametrize("config", CONFIGS, ids=ids)
def test_busy_ratio(summaries, config):
    ours = summaries(*config).cbr[0]["cbr_rx_cca_mean_middle_half"]
    ref = float(reference("load_cbr.csv", *config)[0]["cbr_rx_cca_mean_middle_half"])
    assert ours == pytest.approx(ref, rel=0.10)


@pytest.mark.slow
@pytest.mark.parametrize("stat", ["mean_us", "p95_us"])
@pytest.mark.parametrize("config", CONFIGS, ids=ids)
def test_delivery_delay(summaries, config, stat):
    knee = config[:2] == ("nopd", 25.0) and stat == "p95_us"
    ours = overall(summaries(*config, runs=KNEE_RUNS if knee else RUNS).delay, "delay_enqueue_to_rx_end")[stat]
    ref_rows = reference("load_delay.csv", *config, folder="B_nist_30runs" if knee else "B_nist")
    ref = float(overall(ref_rows, "delay_enqueue_to_rx_end")[stat])
    assert ours == pytest.approx(ref, rel=0.10)
