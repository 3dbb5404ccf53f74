"""Counter-based random numbers: every draw is a hash of who, what and when.

The data link's draws (a packet's error, a link's shadowing) are pure functions of
``(scenario seed, stream, keys…)`` through SplitMix64 (Steele, Lea & Flood 2014, the
finaliser of ``java.util.SplittableRandom``), not the next number of a generator. A
result therefore does not depend on the order in which messages reach the router —
shards in other processes deliver theirs in any order — nor on which process decides
it: the ground link of a node gives the same draws in a shard as in the coordinator.
Keys are 64-bit: a node's key is the CRC-32 of its id, a message's the hash of its
sender's key and its sequence number. Vectorised over numpy ``uint64`` arrays (wrapping
arithmetic) and in plain Python integers for the per-datagram path.
"""

from __future__ import annotations

import math
import zlib

import numpy as np

MASK64 = (1 << 64) - 1
_GOLDEN = 0x9E3779B97F4A7C15
_M1 = 0xBF58476D1CE4E5B9
_M2 = 0x94D049BB133111EB
_U_GOLDEN, _U_M1, _U_M2 = np.uint64(_GOLDEN), np.uint64(_M1), np.uint64(_M2)
_S30, _S27, _S31, _S11 = np.uint64(30), np.uint64(27), np.uint64(31), np.uint64(11)
_TO_UNIT = 2.0**-53
_TO_UNIT_32 = 2.0**-32


def key_of(name: str) -> int:
    """The 64-bit key of a named thing (a node id, a station, a stream)."""
    return zlib.crc32(name.encode())


def mix(x: int) -> int:
    """SplitMix64 of a Python integer."""
    z = (x + _GOLDEN) & MASK64
    z = ((z ^ (z >> 30)) * _M1) & MASK64
    z = ((z ^ (z >> 27)) * _M2) & MASK64
    return z ^ (z >> 31)


def combine(*keys: int) -> int:
    """One key from several (order matters)."""
    h = 0
    for k in keys:
        h = mix(h ^ (k & MASK64))
    return h


def uniform(key: int) -> float:
    """A uniform draw in [0, 1) from a key."""
    return (mix(key) >> 11) * _TO_UNIT


def mix_array(x: np.ndarray) -> np.ndarray:
    """SplitMix64 of a ``uint64`` array (wrapping)."""
    z = x + _U_GOLDEN
    z = (z ^ (z >> _S30)) * _U_M1
    z = (z ^ (z >> _S27)) * _U_M2
    return z ^ (z >> _S31)


def combine_array(base: int, *keys: np.ndarray) -> np.ndarray:
    """:func:`combine` of a scalar base key and arrays of keys, element by element."""
    h = mix_array(np.full(np.shape(keys[0]) if keys else (), base & MASK64, dtype=np.uint64))
    for k in keys:
        h = mix_array(h ^ np.asarray(k, dtype=np.uint64))
    return h


def uniform_array(keys: np.ndarray) -> np.ndarray:
    """Uniform draws in [0, 1), one per key."""
    return (mix_array(keys) >> _S11).astype(np.float64) * _TO_UNIT


def _box_muller(h: np.ndarray) -> np.ndarray:
    """A standard normal from each 64-bit hash: its two 32-bit halves as the two uniforms."""
    u1 = ((h >> np.uint64(32)).astype(np.float64) + 0.5) * _TO_UNIT_32  # (0, 1)
    u2 = (h & np.uint64(0xFFFFFFFF)).astype(np.float64) * _TO_UNIT_32
    return np.sqrt(-2.0 * np.log(u1)) * np.cos(2.0 * math.pi * u2)


def normal_array(keys: np.ndarray) -> np.ndarray:
    """Standard normal draws, one per key (Box–Muller on the two halves of the key's hash)."""
    return _box_muller(mix_array(np.asarray(keys, dtype=np.uint64)))


def normal(key: int) -> float:
    """:func:`normal_array` of one key."""
    h = mix(key)
    u1 = ((h >> 32) + 0.5) * _TO_UNIT_32
    u2 = (h & 0xFFFFFFFF) * _TO_UNIT_32
    return math.sqrt(-2.0 * math.log(u1)) * math.cos(2.0 * math.pi * u2)


def pair_key(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """A symmetric key of two 32-bit keys (a link is the same link both ways)."""
    a = np.asarray(a, dtype=np.uint64)
    b = np.asarray(b, dtype=np.uint64)
    return (np.minimum(a, b) << np.uint64(32)) | np.maximum(a, b)


def knot_normal_array(base: int, link_keys: np.ndarray, knot: np.ndarray) -> np.ndarray:
    """The independent standard normal of each link at integer ``knot`` (keyed by base, link, knot)."""
    link = mix_array(np.asarray(link_keys, dtype=np.uint64) ^ np.uint64(mix(base & MASK64)))
    return _box_muller(mix_array(link ^ np.asarray(knot, dtype=np.int64).astype(np.uint64)))


def blend_knots(z0: np.ndarray, z1: np.ndarray, frac: np.ndarray) -> np.ndarray:
    """Knot values blended with weights ``(1 − a, a)`` normalised to unit variance."""
    w0 = 1.0 - frac
    return (w0 * z0 + frac * z1) / np.sqrt(w0 * w0 + frac * frac)


def correlated_normal_array(base: int, link_keys: np.ndarray, time_s: np.ndarray, correlation_s: float) -> np.ndarray:
    """A standard normal per link that changes smoothly in time: independent draws at knots
    ``correlation_s`` apart (:func:`knot_normal_array`), blended (:func:`blend_knots`), so
    every instant is N(0, 1) and draws a correlation time apart are independent."""
    x = np.asarray(time_s, dtype=float) / correlation_s
    knot = np.floor(x)
    k0 = knot.astype(np.int64)
    return blend_knots(knot_normal_array(base, link_keys, k0), knot_normal_array(base, link_keys, k0 + 1), x - knot)


def correlated_normal(base: int, link: int, time_s: float, correlation_s: float) -> float:
    """:func:`correlated_normal_array` of one link."""
    x = time_s / correlation_s
    knot = math.floor(x)
    a = x - knot
    h = mix((link & MASK64) ^ mix(base & MASK64))
    z0 = normal(h ^ (knot & MASK64))
    z1 = normal(h ^ ((knot + 1) & MASK64))
    return ((1.0 - a) * z0 + a * z1) / math.sqrt((1.0 - a) ** 2 + a * a)
