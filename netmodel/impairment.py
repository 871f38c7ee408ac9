"""Impairments applied between the network and the application, for delay and loss sweeps.

An extra one-way delay (constant, uniform or exponential, each with mean ``delay_s``) is added to
every delivery that survives the loss model (none, Bernoulli, or Gilbert-Elliott per link).
All randomness comes from the generator handed in: a seeded run is reproducible.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

DELAY_MODELS = ("none", "constant", "uniform", "exponential")
LOSS_MODELS = ("none", "bernoulli", "gilbert_elliott")


def extra_delay_s(model: str, mean_s: float, rng: np.random.Generator) -> float:
    """One extra delay, s: ``constant`` = mean; ``uniform`` on [0, 2 mean]; ``exponential``."""
    if model == "none" or mean_s == 0.0:
        return 0.0
    if model == "constant":
        return mean_s
    if model == "uniform":
        return float(rng.uniform(0.0, 2.0 * mean_s))
    if model == "exponential":
        return float(rng.exponential(mean_s))
    raise ValueError(f"delay model {model!r}: must be one of {', '.join(DELAY_MODELS)}")


@dataclass(frozen=True)
class GilbertElliott:
    """Two-state Markov loss per link, stepped once per message on that link.

    ``p_gb``/``p_bg``: probabilities of going Good->Bad and Bad->Good; ``loss_good``/``loss_bad``:
    loss probabilities in each state. With loss_good = 0 and loss_bad = 1 (Gilbert's model) the
    mean loss is p_gb / (p_gb + p_bg) and the mean burst length 1 / p_bg messages.
    """

    p_gb: float
    p_bg: float
    loss_good: float = 0.0
    loss_bad: float = 1.0

    @classmethod
    def from_mean(cls, loss_rate: float, burst_length: float) -> "GilbertElliott":
        """Gilbert's model with mean loss ``loss_rate`` and mean burst length ``burst_length``."""
        if not burst_length >= 1.0:
            raise ValueError(f"burst_length = {burst_length!r}: must be >= 1 message")
        p_bg = 1.0 / burst_length
        if not 0.0 <= loss_rate < 1.0:
            raise ValueError(f"loss_rate = {loss_rate!r}: must be in [0, 1)")
        p_gb = loss_rate * p_bg / (1.0 - loss_rate)
        if p_gb > 1.0:
            raise ValueError(f"loss_rate = {loss_rate!r} with burst_length = {burst_length!r}: "
                             f"needs loss_rate <= burst_length / (burst_length + 1) = "
                             f"{burst_length / (burst_length + 1):g}")
        return cls(p_gb, p_bg)

    @property
    def mean_loss(self) -> float:
        pi_bad = self.p_gb / (self.p_gb + self.p_bg) if self.p_gb + self.p_bg > 0 else 0.0
        return pi_bad * self.loss_bad + (1.0 - pi_bad) * self.loss_good


class Impairment:
    """Decides, per delivery on a link (source -> receiver), whether it is lost and its extra delay."""

    def __init__(self, rng: np.random.Generator, delay_model: str = "none", delay_s: float = 0.0,
                 loss_model: str = "none", loss_rate: float = 0.0, burst_length: float = 1.0) -> None:
        if delay_model not in DELAY_MODELS:
            raise ValueError(f"delay_model = {delay_model!r}: must be one of {', '.join(DELAY_MODELS)}")
        if loss_model not in LOSS_MODELS:
            raise ValueError(f"loss_model = {loss_model!r}: must be one of {', '.join(LOSS_MODELS)}")
        if not delay_s >= 0.0:
            raise ValueError(f"delay_s = {delay_s!r}: must be >= 0")
        if not 0.0 <= loss_rate < 1.0:
            raise ValueError(f"loss_rate = {loss_rate!r}: must be in [0, 1)")
        self.rng = rng
        self.delay_model, self.delay_s = delay_model, delay_s
        self.loss_model, self.loss_rate = loss_model, loss_rate
        self.gilbert = GilbertElliott.from_mean(loss_rate, burst_length) \
            if loss_model == "gilbert_elliott" else None
        self._bad: dict[tuple[int, int], bool] = {}  # Gilbert-Elliott state per link

    @property
    def active(self) -> bool:
        return self.delay_s > 0.0 and self.delay_model != "none" or \
            self.loss_rate > 0.0 and self.loss_model != "none"

    def lost(self, source: int, receiver: int) -> bool:
        """Whether this delivery on link (source, receiver) is lost."""
        if self.loss_model == "none" or self.loss_rate == 0.0:
            return False
        if self.loss_model == "bernoulli":
            return bool(self.rng.random() < self.loss_rate)
        g, link = self.gilbert, (source, receiver)
        bad = self._bad.get(link)
        if bad is None:  # first message on the link: the stationary distribution
            bad = bool(self.rng.random() < g.p_gb / (g.p_gb + g.p_bg))
        else:
            bad = bool(self.rng.random() < (1.0 - g.p_bg if bad else g.p_gb))
        self._bad[link] = bad
        return bool(self.rng.random() < (g.loss_bad if bad else g.loss_good))

    def delay(self) -> float:
        """One extra delay, s."""
        return extra_delay_s(self.delay_model, self.delay_s, self.rng)
