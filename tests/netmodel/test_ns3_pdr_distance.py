"""Agreement with ns-3 3.44, experiment A: PDR of a lone sender against distance (NIST rows).

For every propagation model, tx power and PHY variant of the reference, the model's PDR must be
within 0.05 of ns-3's at every distance, the fine grids included.
"""

from collections import defaultdict

import numpy as np
import pytest

from netmodel.config import NetworkConfig
from netmodel.link import expected_pdr
from netmodel.scenarios import ns3_network_table as network_table
from netmodel.scenarios import run_pdr

from .ns3_reference import rows


def reference_curves():
    curves = defaultdict(list)
    for f in ("A/pdr_vs_distance.csv", "A/pdr_vs_distance_fine.csv"):
        for r in rows(f):
            if r["error_model"] == "nist":
                key = (r["model"], r["phy"], float(r["txpower_dbm"]), f)
                curves[key].append((float(r["distance_m"]), float(r["pdr"])))
    return {k: np.array(sorted(v)) for k, v in curves.items()}


CURVES = reference_curves()


def test_every_nist_configuration_is_covered():
    configs = {(m, p, t) for m, p, t, f in CURVES if f.endswith("distance.csv")}
    assert len(configs) == 4 * 2 * 2
    assert ("logdistance", "nopd", 20.0, "A/pdr_vs_distance_fine.csv") in CURVES


@pytest.mark.parametrize("key", sorted(CURVES), ids=lambda k: f"{k[0]}-{k[1]}-{k[2]:g}dBm-{k[3].split('/')[1][:-4]}")
def test_expected_pdr_matches_ns3(key):
    loss, phy, tx, _ = key
    curve = CURVES[key]
    cfg = NetworkConfig.from_dict(network_table(loss, phy, tx))
    ours = expected_pdr(cfg, curve[:, 0], payload_bytes=300, rng=np.random.default_rng(3))
    worst = np.max(np.abs(ours - curve[:, 1]))
    assert worst <= 0.05, f"max |dPDR| = {worst:.3f} at {curve[np.argmax(np.abs(ours - curve[:, 1])), 0]} m"


@pytest.mark.parametrize("loss, phy, fine", [("logdistance", "nopd", True), ("nakagami_logd2", "default", False)])
def test_discrete_event_pdr_matches_ns3(loss, phy, fine):
    """The SimPy model itself (not only the expectation) reproduces the reference curve."""
    key = (loss, phy, 20.0, "A/pdr_vs_distance_fine.csv" if fine else "A/pdr_vs_distance.csv")
    curve = CURVES[key]
    cfg = NetworkConfig.from_dict(network_table(loss, phy))
    pdr = run_pdr(cfg, curve[:, 0], packets=2000, payload_bytes=300, seed=11) / 2000
    assert np.max(np.abs(pdr - curve[:, 1])) <= 0.05
