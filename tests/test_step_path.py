"""What a one-node step no longer pays (issue 18): a quiet boundary rebuilding the data link's empty result, a
projection of a few points as ≈ 30 numpy calls. Each cut leaves the results bit for bit as they were."""

from __future__ import annotations

import numpy as np
import pytest
from pymap3d.ecef import geodetic2ecef

from datalink_helpers import broadcast, datalink, nodes, spec
from imflysim.datalink.network import DataLink
from imflysim.frames import _ELLIPSOID, LocalFrame


def test_an_ideal_link_with_nothing_sent_builds_no_batch_and_still_delivers_later(monkeypatch):
    members = nodes(("a", "red"), ("b", "red"), ("c", "blue"))
    link = datalink(spec(enabled=False), members)
    built = []
    real_batch = DataLink.batch

    def counting_batch(self, messages):
        built.append(len(messages))
        return real_batch(self, messages)

    monkeypatch.setattr(DataLink, "batch", counting_batch)
    first = link.step(0.1)  # the empty result is made once
    made = len(built)
    for k in range(2, 40):
        quiet = link.step(0.1 * k)
        assert quiet.time_s == pytest.approx(0.1 * k) and link.time_s == quiet.time_s
        assert len(quiet.deliveries) == 0 and len(quiet.drops) == 0
    assert len(built) == made, "a boundary with no message resolved a batch"
    assert quiet.deliveries is first.deliveries
    with pytest.raises(ValueError, match="before the previous step"):
        link.step(1.0)  # a quiet step checks its time like any other
    result = link.step(4.0, [broadcast("a", 3.95)])
    assert sorted((d.sender, d.receiver) for d in result.deliveries) == [("a", "b")]
    assert np.array_equal(link.messages_sent, [1, 0, 0]) and np.array_equal(link.messages_received, [0, 1, 0])


def _ned_numpy(frame, lat, lon, alt):
    """LocalFrame.ned's numpy branch (pymap3d's geodetic2ecef, then the rotation): what the compiled path replaced."""
    x, y, z = geodetic2ecef(lat, lon, alt, _ELLIPSOID)
    x0, y0, z0 = frame._ecef
    dx, dy, dz = x - x0, y - y0, z - z0
    (a, b, c), (d, e, _), (g, h, i) = frame._rows
    return a * dx + b * dy + c * dz, d * dx + e * dy, g * dx + h * dy + i * dz


@pytest.mark.parametrize("origin", [(32.568, 116.785, 25.0), (-45.0, -170.0, 3000.0), (89.9, 0.0, 0.0)])
def test_the_compiled_projection_is_pymap3ds_bit_for_bit(origin):
    frame = LocalFrame(*origin)
    rng = np.random.default_rng(5)
    for n in (1, 2, 7, 100):
        for spread_deg in (1e-6, 1e-3, 0.5, 30.0):
            lat = np.clip(origin[0] + spread_deg * rng.standard_normal(n), -90.0, 90.0)
            lon = origin[1] + spread_deg * rng.standard_normal(n)
            alt = origin[2] + 500.0 * rng.standard_normal(n)
            got, want = frame.ned(lat, lon, alt), _ned_numpy(frame, lat, lon, alt)
            for g, w in zip(got, want):
                assert g.tobytes() == np.asarray(w).tobytes()
    # scalars, lists and broadcasting take the numpy branch, as before
    assert frame.ned(origin[0], origin[1], origin[2]) == _ned_numpy(frame, origin[0], origin[1], origin[2])
    lat = np.full(3, origin[0])
    for g, w in zip(frame.ned(lat, lat * 0 + origin[1], 10.0), _ned_numpy(frame, lat, lat * 0 + origin[1], 10.0)):
        assert np.asarray(g).tobytes() == np.asarray(w).tobytes()
