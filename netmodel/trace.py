"""Event trace of a simulation: one row per event, accumulated as columns, written as Parquet;
exact counts of every kind of event, recorded or not, and the delays of delivered messages.

Columns: kind, time_s, node, source, serial, rx_power_dbm, sinr_db, delay_s, reason, sender, hops,
psid, msg_class. ``node`` is where the event happens (the receiver for rx events), ``source`` the
WSM's origin, ``sender`` the node that transmitted the copy (the source or a relay), ``hops`` the
number of transmissions the copy has travelled, ``psid`` and ``msg_class`` the WSM's PSID and
message class (a code into ``MESSAGE_CLASSES`` in the numpy columns, the name in Arrow). Missing
values are NaN (floats) or -1 (integers); ``reason`` is empty unless the event failed.
Network-layer verdicts (``netmodel.messaging``): forwarded, duplicate_dropped, stale_dropped,
budget_dropped, lost (impairment), delivered.

Trace levels (``LEVELS``): ``events`` records every row, ``deliveries`` the network-layer kinds
(``DELIVERY_KINDS``), ``summary`` no row at all. At every level ``count`` gives the exact number
of events of a kind (and reason) so far, and ``delivered_delays_s`` the age of every delivered
message (float32: 0.06 µs resolution at 0.5 s, enough for percentiles).
"""

from __future__ import annotations

from enum import IntEnum

import numpy as np

from .wsmp import MESSAGE_CLASSES


class Kind(IntEnum):
    GENERATED = 0
    ENQUEUED = 1
    QUEUE_DROP = 2
    TX_START = 3
    TX_END = 4
    RX_OK = 5
    RX_FAILED = 6
    DELIVERED = 7
    FORWARDED = 8
    DUPLICATE_DROPPED = 9
    STALE_DROPPED = 10
    BUDGET_DROPPED = 11
    LOST = 12


class Reason(IntEnum):
    """Why an event failed (rx_failed: the PHY drop reason; queue_drop: the queue's; own_echo: a
    duplicate that is the node's own message; left: the node left the network)."""

    NONE = 0
    BELOW_SENSITIVITY = 1
    PREAMBLE_NOT_DETECTED = 2
    BUSY_RECEIVING = 3
    TRANSMITTING = 4
    HEADER_ERROR = 5
    PAYLOAD_ERROR = 6
    ABORTED_BY_TX = 7
    QUEUE_FULL = 8
    EXPIRED = 9
    OWN_ECHO = 10
    LEFT = 11


DELIVERY_KINDS = (Kind.GENERATED, Kind.DELIVERED, Kind.LOST, Kind.BUDGET_DROPPED, Kind.STALE_DROPPED,
                  Kind.DUPLICATE_DROPPED, Kind.FORWARDED, Kind.QUEUE_DROP)
"""The network-layer kinds: what the ``deliveries`` level records."""
LEVELS = {"events": None, "deliveries": DELIVERY_KINDS, "summary": ()}
"""Trace level -> the kinds recorded (None: all)."""

_NR = len(Reason)
_DELIVERED = int(Kind.DELIVERED)
_CLASS_CODE = {name: i for i, name in enumerate(MESSAGE_CLASSES)}
_COMPACT_AT = 1 << 16
"""Delays kept as Python values up to this many entries, then compacted into a float32 array."""


def sinr_db(signal_mw, total_mw, noise_mw):
    """SINR (dB) of a signal of ``signal_mw`` among ``total_mw`` on the air (the signal included)."""
    return 10 * np.log10(signal_mw / (noise_mw + np.maximum(total_mw - signal_mw, 0.0)))


def batch_column(values, sizes, dtype):
    """One column of batches of rows (``values[b]`` for batch b of ``sizes[b]`` rows): scalars
    repeated over their batch, arrays as they are, SINRs given as powers (a tuple for
    :func:`sinr_db`) converted to dB."""
    arrays = [isinstance(v, np.ndarray) and v.ndim > 0 for v in values]
    powers = [isinstance(v, tuple) for v in values]
    if not any(arrays) and not any(powers):
        return np.repeat(np.array(values, dtype), sizes)
    col = np.repeat(np.array([0 if a or t else v for v, a, t in zip(values, arrays, powers)], dtype), sizes)
    if any(arrays):
        col[np.repeat(arrays, sizes)] = np.concatenate([v for v, a in zip(values, arrays) if a])
    if any(powers):
        signal, total, noise = zip(*(v for v, t in zip(values, powers) if t))
        col[np.repeat(powers, sizes)] = sinr_db(np.concatenate(signal), np.concatenate(total),
                                                np.repeat(noise, sizes[np.asarray(powers)]))
    return col


_FLOAT = ("time_s", "rx_power_dbm", "sinr_db", "delay_s")
COLUMNS = ("kind", "time_s", "node", "source", "serial", "rx_power_dbm", "sinr_db", "delay_s", "reason",
           "sender", "hops", "psid", "msg_class")


class Trace:
    """Columnar event log. ``kinds`` limits what is recorded (None: everything); every event is
    counted whether recorded or not."""

    def __init__(self, kinds=None):
        self.kinds = None if kinds is None else frozenset(Kind(k) for k in kinds)
        self._wanted = [self.kinds is None or k in self.kinds for k in Kind]  # by kind value (no Enum hash)
        # scalar rows (with the number of batches recorded before them, for the recording order)
        # and batches of rows (tuples of columns, scalars broadcast) are kept apart and merged by ``columns``
        self._batches: list[tuple] = []
        self._rows: list[tuple] = []
        self._n = [0] * (len(Kind) * _NR)  # events per kind x reason
        # delays of delivered messages: single values, (value or array, rows) per batch, compacted chunks
        self._delay_one: list[float] = []
        self._delay_batches: list[tuple] = []
        self._delay_chunks: list[np.ndarray] = []

    @classmethod
    def at_level(cls, level: str) -> "Trace":
        """A trace recording what ``level`` (a key of ``LEVELS``) asks for."""
        if level not in LEVELS:
            raise ValueError(f"trace level = {level!r}: must be one of {', '.join(map(repr, LEVELS))}")
        return cls(kinds=LEVELS[level])

    def wants(self, kind: Kind) -> bool:
        return self._wanted[kind]

    def event(self, kind, time_s, node, wsm, rx_power_dbm=np.nan, sinr_db=np.nan, delay_s=np.nan,
              reason=Reason.NONE, sender=-1, hops=-1):
        """Count one event about ``wsm`` at ``node`` (scalars), and record it if its kind is wanted."""
        self._n[kind * _NR + reason] += 1
        if kind == _DELIVERED:
            self._delay_one.append(delay_s)
            if len(self._delay_one) >= _COMPACT_AT:
                self._compact_delays()
        if self._wanted[kind]:  # (kind and reason as plain ints: tuples of them leave the GC's watch)
            self._rows.append((int(kind), time_s, node, wsm.source, wsm.serial, rx_power_dbm, sinr_db, delay_s,
                               int(reason), sender, hops, wsm.psid, _CLASS_CODE[wsm.message_class],
                               len(self._batches)))

    def events(self, kind, time_s, node, wsm, rx_power_dbm=np.nan, sinr_db=np.nan, delay_s=np.nan,
               reason=Reason.NONE, sender=-1, hops=-1):
        """Count one event per element of ``node`` (an int array; the other arguments are scalars or
        arrays like it), and record them if their kind is wanted. ``sinr_db`` may be given as
        powers, a tuple (signal mW, total mW on the air, noise mW) for :func:`sinr_db`, converted
        for all batches at once when the columns are built."""
        size = node.size
        if not size:
            return
        self._n[kind * _NR + reason] += size
        if kind == _DELIVERED:
            self._delay_batches.append((delay_s, size))
            if len(self._delay_batches) >= _COMPACT_AT:
                self._compact_delays()
        if self._wanted[kind]:
            self._batches.append((int(kind), time_s, node, wsm.source, wsm.serial, rx_power_dbm, sinr_db, delay_s,
                                  int(reason), sender, hops, wsm.psid, _CLASS_CODE[wsm.message_class]))
            # (in COLUMNS order)

    def tally(self, kind, reason, count: int) -> None:
        """Count ``count`` events that are not recorded (the caller skipped building their rows)."""
        self._n[kind * _NR + reason] += count

    def count(self, kind, reason=None) -> int:
        """Events of ``kind`` (with ``reason``, or any) since the trace was made, recorded or not."""
        base = int(kind) * _NR
        if reason is None:
            return sum(self._n[base:base + _NR])
        return self._n[base + int(reason)]

    def counts(self) -> dict[str, int]:
        """Events per kind (lower-case name) since the trace was made, recorded or not."""
        return {k.name.lower(): self.count(k) for k in Kind}

    def _compact_delays(self) -> None:
        """Move the delays gathered as Python values into a float32 chunk."""
        if self._delay_one:
            self._delay_chunks.append(np.array(self._delay_one, dtype=np.float32))
            self._delay_one = []
        if self._delay_batches:
            values, sizes = zip(*self._delay_batches)
            self._delay_chunks.append(batch_column(values, np.array(sizes, dtype=np.int64), np.float32))
            self._delay_batches = []

    def delivered_delays_s(self) -> np.ndarray:
        """The age (s, float32) of every delivered message so far, recorded or not (in no particular
        order)."""
        self._compact_delays()
        if len(self._delay_chunks) != 1:
            self._delay_chunks = [np.concatenate(self._delay_chunks or [np.zeros(0, np.float32)])]
        return self._delay_chunks[0]

    def columns(self) -> dict[str, np.ndarray]:
        """All recorded events as numpy columns, ordered by time, then by recording order."""
        rows, parts = self._rows, self._batches
        m = len(rows)
        sizes = np.array([p[2].size for p in parts], dtype=np.int64)  # (node)
        n = m + int(sizes.sum())
        by_col = list(zip(*rows)) if rows else None
        out = {}
        for i, c in enumerate(COLUMNS):
            dtype = np.float64 if c in _FLOAT else np.int64
            col = np.empty(n, dtype)
            if m:
                col[:m] = np.asarray(by_col[i], dtype)
            if parts:
                col[m:] = batch_column([p[i] for p in parts], sizes, dtype)
            out[c] = col
        # recording order: a row recorded after k batches comes after batch k-1 and before batch k
        seq = np.empty(n, dtype=np.int64)
        if m:
            seq[:m] = 2 * np.asarray(by_col[len(COLUMNS)], dtype=np.int64)
        seq[m:] = 2 * np.repeat(np.arange(len(parts), dtype=np.int64), sizes) + 1
        order = np.lexsort((np.arange(seq.size), seq, out["time_s"]))
        return {c: v[order] for c, v in out.items()}

    def drain(self) -> dict[str, np.ndarray]:
        """The events recorded since the last drain, as :meth:`columns`; they are forgotten here
        (for writing a long run's trace incrementally). Counts and delays are kept."""
        cols = self.columns()
        self._batches = []
        self._rows = []
        return cols

    def to_arrow(self, cols: dict[str, np.ndarray] | None = None):
        """The trace (or ``cols``) as a ``pyarrow.Table``; kind, reason and msg_class as lower-case names."""
        import pyarrow as pa

        cols = self.columns() if cols is None else cols
        kinds = np.array([k.name.lower() for k in Kind])
        reasons = np.array([r.name.lower() if r else "" for r in Reason])
        classes = np.array([*MESSAGE_CLASSES, ""])  # (code -1: the last)
        data = {c: cols[c] for c in COLUMNS}
        data["kind"] = kinds[cols["kind"]]
        data["reason"] = reasons[cols["reason"]]
        data["msg_class"] = classes[cols["msg_class"]]
        return pa.table(data)

    def write_parquet(self, path) -> None:
        """Write the trace to a Parquet file at ``path``."""
        import pyarrow.parquet as pq

        pq.write_table(self.to_arrow(), path)
