"""The snapshot's per-step status columns as a compiled kernel (numba): what ``Fleet.table`` copies out of a group
that holds every row of its shard in order, each snapshot.

- :func:`status_moving` — the status table's columns that change every step (landed, alive and the battery's
  voltage, current, remaining charge and consumption), as new arrays.

It was a chain of numpy copies, a ``np.stack`` and a ``np.where`` (≈ 10 a snapshot), numpy's fixed per-call cost on a
one-row group (docs/benchmarks.md §17, "The autopilot's per-snapshot cost"). The same values bit for bit
(tests/test_table_kernel.py). The estimate table's columns of an EKF group are the estimate's own arrays
(``estimate_kernel.ekf_estimate`` computes the position deviations with them): no copy, no kernel. Cached on disk
and holding the GIL, as ekf_kernel.py is.
"""

from __future__ import annotations

import numba
import numpy as np

_T = numba.types
_F1, _B1 = _T.float64[::1], _T.boolean[::1]


@numba.njit(_T.Tuple((_B1, _B1, _T.float64[:, ::1]))(_B1, _B1, _F1, _F1, _F1, _F1, _F1), cache=True)
def status_moving(
    landed: np.ndarray,
    alive: np.ndarray,
    voltage_v: np.ndarray,
    current_a: np.ndarray,
    remaining: np.ndarray,
    remaining_override: np.ndarray,
    consumed_mah: np.ndarray,
):
    """New arrays of ``landed``, ``alive`` and the (n, 4) battery column: voltage, current, the remaining charge
    (``remaining_override`` where it is not NaN: a fault injection's pinned value), consumption. One explicit
    signature (the group's own arrays: C-contiguous, writable)."""
    n = landed.shape[0]
    battery = np.empty((n, 4))
    for k in range(n):
        battery[k, 0] = voltage_v[k]
        battery[k, 1] = current_a[k]
        override = remaining_override[k]
        battery[k, 2] = remaining[k] if override != override else override
        battery[k, 3] = consumed_mah[k]
    return landed.copy(), alive.copy(), battery
