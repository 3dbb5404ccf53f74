"""The referee's view, server side: framing, labels, timeline, models, ground, HUD, overlays.

Pure parts on generated inputs; the service parts on real JSBSim snapshots (stock models).
"""

from __future__ import annotations

import json
import math
import struct
from collections.abc import Iterator

import numpy as np
import pytest
import trimesh

from imflysim.physics.fdm import FIELD_INDEX
from imflysim.referee import RefereeService, ground, meshes
from imflysim.referee import camera as cam
from imflysim.referee.hud import NodeEstimate
from imflysim.referee.labels import Priority, declutter, label_box_px
from imflysim.referee.overlays import (
    FormationSlot,
    GroundStation,
    JammingZone,
    LinkEdge,
    Overlays,
    ScoreRow,
    quality_rgb,
)
from imflysim.referee.scene import enu_positions, pick
from imflysim.referee.service import AUTO_MIN_PX, auto_boost
from imflysim.referee.timeline import Playback, RecentPast, Timeline
from imflysim.runtime import Runtime
from imflysim.settings import Settings
from imflysim.sim.scenarios import validate_scenario
from imflysim.sim.snapshot_size import snapshot_bytes
from referee_helpers import SCENARIO, free_port


@pytest.fixture
def runtime(tmp_path) -> Iterator[Runtime]:
    rt = Runtime(
        Settings(scenarios_dir=tmp_path, referee_port=0, mavlink=False), validate_scenario(SCENARIO), speed=None
    )
    yield rt
    rt.close()


@pytest.fixture
def referee(runtime) -> Iterator[RefereeService]:
    service = RefereeService(runtime, port=free_port(), start_thread=False)
    yield service
    service.close()


# -- framing ---------------------------------------------------------------------------------


@pytest.mark.parametrize("seed", range(6))
def test_frame_points_sees_every_point_inside_the_free_region(seed):
    rng = np.random.default_rng(seed)
    spread = rng.uniform(20, 3000, 3) * (1, 1, 0.1)
    pts = rng.normal(0, 1, (int(rng.integers(1, 300)), 3)) * spread + (rng.uniform(-500, 500), 0, 100)
    for az, el in ((cam.OVERVIEW_AZIMUTH_DEG, cam.OVERVIEW_ELEVATION_DEG), (0.0, cam.TOP_DOWN_ELEVATION_DEG)):
        pose = cam.frame_points(pts, azimuth_deg=az, elevation_deg=el)
        view = cam.CameraView.looking(pose.position, pose.look_at)
        region = cam.free_region(view.width_px, view.height_px)
        assert view.in_view(pts, region).all()
        # ...and as close as that allows: some point is near the region's edge (within the margin) unless
        # the minimum distance held the camera back.
        px, depth = view.project(pts)
        x0, y0, x1, y1 = region
        slack = min((px[:, 0] - x0).min(), (x1 - px[:, 0]).min(), (px[:, 1] - y0).min(), (y1 - px[:, 1]).min())
        assert slack <= cam.FRAME_MARGIN * (x1 - x0) + 2 or depth.min() <= cam.MIN_FRAMING_DISTANCE_M * 1.5
        assert pose.far_m > np.linalg.norm(pts - pose.position, axis=1).max()


def test_frame_points_refuses_nothing_to_frame():
    with pytest.raises(ValueError, match="finite points"):
        cam.frame_points(np.zeros((0, 3)))
    with pytest.raises(ValueError, match="finite points"):
        cam.frame_points(np.array([[0.0, np.nan, 1.0]]))


def test_camera_view_projects_like_a_pinhole_looking_at_its_target():
    view = cam.CameraView.looking((0, -100, 50), (0, 0, 0), math.radians(60), (1000, 600))
    px, depth = view.project(np.array([[0, 0, 0], [10, 0, 0], [0, 0, 10], [0, -200, 0]]))
    assert np.allclose(px[0], (500, 300))  # the target is the centre
    assert px[1, 0] > 500  # east is right when looking north
    assert px[2, 1] < 300  # up is up on screen
    assert np.isnan(px[3]).all() and depth[3] < 0  # behind the camera


def test_reframes_on_a_new_node_set(runtime, referee):
    first = referee.server.initial_camera.position.copy()
    data = dict(
        SCENARIO,
        groups=[
            dict(SCENARIO["groups"][0], count=2, layout={"type": "line", "spacing_m": 60, "center": {"east_m": 4000}})
        ],
    )
    runtime.apply_scenario_data(data)
    referee.frame()
    pose = referee.director.targets[cam.CameraPreset.OVERVIEW]
    assert not np.allclose(referee.server.initial_camera.position, first)
    view = cam.CameraView.looking(pose.position, pose.look_at)
    assert view.in_view(enu_positions(runtime.runner.latest)).all()


def test_presets_move_cameras_smoothly_and_chase_follows_the_node(referee):
    director = referee.director
    overview, top = director.targets[cam.CameraPreset.OVERVIEW], director.targets[cam.CameraPreset.TOP_DOWN]
    assert top.position[2] - top.look_at[2] > 50 * abs(top.position[1] - top.look_at[1])  # looks straight down
    start = cam.CameraPose(overview.position, overview.look_at)
    halfway = start.lerp(top, cam._ease(0.5))
    assert np.allclose(halfway.position, (overview.position + top.position) / 2)
    node = np.array([100.0, 50.0, 80.0])
    chase = cam.chase_pose(node, math.radians(90), 2.0, 1000.0)  # flying east
    assert chase.position[0] < node[0] and chase.look_at[0] > node[0] and chase.position[2] > node[2]


# -- size boost and picking ----------------------------------------------------------------------


def test_auto_boost_keeps_far_vehicles_visible_and_near_ones_true_size():
    view = cam.CameraView.looking((0, -2000, 500), (0, 0, 0))
    pos = np.array([[0, 1500, 0], [0, -1990, 495]], float)  # far away; 10 m from the camera
    boost = auto_boost(view, pos, np.array([2.0, 2.0]))
    depth = view.to_camera(pos)[:, 2]
    drawn_px = 2.0 * boost * view.focal_px / depth
    assert drawn_px[0] >= AUTO_MIN_PX and boost[0] > 10
    assert boost[1] == 1.0


def test_a_click_ray_picks_the_vehicle_under_it():
    pos = np.array([[0, 100, 50], [5, 100, 50], [150, 400, 50]], float)
    radii = np.array([1.0, 1.0, 1.0])
    origin = np.array([0.0, 0.0, 50.0])
    assert pick(pos, radii, origin, pos[1] - origin, math.radians(0.5)) == 1
    assert pick(pos, radii, origin, pos[2] - origin + (0, 0, 3), math.radians(1.0)) == 2  # near enough on screen
    assert pick(pos, radii, origin, (1, 0, 0), math.radians(1.0)) is None


# -- labels --------------------------------------------------------------------------------------


def _boxes_overlap(a, b) -> bool:
    return a[0] < b[2] and b[0] < a[2] and a[1] < b[3] and b[1] < a[3]


@pytest.mark.parametrize("n", [3, 60, 1000])
def test_declutter_never_overlaps_and_keeps_priority(n):
    rng = np.random.default_rng(n)
    anchors = rng.uniform((0, 0), (800, 600), (n, 2))
    k = min(n, 5)
    anchors[:k] = anchors[0] + rng.normal(0, 3, (k, 2))  # a tight cluster
    depth = rng.uniform(100, 2000, n)
    widths = np.full(n, label_box_px("red-wing-12 · mission")[0])
    height = label_box_px("")[1]
    prio = np.full(n, int(Priority.OTHER), np.int8)
    sel = n - 1
    prio[sel] = Priority.SELECTED
    placed = declutter(anchors, depth, widths, height, prio, (0, 0, 800, 600), max_labels=24)
    assert placed and placed[0].index == sel  # the selected node's label comes first and always shows
    assert len(placed) <= 24
    for i, a in enumerate(placed):
        for b in placed[i + 1 :]:
            assert not _boxes_overlap(a.box, b.box), (a, b)
    assert sum(p.index < k and p.index != sel for p in placed) <= 2  # the cluster shows one or two labels, not all


def test_labels_layer_places_for_the_view(runtime, referee):
    runtime.runner.run_until(0.5)
    pose = referee.director.targets[cam.CameraPreset.OVERVIEW]
    view = cam.CameraView.looking(pose.position, pose.look_at)
    labels = referee.layers["labels"]
    labels.update(referee._context(), runtime.runner.latest, view)
    assert labels.placed
    shown = [h for h in labels.handles if h.visible]
    assert len(shown) == len(labels.placed)
    assert {h.text for h in shown} <= set(labels.texts(runtime.runner.latest))


# -- timeline ------------------------------------------------------------------------------------


def test_recent_past_keeps_a_window_within_its_budget(runtime):
    snaps = [runtime.runner.run_until(t) for t in np.arange(0.05, 6.0, 0.05)]
    past = RecentPast(window_s=2.0)
    for s in snaps:
        past.record(s)
    first, last = past.span_s()
    assert last == pytest.approx(snaps[-1].time_s) and last - first <= 2.0 + 1e-6
    assert past.at(first + 0.5).time_s <= first + 0.5 + 1e-9
    tight = RecentPast(window_s=2.0, budget_bytes=10 * snapshot_bytes(snaps[0]))
    for s in snaps:
        tight.record(s)
    assert len(tight) <= 11 and tight.sample_period_s > 0.1
    assert 0 < tight.held_bytes() <= tight.budget_bytes + tight.snapshot_bytes
    assert [round(s.time_s, 2) for s in past.between(first, first + 1.0, 0.5)] == pytest.approx(
        [first, first + 0.5, first + 1.0], abs=0.06
    )
    with pytest.raises(ValueError, match="window_s"):
        RecentPast(window_s=0)


def test_snapshot_bytes_counts_what_a_snapshot_with_sensors_holds():
    """The recent past's budget rests on this estimate; it must count the estimates, the sensor frames and the
    derived columns (an earlier field list counted a third of a sensor-flown snapshot's memory)."""
    import gc
    import tracemalloc

    from imflysim.bench import bench_scenario
    from imflysim.sim.simulation import Simulation

    sim = Simulation(bench_scenario(20, "imfly_quad", sensors=True))
    for _ in range(10):
        sim.step()
    kept = []
    gc.collect()
    tracemalloc.start()
    try:
        for _ in range(30):
            snapshot = sim.step()
            derived = (snapshot.quat_wxyz, snapshot.ned_m, snapshot.sensor_rows)  # what readers derive
            assert all(column.size for column in derived)
            kept.append(snapshot)
        gc.collect()
        held_per_snapshot = tracemalloc.get_traced_memory()[0] / len(kept)
    finally:
        tracemalloc.stop()
    assert kept[-1].estimates is not None and kept[-1].sensors
    assert snapshot_bytes(kept[-1]) == pytest.approx(held_per_snapshot, rel=0.3)


def test_timeline_scrub_play_and_back_to_live(runtime):
    snaps = [runtime.runner.run_until(t) for t in np.arange(0.1, 3.01, 0.1)]
    past = RecentPast()
    for s in snaps:
        past.record(s)
    now = [100.0]
    tl = Timeline(past, clock=lambda: now[0])
    latest = snaps[-1]
    assert tl.current(latest) is latest and tl.state is Playback.LIVE
    tl.scrub(1.0)
    shown = tl.current(latest)
    assert tl.state is Playback.PAUSED and shown.time_s == pytest.approx(1.0, abs=0.051)
    assert not np.allclose(enu_positions(shown), enu_positions(latest))
    tl.set_speed(2.0)
    tl.play()
    tl.current(latest)
    now[0] += 0.5
    assert tl.current(latest).time_s == pytest.approx(2.0, abs=0.051)  # 0.5 s at 2×
    now[0] += 5.0
    assert tl.current(latest) is latest and tl.state is Playback.LIVE  # caught up
    tl.scrub(-50.0)
    assert tl.cursor_s == pytest.approx(snaps[0].time_s)  # clamped to the past held
    with pytest.raises(ValueError, match="speed"):
        tl.set_speed(0.0)
    with pytest.raises(ValueError, match="finite"):
        tl.scrub(float("nan"))
    assert tl.cursor_s == pytest.approx(snaps[0].time_s)  # refused input changed nothing


def test_scrubbing_the_panel_slider_moves_the_vehicles(runtime, referee):
    for t in np.arange(0.5, 4.01, 0.5):
        runtime.runner.run_until(float(t))
        referee.frame()
    live = referee.vehicles.handles[("fixed_wing", "red")].batched_positions.copy()
    referee.panel.time_slider.value = 1.0  # as if dragged in the browser
    referee.frame()
    past = referee.timeline.source.at(1.0)
    scrubbed = referee.vehicles.handles[("fixed_wing", "red")].batched_positions
    assert referee.timeline.state is Playback.PAUSED
    assert np.allclose(scrubbed, enu_positions(past)[referee.vehicles.members[("fixed_wing", "red")]], atol=1e-3)
    assert np.abs(scrubbed - live).max() > 50  # c172x at ~50 m/s, 3 s earlier
    referee.panel._timeline_action(referee.timeline.go_live)  # the Live button
    referee.frame()
    assert np.allclose(referee.vehicles.handles[("fixed_wing", "red")].batched_positions, live, atol=1e-3)


# -- models and ground ---------------------------------------------------------------------------


@pytest.mark.parametrize("kind", list(meshes.VehicleKind))
def test_vehicle_assets_are_the_generated_gltf(kind):
    data = kind.asset.read_bytes()
    assert data[:4] == b"glTF" and struct.unpack("<I", data[4:8])[0] == 2
    doc = json.loads(data[20 : 20 + struct.unpack("<I", data[12:16])[0]])
    assert {m["name"] for m in doc["materials"]} >= {"camp", "trim", "nav_red", "nav_green"}
    fresh = trimesh.load(trimesh.util.wrap_as_stream(meshes.asset_glb(kind)), file_type="glb", force="scene")
    stored = trimesh.load(kind.asset, file_type="glb", force="scene")
    assert np.allclose(fresh.bounds, stored.bounds, atol=1e-6), "regenerate: python -m imflysim.referee.meshes"
    # glTF axes: +Y up; the wing spans X (left–right), the fuselage lies along Z (forward)
    b = stored.bounds
    if kind is meshes.VehicleKind.FIXED_WING:
        assert np.ptp(b[:, 0]) == pytest.approx(2.0, abs=0.02) and np.ptp(b[:, 2]) < 1.4


def test_nav_lights_tell_left_from_right():
    parts = {p.name: p for p in meshes.load_model(meshes.VehicleKind.FIXED_WING)}
    assert parts["nav_red"].mesh.centroid[1] > 0.9 and parts["nav_green"].mesh.centroid[1] < -0.9  # FLU: +y left


def test_models_are_drawn_to_the_aircraft_real_size():
    assert meshes.aircraft_size_m("imfly_fw") == pytest.approx(2.0)
    assert meshes.aircraft_size_m("c172x") == pytest.approx(36.0 * 0.3048)  # JSBSim metrics/wingspan, feet
    assert meshes.true_scale(meshes.VehicleKind.FIXED_WING, meshes.aircraft_size_m("c172x")) == pytest.approx(5.4864)
    assert meshes.true_scale(meshes.VehicleKind.QUADROTOR, None) == 1.0


def test_terrain_heightmap_becomes_a_textured_mesh():
    h = np.array([[0.0, 10.0, 20.0], [0.0, 5.0, 10.0]])
    hm = ground.Heightmap(h, width_m=200.0, height_m=100.0, center_en_m=(50.0, 0.0))
    mesh = ground.terrain_mesh(hm, ground.field_texture(64))
    assert len(mesh.vertices) == 6 and len(mesh.faces) == 4  # 1 × 2 cells, two triangles each
    assert np.allclose(mesh.bounds, [[-50, -50, 0], [150, 50, 20]])
    assert hm.height_at(150.0, 50.0) == pytest.approx(20.0) and hm.height_at(50.0, 0.0) == pytest.approx(7.5)
    assert (mesh.face_normals[:, 2] > 0).all()  # faces up
    with pytest.raises(ValueError, match=r"heights_m\[1, 0\] is not finite"):
        ground.Heightmap(np.array([[0.0, 1.0], [np.nan, 1.0]]), 10.0, 10.0)


def test_ground_layer_uses_the_heightmap_hook(runtime, referee):
    referee.heightmap = ground.Heightmap(np.zeros((3, 3)), 500.0, 500.0)
    referee.layers["ground"].rebuild(referee._context(), runtime.runner.latest)
    assert referee.server.scene.get_handle_by_name("/ground/terrain") is not None


# -- HUD -----------------------------------------------------------------------------------------


def test_hud_instruments_follow_the_attitude_and_show_the_estimate_hook(runtime, referee):
    snap = runtime.runner.run_until(1.0)
    svg = referee.hud.instruments_svg(snap, 0)
    roll = float(svg.split("data-roll-deg='")[1].split("'")[0])
    assert roll == pytest.approx(math.degrees(snap.states[0, FIELD_INDEX["roll_rad"]]), abs=0.05)
    exact = math.degrees(snap.states[0, FIELD_INDEX["roll_rad"]])
    assert f"rotate({-exact:.2f} " in svg  # the horizon turns against the roll
    assert "Link quality" in svg and ">n/a<" in svg  # no data-link model yet
    assert "truth only" in referee.hud.markdown(snap, 0)
    truth = enu_positions(snap)[0]
    referee.hud.estimate = lambda s, i: NodeEstimate(
        tuple(truth + (3.0, 4.0, 0.0)), 0.0, 0.0, float(s.states[i, FIELD_INDEX["yaw_rad"]])
    )
    referee.hud.link_quality = lambda s, i: 0.75
    assert "position error 5.0 m" in referee.hud.markdown(snap, 0)
    assert ">75 %<" in referee.hud.instruments_svg(snap, 0)


def test_hud_compares_the_nodes_ekf_estimate_with_truth(tmp_path):
    """With the sensors landed the HUD's default hook reads each node's EKF estimate from the snapshot."""
    from imflysim import frames
    from imflysim.referee.hud import Hud, snapshot_estimate
    from imflysim.sim.snapshot import SENSOR_INDEX

    scenario = {
        "name": "ekf-hud",
        "origin": {"lat_deg": 47.0, "lon_deg": 8.0, "alt_m": 400.0},
        "camps": [{"name": "red", "color": "#e03c31"}],
        "groups": [
            {"name": "ekf", "count": 1, "model": "imfly_quad", "camp": "red", "altitude_m": 30},
            {
                "name": "truth",
                "count": 1,
                "model": "imfly_quad",
                "camp": "red",
                "altitude_m": 30,
                "estimator": "truth",
                "layout": {"type": "line", "center": {"east_m": 20}},
            },
        ],
    }
    rt = Runtime(
        Settings(scenarios_dir=tmp_path, referee_port=0, mavlink=False), validate_scenario(scenario), speed=None
    )
    try:
        snap = rt.runner.run_until(2.0)
    finally:
        rt.close()
    ekf, truth = snap.index_of("ekf"), snap.index_of("truth")
    est = snapshot_estimate(snap, ekf)
    assert est is not None and snapshot_estimate(snap, truth) is None
    row = snap.sensor_rows[ekf]
    expect = frames.geodetic_to_enu(
        row[SENSOR_INDEX["est_lat_deg"]],
        row[SENSOR_INDEX["est_lon_deg"]],
        row[SENSOR_INDEX["est_alt_amsl_m"]],
        *snap.origin,
    )
    assert est.position_enu_m == pytest.approx(tuple(float(v) for v in expect))
    error_m = float(np.linalg.norm(np.asarray(est.position_enu_m) - enu_positions(snap)[ekf]))
    assert error_m < 20.0  # an EKF on real sensors: close to truth, not truth itself
    hud = Hud()
    assert f"position error {error_m:.1f} m" in hud.markdown(snap, ekf)
    assert "truth only (no EKF on this node)" in hud.markdown(snap, truth)
    assert "estimate in table" in hud.instruments_svg(snap, ekf)


# -- overlays ------------------------------------------------------------------------------------


def test_overlays_refuse_bad_input_and_keep_what_was_shown():
    ov = Overlays()
    ov.set_links([LinkEdge("wing-1", "gcs", 0.9)])
    before = (ov.links, ov.version)
    with pytest.raises(ValueError, match=r"link \[1\] \(wing-1 – quad-1\) quality must be a number from 0 to 1"):
        ov.set_links([LinkEdge("wing-1", "gcs", 0.5), LinkEdge("wing-1", "quad-1", 1.5)])
    with pytest.raises(ValueError, match="jamming zone 'j1': radius_m must be a positive"):
        ov.set_jamming_zones([JammingZone("j1", (0, 0, 0), -5.0)])
    with pytest.raises(ValueError, match="ground station 'gcs' position must be three finite numbers"):
        ov.set_ground_stations([GroundStation("gcs", (0, float("inf"), 0))])
    with pytest.raises(ValueError, match="score row"):
        ov.set_scores([ScoreRow("red", float("nan"))])
    assert (ov.links, ov.version) == before


def test_quality_colours_run_red_amber_green():
    rgb = quality_rgb(np.array([0.0, 0.5, 1.0]))
    assert rgb[0, 0] > 200 and rgb[0, 1] < 60 and rgb[2, 1] > 180 and rgb[2, 0] < 60 and rgb[1, 0] > 200


def test_overlay_layers_draw_and_links_follow_the_vehicles(runtime, referee):
    ov = referee.overlays
    ov.set_ground_stations([GroundStation("gcs", (0.0, -50.0, 0.0), "red")])
    ov.set_jamming_zones([JammingZone("jammer", (300.0, 300.0, 0.0), 150.0, strength=0.5)])
    ov.set_links([LinkEdge("wing-1", "gcs", 0.9), LinkEdge("wing-1", "quad-1", 0.2), LinkEdge("nobody", "gcs", 1.0)])
    ov.set_formation_slots([FormationSlot("wing-2", (60.0, 0.0, 300.0))])
    ov.set_scores([ScoreRow("red", 3.0, "2 hits")])
    runtime.runner.run_until(0.5)
    referee.frame()
    links = referee.layers["links"]
    assert links.unresolved == ["nobody"]
    seg = links.handles[0].points
    pos = enu_positions(runtime.runner.latest)
    assert np.allclose(seg[0, 0], pos[0], atol=1e-3) and np.allclose(seg[0, 1], (0, -50, 6.0))
    assert np.allclose(seg[1, 1], pos[3], atol=1e-3)
    runtime.runner.run_until(1.5)
    referee.frame()
    assert np.allclose(links.handles[0].points[0, 0], enu_positions(runtime.runner.latest)[0], atol=1e-3)
    assert referee.layers["stations"].handles and referee.layers["jamming"].handles
    assert len(referee.layers["formation"].handles) == 2
    referee.panel.refresh(runtime.runner.latest, force=True)
    board = referee.panel.scoreboard_html.content
    assert ">red<" in board and ">3<" in board and "2 hits" in board


def test_a_layer_toggled_while_its_scene_nodes_are_replaced_skips_the_removed_ones():
    """viser's GUI thread toggles a layer while the referee thread replaces its nodes: a node removed meanwhile
    must not raise (viser refuses writes to a removed handle) nor stop the toggle for the others."""
    import viser

    from imflysim.referee.layers import MissionsLayer

    server = viser.ViserServer(host="127.0.0.1", port=free_port(), verbose=False)
    try:
        layer = MissionsLayer()
        gone = server.scene.add_point_cloud("/t/gone", np.zeros((1, 3)), np.zeros((1, 3), np.uint8))
        kept = server.scene.add_point_cloud("/t/kept", np.zeros((1, 3)), np.zeros((1, 3), np.uint8))
        gone.remove()
        layer._nodes = [gone, kept]
        layer.set_visible(False)
        assert layer.visible is False and kept.visible is False
    finally:
        server.stop()
