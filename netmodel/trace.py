"""Event trace of a simulation: one row per event, accumulated as columns, written as Parquet.

Columns: kind, time_s, node, source, serial, rx_power_dbm, sinr_db, delay_s, reason, sender, hops.
``node`` is where the event happens (the receiver for rx events), ``source`` the WSM's origin,
``sender`` the node that transmitted the copy (the source or a relay), ``hops`` the number of
transmissions the copy has travelled. Missing values are NaN (floats) or -1 (integers);
``reason`` is empty unless the event failed. Network-layer verdicts (``netmodel.messaging``):
forwarded, duplicate_dropped, stale_dropped, budget_dropped, lost (impairment), delivered.
"""

from __future__ import annotations

from enum import IntEnum

import numpy as np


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
    """Why an event failed (rx_failed: the PHY drop reason; queue_drop: the queue's)."""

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
           "sender", "hops")


class Trace:
    """Columnar event log. ``kinds`` limits what is recorded (None: everything)."""

    def __init__(self, kinds=None):
        self.kinds = None if kinds is None else frozenset(Kind(k) for k in kinds)
        self._wanted = [self.kinds is None or k in self.kinds for k in Kind]  # by kind value (no Enum hash)
        # scalar rows (with the number of batches recorded before them, for the recording order)
        # and batches of rows (tuples of columns, scalars broadcast) are kept apart and merged by ``columns``
        self._batches: list[dict] = []
        self._rows: list[tuple] = []

    def wants(self, kind: Kind) -> bool:
        return self._wanted[kind]

    def event(self, kind, time_s, node, source=-1, serial=-1, rx_power_dbm=np.nan, sinr_db=np.nan,
              delay_s=np.nan, reason=Reason.NONE, sender=-1, hops=-1):
        """Record one event (scalars)."""
        if self._wanted[kind]:  # (kind and reason as plain ints: tuples of them leave the GC's watch)
            self._rows.append((int(kind), time_s, node, source, serial, rx_power_dbm, sinr_db, delay_s, int(reason),
                               sender, hops, len(self._batches)))

    def events(self, kind, time_s, node, source, serial, rx_power_dbm=np.nan, sinr_db=np.nan,
               delay_s=np.nan, reason=Reason.NONE, sender=-1, hops=-1):
        """Record one event per element of ``node`` (arrays; scalars are broadcast). ``sinr_db`` may
        be given as powers, a tuple (signal mW, total mW on the air, noise mW) for :func:`sinr_db`,
        converted for all batches at once when the columns are built."""
        if not self._wanted[kind]:
            return
        node = np.asarray(node)
        if node.size == 0:
            return
        self._batches.append((int(kind), time_s, node, source, serial, rx_power_dbm, sinr_db, delay_s, int(reason),
                              sender, hops))  # (in COLUMNS order)

    def columns(self) -> dict[str, np.ndarray]:
        """All recorded events as numpy columns, ordered by time, then by recording order."""
        rows, parts = self._rows, self._batches
        m = len(rows)
        sizes = np.array([np.size(p[2]) for p in parts], dtype=np.int64)  # (node)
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
        (for writing a long run's trace incrementally)."""
        cols = self.columns()
        self._batches = []
        self._rows = []
        return cols

    def to_arrow(self, cols: dict[str, np.ndarray] | None = None):
        """The trace (or ``cols``) as a ``pyarrow.Table``; kind and reason as lower-case names."""
        import pyarrow as pa

        cols = self.columns() if cols is None else cols
        kinds = np.array([k.name.lower() for k in Kind])
        reasons = np.array([r.name.lower() if r else "" for r in Reason])
        data = {c: cols[c] for c in COLUMNS}
        data["kind"] = kinds[cols["kind"]]
        data["reason"] = reasons[cols["reason"]]
        return pa.table(data)

    def write_parquet(self, path) -> None:
        """Write the trace to a Parquet file at ``path``."""
        import pyarrow.parquet as pq

        pq.write_table(self.to_arrow(), path)
