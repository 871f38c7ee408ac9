"""The calibrated defaults reproduce the paper's qualitative result under ideal information."""
import pytest

from experiments.ideal_platoon import compare, paper_holds
from vehicles import AutomatonParams, VdtParams


@pytest.mark.parametrize("emergency", ["paper", "stopping"])
def test_defaults_reproduce_the_paper_scenario(emergency):
    res = compare(AutomatonParams(emergency=emergency), VdtParams(), 0.1, 150.0)
    on, off = res["vdt_on"], res["vdt_off"]
    assert on["collision"] == 0 and off["collision"] == 0
    assert on["first_brake_s"] < off["first_brake_s"] - 2.0  # VDT brakes earlier
    assert on["reaccel_s"] < 100.0 < off["reaccel_s"]        # and re-accelerates before 100 s
    assert all(paper_holds(on, off).values())
