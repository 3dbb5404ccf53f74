"""Cameras: EO frames show vehicles where their positions project, IR heat ordering, occlusion in the labels,
the sensor model, the sun, datasets — on real JSBSim snapshots and a real OpenGL (EGL, llvmpipe) context."""

from __future__ import annotations

import json
from datetime import UTC, datetime, timedelta, timezone

import numpy as np
import pytest

from imflysim.camera import thermal
from imflysim.camera.capture import capture
from imflysim.camera.dataset import DatasetWriter
from imflysim.camera.renderer import Renderer
from imflysim.camera.scene import SceneSource
from imflysim.camera.sun import sun_state
from imflysim.camera.view import NED_TO_ENU, camera_view
from imflysim.schema.camera import CameraSpec, InfraredSpec, Palette
from imflysim.sim.simulation import Simulation
from scenario_factory import make_scenario

NIGHT_UTC = "2025-06-01T16:15:00Z"
"""Local solar midnight at the test origin (116.785° E)."""


@pytest.fixture(scope="module")
def renderer():
    r = Renderer()
    yield r
    r.close()


def snapshot_of(groups, start_time="2025-06-01T03:00:00Z", steps=1):
    scenario = make_scenario(start_time=start_time, groups=groups)
    sim = Simulation(scenario)
    snap = None
    for _ in range(steps):
        snap = sim.step()
    return scenario, snap


def shoot(renderer, scenario, snap, spec, node="cam"):
    source = SceneSource(scenario, snap.nodes)
    return capture(renderer, source, snap, snap.index_of(node), spec), source


CAMERA = {"name": "cam", "model": "imfly_quad", "camp": "blue", "altitude_m": 40, "autopilot": False}


def test_eo_frame_shows_each_vehicle_where_its_position_projects(renderer):
    scenario, snap = snapshot_of(
        [
            CAMERA,
            {
                "name": "wing",
                "count": 3,
                "model": "imfly_fw",
                "camp": "red",
                "altitude_m": 46,
                "autopilot": False,
                "layout": {"type": "line", "spacing_m": 10, "center": {"north_m": 40}},
            },
            {
                "name": "quad",
                "count": 2,
                "model": "imfly_quad",
                "camp": "blue",
                "altitude_m": 37,
                "autopilot": False,
                "layout": {"type": "line", "spacing_m": 4, "center": {"north_m": 15}},
            },
            {
                "name": "behind",
                "model": "imfly_quad",
                "camp": "red",
                "altitude_m": 40,
                "autopilot": False,
                "positions": [{"north_m": -20}],
            },
        ]
    )
    frame, _ = shoot(renderer, scenario, snap, CameraSpec(kind="eo", width_px=640, height_px=480))
    seen = {label.node_id: label for label in frame.labels}
    assert set(seen) == {"wing-1", "wing-2", "wing-3", "quad-1", "quad-2"}  # not itself, not the one behind it
    for label in frame.labels:
        x0, y0, x1, y1 = label.bbox_px
        u, v = label.center_px
        assert x0 <= u <= x1 and y0 <= v <= y1, (label.node_id, label.bbox_px, label.center_px)
        patch = frame.image[y0:y1, x0:x1].reshape(-1, 3).astype(int)
        mask = frame.range_m[y0:y1, x0:x1].ravel() > 0
        ids = patch[mask]
        if label.camp == "red":  # its camp colour is in the picture, inside its box
            assert (ids[:, 0] > ids[:, 2] + 40).any(), label.node_id
        else:
            assert (ids[:, 2] > ids[:, 0] + 40).any(), label.node_id
    # the fixed wings are drawn at their 2 m span: the box is that wide at that range (± a pixel each side)
    wing = seen["wing-2"]
    expected_px = frame.view.focal_px * 2.0 / (wing.range_m)
    assert abs((wing.bbox_px[2] - wing.bbox_px[0]) - expected_px) <= 3.0
    assert frame.sun_elevation_deg > 20  # 03:00 UTC is late morning in Anhui


def test_labels_respect_occlusion(renderer):
    # both on one ray from the camera, 20.6° below the horizon: the near one hides the far one
    far = {
        "name": "far",
        "model": "imfly_quad",
        "camp": "red",
        "altitude_m": 35.5,
        "autopilot": False,
        "positions": [{"north_m": 12}],
    }
    near = {
        "name": "near",
        "model": "imfly_quad",
        "camp": "red",
        "altitude_m": 38.5,
        "autopilot": False,
        "positions": [{"north_m": 4}],
    }
    spec = CameraSpec(kind="eo", width_px=320, height_px=240, mount={"gimbal_pitch_deg": -20.6})

    scenario, snap = snapshot_of([CAMERA, far])
    alone, _ = shoot(renderer, scenario, snap, spec)
    assert [label.node_id for label in alone.labels] == ["far"]
    unoccluded_px = alone.labels[0].visible_px

    scenario, snap = snapshot_of([CAMERA, far, near])
    hidden, _ = shoot(renderer, scenario, snap, spec)
    labels = {label.node_id: label for label in hidden.labels}
    assert "near" in labels
    far_label = labels.get("far")
    assert far_label is None or far_label.visible_px < unoccluded_px / 4
    u, v = hidden.view.project(snap.ned_m[[snap.index_of("far")]] @ NED_TO_ENU.T)[0][0]
    assert 0 <= u < 320 and 0 <= v < 240  # it is in the field of view: hidden, not outside

    for label in hidden.labels + alone.labels:  # every label's pixels are its own in the id buffer
        assert label.visible_px > 0


def test_ir_running_motor_hotter_than_airframe_hotter_than_night_sky(renderer):
    # the camera looks 60° up at a quadrotor against the night sky (a cold sky is the sky well above the horizon)
    target = {
        "name": "target",
        "model": "imfly_quad",
        "camp": "red",
        "altitude_m": 42.0,
        "autopilot": False,
        "positions": [{"north_m": 1.2}],
    }
    scenario, snap = snapshot_of([CAMERA, target], start_time=NIGHT_UTC, steps=1)
    spec = CameraSpec(kind="ir", width_px=640, height_px=512, mount={"gimbal_pitch_deg": 60.0}, ir={"netd_mk": 40.0})
    # the motors have run at hover throttle for two minutes when the frame is taken
    late = type(snap)(
        frame=snap.frame + 14_400,
        time_s=120.0,
        nodes=snap.nodes,
        states=snap.states.copy(),
        status=snap.status.copy(),
        crash_reasons={},
        origin=snap.origin,
        autopilot=snap.autopilot,
    )
    frame, source = shoot(renderer, scenario, late, spec)
    assert frame.sun_elevation_deg < -30
    temps_k = frame.radiometric_ck.astype(float) / 100.0
    label = next(lb for lb in frame.labels if lb.node_id == "target")
    world = source.world(late)
    i = late.index_of("target")
    motor_k, airframe_k = world.vehicles.motor_k[i], world.vehicles.airframe_k[i]
    assert np.all(motor_k > airframe_k + 5.0) and airframe_k > world.heat.sky_effective_k + 10.0

    x0, y0, x1, y1 = label.bbox_px
    box = temps_k[y0:y1, x0:x1]
    box_range = frame.range_m[y0:y1, x0:x1]
    vehicle = box[box_range > 0]
    sky = temps_k[frame.range_m == 0]
    assert np.percentile(vehicle, 99) > np.median(vehicle) + 3.0  # the motors stand out of the airframe
    assert abs(np.percentile(vehicle, 99.5) - motor_k.mean()) < 4.0
    assert np.median(vehicle) > np.median(sky) + 8.0  # the airframe is far warmer than the cold night sky
    assert np.median(sky) < world.heat.air_ground_k - 5.0


def test_netd_noise_and_palettes():
    band = (7.5, 13.5)
    scene = np.full((200, 200), thermal.band_radiance(300.0, band), dtype=np.float32)
    rng = np.random.default_rng(1)
    white = thermal.sense(scene, InfraredSpec(netd_mk=50.0, blur_sigma_px=0.0), rng)
    t = white.radiometric_ck.astype(float) / 100.0
    assert abs(t.mean() - 300.0) < 0.01
    assert 0.045 < t.std() < 0.055  # NETD is the 1σ temporal noise at 300 K
    black = thermal.sense(
        scene, InfraredSpec(netd_mk=50.0, blur_sigma_px=0.0, palette=Palette.BLACK_HOT), np.random.default_rng(1)
    )
    assert np.array_equal(black.preview, 255 - white.preview)
    blurred = thermal.sense(scene, InfraredSpec(netd_mk=50.0, blur_sigma_px=1.0), np.random.default_rng(1))
    assert abs(blurred.radiometric_ck.astype(float).std() / 100.0 - t.std()) < 0.005  # optics first: noise unblurred
    edge = scene.copy()
    edge[:, 100:] = thermal.band_radiance(320.0, band)
    sharp = thermal.sense(edge, InfraredSpec(netd_mk=0.0, blur_sigma_px=0.0), rng).radiometric_ck[0, 97:103] / 100.0
    soft = thermal.sense(edge, InfraredSpec(netd_mk=0.0, blur_sigma_px=1.0), rng).radiometric_ck[0, 97:103] / 100.0
    assert list(sharp) == [300.0] * 3 + [320.0] * 3
    assert 300.0 < soft[2] < 310.0 < soft[3] < 320.0 and soft[0] < 300.3
    temps = np.linspace(200.0, 400.0, 50)
    back = thermal.brightness_temperature_k(thermal.band_radiance(temps, band), band)
    assert np.max(np.abs(back - temps)) < 1e-3


def test_sun_position_matches_spa_worked_example():
    # NREL SPA (Reda & Andreas 2004), its example: 2003-10-17 12:30:30 at UTC-7, 39.742476 N, 105.1786 W;
    # topocentric zenith 50.11162°, azimuth 194.34024°
    sun = sun_state(datetime(2003, 10, 17, 12, 30, 30, tzinfo=timezone(timedelta(hours=-7))), 39.742476, -105.1786)
    assert abs((90.0 - sun.elevation_deg) - 50.11162) < 0.02
    assert abs(sun.azimuth_deg - 194.34024) < 0.02
    assert 700 < sun.direct_normal_wpm2 < 1000
    night = sun_state(datetime(2025, 6, 1, 16, 15, tzinfo=UTC), 32.568, 116.785)
    assert (
        night.elevation_deg < -30
        and night.direct_normal_wpm2 == 0.0
        and abs(night.local_solar_hour - 24) < 0.3
        or night.local_solar_hour < 0.3
    )


def test_scenario_cameras_defaults_and_errors():
    from imflysim.errors import ScenarioError

    scenario = make_scenario(groups=[{**CAMERA, "cameras": [{"kind": "eo"}, {"kind": "ir"}]}])
    eo, ir = scenario.groups[0].cameras
    assert (eo.width_px, eo.height_px, eo.hfov_deg) == (640, 480, 62.2) and eo.ir is None
    assert (ir.width_px, ir.height_px, ir.ir.netd_mk, ir.ir.palette) == (320, 256, 50.0, Palette.WHITE_HOT)
    for cameras, words in (
        ([{"kind": "eo"}, {"kind": "eo"}], "a second eo camera"),
        ([{"kind": "eo", "ir": {}}], "only a camera of kind ir"),
        ([{"kind": "uv"}], "'eo' or 'ir'"),
        ([{"kind": "ir", "ir": {"palette": "rainbow"}}], "white-hot"),
        ([{"kind": "eo", "hfov_deg": 180}], "hfov_deg"),
        ([{"kind": "ir", "ir": {"band_um": [14, 8]}}], "band_um"),
    ):
        with pytest.raises(ScenarioError) as err:
            make_scenario(groups=[{**CAMERA, "cameras": cameras}])
        assert words in str(err.value) and "groups[0].cameras" in str(err.value), str(err.value)


def test_stabilised_gimbal_keeps_the_horizon_level_a_fixed_camera_rolls():
    from imflysim import frames

    q = np.array(frames.euler_to_quat(np.radians(30.0), 0.0, np.radians(90.0)))
    fixed = camera_view(CameraSpec(kind="eo", mount={"stabilized": False}), np.zeros(3), q, np.radians(90.0))
    level = camera_view(CameraSpec(kind="eo"), np.zeros(3), q, np.radians(90.0))
    assert np.allclose(level.axes_enu[:, 2], [1.0, 0.0, 0.0], atol=1e-9)  # looking east, the heading
    assert abs(level.axes_enu[2, 0]) < 1e-9  # image x axis horizontal
    assert abs(np.degrees(np.arcsin(-fixed.axes_enu[2, 0])) - 30.0) < 1e-6  # rolled right 30°: right side down


@pytest.mark.parametrize("fmt", ["coco", "yolo"])
def test_dataset_export(renderer, tmp_path, fmt):
    scenario, snap = snapshot_of(
        [
            CAMERA,
            {
                "name": "quad",
                "count": 2,
                "model": "imfly_quad",
                "camp": "red",
                "altitude_m": 40,
                "autopilot": False,
                "layout": {"type": "line", "spacing_m": 4, "center": {"north_m": 12}},
            },
        ]
    )
    frame, _ = shoot(renderer, scenario, snap, CameraSpec(kind="ir", width_px=320, height_px=256))
    with DatasetWriter(tmp_path, fmt, radiometric=True) as writer:
        name = writer.add(frame)
    assert (tmp_path / "images" / name).is_file() and (tmp_path / "images" / name.replace(".png", "_ck.png")).is_file()
    assert len(frame.labels) == 2
    if fmt == "coco":
        body = json.loads((tmp_path / "annotations.json").read_text())
        assert [a["node_id"] for a in body["annotations"]] == [lb.node_id for lb in frame.labels]
        for a, lb in zip(body["annotations"], frame.labels):
            x0, y0, x1, y1 = lb.bbox_px
            assert a["bbox"] == [x0, y0, x1 - x0, y1 - y0] and a["category_id"] == 2  # multicopter
    else:
        rows = (tmp_path / "labels" / name.replace(".png", ".txt")).read_text().split("\n")[:-1]
        for row, lb in zip(rows, frame.labels):
            cls, xc, yc, w, h = row.split()
            x0, y0, x1, y1 = lb.bbox_px
            assert cls == "1" and abs(float(xc) * 320 - (x0 + x1) / 2) < 1e-3 and abs(float(w) * 320 - (x1 - x0)) < 1e-3


def test_airframes_come_from_the_jsbsim_models():
    from imflysim.physics.models import airframe, resolve_model

    facts = {name: airframe(resolve_model(name)) for name in ("imfly_fw", "imfly_quad", "c172x", "J3Cub", "F450")}
    assert abs(facts["imfly_fw"].span_m - 2.0) < 1e-9 and facts["imfly_fw"].engine == "electric"
    assert abs(facts["c172x"].span_m - 36.0 * 0.3048) < 1e-9 and facts["c172x"].engine == "piston"
    assert abs(facts["J3Cub"].span_m - 35.25 * 0.3048) < 1e-9 and facts["J3Cub"].engine == "piston"
    for quad in ("imfly_quad", "F450"):
        assert facts[quad].span_m == 0.45 and facts[quad].engine == "electric" and facts[quad].engine_count == 4
