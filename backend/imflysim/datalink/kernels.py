"""The inter-UAV router's compiled per-reception kernels (numba): ``python -m imflysim.datalink.kernels`` compiles them.

The router (:mod:`~imflysim.datalink.network`) decides some fifteen receptions per beacon, a hundred
thousand a second in the benchmark's swarm. In numpy each step of a reception is a pass over a column
and a temporary, and the bookkeeping between the physics (which hearers, which link's shadowing memo,
which transmissions overlap, the statistics fold) is many small passes: profiled, no one of them was
above a sixth of the router's time. These kernels fuse those loops, one pass per reception, and leave
the physics where it is (path loss, antenna patterns, terrain, the error curves' tables and every
random draw stay in numpy, in their own modules), so there is still one implementation of each:

- :func:`hearers`: the nodes in the grid cells about each transmitter (``spatial.SpatialGrid.runs``),
  their offsets and distances, kept if within the hard range, in the order numpy's expansion had
  (cell offset, then message, then member of the cell);
- :func:`shadowing_slots`: the link shadowing memo's lookup (which knot interval each link holds);
- :func:`overlap_power_mw`: the summed power of the other transmissions overlapping each reception
  at its receiver (entries sorted by receiver and start);
- :func:`decide_receptions`: each reception's SINR, whether it survives its uniform draw against the
  frame's PER (the error curve's table, :func:`log_survival`: the one interpolation the curves use)
  and the cause of a loss;
- :func:`fold_receptions`: the link statistics, one reception at a time in recording order (counts,
  drops by cause, the latency ring, the per-delivery exponentially weighted RSSI/SNR means).

Integer and comparison work is exact, so what they return is what the numpy code returned, bit for
bit; the sums of powers and the weighted means are summed in a loop where numpy summed in closed form
or in another order (a difference in the last bits, which no result is pinned to). ``cache=True``:
``make setup`` compiles them once into numba's disk cache (:func:`compile_all`), and every later
process loads them.
"""

from __future__ import annotations

import time

import numba
import numpy as np

from imflysim.datalink.propagation import _LN10_OVER_10  # dbm_to_mw's constant: the same power


@numba.njit(cache=True)
def hearers(
    lo: np.ndarray,
    counts: np.ndarray,
    members: np.ndarray,
    sources: np.ndarray,
    north: np.ndarray,
    east: np.ndarray,
    down: np.ndarray,
    max_range_m: np.ndarray,
    include_self: bool,
):
    """Expand cell runs into hearers: run ``q`` (of ``len(sources)`` per cell offset, offset-major) is
    ``members[lo[q] : lo[q] + counts[q]]``, the nodes in one cell about source ``q % len(sources)``;
    each is kept if within ``max_range_m`` of its source (by row) and not the source itself (unless
    ``include_self``). Returns ``(row, node, dn, de, dd, distance)`` in run order."""
    n_src = sources.shape[0]
    total = 0
    for q in range(lo.shape[0]):
        total += counts[q]
    rows = np.empty(total, dtype=np.int64)
    node = np.empty(total, dtype=np.int64)
    dn = np.empty(total)
    de = np.empty(total)
    dd = np.empty(total)
    distance = np.empty(total)
    m = 0
    for q in range(lo.shape[0]):
        k = q % n_src
        s = sources[k]
        reach_m = max_range_m[k]
        for j in range(lo[q], lo[q] + counts[q]):
            r = members[j]
            if r == s and not include_self:
                continue
            a = north[r] - north[s]
            b = east[r] - east[s]
            c = down[r] - down[s]
            d = np.sqrt(a * a + b * b + c * c)
            if d <= reach_m:
                rows[m] = k
                node[m] = r
                dn[m] = a
                de[m] = b
                dd[m] = c
                distance[m] = d
                m += 1
    return rows[:m], node[:m], dn[:m], de[:m], dd[:m], distance[:m]


@numba.njit(cache=True)
def shadowing_slots(a: np.ndarray, b: np.ndarray, count: int, slot_of_pair: np.ndarray, knot_of_slot: np.ndarray, knot):
    """The memo slot of each link ``a``–``b`` (−1: none yet) and whether the slot holds ``knot``'s interval."""
    n = a.shape[0]
    slot = np.empty(n, dtype=np.int64)
    current = np.empty(n, dtype=np.bool_)
    for i in range(n):
        lo, hi = (a[i], b[i]) if a[i] < b[i] else (b[i], a[i])
        s = slot_of_pair[lo * count + hi]
        slot[i] = s
        current[i] = s >= 0 and knot_of_slot[s] == knot[i]
    return slot, current


@numba.njit(cache=True)
def overlap_power_mw(rx: np.ndarray, start: np.ndarray, end: np.ndarray, level_dbm: np.ndarray) -> np.ndarray:
    """Entries sorted by (receiver, start): for each, the summed power (mW) of the other entries at the
    same receiver that overlap it in time (``level_dbm`` +inf: the receiver's own transmission)."""
    n = rx.shape[0]
    total = np.zeros(n)
    for i in range(n):
        for j in range(i + 1, n):
            if rx[j] != rx[i] or not start[j] < end[i]:
                break
            total[i] += np.exp(level_dbm[j] * _LN10_OVER_10)
            total[j] += np.exp(level_dbm[i] * _LN10_OVER_10)
    return total


@numba.njit(cache=True)
def log_survival(table: np.ndarray, snr_db: float, snr_min_db: float, inv_step: float) -> float:
    """``log(1 − p)`` at ``snr_db`` from an error curve's table on its grid (interpolated in that form)."""
    last = table.shape[0] - 2
    x = min(max((snr_db - snr_min_db) * inv_step, 0.0), last + 1.0)
    i = min(int(x), last)
    lo = table[i]
    return lo + (x - i) * (table[i + 1] - lo)


@numba.njit(cache=True)
def log_survival_array(table: np.ndarray, snr_db: np.ndarray, snr_min_db: float, inv_step: float) -> np.ndarray:
    """:func:`log_survival` of many SNRs."""
    out = np.empty(snr_db.shape[0])
    for i in range(snr_db.shape[0]):
        out[i] = log_survival(table, snr_db[i], snr_min_db, inv_step)
    return out


@numba.njit(cache=True)
def _mw_to_dbm(mw: float) -> float:
    return 10.0 * np.log10(max(mw, 1e-30))


@numba.njit(cache=True)
def decide_receptions(
    rssi_dbm: np.ndarray,
    los_loss_db: np.ndarray,
    thermal_mw: np.ndarray,
    jam_mw: np.ndarray,
    overlap_mw: np.ndarray,
    u: np.ndarray,
    units: np.ndarray,
    blocked: np.ndarray,
    curve: np.ndarray,
    tables: np.ndarray,
    snr_min_db: float,
    inv_step: float,
    causes: np.ndarray,
):
    """Each reception's SINR and fate: lost when its uniform ``u`` falls below the frame's PER
    ``1 − exp(units · log(1 − p(SINR)))`` (or its path is ``blocked``), put down to the first of
    ``causes`` = (thermal noise, terrain, jamming, other transmissions) whose addition brings the PER
    above ``u``; ``cause`` −1: delivered. ``curve`` is each entry's row of ``tables``."""
    snr_cause, los_cause, jam_cause, collision_cause = causes[0], causes[1], causes[2], causes[3]
    n = rssi_dbm.shape[0]
    sinr = np.empty(n)
    cause = np.full(n, -1, dtype=np.int64)
    for i in range(n):
        extra = jam_mw[i] + overlap_mw[i]
        noise_dbm = _mw_to_dbm(thermal_mw[i])
        s = rssi_dbm[i] - noise_dbm if not extra > 0.0 else rssi_dbm[i] - _mw_to_dbm(thermal_mw[i] + extra)
        sinr[i] = s
        table = tables[curve[i]]
        if not (u[i] < -np.expm1(units[i] * log_survival(table, s, snr_min_db, inv_step)) or blocked[i]):
            continue
        clean = rssi_dbm[i] + los_loss_db[i] - noise_dbm
        los = rssi_dbm[i] - noise_dbm
        jammed = rssi_dbm[i] - _mw_to_dbm(thermal_mw[i] + jam_mw[i])
        if u[i] < -np.expm1(units[i] * log_survival(table, clean, snr_min_db, inv_step)):
            cause[i] = snr_cause
        elif blocked[i] or u[i] < -np.expm1(units[i] * log_survival(table, los, snr_min_db, inv_step)):
            cause[i] = los_cause
        elif u[i] < -np.expm1(units[i] * log_survival(table, jammed, snr_min_db, inv_step)):
            cause[i] = jam_cause
        else:
            cause[i] = collision_cause
    return sinr, cause


@numba.njit(cache=True)
def fold_receptions(
    row: np.ndarray,
    time_s: np.ndarray,
    cause: np.ndarray,
    size_bytes: np.ndarray,
    latency_s: np.ndarray,
    rssi_dbm: np.ndarray,
    snr_db: np.ndarray,
    distance_m: np.ndarray,
    weight: float,
    sent: np.ndarray,
    delivered: np.ndarray,
    bytes_delivered: np.ndarray,
    latency_count: np.ndarray,
    rssi_mean: np.ndarray,
    snr_mean: np.ndarray,
    last_distance_m: np.ndarray,
    first_time_s: np.ndarray,
    last_time_s: np.ndarray,
    dropped: np.ndarray,
    latency_ring: np.ndarray,
) -> None:
    """Fold receptions (each with its link's ``row``, in recording order) into the link table's columns."""
    window = latency_ring.shape[1]
    for i in range(row.shape[0]):
        r = row[i]
        sent[r] += 1
        t = time_s[i]
        if t < first_time_s[r]:
            first_time_s[r] = t
        if t > last_time_s[r]:
            last_time_s[r] = t
        if np.isfinite(distance_m[i]):
            last_distance_m[r] = distance_m[i]
        c = cause[i]
        if c >= 0:
            dropped[r, c] += 1
            continue
        delivered[r] += 1
        bytes_delivered[r] += size_bytes[i]
        latency_ring[r, latency_count[r] % window] = latency_s[i]
        latency_count[r] += 1
        if np.isnan(rssi_mean[r]):
            rssi_mean[r] = rssi_dbm[i]
            snr_mean[r] = snr_db[i]
        else:
            rssi_mean[r] += weight * (rssi_dbm[i] - rssi_mean[r])
            snr_mean[r] += weight * (snr_db[i] - snr_mean[r])


def compile_all() -> dict[str, float]:
    """Compile (or load from numba's cache) every kernel on inputs of the router's types; seconds each took."""
    took = {}
    i, f = np.zeros(1, dtype=np.int64), np.zeros(1)
    readonly = np.zeros(3)
    readonly.flags.writeable = False  # an error curve's table (modulation.ErrorCurve)
    calls = {
        "hearers": lambda: hearers(i, i, i, i, f, f, f, np.ones(1), False),
        "shadowing_slots": lambda: shadowing_slots(i, i, 1, np.full(1, -1, dtype=np.int32), i, i),
        "overlap_power_mw": lambda: overlap_power_mw(i, f, f, f),
        "log_survival_array": lambda: log_survival_array(readonly, f, -60.0, 100.0),
        "decide_receptions": lambda: decide_receptions(
            f, f, np.ones(1), f, f, f, f, np.zeros(1, dtype=np.bool_), i, np.zeros((1, 3)), -60.0, 100.0, i
        ),
        "fold_receptions": lambda: fold_receptions(
            i,
            f,
            i,
            i,
            f,
            f,
            f,
            f,
            0.1,
            i.copy(),
            i.copy(),
            i.copy(),
            i.copy(),
            f.copy(),
            f.copy(),
            f.copy(),
            f.copy(),
            f.copy(),
            np.zeros((1, 1), dtype=np.int64),
            np.zeros((1, 1), dtype=np.float32),
        ),  # fmt: skip
    }
    for name, call in calls.items():
        t0 = time.perf_counter()
        call()
        took[name] = time.perf_counter() - t0
    return took


if __name__ == "__main__":
    for kernel, seconds in compile_all().items():
        print(f"{kernel} kernel ready in {seconds:.2f} s")
