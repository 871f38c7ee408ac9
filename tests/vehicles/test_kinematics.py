import numpy as np
import pytest

from vehicles import advance


@pytest.mark.parametrize("v, a, h, dx, v_end", [
    (10.0, 2.0, 1.0, 11.0, 12.0),              # v h + a h^2 / 2
    (10.0, -5.0, 3.0, 10.0, 0.0),              # stops after 2 s, v^2 / (2|a|), never reverses
    (35.0, 2.0, 1.0, 17.5 + 0.25 + 18.0, 36.0),  # reaches v_cap after 0.5 s, then cruises
    (20.0, 0.0, 0.5, 10.0, 20.0),
    (0.0, -3.0, 1.0, 0.0, 0.0),
])
def test_advance_by_hand(v, a, h, dx, v_end):
    assert advance(v, a, h, 36.0) == (pytest.approx(dx), pytest.approx(v_end))


def test_advance_arrays():
    dx, v = advance(np.array([10.0, 10.0, 35.0]), np.array([2.0, -5.0, 2.0]), 1.0, 36.0)
    np.testing.assert_allclose(dx, [11.0, 7.5, 35.75])
    np.testing.assert_allclose(v, [12.0, 5.0, 36.0])
