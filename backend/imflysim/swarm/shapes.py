"""Formation shapes: where each slot of a formation sits relative to its reference.

A shape is a list of slots in the formation's own frame — forward along the formation's
heading, right, down, metres — with slot 0 at the reference (the leader's place in a
leader–follower formation, the virtual structure's origin in the consensus variant).
The heading rotates the slots into north-east-down (:func:`slots_to_ned`). Spacing is the
distance between neighbouring slots; vertical separation steps every rank behind (or
beside) the leader up by that many metres (a negative value steps down), so vehicles in
one another's wake fly at different heights.

==================  ===========================================================================
shape               slots
==================  ===========================================================================
``diamond``         the leader at the nose, rows of 1, 2, 3 … up to ⌈√n⌉ and back down, on a
                    square lattice turned 45° (neighbours ``spacing`` apart along the diagonals);
                    an incomplete last row takes the lattice places nearest the centre line
                    (14 nodes: 1, 2, 3, 4, 3, 1)
``echelon_right``   each slot back and to the right of the previous at 45° (the paper's diagonal)
``echelon_left``    the mirror image
``line_abreast``    the leader in the middle, the others alternately right and left
``column``          in trail
``v``               the leader at the apex, alternately right and left behind it at 45°
``circle``          evenly on a circle of circumference ``n × spacing``, the leader at its front
``grid``            rows of ⌈√n⌉ behind the leader's row, centred across
``user``            the slots given, heights included (the first is the reference)
==================  ===========================================================================
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from imflysim.schema.swarm import FormationShape


@dataclass(frozen=True)
class Slots:
    """The slots of one shape: ``frd_m`` (n, 3) forward-right-down offsets from the reference,
    and each slot's ``rank`` (0 for the reference; how many rows or steps behind or beside it)."""

    frd_m: np.ndarray
    rank: np.ndarray

    def __post_init__(self):
        self.frd_m.flags.writeable = False
        self.rank.flags.writeable = False

    def __len__(self) -> int:
        return len(self.rank)


def _diamond(count: int, spacing_m: float) -> list[tuple[float, float, int]]:
    pitch = spacing_m / math.sqrt(2.0)
    width = max(1, math.ceil(math.sqrt(count)))
    widths = list(range(1, width + 1)) + list(range(width - 1, 0, -1))
    out: list[tuple[float, float, int]] = []
    for row, w in enumerate(widths):
        k = min(w, count - len(out))
        if k <= 0:
            break
        lattice = [(j - (w - 1) / 2) * 2 * pitch for j in range(w)]
        # an incomplete row takes the lattice places nearest the centre line (the right one of two equals)
        chosen = sorted(sorted(lattice, key=lambda r: (abs(r), -r))[:k])
        out += [(-row * pitch, r, row) for r in chosen]
    return out


def _offsets(shape: FormationShape, count: int, spacing_m: float) -> list[tuple[float, float, int]]:
    """(forward, right, rank) of each slot."""
    s = spacing_m
    d = s / math.sqrt(2.0)
    side = [0] + [1 if k % 2 else -1 for k in range(1, count)]
    rank = [(k + 1) // 2 for k in range(count)]
    match shape:
        case FormationShape.DIAMOND:
            return _diamond(count, s)
        case FormationShape.ECHELON_RIGHT:
            return [(-k * d, k * d, k) for k in range(count)]
        case FormationShape.ECHELON_LEFT:
            return [(-k * d, -k * d, k) for k in range(count)]
        case FormationShape.LINE_ABREAST:
            return [(0.0, side[k] * rank[k] * s, rank[k]) for k in range(count)]
        case FormationShape.COLUMN:
            return [(-k * s, 0.0, k) for k in range(count)]
        case FormationShape.V:
            return [(-rank[k] * d, side[k] * rank[k] * d, rank[k]) for k in range(count)]
        case FormationShape.CIRCLE:
            if count == 1:
                return [(0.0, 0.0, 0)]
            radius = s * count / (2 * math.pi) if count > 2 else s / 2
            out = []
            for k in range(count):
                a = 2 * math.pi * k / count
                out.append((radius * (math.cos(a) - 1.0), radius * math.sin(a), min(k, count - k)))
            return out
        case FormationShape.GRID:
            cols = max(1, math.ceil(math.sqrt(count)))
            out = []
            for k in range(count):
                row, col = divmod(k, cols)
                in_row = min(cols, count - row * cols)
                out.append((-row * s, (col - (in_row - 1) / 2) * s, row))
            # the leader's slot is the reference: shift so that slot 0 is at the origin
            f0, r0, _ = out[0]
            return [(f - f0, r - r0, rank) for f, r, rank in out]
    raise ValueError(f"shape {shape!r} has no generator (user slots are given, not generated)")


def shape_slots(
    shape: FormationShape | str,
    count: int,
    spacing_m: float,
    vertical_separation_m: float = 0.0,
    user_frd_m: list[tuple[float, float, float]] | None = None,
) -> Slots:
    """The ``count`` slots of ``shape``. ``user`` takes ``user_frd_m`` (at least ``count`` slots; the
    first ``count`` are used, and shifted so the first is at the origin)."""
    shape = FormationShape(shape)
    if count < 1:
        raise ValueError(f"a formation needs at least one slot, not {count}")
    if not (spacing_m > 0 and math.isfinite(spacing_m)):
        raise ValueError(f"spacing_m must be positive, not {spacing_m}")
    if not math.isfinite(vertical_separation_m):
        raise ValueError(f"vertical_separation_m must be finite, not {vertical_separation_m}")
    if shape is FormationShape.USER:
        if user_frd_m is None or len(user_frd_m) < count:
            given = 0 if user_frd_m is None else len(user_frd_m)
            raise ValueError(f"a user formation of {count} nodes needs {count} slots, {given} given")
        frd = np.array(user_frd_m[:count], dtype=float).reshape(count, 3)
        frd = frd - frd[0]
        rank = np.rint(np.hypot(frd[:, 0], frd[:, 1]) / spacing_m).astype(np.int64)
        rank[0] = 0
        return Slots(frd, rank)
    rows = _offsets(shape, count, spacing_m)
    rank = np.array([r for _, _, r in rows], dtype=np.int64)
    frd = np.array([(f, r, -k * vertical_separation_m) for (f, r, _), k in zip(rows, rank)], dtype=float)
    return Slots(frd.reshape(count, 3), rank)


def rotation(heading_rad: float) -> np.ndarray:
    """The 3×3 matrix taking forward-right-down offsets to north-east-down at ``heading_rad``."""
    c, s = math.cos(heading_rad), math.sin(heading_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def slots_to_ned(frd_m: np.ndarray, heading_rad: float) -> np.ndarray:
    """Forward-right-down offsets (n, 3) as north-east-down offsets at ``heading_rad``."""
    return np.asarray(frd_m, dtype=float) @ rotation(heading_rad).T
