import numpy as np
import pytest

from netmodel.impairment import GilbertElliott, Impairment


def rng(seed=3):
    return np.random.default_rng(seed)


def test_delay_models_have_the_configured_mean():
    assert Impairment(rng(), "constant", 0.05).delay() == 0.05
    assert Impairment(rng(), "none", 0.05).delay() == 0.0
    for model in ("uniform", "exponential"):
        imp = Impairment(rng(), model, 0.2)
        d = np.array([imp.delay() for _ in range(40_000)])
        assert d.mean() == pytest.approx(0.2, rel=0.02)
        assert d.min() >= 0.0
    u = Impairment(rng(), "uniform", 0.2)
    assert max(u.delay() for _ in range(5000)) <= 0.4


def test_bernoulli_loss_rate():
    imp = Impairment(rng(), loss_model="bernoulli", loss_rate=0.3)
    lost = np.array([imp.lost(0, 1) for _ in range(100_000)])
    assert lost.mean() == pytest.approx(0.3, abs=4 * np.sqrt(0.3 * 0.7 / lost.size))


def bursts(lost):
    """Lengths of the runs of consecutive losses."""
    edges = np.diff(np.concatenate([[0], lost.astype(int), [0]]))
    return np.flatnonzero(edges == -1) - np.flatnonzero(edges == 1)


@pytest.mark.parametrize("loss, burst", [(0.2, 4.0), (0.5, 10.0), (0.05, 1.5)])
def test_gilbert_elliott_gives_the_configured_mean_loss_and_burst_length(loss, burst):
    imp = Impairment(rng(), loss_model="gilbert_elliott", loss_rate=loss, burst_length=burst)
    lost = np.array([imp.lost(0, 1) for _ in range(300_000)])
    assert lost.mean() == pytest.approx(loss, rel=0.05)
    assert bursts(lost).mean() == pytest.approx(burst, rel=0.05)
    # bursty, unlike Bernoulli at the same rate (mean run 1 / (1 - loss))
    assert bursts(lost).mean() > 1.2 / (1 - loss)


def test_gilbert_elliott_links_are_independent_and_seeded():
    a = Impairment(rng(9), loss_model="gilbert_elliott", loss_rate=0.3, burst_length=5)
    b = Impairment(rng(9), loss_model="gilbert_elliott", loss_rate=0.3, burst_length=5)
    seq_a = [a.lost(s, 1) for s in (0, 2) * 500]
    assert seq_a == [b.lost(s, 1) for s in (0, 2) * 500]
    assert set(a._bad) == {(0, 1), (2, 1)}


def test_gilbert_elliott_closed_form():
    g = GilbertElliott.from_mean(0.2, 4.0)
    assert g.p_bg == 0.25 and g.p_gb == pytest.approx(0.0625) and g.mean_loss == pytest.approx(0.2)


@pytest.mark.parametrize("kwargs, needle", [
    (dict(delay_model="gamma"), "delay_model = 'gamma': must be one of none, constant"),
    (dict(delay_s=-1.0), "delay_s = -1.0: must be >= 0"),
    (dict(loss_model="bernoulli", loss_rate=1.0), "loss_rate = 1.0: must be in [0, 1)"),
    (dict(loss_model="gilbert_elliott", loss_rate=0.6, burst_length=1.0), "needs loss_rate <= "),
    (dict(loss_model="gilbert_elliott", loss_rate=0.1, burst_length=0.5), "burst_length = 0.5"),
])
def test_bad_parameters_name_the_field(kwargs, needle):
    with pytest.raises(ValueError) as err:
        Impairment(rng(), **kwargs)
    assert needle in str(err.value)
