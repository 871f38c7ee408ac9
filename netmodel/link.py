"""Single-link expectation: the PDR of a lone sender's frames against distance (no interference).

The same reception rules as the discrete-event PHY (``PhyParams.lone_frame_success``), averaged
over fading draws when the configuration has fading.
"""

from __future__ import annotations

import numpy as np

from . import airtime, frames
from .config import NetworkConfig
from .phy import PhyParams
from .propagation import fading_from_config, path_loss_from_config
from .wsmp import PSID_BSM, header_bytes


def psdu_bytes_for(config: NetworkConfig, payload_bytes: int, psid: int = PSID_BSM) -> int:
    """PSDU octets of a WSM with ``payload_bytes`` under ``config``'s framing."""
    msdu = payload_bytes + (header_bytes(psid, payload_bytes) if config.mac.wsmp_header else 0)
    return frames.psdu_bytes(msdu)


def expected_pdr(config: NetworkConfig, distances_m, payload_bytes: int, rng=None, fading_draws: int = 20000):
    """Probability that a frame of a lone sender is received at each distance (m)."""
    radio = config.radio
    d = np.asarray(distances_m, dtype=float)
    mean_dbm = radio.tx_power_dbm - path_loss_from_config(config.propagation, radio.frequency_hz).loss_db(d)
    params = PhyParams.from_config(radio)
    rate = airtime.rate(radio.data_rate_mbps)
    psdu = psdu_bytes_for(config, payload_bytes)
    fading = fading_from_config(config.propagation)
    if fading is None:
        return params.lone_frame_success(mean_dbm, psdu, rate)
    rng = np.random.default_rng(0) if rng is None else rng
    faded = fading.sample_rx_dbm(rng, np.broadcast_to(mean_dbm, (fading_draws, d.size)), np.broadcast_to(d, (fading_draws, d.size)))
    return params.lone_frame_success(faded, psdu, rate).mean(axis=0)
