"""Formation metrics: how far each follower is from its slot, and the RMS over the formation, over time.

Measured on truth (the snapshot's positions, not what any node believes): the reference
is the leader's true position and its formation heading (``formation.formation_heading``,
the rule the leader's own beacons follow), each follower's slot is placed from it, and the
error is the 3-D distance from the follower to its slot. :class:`FormationMetrics` keeps the
series of one formation; :meth:`FormationMetrics.summary` gives the figures
``imflysim run`` and ``GET /api/swarm/formations`` report (phase B).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from imflysim.swarm.formation import formation_heading
from imflysim.swarm.shapes import slots_to_ned


def slot_errors_m(
    positions_ned_m: np.ndarray,
    leader_index: int,
    leader_velocity_ned_mps,
    leader_yaw_rad: float,
    follower_index: np.ndarray,
    follower_slot_frd_m: np.ndarray,
    heading_rad: float | None = None,
) -> np.ndarray:
    """Each follower's distance from its slot (rows of ``positions_ned_m`` by index), metres; the slots placed with
    ``heading_rad`` (a turning formation's ``FormationHeading``), by default the leader's formation heading."""
    pos = np.asarray(positions_ned_m, dtype=float)
    heading = formation_heading(leader_velocity_ned_mps, leader_yaw_rad) if heading_rad is None else heading_rad
    slots = pos[leader_index] + slots_to_ned(follower_slot_frd_m, heading)
    d = pos[np.asarray(follower_index, dtype=np.int64)] - slots
    return np.sqrt((d * d).sum(axis=1))


@dataclass(frozen=True)
class FormationSummary:
    samples: int
    rms_m: float
    """RMS slot error over followers and samples since ``after_s``."""
    max_rms_m: float
    """The worst sample's RMS over followers."""
    per_follower_rms_m: dict[str, float]
    after_s: float


class FormationMetrics:
    """The slot-error series of one formation."""

    def __init__(self, follower_ids: list[str]):
        self.follower_ids = list(follower_ids)
        self.times_s: list[float] = []
        self.errors_m: list[np.ndarray] = []

    def record(self, time_s: float, errors_m: np.ndarray) -> float:
        """Add one sample (one error per follower, NaN for a follower that is out); returns its RMS."""
        e = np.asarray(errors_m, dtype=float)
        if e.shape != (len(self.follower_ids),):
            raise ValueError(f"{len(self.follower_ids)} followers, {e.shape} errors")
        self.times_s.append(float(time_s))
        self.errors_m.append(e.copy())
        return rms(e)

    def rms_series(self) -> np.ndarray:
        """(samples, 2): time and RMS over the followers."""
        return np.array([(t, rms(e)) for t, e in zip(self.times_s, self.errors_m)]).reshape(-1, 2)

    def summary(self, after_s: float = 0.0) -> FormationSummary:
        keep = [e for t, e in zip(self.times_s, self.errors_m) if t >= after_s]
        if not keep:
            return FormationSummary(0, math.nan, math.nan, {i: math.nan for i in self.follower_ids}, after_s)
        arr = np.array(keep)
        per = {i: rms(arr[:, k]) for k, i in enumerate(self.follower_ids)}
        return FormationSummary(len(keep), rms(arr.ravel()), max(rms(e) for e in keep), per, after_s)


def rms(values: np.ndarray) -> float:
    """Root mean square of the finite values (NaN when there are none)."""
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    return float(np.sqrt(np.mean(v * v))) if len(v) else math.nan
