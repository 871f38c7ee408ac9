"""PHY reception of IEEE 802.11p frames, vectorised over receivers.

The state machine follows ns-3 3.44 (``phy-entity.cc``, ``ofdm-phy.cc``, ``interference-helper.cc``,
``wifi-phy-state-helper.cc``), read from its source, with its timing:

* a frame below the receiver sensitivity is not seen at all (not even as interference);
* an idle receiver (no frame locked) starts a preamble-detection window of 4 µs; a stronger
  frame arriving inside the window takes it over; at the window end the frame is detected if
  SINR >= ``preamble_snr_db`` and RSSI >= ``preamble_rssi_dbm`` (always, without preamble
  detection) and the receiver locks onto it; frames arriving while a frame is locked (or while
  transmitting) are interference only (half-duplex);
* the SIGNAL field (8 µs after the 32 µs preamble, 3 Mb/s) is judged at its end, the data field
  at the frame's end; each span is cut into chunks of constant interference at the starts and ends
  of the other frames on the air, and every chunk's bits are judged by the error model at that
  chunk's SINR (ns-3 multiplies the same chunk success rates); a failed SIGNAL aborts the reception;
* the medium is busy (CCA) while a frame is locked, and while the energy of frames not locked
  onto reaches the CCA threshold; the MAC sees busy ends through ``tx_end``, ``rx_end``,
  ``cca_end`` and whether the last reception failed (EIFS), like ns-3's ChannelAccessManager.
Propagation delay is neglected (< 1 µs per 300 m).
"""

from __future__ import annotations

import math
from bisect import bisect_left
from operator import attrgetter
from dataclasses import dataclass

import numpy as np

from . import airtime
from .airtime import HEADER_S, PREAMBLE_S, SIGNAL_RATE
from .error_models import error_model_from_config
from .noise import dbm_to_mw, thermal_noise_dbm
from .trace import Kind, Reason, Trace

try:  # SimPy's event priorities (an initialised process runs before timeouts at the same time)
    from simpy.events import NORMAL, URGENT
except ImportError:  # pragma: no cover
    NORMAL, URGENT = 1, 0


class Call:
    """A bare SimPy event that calls ``fn(event)`` when processed: a frame stage or a MAC timer
    without the cost of a process and its generator (same place in the event queue as the
    ``Timeout`` / process ``Initialize`` it stands for)."""

    __slots__ = ("callbacks",)
    _ok = True
    _value = None

    def __init__(self, fn):
        self.callbacks = [fn]


_END_S = attrgetter("end_s")


def call_at(env, delay: float, fn, priority=NORMAL) -> None:
    """Run ``fn(event)`` after ``delay`` s (``env.schedule`` of a :class:`Call`)."""
    if delay < 0:
        raise ValueError(f"Negative delay {delay}")
    env.schedule(Call(fn), priority, delay)


@dataclass(frozen=True)
class PhyParams:
    """Receiver parameters derived from a ``RadioConfig`` (powers in mW where noted)."""

    noise_mw: float
    sensitivity_dbm: float
    preamble_detection: bool
    preamble_snr: float  # linear
    preamble_rssi_dbm: float
    window_s: float
    cca_mw: float
    error_model: object
    rounding: str

    @classmethod
    def from_config(cls, radio) -> "PhyParams":
        cca_dbm = radio.cca_ed_dbm if radio.cca_sensitivity_dbm is None else min(
            radio.cca_sensitivity_dbm, radio.cca_ed_dbm)
        return cls(
            noise_mw=float(dbm_to_mw(thermal_noise_dbm(radio.bandwidth_hz, radio.noise_figure_db))),
            sensitivity_dbm=radio.rx_sensitivity_dbm,
            preamble_detection=radio.preamble_detection,
            preamble_snr=10 ** (radio.preamble_snr_db / 10),
            preamble_rssi_dbm=radio.preamble_rssi_dbm,
            window_s=radio.preamble_detection_window_s,
            cca_mw=float(dbm_to_mw(cca_dbm)),
            error_model=error_model_from_config(radio),
            rounding=radio.symbol_rounding,
        )

    def detected(self, rx_dbm, sinr):
        """Whether the preamble is detected at the end of the detection window."""
        if not self.preamble_detection:
            return np.ones(np.shape(rx_dbm), bool)
        return (np.asarray(sinr) >= self.preamble_snr) & (np.asarray(rx_dbm) >= self.preamble_rssi_dbm)

    def lone_frame_success(self, rx_dbm, psdu_bytes: int, rate: airtime.OfdmRate):
        """Probability that a frame received alone (no interference) at ``rx_dbm`` is decoded."""
        rx_dbm = np.asarray(rx_dbm, dtype=float)
        snr = dbm_to_mw(rx_dbm) / self.noise_mw
        data_s = airtime.data_field_s(psdu_bytes, rate, self.rounding)
        hdr = self.error_model.log_success(snr, SIGNAL_RATE.n_dbps, SIGNAL_RATE)
        pay = self.error_model.log_success(snr, np.floor(data_s * rate.bits_per_s + 1e-6), rate)
        ok = (rx_dbm >= self.sensitivity_dbm) & self.detected(rx_dbm, snr)
        return np.where(ok, np.exp(hdr + pay), 0.0)


@dataclass
class Frame:
    """One PPDU on the air: a WSM from ``sender`` and its receivers (indices, powers)."""

    id: int
    sender: int
    start_s: float
    end_s: float
    rate: airtime.OfdmRate
    wsm: object
    rx_idx: np.ndarray
    rx_dbm: np.ndarray
    rx_mw: np.ndarray
    mw_at: np.ndarray  # dense power per node (mW), 0 where not received
    x_m: float = 0.0  # sender position
    y_m: float = 0.0


class PhyLayer:
    """The PHYs of all nodes as arrays; a frame is four scheduled stages (start, window end, SIGNAL end, end).

    ``mac`` must provide ``pending`` (bool array: node needs its backoff updated before a busy
    start), ``stations`` (each with ``update_backoff()``), ``eifs``, ``tx_ended(node)`` and
    ``received(nodes, frame)``.
    ``busy_window_s`` is the (start, end) over which busy time is accumulated.
    """

    def __init__(self, env, n: int, params: PhyParams, trace: Trace, rng: np.random.Generator,
                 busy_window_s=(0.0, np.inf), ideal: bool = False, reach_m: float = np.inf):
        self.env, self.n, self.p, self.trace, self.rng = env, n, params, trace, rng
        self._near2 = (2.0 * reach_m) ** 2  # frames from senders farther apart share no receiver
        self.ideal = ideal  # disk model: every frame in range is received unless transmitting
        self.mac = None
        self.active: dict[int, Frame] = {}
        self._next_id = 0
        self._airtime_s: dict[tuple, float] = {}
        # links without fading come from the Channel's cache (the same arrays for a sender while the
        # positions stay): their powers in mW, by id(rx dBm array) -> (it, rx indices, mW, dense mW)
        self.links_cached = False
        self._mw: dict[int, tuple] = {}
        f = lambda v: np.full(n, v, dtype=float)  # noqa: E731
        i = lambda v: np.full(n, v, dtype=np.int64)  # noqa: E731
        # MAC view of the medium (ns-3 ChannelAccessManager m_lastTxEnd, m_lastRx, m_lastBusyEnd)
        self.tx_end, self.rx_end, self.cca_end = f(0.0), f(0.0), f(0.0)
        self.rx_ok = np.ones(n, bool)
        # received power of all frames on the air (mW) and their number
        self.total_mw, self.n_on_air = f(0.0), i(0)
        # preamble-detection window
        self.det_frame, self.det_mw = i(-1), f(0.0)
        # frame the receiver is locked onto after preamble detection
        self.lock_frame = i(-1)
        # frames on the air or ended less than the longest airtime ago (interference history)
        self.recent: list[Frame] = []
        self._longest_s = 0.0
        # busy-time accounting inside busy_window_s: TX/RX/CCA intervals (nodes, start, end), TX alone
        self.window = busy_window_s
        self._busy_log: list[tuple] = []
        self.tx_s = f(0.0)

    # -- medium state seen by the MAC --------------------------------------------------------
    def _busy(self, idx, until):
        """Log [now, until) as busy time of nodes ``idx`` (the union is taken by ``busy_ratio``)."""
        self._busy_log.append((idx, self.env.now, until))

    def _notify_mac(self, idx):
        pend = idx[self.mac.pending[idx]]
        if pend.size:
            stations = self.mac.stations
            for i in pend.tolist():
                stations[i].update_backoff()

    def _extend_cca(self, idx, until):
        """CCA busy until ``until`` (array) where that is later than now."""
        keep = until > self.env.now
        if not keep.all():
            idx, until = idx[keep], until[keep]
        if idx.size:
            self._notify_mac(idx)
            self.cca_end[idx] = np.maximum(self.cca_end[idx], until)
            self._busy(idx, until)

    def _near(self, frames, fr: Frame):
        """The frames whose sender is close enough to ``fr``'s to share receivers with it."""
        x, y, near2 = fr.x_m, fr.y_m, self._near2
        return [g for g in frames if (g.x_m - x) ** 2 + (g.y_m - y) ** 2 <= near2]

    def _energy_busy_until(self, idx, fr: Frame):
        """Time until which the energy of the frames on the air at ``idx`` (receivers of ``fr``)
        stays at the CCA level."""
        frames = sorted(self._near(self.active.values(), fr), key=_END_S)
        if len(frames) == 1:  # the energy that reaches the level is that of one frame
            return np.full(idx.size, frames[0].end_s)
        if len(frames) == 2 and not self.ideal:  # the general case below, written out for two frames
            first, second = frames[0].mw_at[idx], frames[1].mw_at[idx]
            return np.where((first + second) - first < self.p.cca_mw, frames[0].end_s, frames[1].end_s)
        ends = np.array([fr.end_s for fr in frames])
        mw = np.stack([fr.mw_at[idx] for fr in frames])  # frames x receivers
        if self.ideal:  # (negative powers mark receivers that cannot hear a frame)
            mw = np.abs(mw)
        after = mw.sum(axis=0) - np.cumsum(mw, axis=0)  # energy left after each end
        return ends[np.argmax(after < self.p.cca_mw, axis=0)]

    def _cca_from_energy(self, idx, fr: Frame):
        """CCA busy while the energy on the air at ``idx`` (receivers of ``fr``) reaches the CCA level."""
        loud = idx[self.total_mw[idx] >= self.p.cca_mw]
        if loud.size and self.active:
            self._extend_cca(loud, self._energy_busy_until(loud, fr))

    # -- SINR over time of a locked frame ------------------------------------------------------
    def _log_success(self, fr: Frame, nodes, t_from: float, t_to: float, rate: airtime.OfdmRate):
        """ln P(the bits of ``fr`` sent in [t_from, t_to) at ``rate`` are correct) at ``nodes``.

        The span is cut into chunks of constant interference at the starts and ends of the
        other frames on the air; each chunk's bits are judged at that chunk's SINR.
        """
        x, y, near2 = fr.x_m, fr.y_m, self._near2
        others = [g for g in self.recent if g.end_s > t_from and g.start_s < t_to and g is not fr
                  and (g.x_m - x) ** 2 + (g.y_m - y) ** 2 <= near2]
        own = fr.mw_at[nodes]
        em, noise = self.p.error_model, self.p.noise_mw
        if not others:
            return em.log_success(own / noise, float(math.floor((t_to - t_from) * rate.bits_per_s + 1e-6)), rate)
        cuts = sorted({t_from, t_to}.union(*((g.start_s, g.end_s) for g in others)))
        cuts = [t for t in cuts if t_from <= t <= t_to]
        if len(cuts) == 2:  # one chunk: every other frame covers the whole span (the general case below)
            interference = others[0].mw_at[nodes]
            for g in others[1:]:
                interference = interference + g.mw_at[nodes]
            return em.log_success(own / (noise + interference),
                                  float(math.floor((t_to - t_from) * rate.bits_per_s + 1e-6)), rate)
        interference = np.zeros((len(cuts) - 1, own.size))
        last = len(cuts) - 1
        for g in others:  # g is on in the chunks [lo, hi): the cuts are sorted
            lo, hi = bisect_left(cuts, g.start_s), min(bisect_left(cuts, g.end_s), last)
            if lo < hi:
                interference[lo:hi] += g.mw_at[nodes]  # (never negative outside the disk model)
        bps = rate.bits_per_s
        nbits = np.array([[math.floor((b - a) * bps + 1e-6)] for a, b in zip(cuts, cuts[1:])], dtype=float)
        return em.log_success(own / (noise + interference), nbits, rate).sum(axis=0)

    def _sinr_db(self, fr: Frame, nodes):
        """SINR of ``fr`` at ``nodes`` now (frame still counted in total_mw), dB."""
        own = fr.mw_at[nodes]
        if self.ideal:
            own = np.abs(own)
        return 10 * np.log10(own / (self.p.noise_mw + np.maximum(self.total_mw[nodes] - own, 0.0)))

    @property
    def _trace_failed(self) -> bool:
        return self.trace.wants(Kind.RX_FAILED)

    def _drop(self, fr: Frame, sel, reason: Reason):
        """Trace rx_failed for the receivers ``sel`` (bool mask or indices into fr.rx_idx)."""
        if self.trace.wants(Kind.RX_FAILED):
            nodes = fr.rx_idx[sel]
            self.trace.events(Kind.RX_FAILED, self.env.now, nodes, fr.wsm.source, fr.wsm.serial,
                              fr.rx_dbm[sel], self._sinr_db(fr, nodes), reason=reason,
                              sender=fr.sender, hops=fr.wsm.hop_count + 1)

    # -- a frame on the air --------------------------------------------------------------------
    def transmit(self, sender: int, wsm, rate: airtime.OfdmRate, psdu_bytes: int, links, position_m=(0.0, 0.0)):
        """Put a frame on the air now; ``links`` = (rx indices, rx dBm) from the Channel."""
        now = self.env.now
        duration = self._airtime_s.get((psdu_bytes, rate.mbps))
        if duration is None:
            duration = float(airtime.ppdu_duration_s(psdu_bytes, rate, self.p.rounding))
            self._airtime_s[psdu_bytes, rate.mbps] = duration
        rx_idx, rx_dbm = links
        hit = self._mw.get(id(rx_dbm)) if self.links_cached else None
        if hit is None or hit[0] is not rx_dbm or hit[1] is not rx_idx:
            mw = dbm_to_mw(rx_dbm)
            mw_at = np.zeros(self.n)
            mw_at[rx_idx] = mw
            if self.links_cached:
                if len(self._mw) >= self.n:  # positions changed (the channel returns new arrays)
                    self._mw.clear()
                self._mw[id(rx_dbm)] = (rx_dbm, rx_idx, mw, mw_at.copy())
        else:
            mw, mw_at = hit[2], hit[3].copy()
        fr = Frame(self._next_id, sender, now, now + duration, rate, wsm, rx_idx, rx_dbm, mw, mw_at,
                   float(position_m[0]), float(position_m[1]))
        self._next_id += 1
        self._abort_at_sender(sender)
        if self.mac.pending[sender]:
            self.mac.stations[sender].update_backoff()
        self.tx_end[sender] = fr.end_s
        self.rx_ok[sender] = True
        self._busy_log.append((sender, now, fr.end_s))
        w0, w1 = self.window
        self.tx_s[sender] += max(0.0, min(fr.end_s, w1) - max(now, w0))
        call_at(self.env, 0, lambda _ev: self._stage_start(fr), URGENT)  # where a process would start
        return fr

    def _abort_at_sender(self, sender: int):
        """A node that starts to transmit drops the frame it was detecting or receiving."""
        for state in (self.det_frame, self.lock_frame):
            other = state[sender]
            if other >= 0:
                ofr = self.active[other]
                self._drop(ofr, ofr.rx_idx == sender, Reason.ABORTED_BY_TX)
                state[sender] = -1
        if self.ideal:  # nor can it hear the frames on the air any more
            for ofr in self.active.values():
                ofr.mw_at[sender] = -abs(ofr.mw_at[sender])

    # stages of a frame on the air, scheduled exactly as the timeouts of a SimPy process would be
    def _stage_start(self, fr: Frame):
        self._start(fr)
        if self.ideal:
            self.env.schedule(Call(lambda _ev: self._end_ideal(fr)), NORMAL, fr.end_s - fr.start_s)
            return
        self.env.schedule(Call(lambda _ev: self._stage_window(fr)), NORMAL, self.p.window_s)

    def _stage_window(self, fr: Frame):
        self._end_window(fr)
        self.env.schedule(Call(lambda _ev: self._stage_signal(fr)), NORMAL, fr.start_s + HEADER_S - self.env.now)

    def _stage_signal(self, fr: Frame):
        self._end_signal(fr)
        self.env.schedule(Call(lambda _ev: self._end(fr)), NORMAL, fr.end_s - self.env.now)

    def _start(self, fr: Frame):
        now = self.env.now
        self.active[fr.id] = fr
        self.recent.append(fr)
        self._longest_s = max(self._longest_s, fr.end_s - fr.start_s)
        r, mw = fr.rx_idx, fr.rx_mw
        self.total_mw[r] += mw
        self.n_on_air[r] += 1
        if self.ideal:
            transmitting = self.tx_end[r] > now
            fr.mw_at[r[transmitting]] *= -1.0  # marks a receiver that cannot hear this frame
            self._extend_cca(r, np.full(r.size, fr.end_s))
            return
        tx = self.tx_end[r] > now
        blocked = tx | (self.lock_frame[r] >= 0)  # transmitting, or busy receiving a locked frame
        det = self.det_frame[r]
        detecting = (det >= 0) & ~blocked
        stronger = detecting & (mw > self.det_mw[r])
        if self._trace_failed:
            for sel, reason in ((tx, Reason.TRANSMITTING), (blocked & ~tx, Reason.BUSY_RECEIVING),
                                (detecting & ~stronger, Reason.BUSY_RECEIVING)):
                if sel.any():
                    self._drop(fr, sel, reason)
        start = ~(blocked | detecting)
        if stronger.any():  # the weaker frame in the window loses it
            if self._trace_failed:
                for fid in np.unique(det[stronger]):
                    ofr = self.active[fid]
                    lost = np.isin(ofr.rx_idx, r[stronger & (det == fid)])
                    self._drop(ofr, lost, Reason.BUSY_RECEIVING)
            start |= stronger
        j = r[start]
        self.det_frame[j], self.det_mw[j] = fr.id, mw[start]
        # energy of a frame not locked onto may keep CCA busy after the current TX / SIGNAL field
        not_rx = blocked & (self.rx_end[r] <= now)
        if not_rx.any():
            self._cca_from_energy(r[not_rx], fr)

    def _end_window(self, fr: Frame):
        mine = self.det_frame[fr.rx_idx] == fr.id
        if not mine.any():
            return
        j = fr.rx_idx[mine]
        self.det_frame[j] = -1
        p = self.p
        total = self.total_mw[j]
        if p.preamble_detection:
            mw = fr.rx_mw[mine]
            ok = ((mw / (p.noise_mw + np.maximum(total - mw, 0.0))) >= p.preamble_snr) & (
                fr.rx_dbm[mine] >= p.preamble_rssi_dbm)
        else:
            ok = np.ones(j.size, bool)
        self.lock_frame[j[ok]] = fr.id
        busy_until = np.where(ok, fr.start_s + HEADER_S, self.env.now)  # locked: CCA busy to the SIGNAL end
        if not ok.all():
            if self._trace_failed:
                self._drop(fr, np.nonzero(mine)[0][~ok], Reason.PREAMBLE_NOT_DETECTED)
            loud = ~ok & (total >= p.cca_mw)  # not detected: busy while the energy lasts
            if loud.any():
                busy_until[loud] = self._energy_busy_until(j[loud], fr)
        self._extend_cca(j, busy_until)

    def _end_signal(self, fr: Frame):
        mine = self.lock_frame[fr.rx_idx] == fr.id
        if not mine.any():
            return
        j = fr.rx_idx[mine]
        log_ok = self._log_success(fr, j, fr.start_s + PREAMBLE_S, fr.start_s + HEADER_S, SIGNAL_RATE)
        ok = self.rng.random(j.size) < np.exp(log_ok)
        if (~ok).any():
            if self._trace_failed:
                self._drop(fr, np.nonzero(mine)[0][~ok], Reason.HEADER_ERROR)
            self.lock_frame[j[~ok]] = -1
            self._cca_from_energy(j[~ok], fr)
        k = j[ok]
        if k.size:
            self._notify_mac(k)
            self.rx_end[k] = fr.end_s
            self.rx_ok[k] = True
            self._busy(k, fr.end_s)

    def _end(self, fr: Frame):
        del self.active[fr.id]
        now = self.env.now
        self.trace.event(Kind.TX_END, now, fr.sender, fr.wsm.source, fr.wsm.serial)
        r = fr.rx_idx
        mine = self.lock_frame[r] == fr.id
        j = r[mine]
        if j.size:
            self.lock_frame[j] = -1
            ok = self.rng.random(j.size) < np.exp(self._log_success(fr, j, fr.start_s + HEADER_S, fr.end_s, fr.rate))
            self.rx_ok[j] = ok if self.mac.eifs else True
            if ok.all():
                self._delivered(fr, mine)
            else:
                if self._trace_failed:
                    self._drop(fr, np.nonzero(mine)[0][~ok], Reason.PAYLOAD_ERROR)
                if ok.any():
                    self._delivered(fr, np.nonzero(mine)[0][ok])
        self._off_air(fr)
        self.recent = [g for g in self.recent if g.end_s > now - self._longest_s]
        self._cca_from_energy(j, fr)
        self.mac.tx_ended(fr.sender)

    def _off_air(self, fr: Frame):
        r = fr.rx_idx
        self.total_mw[r] -= fr.rx_mw
        self.n_on_air[r] -= 1
        self.total_mw[r[self.n_on_air[r] == 0]] = 0.0

    def _end_ideal(self, fr: Frame):
        del self.active[fr.id]
        self.trace.event(Kind.TX_END, self.env.now, fr.sender, fr.wsm.source, fr.wsm.serial)
        self._off_air(fr)
        self.recent.remove(fr)
        heard = fr.mw_at[fr.rx_idx] > 0
        if (~heard).any():
            self._drop(fr, ~heard, Reason.TRANSMITTING)
        self._delivered(fr, np.nonzero(heard)[0])
        self.mac.tx_ended(fr.sender)

    def _delivered(self, fr: Frame, sel):
        nodes = fr.rx_idx[sel]
        if self.trace.wants(Kind.RX_OK):
            self.trace.events(Kind.RX_OK, self.env.now, nodes, fr.wsm.source, fr.wsm.serial, fr.rx_dbm[sel],
                              self._sinr_db(fr, nodes), self.env.now - fr.wsm.generated_s,
                              sender=fr.sender, hops=fr.wsm.hop_count + 1)
        self.mac.received(nodes, fr)

    def busy_ratio(self):
        """(RX + CCA busy, RX + CCA + own TX) share of the busy window per node, up to now."""
        w0, w1 = self.window[0], min(self.window[1], self.env.now)
        busy = np.zeros(self.n)
        log = self._busy_log
        if log:
            parts = [np.atleast_1d(i) if isinstance(i, (int, np.integer)) else i for i, _, _ in log]
            sizes = np.array([p.size for p in parts])
            nodes = np.concatenate(parts)
            start = np.repeat(np.array([t for _, t, _ in log], dtype=float), sizes)
            scalar = np.array([isinstance(u, float) for _, _, u in log])
            end = np.repeat(np.array([u if sc else np.nan for (_, _, u), sc in zip(log, scalar)], dtype=float),
                            sizes)
            if not scalar.all():
                end[np.repeat(~scalar, sizes)] = np.concatenate([u for (_, _, u), sc in zip(log, scalar) if not sc])
            start, end = np.maximum(start, w0), np.minimum(end, w1)
            keep = end > start
            busy = union_length_per_node(nodes[keep], start[keep], end[keep], self.n)
        span = w1 - w0
        return (busy - self.tx_s) / span, busy / span


def union_length_per_node(nodes, start, end, n):
    """Length of the union of the intervals [start, end) of each node (0..n-1)."""
    order = np.lexsort((start, nodes))
    nodes, start, end = nodes[order], start[order], end[order]
    shift = nodes * (float(end.max() - start.min()) + 1.0 if end.size else 0.0)  # keep nodes apart
    a, b = start + shift, end + shift
    covered = np.r_[-np.inf, np.maximum.accumulate(b)[:-1]]
    return np.bincount(nodes, np.maximum(0.0, b - np.maximum(a, covered)), minlength=n)
