"""Units and frames: conversions round-trip and agree with rotation matrices."""

import math
import pickle

import numpy as np
import pymap3d
import pytest

import wgs84
from imflysim import frames

ORIGIN = (32.568, 116.785, 25.0)


@pytest.mark.parametrize("ned", [(0, 0, 0), (1000.0, -250.0, -120.0), (-4000.0, 3000.0, 50.0)])
def test_ned_geodetic_round_trip(ned):
    lat, lon, alt = frames.ned_to_geodetic(*ned, *ORIGIN)
    back = frames.geodetic_to_ned(lat, lon, alt, *ORIGIN)
    assert np.allclose(back, ned, atol=1e-6)


def test_enu_is_ned_reordered():
    lat, lon, alt = frames.ned_to_geodetic(100.0, 200.0, -30.0, *ORIGIN)
    e, n, u = frames.geodetic_to_enu(lat, lon, alt, *ORIGIN)
    assert (e, n, u) == pytest.approx((200.0, 100.0, 30.0), abs=1e-6)
    lat2, lon2, alt2 = frames.enu_to_geodetic(e, n, u, *ORIGIN)
    assert (lat2, lon2) == pytest.approx((lat, lon), abs=1e-10)
    assert alt2 == pytest.approx(alt, abs=1e-6)


def test_unit_constants():
    assert 1000 * frames.FT_TO_M == pytest.approx(304.8)
    assert 100 * frames.KT_TO_MPS == pytest.approx(51.4444, rel=1e-5)
    assert frames.M_TO_FT * frames.FT_TO_M == pytest.approx(1.0)


def _rot(q):
    w, x, y, z = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def _euler_matrix(roll, pitch, yaw):
    cr, sr, cp, sp = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    return rz @ ry @ rx


ANGLES = [(0.0, 0.0, 0.0), (0.3, -0.2, 1.0), (-1.2, 0.7, -2.5), (0.05, 1.4, 3.0)]


@pytest.mark.parametrize("rpy", ANGLES)
def test_euler_quat_round_trip_and_matrix(rpy):
    q = frames.euler_to_quat(*rpy)
    assert np.linalg.norm(q) == pytest.approx(1.0)
    assert np.allclose(_rot(q), _euler_matrix(*rpy), atol=1e-12)
    assert frames.quat_to_euler(*q) == pytest.approx(rpy, abs=1e-9)


def test_euler_to_quat_works_on_arrays_as_on_scalars():
    rpy = np.array(ANGLES)
    q = np.stack(frames.euler_to_quat(rpy[:, 0], rpy[:, 1], rpy[:, 2]), axis=1)
    assert np.allclose(q, [frames.euler_to_quat(*a) for a in ANGLES], atol=1e-15)


@pytest.mark.parametrize("rpy", ANGLES)
def test_quat_ned_to_enu_matches_frame_change(rpy):
    q_ned = frames.euler_to_quat(*rpy)
    ned_to_enu = np.array([[0, 1, 0], [1, 0, 0], [0, 0, -1]])
    flu_to_frd = np.diag([1, -1, -1])
    expected = ned_to_enu @ _rot(q_ned) @ flu_to_frd
    assert np.allclose(_rot(frames.quat_ned_to_enu(*q_ned)), expected, atol=1e-12)


def test_nose_north_level_points_along_enu_y():
    q = frames.quat_ned_to_enu(*frames.euler_to_quat(0.0, 0.0, 0.0))
    nose_enu = _rot(q) @ np.array([1.0, 0, 0])
    assert np.allclose(nose_enu, [0, 1, 0], atol=1e-12)


def test_wraps():
    assert frames.wrap_pi(3 * math.pi / 2) == pytest.approx(-math.pi / 2)


# -- the one projection: LocalFrame and FrameChange ---------------------------------------
ZURICH = frames.LocalFrame(47.397742, 8.545594, 488.0)  # PX4 SITL's home


def test_local_frame_is_the_wgs84_tangent_plane_of_an_independent_implementation():
    for ned in [(0.0, 0.0, 0.0), (200.0, 565.685, -20.0), (-3000.0, 8000.0, 150.0), (40_000.0, -25_000.0, -900.0)]:
        lat, lon, alt = wgs84.ned_to_geodetic(*ned, ZURICH.origin)
        assert np.allclose(ZURICH.ned(lat, lon, alt), ned, atol=1e-6), ned
        lat2, lon2, alt2 = ZURICH.geodetic(*ned)
        assert abs(lat2 - lat) < 1e-10 and abs(lon2 - lon) < 1e-10 and abs(alt2 - alt) < 1e-6, ned  # 1e-10° ≈ 11 µm


def test_local_frame_round_trips_arrays_and_matches_pymap3d():
    rng = np.random.default_rng(7)
    ned = rng.uniform(-5000.0, 5000.0, (500, 3))
    lat, lon, alt = ZURICH.geodetic(ned[:, 0], ned[:, 1], ned[:, 2])
    assert np.allclose(np.stack(ZURICH.ned(lat, lon, alt), axis=1), ned, rtol=0, atol=1e-6)
    ref = pymap3d.geodetic2ned(lat, lon, alt, *ZURICH.origin, ell=pymap3d.Ellipsoid.from_name("wgs84"))
    assert np.allclose(np.stack(ref, axis=1), ned, rtol=0, atol=1e-6)
    one = ZURICH.ned(float(lat[3]), float(lon[3]), float(alt[3]))  # scalars as arrays
    assert np.allclose(one, ned[3], rtol=0, atol=1e-6)


def test_down_is_along_the_origins_vertical():
    # a point at the origin's altitude 600 m east lies d²/2N below the plane (N: prime-vertical radius)
    lat, lon, alt = wgs84.ned_to_geodetic(0.0, 600.0, 0.0, ZURICH.origin)
    n, e, d = ZURICH.ned(lat, lon, ZURICH.alt_m)
    assert abs(e - 600.0) < 1e-3 and d == pytest.approx(600.0**2 / (2 * 6_389_000), rel=0.01)


def test_frame_change_is_exact_and_inverts():
    home = frames.LocalFrame(47.3999903, 8.5402954, 488.0)
    there = home.geodetic(200.0, 565.685, -20.0)
    to_ref = home.change_to(ZURICH)
    assert np.allclose(to_ref.apply(200.0, 565.685, -20.0), ZURICH.ned(*there), rtol=0, atol=1e-6)
    back = ZURICH.change_to(home)
    assert np.allclose(back.apply(*to_ref.apply(200.0, 565.685, -20.0)), (200.0, 565.685, -20.0), rtol=0, atol=1e-6)
    v = to_ref.rotate(3.0, 4.0, 12.0)
    assert math.hypot(*v) == pytest.approx(13.0, abs=1e-12)
    assert np.allclose(ZURICH.change_to(ZURICH).apply(1.0, 2.0, 3.0), (1.0, 2.0, 3.0), rtol=0, atol=1e-9)


def test_module_functions_are_the_local_frame():
    lat, lon, alt = ZURICH.geodetic(120.0, -340.0, -35.0)
    assert frames.geodetic_to_ned(lat, lon, alt, *ZURICH.origin) == pytest.approx(ZURICH.ned(lat, lon, alt), abs=1e-12)
    assert frames.geodetic_to_enu(lat, lon, alt, *ZURICH.origin) == pytest.approx((-340.0, 120.0, 35.0), abs=1e-6)


def test_a_local_frame_pickles_as_its_origin_and_refuses_bad_origins():
    data = pickle.dumps(ZURICH)
    back = pickle.loads(data)
    assert back == ZURICH and len(data) < 120
    assert back.ned(*ZURICH.geodetic(10.0, 20.0, 30.0)) == pytest.approx((10.0, 20.0, 30.0), abs=1e-6)
    with pytest.raises(ValueError, match="lat_deg = nan is not a finite number"):
        frames.LocalFrame(math.nan, 8.0, 400.0)
    with pytest.raises(ValueError, match="lat_deg = 95.0 is outside -90..90"):
        frames.LocalFrame(95.0, 8.0, 400.0)
    with pytest.raises(ValueError, match="alt_m = 'high' is not a finite number"):
        frames.LocalFrame(47.0, 8.0, "high")


def test_surface_distance_is_the_distance_along_the_earth_not_the_tangent_plane():
    """PX4's distance checks (MIS_DIST_1WP) mean the distance along the Earth; far from the
    origin the tangent plane's horizontal offset falls far short of it (11,000 km → 6,200 km)."""
    import math

    from imflysim import frames

    def haversine_m(la1, lo1, la2, lo2, radius_m=6371008.8):
        la1, lo1, la2, lo2 = map(math.radians, (la1, lo1, la2, lo2))
        a = math.sin((la2 - la1) / 2) ** 2 + math.cos(la1) * math.cos(la2) * math.sin((lo2 - lo1) / 2) ** 2
        return 2 * radius_m * math.asin(math.sqrt(a))

    for a, b in [((32.568, 116.785), (-40.0, 40.0)), ((47.0, 8.0), (47.01, 8.02)), ((0.0, 0.0), (0.0, 90.0))]:
        assert frames.surface_distance_m(*a, *b) == pytest.approx(haversine_m(*a, *b), rel=0.005)
    n, e, _ = frames.LocalFrame(32.568, 116.785, 25.0).ned(-40.0, 40.0, 25.0)
    assert math.hypot(n, e) < 0.6 * frames.surface_distance_m(32.568, 116.785, -40.0, 40.0)


def test_ecef_to_geodetic_is_pymap3ds_bit_for_bit_everywhere():
    """frames.ecef_to_geodetic (LocalFrame.geodetic's inverse, without pymap3d's masked copies) gives pymap3d's
    ecef2geodetic values exactly: 20,000 points over every latitude and altitudes from −500 m to 30 km, the poles
    and the equator, points on the axis and the Earth's centre, arrays and scalars."""
    ell = pymap3d.Ellipsoid.from_name("wgs84")
    rng = np.random.default_rng(7)
    lat = np.concatenate([rng.uniform(-90, 90, 20_000), [90.0, -90.0, 0.0, 89.99999999, -89.99999999]])
    lon = np.concatenate([rng.uniform(-180, 180, 20_000), [0.0, 45.0, -180.0, 10.0, 170.0]])
    alt = np.concatenate([rng.uniform(-500, 30_000, 20_000), [0.0, 100.0, -20.0, 5.0, 3000.0]])
    x, y, z = pymap3d.geodetic2ecef(lat, lon, alt, ell)
    for got, want in zip(frames.ecef_to_geodetic(x, y, z), pymap3d.ecef2geodetic(x, y, z, ell), strict=True):
        assert np.array_equal(got, want)
    for point in [(0.0, 0.0, 0.0), (0.0, 0.0, 6356752.0), (0.0, 0.0, -6356752.0), (6378137.0, 0.0, 0.0), (1e3, 0, 0)]:
        got, want = frames.ecef_to_geodetic(*point), pymap3d.ecef2geodetic(*point, ell)
        assert [float(v) for v in got] == [float(v) for v in want], point
        assert all(np.ndim(v) == 0 for v in got)
