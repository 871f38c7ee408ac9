"""The beacon rule of the protocol: node i's times from PCG64 seeded [seed, i], from when it joins."""
import numpy as np
import pytest

from cosim.beacons import BeaconClock, BeaconConfig


def test_the_times_follow_the_stated_rule():
    cfg = BeaconConfig(rate_hz=10.0, jitter_s=0.005)
    clock = BeaconClock(cfg, seed=7, index=3)
    rng = np.random.default_rng([7, 3])
    expected, t = [], float(rng.uniform(0.0, 0.1))
    while t < 5.0:
        expected.append(t)
        t += 0.1 + float(rng.uniform(-0.005, 0.005))
    got = [k * 0.1 + off for k in range(50) for off in clock.offsets(k * 0.1, 0.1)]
    assert got == pytest.approx(expected, abs=1e-12) and clock.serial == len(expected)


def test_a_node_that_joins_late_starts_at_a_phase_after_it_joined():
    clock = BeaconClock(BeaconConfig(rate_hz=10.0), seed=1, index=12, start_s=60.0)
    assert all(not clock.offsets(k * 0.1, 0.1) for k in range(600))  # nothing before it joins
    burst = [len(clock.offsets(60.0 + k * 0.1, 0.1)) for k in range(20)]
    assert sum(burst) == 20 and max(burst) == 1  # one per period, no catching up since t = 0
