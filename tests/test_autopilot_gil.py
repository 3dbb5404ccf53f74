"""The outer loops avoid numpy calls that let go of the GIL for a moment (fancy
indexing of 2-D arrays, ``np.interp``): such releases, once per snapshot on the
simulation thread, starve the MAVLink I/O thread. The GIL-keeping replacements must
compute exactly what they replace."""

from __future__ import annotations

import numpy as np
import pytest

from imflysim.autopilot.battery import _CURVE, _SOC, lipo_curve
from imflysim.autopilot.group import Group, _runs


def test_lipo_curve_is_np_interp():
    soc = np.concatenate([np.linspace(-0.2, 1.2, 301), _SOC, np.random.default_rng(3).random(500)])
    assert np.allclose(lipo_curve(soc), np.interp(soc, _SOC, _CURVE), rtol=0, atol=1e-12)


@pytest.mark.parametrize("rows", [[0, 1, 2, 3], [2, 3, 4, 7, 8, 11], [5], [6, 5, 4], [0, 2, 4, 6]])
def test_row_runs_rebuild_fancy_indexing(rows):
    table = np.arange(12 * 21, dtype=float).reshape(12, 21)
    group = Group.__new__(Group)  # gather() needs only the row runs
    group._row_runs = _runs(rows)
    gathered = group.gather(table)
    assert np.array_equal(gathered, table[np.array(rows)])
    gathered[:] = -1  # a copy: the (snapshot's) table is never written through it
    assert table.min() >= 0
