"""Neighbour search on a uniform grid: which nodes might hear a transmitter.

Nodes are binned by channel and by horizontal cell (north/east, side ``cell_m``); a
transmitter's candidates are the nodes on its channel in the ``(2·reach + 1)²`` cells
about it. With cells half the largest hard range and ``reach`` 2 the candidates cover
6.25 r² for the π r² that can hear (3 × 3 cells of a whole range: 9 r²). The bins are
one sorted key array with, for swarms that fit (up to :data:`DENSE_CELLS` cells), a dense
table of each cell's first member and count, so a query for many transmitters is a few
vectorised gathers (``searchsorted`` beyond) and a compiled expansion (``kernels.hearers``, which
for the router also keeps only the nodes within range) — no Python loop over nodes.
"""

from __future__ import annotations

import numpy as np

from imflysim.datalink.kernels import hearers

DENSE_CELLS = 1 << 22
"""Largest key space given a dense cell table (32 MB); sparser swarms fall back to ``searchsorted``."""


class SpatialGrid:
    """The nodes of one position update binned by ``(channel, cell)``; nodes with a NaN
    position are left out."""

    def __init__(self, north_m: np.ndarray, east_m: np.ndarray, channel: np.ndarray, cell_m: float, reach: int = 1):
        if not cell_m > 0:
            raise ValueError(f"cell size must be positive, not {cell_m}")
        if reach < 1:
            raise ValueError(f"reach must be at least one cell, not {reach}")
        span = range(-reach, reach + 1)
        self._offsets = np.array([(dx, dy) for dx in span for dy in span], dtype=np.int64)
        self.reach = reach
        valid = np.isfinite(north_m) & np.isfinite(east_m)
        self.cell_m = float(cell_m)
        self.count = len(north_m)
        cx = np.zeros(self.count, dtype=np.int64)
        cy = np.zeros(self.count, dtype=np.int64)
        cx[valid] = np.floor(north_m[valid] / cell_m).astype(np.int64)
        cy[valid] = np.floor(east_m[valid] / cell_m).astype(np.int64)
        self._x0 = int(cx[valid].min()) - reach if valid.any() else 0
        self._y0 = int(cy[valid].min()) - reach if valid.any() else 0
        self._width = (int(cx[valid].max()) - self._x0 + 2 * reach) if valid.any() else 1
        self._height = (int(cy[valid].max()) - self._y0 + 2 * reach) if valid.any() else 1
        self._cx, self._cy = cx, cy
        self._channel = np.asarray(channel, dtype=np.int64)
        keys = self._key(self._channel, cx, cy)
        members = np.flatnonzero(valid)
        order = np.argsort(keys[members], kind="stable")
        self._members = members[order]
        self._sorted_keys = keys[self._members]
        self._valid = valid
        channels = int(self._channel.max()) + 1 if self.count else 1
        space = channels * (self._width + 2 * reach) * (self._height + 2 * reach)
        self._first: np.ndarray | None = None
        self._size: np.ndarray | None = None
        if space <= DENSE_CELLS:
            self._size = np.bincount(self._sorted_keys, minlength=space)
            self._first = np.cumsum(self._size) - self._size

    def _key(self, channel: np.ndarray, cx: np.ndarray, cy: np.ndarray) -> np.ndarray:
        r = self.reach
        return (channel * (self._width + 2 * r) + (cx - self._x0 + r)) * (self._height + 2 * r) + (cy - self._y0 + r)

    def runs(self, sources: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The cells about each source (an array of node indices) as runs of :attr:`members`: ``(first,
        count)`` per (cell offset, source), offset-major; a source without a position has empty runs."""
        ok = self._valid[sources]
        offsets = self._offsets
        cx = self._cx[sources][None, :] + offsets[:, 0:1]
        cy = self._cy[sources][None, :] + offsets[:, 1:2]
        keys = self._key(self._channel[sources][None, :], cx, cy).ravel()
        keys = np.where(np.tile(ok, len(offsets)), keys, 0)  # a source without a position has no cell
        if self._first is not None and self._size is not None:
            lo, counts = self._first[keys], self._size[keys]
        else:
            lo = np.searchsorted(self._sorted_keys, keys, side="left")
            counts = np.searchsorted(self._sorted_keys, keys, side="right") - lo
        return lo, np.where(np.tile(ok, len(offsets)), counts, 0)

    @property
    def members(self) -> np.ndarray:
        """The placed nodes sorted by (channel, cell): what :meth:`runs` index."""
        return self._members

    def candidates(self, sources: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """For each source node (an array of node indices, repeats allowed), the nodes on its
        channel in the cells about it, itself included: ``(row into sources, node)``."""
        sources = np.asarray(sources, dtype=np.int64)
        if sources.size == 0 or self._members.size == 0:
            return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
        lo, counts = self.runs(sources)
        zero = np.zeros(self.count)
        rows, node, *_ = hearers(
            lo, counts, self._members, sources, zero, zero, zero, np.full(sources.size, np.inf), True
        )
        return rows, node
