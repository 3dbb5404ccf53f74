"""Shadowing of the links between nodes, memoised per link and knot.

A link's shadowing is :func:`~imflysim.datalink.randomness.correlated_normal_array`: a
standard normal per unordered pair of nodes that moves smoothly between independent
draws at knots ``correlation_s`` apart. With 10 Hz beacons and 2 s knots a link carries
some forty packets between two knots, so :class:`LinkShadowing` keeps each link's two
knot values (in a table indexed through a dense pair map) and draws them again only when
a packet falls past the knot; the lookup is a compiled pass (``kernels.shadowing_slots``).
The values are the pure function's, whatever was cached.
"""

from __future__ import annotations

import numpy as np

from imflysim.datalink.kernels import shadowing_slots
from imflysim.datalink.randomness import blend_knots, correlated_normal_array, knot_normal_array, pair_key

DENSE_PAIRS = 1 << 22
"""Largest ``nodes²`` given a pair map (16 MB); larger swarms draw without the memo."""


class LinkShadowing:
    """Standard-normal shadowing per link of ``len(node_keys)`` nodes (scale by σ)."""

    def __init__(self, base_key: int, node_keys: np.ndarray, correlation_s: float):
        if not correlation_s > 0:
            raise ValueError(f"a link shadowing memo needs a positive correlation time, not {correlation_s}")
        self.base_key = base_key
        self.node_keys = np.asarray(node_keys, dtype=np.uint64)
        self.correlation_s = float(correlation_s)
        self.count = len(self.node_keys)
        self.memo = self.count**2 <= DENSE_PAIRS
        self._slot = np.full(self.count**2 if self.memo else 0, -1, dtype=np.int32)
        self._knot = np.zeros(0, dtype=np.int64)
        self._first = np.zeros(0)
        self._second = np.zeros(0)
        self._slots = 0

    def __call__(self, a: np.ndarray, b: np.ndarray, time_s: np.ndarray) -> np.ndarray:
        """The shadowing of links ``a``–``b`` (node indices) at ``time_s``."""
        if not self.memo:
            return correlated_normal_array(
                self.base_key, pair_key(self.node_keys[a], self.node_keys[b]), time_s, self.correlation_s
            )
        x = np.asarray(time_s, dtype=float) / self.correlation_s
        knot = np.floor(x)
        frac = x - knot
        knot = knot.astype(np.int64)
        slot, current = shadowing_slots(a, b, self.count, self._slot, self._knot, knot)
        if (slot < 0).any():
            pair = np.minimum(a, b) * self.count + np.maximum(a, b)
            new = np.unique(pair[slot < 0])
            self._grow(self._slots + len(new))
            self._slot[new] = np.arange(self._slots, self._slots + len(new), dtype=np.int32)
            self._slots += len(new)
            slot, current = shadowing_slots(a, b, self.count, self._slot, self._knot, knot)
        stale = np.flatnonzero(~current)
        if stale.size:  # a packet past its link's knot: draw that interval's two knots
            keys = pair_key(self.node_keys[a[stale]], self.node_keys[b[stale]])
            self._first[slot[stale]] = knot_normal_array(self.base_key, keys, knot[stale])
            self._second[slot[stale]] = knot_normal_array(self.base_key, keys, knot[stale] + 1)
            self._knot[slot[stale]] = knot[stale]
        z0, z1 = self._first[slot], self._second[slot]
        if stale.size:
            # a link seen on both sides of a knot in one call keeps one interval: draw the others directly
            clash = np.flatnonzero(self._knot[slot] != knot)
            if clash.size:
                keys = pair_key(self.node_keys[a[clash]], self.node_keys[b[clash]])
                z0[clash] = knot_normal_array(self.base_key, keys, knot[clash])
                z1[clash] = knot_normal_array(self.base_key, keys, knot[clash] + 1)
        return blend_knots(z0, z1, frac)

    def _grow(self, slots: int) -> None:
        if slots <= len(self._knot):
            return
        size = max(slots, 2 * len(self._knot), 1024)
        for name, fill in (("_knot", np.iinfo(np.int64).min), ("_first", 0.0), ("_second", 0.0)):
            old = getattr(self, name)
            new = np.full(size, fill, dtype=old.dtype)
            new[: len(old)] = old
            setattr(self, name, new)
