"""Reading the copied ns-3 3.44 reference CSVs (tests/data/ns3) and mapping their settings to keys."""

import csv
from pathlib import Path

DATA = Path(__file__).resolve().parents[1] / "data" / "ns3"

PROPAGATION = {
    "logdistance": {"model": "log-distance"},
    "friis": {"model": "friis"},
    "nakagami_logd2": {"model": "log-distance", "exponent": 2.0, "fading": "nakagami"},
    "nakagami_3logd": {"model": "three-log-distance", "fading": "nakagami"},
}
"""ns-3 harness ``--loss`` names -> ``[network.propagation]`` keys (RESULTS.md, propagation settings)."""


def network_table(loss: str, phy: str, tx_power_dbm: float = 20.0) -> dict:
    """The ``[network]`` table that reproduces one ns-3 reference configuration (NIST error model)."""
    return {
        "profile": "ns3-3.44",
        "radio": {"tx_power_dbm": tx_power_dbm, "preamble_detection": phy == "default", "error_model": "nist"},
        "propagation": dict(PROPAGATION[loss]),
    }


def rows(relative: str) -> list[dict]:
    with open(DATA / relative, newline="") as f:
        return list(csv.DictReader(f))
