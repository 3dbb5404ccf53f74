"""The referee, server side: scene state from real snapshots, layers, panel, port, proxy.

Real JSBSim on small scenarios (stock c172x and F450); viser on a free port.
"""

from __future__ import annotations

import dataclasses
import socket
from collections.abc import Iterator

import numpy as np
import pytest

from autopilot_helpers import node
from imflysim import frames
from imflysim.referee import RefereePortInUse, RefereeService, check_port_free, meshes
from imflysim.referee.scene import CRASHED_RGB, HIDDEN_SCALE, hex_to_rgb, scene_state
from imflysim.referee.status import Column
from imflysim.runtime import Runtime
from imflysim.settings import Settings
from imflysim.sim.boundary import SetActuators
from imflysim.sim.node import NodeStatus
from imflysim.sim.scenarios import validate_scenario
from referee_helpers import SCENARIO, free_port


@pytest.fixture
def settings(tmp_path) -> Settings:
    scenarios = tmp_path / "scenarios"
    scenarios.mkdir()
    import yaml

    (scenarios / "referee-test.yaml").write_text(yaml.safe_dump(SCENARIO))
    return Settings(scenario=scenarios / "referee-test.yaml", scenarios_dir=scenarios, referee_port=0)


@pytest.fixture
def runtime(settings) -> Iterator[Runtime]:
    rt = Runtime(settings, validate_scenario(SCENARIO), speed=None)
    yield rt
    rt.close()


@pytest.fixture
def referee(runtime) -> Iterator[RefereeService]:
    """A referee whose frames the test drives (no refresh thread)."""
    service = RefereeService(runtime, port=free_port(), start_thread=False)
    yield service
    service.close()


def _glb_camp_rgb(glb: bytes) -> tuple[int, int, int]:
    """The sRGB colour of a vehicle GLB's camp parts (the fuselage or the body, its last vertices), from its
    linear vertex colours."""
    import trimesh

    from imflysim.referee import meshes as m

    mesh = trimesh.load(trimesh.util.wrap_as_stream(glb), file_type="glb", force="mesh")
    kind = (
        m.VehicleKind.FIXED_WING
        if len(mesh.vertices) == len(m.vertices_faces("fixed_wing")[0])
        else m.VehicleKind.QUADROTOR
    )
    camp_part = [p for p in m.load_model(kind) if p.material is m.Material.CAMP][-1]
    assert np.allclose(mesh.vertices[-len(camp_part.mesh.vertices) :], camp_part.mesh.vertices, atol=1e-5)
    linear = np.asarray(mesh.visual.vertex_colors)[-1, :3] / 255.0
    srgb = [12.92 * c if c <= 0.0031308 else 1.055 * c ** (1 / 2.4) - 0.055 for c in linear]
    return tuple(int(round(255 * c)) for c in srgb)


def _instances(referee):
    """node index → (position, wxyz, colour, drawn) as the viser handles hold them (drawn: in its camp
    batch; a crashed node is hidden there and drawn in its type's wreck batch)."""
    out = {}
    batches = referee.vehicles
    for key, idx in batches.members.items():
        h = batches.handles[key]
        color = _glb_camp_rgb(h.glb_data)
        for k, i in enumerate(idx):
            out[int(i)] = (h.batched_positions[k], h.batched_wxyzs[k], color, h.batched_scales[k] > HIDDEN_SCALE)
    for vehicle_type, idx in batches.wreck_members.items():
        h = batches.wrecks[vehicle_type]
        for k, i in enumerate(idx):
            if h.batched_scales[k] > HIDDEN_SCALE:
                out[int(i)] = (h.batched_positions[k], h.batched_wxyzs[k], _glb_camp_rgb(h.glb_data), True)
    return out


def test_scene_matches_snapshot(runtime, referee):
    snap = runtime.runner.run_until(2.0)
    referee.frame()
    batches = referee.vehicles
    assert {k: len(v) for k, v in batches.members.items()} == {
        ("fixed_wing", "red"): 3,
        ("multicopter", "blue"): 2,
        ("multicopter", "red"): 1,
    }
    inst = _instances(referee)
    assert sorted(inst) == list(range(len(snap.nodes)))
    ned = snap.ned_m
    q = snap.quat_wxyz
    for info in snap.nodes:
        pos, wxyz, color, drawn = inst[info.index]
        assert drawn
        n, e, d = ned[info.index]
        assert np.allclose(pos, [e, n, -d], atol=1e-3)  # ENU, z up
        assert np.allclose(wxyz, frames.quat_ned_to_enu(*q[info.index]), atol=1e-5)
        assert np.allclose(color, hex_to_rgb(info.color), atol=4)  # through 8-bit linear vertex colours
        assert info.camp == ("blue" if info.group == "quad" else "red")
    # The wings fly east (heading 90°): they moved +x, and their noses point along +x.
    wing = [i.index for i in snap.nodes if i.group == "wing"]
    for i in wing:
        w, x, y, z = inst[i][1]
        nose = np.array([1 - 2 * (y * y + z * z), 2 * (x * y + w * z), 2 * (x * z - w * y)])
        assert nose[0] > 0.95
    assert referee.frame_ms_median() is not None


def test_a_chosen_vehicle_size_survives_a_scenario_change(runtime, referee):
    # The panel's "20× true size" (or a script's set_vehicle_size) holds for the next scenario's vehicles too,
    # whatever their number; before, a rebuild for another node count drew them at true size again.
    referee.frame()
    referee.set_vehicle_size(10.0)
    runtime.apply_scenario_data(dict(SCENARIO, groups=[dict(SCENARIO["groups"][1], count=4)]))
    referee.frame()
    batches = referee.vehicles
    assert len(batches.true_scales) == 4 and np.all(batches.boost == 10.0)
    for key, idx in batches.members.items():
        np.testing.assert_allclose(batches.handles[key].batched_scales, 10.0 * batches.true_scales[idx], rtol=1e-6)


def test_frames_only_send_when_the_snapshot_changes(runtime, referee):
    runtime.runner.run_until(0.5)
    assert referee.frame() is True
    assert referee.frame() is False  # same snapshot: nothing to move


def test_crashed_nodes_turn_grey(runtime, referee):
    snap = runtime.runner.run_until(0.5)
    status = np.array(snap.status)
    status[1] = NodeStatus.CRASHED
    crashed = dataclasses.replace(snap, frame=snap.frame + 1, status=status, states=np.array(snap.states))
    referee.frame(crashed)
    inst = _instances(referee)
    assert np.allclose(inst[1][2], CRASHED_RGB, atol=4) and inst[1][3]  # drawn, as a wreck
    assert np.allclose(inst[0][2], hex_to_rgb(snap.nodes[0].color), atol=4)
    assert np.allclose(inst[1][0], scene_state(crashed).positions_enu[1])
    state = scene_state(crashed)
    assert tuple(state.colors[1]) == CRASHED_RGB


def test_scenario_change_rebuilds_the_scene(runtime, referee):
    referee.frame()
    data = dict(SCENARIO, groups=[dict(SCENARIO["groups"][1], count=4)])
    runtime.apply_scenario_data(data)
    referee.frame()
    assert {k: len(v) for k, v in referee.vehicles.members.items()} == {("multicopter", "blue"): 4}
    assert len(referee.layers["homes"].points) == 4
    assert referee.panel.node.options[1:] == tuple(f"quad-{k}" for k in range(1, 5))


def test_trails_cover_the_last_seconds(runtime, referee):
    trails = referee.layers["trails"]
    trails.redraw_hz = 1e9  # redraw every frame for the test
    for t in np.arange(0.5, 5.01, 0.5):
        runtime.runner.run_until(float(t))
        referee.frame()
    points, colors = trails.segments()
    n = len(runtime.runner.latest.nodes)
    assert points.shape == (n * 5, 2, 3)  # 6 one-second samples → 5 segments per node
    assert trails.handle is not None and trails.handle.points.shape == points.shape
    # The last segment of node 0 ends where node 0 is now, in its camp colour; older ones fade.
    assert np.allclose(points[4, 1], referee.vehicles.handles[("fixed_wing", "red")].batched_positions[0], atol=1e-3)
    assert tuple(colors[4, 1]) == hex_to_rgb("#e03c31")
    assert np.abs(colors[0, 0].astype(int) - hex_to_rgb("#e03c31")).sum() > 20  # 5 s of 30: 14 % faded


def test_layers_toggle(runtime, referee):
    referee.frame()
    for name in referee.layers.names():
        box = referee.panel.layer_boxes[name]
        box.value = False  # as if unticked in the browser
        assert referee.layers[name].visible is False
    assert all(not h.visible for h in referee.vehicles.handles.values())
    assert referee.layers["labels"].handles == []


def test_missions_layer_draws_what_it_is_given(runtime, referee):
    referee.frame()
    missions = referee.layers["missions"]
    missions.set_paths({0: [[0, 0, 100], [100, 0, 100], [100, 100, 120]]})
    runtime.runner.run_until(0.2)
    referee.frame()
    paths, points = missions._nodes
    assert paths.points.shape == (2, 2, 3) and points.points.shape == (3, 3)


def test_selection_hud_and_follow(runtime, referee):
    referee.frame()
    referee.panel.node.value = "wing-2"
    assert referee.focus.selected == 1
    runtime.runner.run_until(0.5)
    referee.frame()
    md = referee.panel.hud_md.content
    for word in (
        "wing-2",
        "Airspeed",
        "Altitude",
        "Heading",
        "Mode",
        "Armed",
        "Battery",
        "Link",
        "no autopilot",
        "no MAVLink endpoint",
    ):  # stock c172x: no autopilot, so no endpoint
        assert word in md
    assert "m/s" in md
    assert "truth only" in md  # estimate vs truth: no estimator feed yet
    svg = referee.panel.hud_svg.content
    assert svg.startswith("<svg class='imfly-hud'") and "HDG" in svg and "ALT" in svg and "IAS" in svg


def test_status_table_columns(runtime, referee):
    snap = runtime.runner.latest
    rows = referee.status_table.rows(snap)
    titles = [c.title for c in referee.status_table.columns]
    assert titles == ["Node", "Model", "Camp", "SIL/HIL", "State", "MAVLink", "GCS", "Ready/armed", "Mode"]
    # stock JSBSim models fly without an autopilot, so they have no MAVLink endpoint either
    assert rows[0] == ["wing-1", "c172x", "red", "none", "active", "—", "—", "—", "—"]
    referee.status_table.set_column(Column("mavlink", "MAVLink", lambda s: ["up"] * len(s.nodes)))
    assert referee.status_table.rows(snap)[0][5] == "up"
    referee.panel.refresh(snap, force=True)
    assert "wing-1" in referee.panel.table_html.content and "up" in referee.panel.table_html.content


def test_status_table_html_follows_changing_rows(runtime):
    """Rows' HTML is reused while a row is unchanged; a changed value or camp colour shows at once."""
    from imflysim.referee.status import StatusTable

    snap = runtime.runner.latest
    states = {"value": "ready"}
    table = StatusTable(
        [
            Column("node", "Node", lambda s: [i.node_id for i in s.nodes]),
            Column("camp", "Camp", lambda s: [i.camp for i in s.nodes]),
            Column("state", "State", lambda s: [states["value"]] * len(s.nodes)),
        ]
    )
    first = table.html(snap, {"red": "#e03c31"})
    assert first == table.html(snap, {"red": "#e03c31"})
    assert first.count("<tr>") == len(snap.nodes) + 1 and "color:#e03c31" in first and ">ready<" in first
    states["value"] = "crashed"
    crashed = table.html(snap, {"red": "#e03c31"})
    assert ">ready<" not in crashed and crashed.count("color:#c00") == len(snap.nodes)
    assert "color:#123456" in table.html(snap, {"red": "#123456"}) and "#e03c31" not in table.html(snap, {})
    for _ in range(3):  # a cache that keeps every row ever seen would grow without bound
        for k in range(40):
            states["value"] = f"state {k}"
            table.html(snap, {})
    assert len(table._row_html) <= 4 * len(snap.nodes) + 64


def test_panel_controls_go_through_the_runtime(runtime, referee):
    panel = referee.panel
    assert panel._do("started", runtime.start)
    assert runtime.status()["state"] == "running"
    assert not panel._do("started", runtime.start)  # already running: message, no change
    assert "cannot start" in panel.message.content
    panel.speed.value = "2×"
    assert runtime.runner.speed == 2.0
    panel.speed.value = "max"
    assert runtime.runner.speed is None
    assert panel._do("paused", runtime.pause)
    assert runtime.status()["state"] == "paused"


def _snapshot_of_everything(runtime):
    return runtime.scenario, runtime.runner.simulation, runtime.status()


def test_invalid_scenario_edit_changes_nothing(runtime, referee):
    referee.frame()
    runtime.start()
    runtime.pause()
    before = _snapshot_of_everything(runtime)
    panel = referee.panel
    panel.start_time.value = "yesterday"
    assert panel.apply() is False
    assert "start_time" in panel.setup_message.content and "not applied" in panel.setup_message.content
    after = _snapshot_of_everything(runtime)
    assert after[0] is before[0] and after[1] is before[1] and after[2] == before[2]


def test_hil_is_offered_but_refused(runtime, referee):
    before = _snapshot_of_everything(runtime)
    panel = referee.panel
    panel.fill(panel.edits())
    panel._group_widgets[0][3].value = "hil (unavailable)"
    assert panel.apply() is False
    assert "hil" in panel.setup_message.content.lower()
    assert _snapshot_of_everything(runtime)[1] is before[1]


def test_valid_scenario_edit_applies(runtime, referee):
    panel = referee.panel
    panel.wind_speed.value = 7.5
    panel.wind_from.value = 270.0
    panel.turb_type.value = "standard"
    g, model, count, link, _ = panel._group_widgets[1]
    count.value = 3
    assert panel.apply() is True, panel.setup_message.content
    sc = runtime.scenario
    assert sc.environment.wind.speed_mps == 7.5 and sc.environment.wind.from_deg == 270.0
    assert sc.environment.turbulence.type == "standard"
    assert sc.node_count == 3 + 3 + 1
    assert runtime.status()["state"] == "ready"


def test_an_edit_of_the_running_scenario_keeps_its_signing_keys(settings):
    """A dump of the scenario never holds its MAVLink signing keys; applying the edited form keeps them."""
    scenario = validate_scenario(dict(SCENARIO, mavlink_signing={"camps": {"red": "red camp key"}}))
    rt = Runtime(settings.model_copy(update={"mavlink": False}), scenario, speed=None)
    service = RefereeService(rt, port=free_port(), start_thread=False)
    try:
        service.panel._revert()
        service.panel.wind_speed.value = 3.0
        assert service.panel.apply() is True, service.panel.setup_message.content
        assert rt.scenario.environment.wind.speed_mps == 3.0
        assert rt.scenario.mavlink_signing.camps["red"].get_secret_value() == "red camp key"
    finally:
        service.close()
        rt.close()


def test_pick_a_scenario_file(runtime, referee, settings):
    import yaml

    (settings.scenarios_dir / "bad.yaml").write_text("name: bad\ngroups: 3\n")
    other = dict(SCENARIO, name="other", groups=[SCENARIO["groups"][0]])
    (settings.scenarios_dir / "other.yaml").write_text(yaml.safe_dump(other))
    panel = referee.panel
    panel._revert()
    assert {"bad.yaml", "other.yaml", "referee-test.yaml"} <= set(panel.file.options)
    panel.file.value = "bad.yaml"
    before = _snapshot_of_everything(runtime)
    assert panel.apply() is False
    assert _snapshot_of_everything(runtime)[1] is before[1]
    panel.file.value = "other.yaml"
    assert [g.name for g, *_ in panel._group_widgets] == ["wing"]
    assert panel.apply() is True
    assert runtime.scenario.name == "other" and runtime.scenario.node_count == 3


def test_port_in_use_is_a_clear_error(runtime):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen(1)
        port = s.getsockname()[1]
        with pytest.raises(RefereePortInUse, match=f"referee port {port} .* in use"):
            RefereeService(runtime, port=port, start_thread=False)


def test_close_frees_the_port(runtime):
    port = free_port()
    service = RefereeService(runtime, port=port)
    assert service.port == port
    service.close()
    check_port_free("127.0.0.1", port)


def test_meshes_are_true_scale():
    v, _ = meshes.vertices_faces("fixed_wing")
    assert np.ptp(v[:, 1]) == pytest.approx(2.0, abs=0.02)  # span along y (left)
    assert np.ptp(v[:, 0]) == pytest.approx(1.25, abs=0.1)  # fuselage + propeller along x (forward)
    v, _ = meshes.vertices_faces("multicopter")
    # motor to motor 0.45 m across the diagonal, plus the 10 in rotor discs
    assert np.ptp(v[:, 0]) * np.sqrt(2) == pytest.approx(0.45 + 0.254 * np.sqrt(2), abs=0.03)
    assert np.ptp(v[:, 2]) < 0.25


# -- the proxy (through the API app) ----------------------------------------------------


@pytest.fixture
def served(tmp_path):
    """An API app whose runtime runs a referee on a free port."""
    from fastapi.testclient import TestClient

    from imflysim.api import create_app

    settings = Settings(scenarios_dir=tmp_path, referee_port=free_port())
    rt = Runtime(settings, validate_scenario(SCENARIO), speed=None)
    try:
        with TestClient(create_app(settings, rt)) as client:
            yield client, rt
    finally:
        rt.close()


def test_proxy_serves_the_page_and_the_websocket(served):
    import viser

    client, rt = served
    r = client.get("/referee", follow_redirects=False)
    assert r.status_code == 307 and r.headers["location"] == "/referee/"
    r = client.get("/referee/")
    assert r.status_code == 200 and "text/html" in r.headers["content-type"]
    assert "<title>Viser</title>" in r.text
    protocol = f"viser-v{viser.__version__}"
    with client.websocket_connect("/referee", subprotocols=[protocol]) as ws:
        assert ws.accepted_subprotocol == protocol
        first = ws.receive_bytes()
        assert len(first) > 16  # a viser frame: sizes, zstd msgpack, binary buffers


def test_proxy_says_when_the_referee_is_disabled(api_client):
    r = api_client.get("/referee/")
    assert r.status_code == 503 and "disabled" in r.text


# -- autopilot and MAVLink state (IMFlySim models, real endpoints) ---------------------------

AP_SCENARIO = {
    "name": "referee-ap",
    "seed": 5,
    "origin": {"lat_deg": 47.0, "lon_deg": 8.0, "alt_m": 400.0},
    "camps": [{"name": "red", "color": "#e03c31"}, {"name": "blue", "color": "#2f6fdf"}],
    "groups": [
        {
            "name": "wing",
            "count": 2,
            "model": "imfly_fw",
            "camp": "red",
            "altitude_m": 120,
            "heading_deg": 90,
            "layout": {"type": "line", "spacing_m": 60},
            "mission": {
                "items": [
                    {"command": "waypoint", "north_m": 0, "east_m": 400, "alt_m": 120},
                    {"command": "waypoint", "north_m": 400, "east_m": 400, "alt_m": 130},
                    {"command": "jump", "to": 0, "repeat": -1},
                ]
            },
        },
        {
            "name": "quad",
            "model": "imfly_quad",
            "camp": "blue",
            "altitude_m": 0,
            "layout": {"center": {"north_m": 200}},
        },
    ],
}
for _group in AP_SCENARIO["groups"]:  # the referee's tables are checked from t = 0: fly on truth (no EKF alignment)
    _group["estimator"] = "truth"


def free_mavlink_offset() -> int:
    """A free MAVLink port block that Settings accepts (``mavlink_port_offset`` ≤ 40,000)."""
    from mavlink_client import free_offset

    for _ in range(800):
        off = free_offset()
        if off <= next(m.le for m in Settings.model_fields["mavlink_port_offset"].metadata if hasattr(m, "le")):
            return off
    raise RuntimeError("no free MAVLink port block")


@pytest.fixture
def ap_runtime(tmp_path) -> Iterator[Runtime]:
    settings = Settings(scenarios_dir=tmp_path, referee_port=0, mavlink=True, mavlink_port_offset=free_mavlink_offset())
    rt = Runtime(settings, validate_scenario(AP_SCENARIO), speed=None)
    assert rt.mavlink is not None
    yield rt
    rt.close()


@pytest.fixture
def ap_referee(ap_runtime) -> Iterator[RefereeService]:
    service = RefereeService(ap_runtime, port=free_port(), start_thread=False)
    yield service
    service.close()


def _enu(lat, lon, alt, origin):
    e, n, u = frames.geodetic_to_enu(lat, lon, alt, *origin)
    return np.array([e, n, u], float)


def _wait(cond, timeout=3.0):
    import time

    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(0.02)
    return False


def test_node_table_shows_mavlink_gcs_ready_armed_and_mode(ap_runtime, ap_referee):
    from pymavlink.dialects.v20 import common as mav

    from mavlink_client import Client

    rt, ref = ap_runtime, ap_referee
    snap = rt.runner.run_until(1.0)
    ref.frame()
    rows = {r[0]: r for r in ref.status_table.rows(snap)}
    ports = [rt.mavlink.ports(i) for i in range(3)]
    assert rows["wing-1"][5:] == [f"up {ports[0].gcs_local}/{ports[0].offboard_local}", "no client", "armed", "mission"]
    assert rows["wing-2"][5] == f"up {ports[1].gcs_local}/{ports[1].offboard_local}"
    assert rows["quad"][5:] == [f"up {ports[2].gcs_local}/{ports[2].offboard_local}", "no client", "ready", "hold"]
    assert rt.mavlink.link_status(2) == {
        "endpoint": True,
        "gcs_peer": False,
        "offboard_peer": False,
        "console_peer": False,
        "last_rx_age_s": None,
    }

    # A ground station and a console talk to the quad (its GCS and console ports), an offboard
    # script to wing-1's offboard port.
    gcs = Client(ports[2].gcs_local, target=3)
    off = Client(ports[0].offboard_local, target=1)
    con = Client(ports[2].console_local, target=3)
    try:
        gcs.send(mav.MAVLink_heartbeat_message(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3))
        off.send(mav.MAVLink_heartbeat_message(mav.MAV_TYPE_ONBOARD_CONTROLLER, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3))
        con.send(mav.MAVLink_heartbeat_message(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3))
        assert _wait(
            lambda: (
                rt.mavlink.link_status(2)["gcs_peer"]
                and rt.mavlink.link_status(0)["offboard_peer"]
                and rt.mavlink.link_status(2)["console_peer"]
            )
        )
    finally:
        gcs.close()
        off.close()
        con.close()
    st = rt.mavlink.link_status(2)
    assert st["endpoint"] and not st["offboard_peer"] and st["console_peer"] and 0.0 <= st["last_rx_age_s"] < 3.0
    assert rt.mavlink.link_status(1)["last_rx_age_s"] is None
    ref.panel.refresh(snap, force=True)  # the table is re-read from the service (links cached ≤ 0.5 s)
    ref.sources._links = None
    rows = {r[0]: r for r in ref.status_table.rows(snap)}
    assert rows["quad"][6] == "GCS + console" and rows["wing-1"][6] == "offboard" and rows["wing-2"][6] == "no client"
    # ...and the client is forgotten once it has been silent for PEER_TIMEOUT_S
    from imflysim.mavlink import service as mavlink_service

    future = __import__("time").monotonic() + mavlink_service.PEER_TIMEOUT_S + 1.0
    assert rt.mavlink.link_status(2, now=future)["gcs_peer"] is False

    # Disarmed and not armable: the reason shows (a script took direct actuator control).
    rt.runner.command(2, SetActuators((0.0, 0.0, 0.0, 0.0)))
    snap = rt.runner.run_until(1.2)
    for _ in range(25):  # one round-robin cycle (1 s at 20 Hz)
        ref.frame()
    row = ref.status_table.rows(snap)[2]
    assert row[7] == "not ready: under direct actuator control"
    html = ref.status_table.html(snap)
    assert "no client" in html and "mission" in html

    # The service closed: no endpoint any more.
    rt.mavlink.close()
    assert rt.mavlink.link_status(0)["endpoint"] is False
    ref.sources._links = None
    assert ref.status_table.rows(snap)[0][5:7] == ["—", "—"]


def test_hud_shows_mode_armed_battery_and_link(ap_runtime, ap_referee):
    rt, ref = ap_runtime, ap_referee
    rt.runner.run_until(0.5)
    ref.panel.node.value = "quad"
    ref.frame()
    md = ref.panel.hud_md.content
    p = rt.mavlink.ports(2)
    assert "| Mode | hold |" in md
    assert "| Armed | disarmed · ready to arm |" in md
    assert "| Battery | 100.0 % |" in md or "| Battery | 99.9 % |" in md
    assert f"endpoint up (sysid 3, GCS {p.gcs_local}, offboard {p.offboard_local})" in md
    assert "never heard from a client" in md
    ref.panel.node.value = "wing-1"
    md = ref.panel.hud_md.content
    assert "| Mode | mission |" in md and "| Armed | armed |" in md
    assert "MISSION" in ref.panel.hud_svg.content


def test_labels_show_node_id_and_mode(ap_runtime, ap_referee):
    rt, ref = ap_runtime, ap_referee
    rt.runner.run_until(0.3)
    ref.frame()
    assert ref.layers["labels"].texts(rt.runner.latest) == ["wing-1 · mission", "wing-2 · mission", "quad · hold"]


def test_missions_and_homes_come_from_the_autopilots(ap_runtime, ap_referee):
    from mavlink_client import Client, mission_items, upload_mission

    rt, ref = ap_runtime, ap_referee
    snap = rt.runner.run_until(1.0)
    missions = ref.layers["missions"]
    assert _frames_until(ref, lambda: sorted(missions._paths) == [0, 1])  # the items asked for have come back
    origin = snap.origin
    assert sorted(missions._paths) == [0, 1]  # the quad has no mission
    for i in (0, 1):
        h = node(rt.runner, i)
        items, home = h.mission_items(), h.status().home
        wps = [_enu(it.lat_deg, it.lon_deg, home.alt_amsl_m + it.alt_m, origin) for it in items[:2]]
        assert np.allclose(missions._waypoints[i], wps, atol=0.05)
        # the DO_JUMP back to item 0 closes the patrol loop
        assert np.allclose(missions._paths[i], [wps[0], wps[1], wps[0]], atol=0.05)
    paths, points = missions._nodes
    assert paths.points.shape == (4, 2, 3) and points.points.shape == (4, 3)
    homes = ref.layers["homes"].points
    for i in range(3):
        home = rt.runner.latest.autopilot_status(i).home
        assert np.allclose(homes[i], _enu(home.lat_deg, home.lon_deg, home.alt_amsl_m, origin) + (0, 0, 0.1), atol=0.05)

    # A ground station uploads a mission to the quad over MAVLink: the layer follows.
    c = Client(rt.mavlink.ports(2).gcs_local, target=3)
    try:
        ack = upload_mission(c, mission_items(4, target=3))
        assert ack is not None and ack.type == 0
    finally:
        c.close()
    snap = rt.runner.run_until(1.2)
    # the mission version changed in the snapshot: that node's items are asked for, and come back
    assert _frames_until(ref, lambda: 2 in missions._paths)
    assert len(missions._waypoints[2]) == 4
    home = rt.runner.latest.autopilot_status(2).home
    assert np.allclose(missions._waypoints[2][3], _enu(47.003, 8.0, home.alt_amsl_m + 33.0, origin), atol=0.05)
    assert missions._nodes[1].points.shape == (8, 3)

    # Same length, other positions (no count change): a new mission version, read again at once.
    quad = node(rt.runner, 2)
    quad.mission_upload([dataclasses.replace(it, lat_deg=it.lat_deg + 0.001) for it in quad.mission_items()])
    moved = _enu(47.004, 8.0, home.alt_amsl_m + 33.0, origin)
    assert _frames_until(ref, lambda: np.allclose(missions._waypoints[2][3], moved, atol=0.05))


def _frames_until(ref, cond, timeout_s: float = 5.0) -> bool:
    """Referee frames until ``cond()`` (a query's answer comes back on the simulation thread)."""
    import time

    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        ref.frame()
        if cond():
            return True
        time.sleep(0.01)
    return False


def test_the_referee_reads_the_snapshot_and_asks_for_missions_only_when_they_change(ap_runtime, ap_referee):
    rt, ref = ap_runtime, ap_referee
    rt.runner.run_until(0.5)
    ref.frame()
    ref.frame()
    before = ref.sources.queries
    for t in (0.6, 0.7, 0.8, 0.9):
        rt.runner.run_until(t)
        ref.frame()
    assert ref.sources.queries == before  # status, homes, readiness: all from the snapshot's table
    node(rt.runner, 2).mission_clear()  # a new mission version for node 2: its items are asked for, once
    rt.runner.run_until(1.0)
    assert _frames_until(ref, lambda: not ref.sources._asked)
    for _ in range(5):
        ref.frame()
    assert ref.sources.queries == before + 1
