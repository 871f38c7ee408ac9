"""Receiver noise floor (thermal noise kTB at 290 K plus noise figure) and dBm/mW conversion."""

import math

import numpy as np

BOLTZMANN_J_PER_K = 1.380649e-23
REFERENCE_TEMPERATURE_K = 290.0


def thermal_noise_dbm(bandwidth_hz: float, noise_figure_db: float = 0.0) -> float:
    """Noise power in dBm of a ``bandwidth_hz`` receiver with ``noise_figure_db``.

    10 MHz, NF 7 dB -> -96.98 dBm (ns-3 ``InterferenceHelper::CalculateSnr`` computes the same
    with k = 1.3803e-23, 0.001 dB away).
    """
    ktb_w = BOLTZMANN_J_PER_K * REFERENCE_TEMPERATURE_K * bandwidth_hz
    return 10.0 * math.log10(ktb_w) + 30.0 + noise_figure_db


def dbm_to_mw(dbm):
    """Power in mW of ``dbm`` (scalar or array)."""
    return 10.0 ** (np.asarray(dbm, dtype=float) / 10.0)


def mw_to_dbm(mw):
    """Power in dBm of ``mw`` (scalar or array; 0 mW -> -inf)."""
    with np.errstate(divide="ignore"):
        return 10.0 * np.log10(np.asarray(mw, dtype=float))
