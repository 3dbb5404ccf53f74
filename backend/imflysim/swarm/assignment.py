"""Slot assignment: which node takes which slot when a formation forms or changes shape.

Every node of a formation must pick the same assignment without talking, so it is
computed from what all of them know alike: the old slots and the new shape (not from
positions, which each node knows only through its own, lossy view of the data link).
The assignment minimises the sum of squared moves from each node's old slot to its new
one — the Hungarian method (Kuhn 1955, with Jonker–Volgenant's shortest augmenting
paths and potentials: O(n³), vectorised over columns), exact, and deterministic for
the same input. The reference slot (0) stays with the node that holds it: the leader
stays the leader.
"""

from __future__ import annotations

import numpy as np


def min_cost_assignment(cost: np.ndarray) -> np.ndarray:
    """For a square cost matrix, ``col[i]`` for each row ``i`` minimising ``Σ cost[i, col[i]]``."""
    cost = np.asarray(cost, dtype=float)
    n = cost.shape[0]
    if cost.ndim != 2 or cost.shape[1] != n:
        raise ValueError(f"the cost matrix must be square, not {cost.shape}")
    if not np.all(np.isfinite(cost)):
        raise ValueError("the cost matrix has non-finite entries")
    u = np.zeros(n + 1)
    v = np.zeros(n + 1)
    row_of = np.zeros(n + 1, dtype=np.int64)  # row_of[j]: the row (1-based) matched to column j; 0 = free
    way = np.zeros(n + 1, dtype=np.int64)
    for i in range(1, n + 1):
        row_of[0] = i
        j0 = 0
        minv = np.full(n + 1, np.inf)
        used = np.zeros(n + 1, dtype=bool)
        while True:
            used[j0] = True
            i0 = row_of[j0]
            free = ~used
            free[0] = False
            cur = cost[i0 - 1] - u[i0] - v[1:]
            better = free[1:] & (cur < minv[1:])
            minv[1:][better] = cur[better]
            way[1:][better] = j0
            cand = np.where(free[1:], minv[1:], np.inf)
            j1 = int(np.argmin(cand)) + 1
            delta = cand[j1 - 1]
            u[row_of[used]] += delta
            v[used] -= delta
            minv[1:][free[1:]] -= delta
            j0 = j1
            if row_of[j0] == 0:
                break
        while j0:
            j1 = way[j0]
            row_of[j0] = row_of[j1]
            j0 = j1
    col = np.empty(n, dtype=np.int64)
    col[row_of[1:] - 1] = np.arange(n)
    return col


def assign_slots(old_frd_m: np.ndarray, new_frd_m: np.ndarray) -> np.ndarray:
    """``new_slot[k]`` for the node in old slot ``k``: slot 0 keeps slot 0, the others move as little as
    possible in total (squared distances in the formation frame)."""
    old = np.asarray(old_frd_m, dtype=float)
    new = np.asarray(new_frd_m, dtype=float)
    if old.shape != new.shape or old.ndim != 2 or old.shape[1] != 3:
        raise ValueError(f"old and new slots must both be (n, 3), not {old.shape} and {new.shape}")
    n = len(old)
    out = np.zeros(n, dtype=np.int64)
    if n > 1:
        d = old[1:, None, :] - new[None, 1:, :]
        out[1:] = min_cost_assignment((d * d).sum(axis=2)) + 1
    return out
