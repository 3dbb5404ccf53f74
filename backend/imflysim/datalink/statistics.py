"""Link statistics: per directed link and per endpoint, in the shape of ``GET /api/datalink/links``.

A :class:`LinkTable` keeps, for every link ``src → dst`` that carried traffic: messages
sent and delivered, drops by cause, bytes delivered, the latency of the last
:data:`LATENCY_WINDOW` deliveries (for p50/p95), RSSI and SNR as exponentially weighted
means (weight 1/16 per delivery), the latest distance, and the times of the first and latest
receptions recorded.
Receptions are folded in by a compiled loop (``kernels.fold_receptions``: one pass in recording
order), so a swarm's hundred thousand receptions a second cost a few operations each; a link appears
when it first carries (or loses) a message. :meth:`LinkTable.links` renders rows as JSON-ready dicts
(NaN → ``None``). :class:`LinkCounters` keeps the same figures for one link, updated one
datagram at a time in plain Python (the ground link's per-datagram path).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence

import numpy as np

from imflysim.datalink.kernels import fold_receptions
from imflysim.datalink.messages import DROP_CAUSES

LATENCY_WINDOW = 32
EWMA_WEIGHT = 1.0 / 16.0
_NO_CAUSE = -1


def _json_float(value: float, digits: int) -> float | None:
    value = float(value)
    return None if not np.isfinite(value) else round(value, digits)


def link_row(
    src: str,
    dst: str,
    sent: int,
    delivered: int,
    dropped: Sequence[int],
    latencies_s,
    rssi_dbm: float,
    snr_db: float,
    distance_m: float,
    bytes_delivered: int,
    first_time_s: float,
    last_time_s: float,
) -> dict:
    """One link in the shape of ``GET /api/datalink/links`` (latency percentiles over ``latencies_s``)."""
    window = np.asarray(latencies_s, dtype=float)
    window = window[np.isfinite(window)]
    p50, p95 = (np.percentile(window, [50, 95]) * 1e3) if window.size else (np.nan, np.nan)
    span = last_time_s - first_time_s
    return {
        "src": src,
        "dst": dst,
        "sent": int(sent),
        "delivered": int(delivered),
        "dropped": {c.value: int(n) for c, n in zip(DROP_CAUSES, dropped) if n},
        "latency_ms_p50": _json_float(p50, 3),
        "latency_ms_p95": _json_float(p95, 3),
        "rssi_dbm": _json_float(rssi_dbm, 2),
        "snr_db": _json_float(snr_db, 2),
        "distance_m": _json_float(distance_m, 1),
        "throughput_bps": _json_float(8.0 * bytes_delivered / span if span > 0 else np.nan, 1),
    }


class LinkCounters:
    """The figures of one link, updated one datagram at a time."""

    def __init__(self):
        self.sent = 0
        self.delivered = 0
        self.bytes_delivered = 0
        self.dropped = [0] * len(DROP_CAUSES)
        self.latencies_s: deque[float] = deque(maxlen=LATENCY_WINDOW)
        self.rssi_dbm = float("nan")
        self.snr_db = float("nan")
        self.distance_m = float("nan")
        self.first_time_s = float("inf")
        self.last_time_s = -float("inf")

    def record(
        self,
        time_s: float,
        cause: int,
        size_bytes: int,
        latency_s: float,
        rssi_dbm: float,
        snr_db: float,
        distance_m: float,
    ) -> None:
        self.sent += 1
        self.first_time_s = min(self.first_time_s, time_s)
        self.last_time_s = max(self.last_time_s, time_s)
        self.distance_m = distance_m
        if cause != _NO_CAUSE:
            self.dropped[cause] += 1
            return
        self.delivered += 1
        self.bytes_delivered += size_bytes
        self.latencies_s.append(latency_s)
        if self.rssi_dbm != self.rssi_dbm:  # NaN: the first delivery
            self.rssi_dbm, self.snr_db = rssi_dbm, snr_db
        else:
            self.rssi_dbm += EWMA_WEIGHT * (rssi_dbm - self.rssi_dbm)
            self.snr_db += EWMA_WEIGHT * (snr_db - self.snr_db)

    def row(self, src: str, dst: str) -> dict:
        return link_row(
            src,
            dst,
            self.sent,
            self.delivered,
            self.dropped,
            list(self.latencies_s),
            self.rssi_dbm,
            self.snr_db,
            self.distance_m,
            self.bytes_delivered,
            self.first_time_s,
            self.last_time_s,
        )


DENSE_LINKS = 1 << 22
"""Largest ``endpoints²`` given a dense link → row map (16 MB); more endpoints use a sorted index."""


class LinkTable:
    """Statistics of directed links between ``len(names)`` endpoints (nodes, stations).

    ``record`` folds a step's receptions in at once: one compiled pass over them in recording order
    (``kernels.fold_receptions``: counts and sums add, the latency ring takes the last deliveries, the
    RSSI/SNR means are the per-delivery exponentially weighted means). Rows are appended when a link
    first appears (capacity doubles), found through a dense map (or a sorted index for very many
    endpoints)."""

    _COLUMNS = {
        "keys": (np.int64, 0),
        "sent": (np.int64, 0),
        "delivered": (np.int64, 0),
        "bytes_delivered": (np.int64, 0),
        "latency_count": (np.int64, 0),
        "rssi_dbm": (float, np.nan),
        "snr_db": (float, np.nan),
        "distance_m": (float, np.nan),
        "first_time_s": (float, np.inf),
        "last_time_s": (float, -np.inf),
    }

    def __init__(self, names: Sequence[str]):
        self.names = tuple(names)
        self.size = len(self.names)
        self._count = 0
        self.capacity = 64
        self.keys = np.zeros(self.capacity, dtype=np.int64)
        self.sent = np.zeros(self.capacity, dtype=np.int64)
        self.delivered = np.zeros(self.capacity, dtype=np.int64)
        self.bytes_delivered = np.zeros(self.capacity, dtype=np.int64)
        self.latency_count = np.zeros(self.capacity, dtype=np.int64)
        self.rssi_dbm = np.full(self.capacity, np.nan)
        self.snr_db = np.full(self.capacity, np.nan)
        self.distance_m = np.full(self.capacity, np.nan)
        self.first_time_s = np.full(self.capacity, np.inf)
        self.last_time_s = np.full(self.capacity, -np.inf)
        self.dropped = np.zeros((self.capacity, len(DROP_CAUSES)), dtype=np.int64)
        self.latency_s = np.full((self.capacity, LATENCY_WINDOW), np.nan, dtype=np.float32)
        self._dense = np.full(self.size * self.size, -1, dtype=np.int32) if self.size**2 <= DENSE_LINKS else None
        self._index_keys = np.zeros(0, dtype=np.int64)
        self._index_rows = np.zeros(0, dtype=np.int64)

    def __len__(self) -> int:
        return self._count

    @property
    def count(self) -> int:
        """Links recorded so far."""
        return self._count

    def _ensure(self, rows: int) -> None:
        if rows <= self.capacity:
            return
        capacity = max(rows, 2 * self.capacity)
        for name, (dtype, fill) in self._COLUMNS.items():
            old = getattr(self, name)
            new = np.full(capacity, fill, dtype=dtype)
            new[: self.capacity] = old
            setattr(self, name, new)
        dropped = np.zeros((capacity, len(DROP_CAUSES)), dtype=np.int64)
        dropped[: self.capacity] = self.dropped
        latency = np.full((capacity, LATENCY_WINDOW), np.nan, dtype=np.float32)
        latency[: self.capacity] = self.latency_s
        self.dropped, self.latency_s, self.capacity = dropped, latency, capacity

    def _rows(self, keys: np.ndarray) -> np.ndarray:
        """The row of each link key, new links appended."""
        if self._dense is not None:
            rows = self._dense[keys]
            missing = rows < 0
            if missing.any():
                new = np.unique(keys[missing])
                self._ensure(self._count + len(new))
                self.keys[self._count : self._count + len(new)] = new
                self._dense[new] = np.arange(self._count, self._count + len(new), dtype=np.int32)
                self._count += len(new)
                rows = self._dense[keys]
            return rows.astype(np.int64)
        at = np.searchsorted(self._index_keys, keys)
        found = np.zeros(len(keys), dtype=bool)
        if len(self._index_keys):
            inside = at < len(self._index_keys)
            found[inside] = self._index_keys[at[inside]] == keys[inside]
        if not found.all():
            new = np.unique(keys[~found])
            rows = np.arange(self._count, self._count + len(new))
            self._ensure(self._count + len(new))
            self.keys[rows] = new
            self._count += len(new)
            where = np.searchsorted(self._index_keys, new)
            self._index_keys = np.insert(self._index_keys, where, new)
            self._index_rows = np.insert(self._index_rows, where, rows)
            at = np.searchsorted(self._index_keys, keys)
        return self._index_rows[at]

    def record(
        self,
        src: np.ndarray,
        dst: np.ndarray,
        time_s: np.ndarray,
        cause: np.ndarray,
        size_bytes: np.ndarray,
        latency_s: np.ndarray,
        rssi_dbm: np.ndarray,
        snr_db: np.ndarray,
        distance_m: np.ndarray,
    ) -> None:
        """Record receptions, in time order across calls: ``cause`` −1 = delivered (then latency,
        RSSI and SNR count), else the index of the drop cause. Distances may be NaN (unknown)."""
        if len(src) == 0:
            return
        key = np.asarray(src, dtype=np.int64) * self.size + np.asarray(dst, dtype=np.int64)
        fold_receptions(
            self._rows(key),
            np.asarray(time_s, dtype=float),
            np.asarray(cause, dtype=np.int64),
            np.asarray(size_bytes, dtype=np.int64),
            np.asarray(latency_s, dtype=float),
            np.asarray(rssi_dbm, dtype=float),
            np.asarray(snr_db, dtype=float),
            np.asarray(distance_m, dtype=float),
            EWMA_WEIGHT,
            self.sent,
            self.delivered,
            self.bytes_delivered,
            self.latency_count,
            self.rssi_dbm,
            self.snr_db,
            self.distance_m,
            self.first_time_s,
            self.last_time_s,
            self.dropped,
            self.latency_s,
        )

    def endpoints(self) -> tuple[np.ndarray, np.ndarray]:
        """Source and destination index of each link (row order)."""
        keys = self.keys[: self.count]
        return keys // self.size, keys % self.size

    def links(self, mask: np.ndarray | None = None) -> list[dict]:
        """The links (all, or where ``mask``) as dicts: src, dst, sent, delivered, dropped by cause,
        latency p50/p95 (ms, over the last deliveries), RSSI, SNR, distance, throughput."""
        src, dst = self.endpoints()
        rows = np.flatnonzero(mask) if mask is not None else np.arange(self.count)
        return [
            link_row(
                self.names[src[r]],
                self.names[dst[r]],
                self.sent[r],
                self.delivered[r],
                self.dropped[r],
                self.latency_s[r],
                self.rssi_dbm[r],
                self.snr_db[r],
                self.distance_m[r],
                self.bytes_delivered[r],
                self.first_time_s[r],
                self.last_time_s[r],
            )
            for r in rows
        ]

    def endpoint_summary(self, index: int) -> dict:
        """Totals over an endpoint's outgoing and incoming links."""
        src, dst = self.endpoints()
        n = self.count
        summary = {}
        for name, mask in (("out", src == index), ("in", dst == index)):
            dropped = self.dropped[:n][mask].sum(axis=0)
            summary[name] = {
                "links": int(mask.sum()),
                "sent": int(self.sent[:n][mask].sum()),
                "delivered": int(self.delivered[:n][mask].sum()),
                "dropped": {c.value: int(k) for c, k in zip(DROP_CAUSES, dropped) if k},
            }
        incoming = dst == index
        window = self.latency_s[:n][incoming].ravel()
        window = window[np.isfinite(window)]
        p50, p95 = (np.percentile(window, [50, 95]) * 1e3) if window.size else (np.nan, np.nan)
        summary["in"].update(latency_ms_p50=_json_float(p50, 3), latency_ms_p95=_json_float(p95, 3))
        return summary
