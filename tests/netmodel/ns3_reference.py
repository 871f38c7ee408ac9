"""Reading the copied ns-3 3.44 reference CSVs (tests/data/ns3)."""

import csv
from pathlib import Path

DATA = Path(__file__).resolve().parents[1] / "data" / "ns3"


def rows(relative: str) -> list[dict]:
    with open(DATA / relative, newline="") as f:
        return list(csv.DictReader(f))
