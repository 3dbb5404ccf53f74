"""REST API: every route, its error paths, and that bad input changes nothing (real JSBSim)."""

from __future__ import annotations

import json
import math
import textwrap

import pytest
import yaml
from fastapi.testclient import TestClient

import imflysim
from api_helpers import sim, time_advances, wait_for
from conftest import PAIR_YAML, TINY_YAML
from imflysim.api import create_app
from imflysim.api.errors import status_of
from imflysim.errors import IMFlySimError, ModelError, NotFoundError, ScenarioError, SimStateError
from imflysim.schema.api import NodeState
from imflysim.schema.scenario import Scenario


# -- health, pages, OpenAPI ------------------------------------------------------------
def test_health(api_client):
    r = api_client.get("/api/health")
    assert r.status_code == 200
    assert r.json() == {"status": "ok", "version": imflysim.__version__}


def test_landing_page_links_and_controls(api_client):
    r = api_client.get("/")
    assert r.status_code == 200
    assert r.headers["content-type"].startswith("text/html")
    page = r.text
    assert "<title>IMFlySim</title>" in page
    for target in ('href="/referee/"', 'href="/console/"', 'href="/docs"', '"/api/sim"', '"/api/sim/" +'):
        assert target in page
    for action in ("start", "pause", "resume", "reset"):
        assert f'data-action="{action}"' in page
    assert imflysim.__version__ in page and "{{version}}" not in page
    icon = api_client.get("/favicon.ico")  # what every browser asks for: no 404 in its console or our log
    assert icon.status_code == 200 and icon.headers["content-type"] == "image/svg+xml" and icon.text.startswith("<svg")


def test_openapi_every_route_has_summary_and_typed_response(api_client):
    assert api_client.get("/docs").status_code == 200
    spec = api_client.get("/openapi.json").json()
    ops = [(path, method, op) for path, item in spec["paths"].items() for method, op in item.items()]
    assert len(ops) >= 12
    for path, method, op in ops:
        assert op.get("summary"), f"{method} {path} has no summary"
        if path in ("/", "/signin"):  # pages
            continue
        if "204" in op["responses"]:  # nothing to answer (sign out)
            continue
        content = op["responses"]["200"]["content"]
        # images: the camera; zips: a recording
        body = content.get("application/json") or content.get("image/png") or content.get("application/zip")
        schema = body["schema"]
        assert schema, f"{method} {path} has no response model"
    for code, model in (("409", "ErrorResponse"),):
        assert spec["paths"]["/api/sim/start"]["post"]["responses"][code]["content"]["application/json"]["schema"][
            "$ref"
        ].endswith(model)
    put = spec["paths"]["/api/scenario"]["put"]
    assert put["responses"]["422"]["content"]["application/json"]["schema"]["$ref"].endswith("ScenarioErrorResponse")
    assert {"application/json", "application/yaml", "text/plain"} <= set(put["requestBody"]["content"])


# -- simulation control --------------------------------------------------------------
def test_sim_lifecycle_and_409s(api_client):
    s = sim(api_client)
    assert s["state"] == "ready" and s["time_s"] == 0.0 and s["node_count"] == 3
    assert s["speed"] is None and s["scenario"] == "tiny"

    for action in ("pause", "resume"):
        r = api_client.post(f"/api/sim/{action}")
        assert r.status_code == 409
        assert f"cannot {action}" in r.json()["detail"] and "ready" in r.json()["detail"]

    r = api_client.post("/api/sim/start")
    assert r.status_code == 200 and r.json()["state"] == "running"
    assert api_client.post("/api/sim/start").status_code == 409
    assert api_client.post("/api/sim/resume").status_code == 409
    t = time_advances(api_client)
    wait_for(lambda: sim(api_client)["achieved_rtf"] > 0, what="a measured real-time factor")

    r = api_client.post("/api/sim/pause")
    assert r.status_code == 200 and r.json()["state"] == "paused"
    assert r.json()["achieved_rtf"] == 0.0
    paused_at = sim(api_client)["time_s"]
    assert paused_at >= t
    assert api_client.post("/api/sim/pause").status_code == 409
    r = api_client.post("/api/sim/start")
    assert r.status_code == 409 and "reset first" in r.json()["detail"]
    assert sim(api_client)["time_s"] == paused_at

    r = api_client.post("/api/sim/resume")
    assert r.status_code == 200 and r.json()["state"] == "running"
    time_advances(api_client, paused_at)

    r = api_client.post("/api/sim/reset")
    assert r.status_code == 200
    assert r.json()["state"] == "ready" and r.json()["time_s"] == 0.0 and r.json()["frame"] == 0
    assert r.json()["node_count"] == 3


@pytest.mark.parametrize(
    "body, expected",
    [
        ({"speed": 2.0}, 2.0),
        ({"speed": 1}, 1.0),
        ({"speed": 0.5}, 0.5),
        ({"speed": "max"}, None),
        ({"speed": None}, None),
    ],
)
def test_set_speed(api_client, body, expected):
    api_client.put("/api/sim/speed", json={"speed": 3.0})
    r = api_client.put("/api/sim/speed", json=body)
    assert r.status_code == 200
    assert r.json()["speed"] == expected
    assert sim(api_client)["speed"] == expected


@pytest.mark.parametrize(
    "body",
    [
        {"speed": 0},
        {"speed": -1},
        {"speed": 1e6},
        {"speed": "fast"},
        {"speed": "2"},
        {"speed": True},
        {},
        {"speed": 2, "extra": 1},
        [2],
    ],
)
def test_set_speed_rejects_bad_values(api_client, body):
    api_client.put("/api/sim/speed", json={"speed": 4.0})
    r = api_client.put("/api/sim/speed", json=body)
    assert r.status_code == 422
    assert sim(api_client)["speed"] == 4.0


# -- scenario ----------------------------------------------------------------------
def test_get_scenario(api_client, api_runtime):
    r = api_client.get("/api/scenario")
    assert r.status_code == 200
    assert r.json() == api_runtime.scenario.model_dump(mode="json")
    assert r.json()["name"] == "tiny"
    assert Scenario.model_validate(r.json()) == api_runtime.scenario


def _check_pair_loaded(client, r):
    assert r.status_code == 200, r.text
    body = r.json()
    assert body["scenario"]["name"] == "pair"
    assert body["status"]["state"] == "ready" and body["status"]["node_count"] == 2
    assert client.get("/api/scenario").json()["name"] == "pair"
    assert [n["node_id"] for n in client.get("/api/nodes").json()] == ["lead", "hover"]


def test_put_scenario_json(api_client):
    data = yaml.safe_load(PAIR_YAML)
    _check_pair_loaded(api_client, api_client.put("/api/scenario", json=data))


@pytest.mark.parametrize(
    "content_type", ["application/yaml", "text/yaml", "text/plain; charset=utf-8", "application/x-yaml"]
)
def test_put_scenario_yaml(api_client, content_type):
    r = api_client.put("/api/scenario", content=PAIR_YAML, headers={"content-type": content_type})
    _check_pair_loaded(api_client, r)


def test_put_scenario_resets_a_running_simulation(api_client):
    api_client.post("/api/sim/start")
    time_advances(api_client)
    r = api_client.put("/api/scenario", content=TINY_YAML, headers={"content-type": "application/yaml"})
    assert r.status_code == 200
    assert r.json()["status"]["state"] == "ready" and r.json()["status"]["time_s"] == 0.0


def test_put_scenario_file(api_client):
    _check_pair_loaded(api_client, api_client.put("/api/scenario", params={"file": "pair.yaml"}))


@pytest.mark.parametrize(
    "name, status",
    [
        ("../tiny.yaml", 422),
        ("..%2Ftiny.yaml", 422),
        ("/etc/passwd", 422),
        ("sub/tiny.yaml", 422),
        ("tiny.txt", 422),
        (".hidden.yaml", 422),
        ("missing.yaml", 404),
    ],
)
def test_put_scenario_file_refuses_traversal_and_missing(api_client, name, status):
    r = api_client.put("/api/scenario", params={"file": name})
    assert r.status_code == status
    if status == 404:
        assert "missing.yaml" in r.json()["detail"]
    assert api_client.get("/api/scenario").json()["name"] == "tiny"


def test_put_scenario_file_and_body_is_400(api_client):
    r = api_client.put(
        "/api/scenario", params={"file": "pair.yaml"}, content=PAIR_YAML, headers={"content-type": "application/yaml"}
    )
    assert r.status_code == 400 and "not both" in r.json()["detail"]


def test_put_scenario_unsupported_media_type(api_client):
    r = api_client.put("/api/scenario", content="<scenario/>", headers={"content-type": "application/xml"})
    assert r.status_code == 415


BAD_SCENARIOS = [
    # (content type, body, expected problem path (substring), expected message (substring))
    ("application/yaml", "name: x\norigin: {lat_deg: 47\n", "line", "YAML syntax error"),
    ("application/json", '{"name": "x", ', "line 1", "JSON syntax error"),
    ("application/yaml", TINY_YAML.replace("model: c172x", "model: no_such_plane"), "groups[0].model", "no_such_plane"),
    ("application/yaml", TINY_YAML + "wings: 3\n", "wings", "unknown field"),
    (
        "application/json",
        json.dumps({**yaml.safe_load(TINY_YAML), "origin": {"lat_deg": 95, "lon_deg": 0}}),
        "origin.lat_deg",
        "less than or equal",
    ),
    ("text/plain", "", "", "empty body"),
    ("application/json", "[1, 2]", "", "mapping"),
    ("application/yaml", TINY_YAML.replace("name: quad", "name: fw-1"), "", "collide"),
]


@pytest.mark.parametrize("content_type, body, path, message", BAD_SCENARIOS)
def test_bad_scenario_is_422_and_changes_nothing(api_client, content_type, body, path, message):
    api_client.post("/api/sim/start")
    t0 = time_advances(api_client)
    r = api_client.put("/api/scenario", content=body, headers={"content-type": content_type})
    assert r.status_code == 422, r.text
    detail = r.json()["detail"]
    assert detail["source"] == "<request>"
    assert detail["problems"], detail
    assert any(path in p["path"] and message in p["message"] for p in detail["problems"]), detail
    # the running simulation is untouched and still flying
    s = sim(api_client)
    assert s["state"] == "running" and s["node_count"] == 3 and s["scenario"] == "tiny"
    time_advances(api_client, max(t0, s["time_s"]))
    assert api_client.get("/api/scenario").json()["name"] == "tiny"


def test_list_scenarios(api_client):
    r = api_client.get("/api/scenarios")
    assert r.status_code == 200
    files = {f["file"]: f for f in r.json()}
    assert set(files) == {"broken.yaml", "pair.yaml", "tiny.yaml"}
    assert (
        files["tiny.yaml"]["valid"] and files["tiny.yaml"]["name"] == "tiny" and files["tiny.yaml"]["node_count"] == 3
    )
    assert files["pair.yaml"]["node_count"] == 2
    assert not files["broken.yaml"]["valid"] and "groups" in files["broken.yaml"]["error"]


# -- nodes -------------------------------------------------------------------------
INFO_KEYS = {
    "node_id",
    "index",
    "group",
    "camp",
    "color",
    "model",
    "vehicle_type",
    "link",
    "flown_by",
    "control_names",
    "status",
}


def test_list_nodes(api_client, api_runtime):
    r = api_client.get("/api/nodes")
    assert r.status_code == 200
    nodes = r.json()
    assert [n["node_id"] for n in nodes] == ["fw-1", "fw-2", "quad"]
    assert [n["index"] for n in nodes] == [0, 1, 2]
    for n in nodes:
        assert INFO_KEYS | {"state", "mode", "armed", "shard", "shard_host", "host", "mavlink"} == set(n)
        assert n["mode"] is None and n["armed"] is None  # stock models fly without our autopilot
        assert n["flown_by"] == "none"
        assert n["shard"] == 0 and n["mavlink"] is None  # one shard in the server; no autopilot, no endpoint
        assert all(math.isfinite(v) for v in n["state"].values())
        assert n["status"] == "active"
    fw, quad = nodes[0], nodes[2]
    assert (fw["camp"], fw["color"], fw["model"], fw["vehicle_type"], fw["link"]) == (
        "blue",
        "#3070ff",
        "c172x",
        "fixed_wing",
        "sil",
    )
    assert (quad["camp"], quad["color"], quad["model"], quad["vehicle_type"]) == (
        "red",
        "#ff3030",
        "F450",
        "multicopter",
    )
    snap = api_runtime.runner.latest
    assert fw["state"]["lat_deg"] == snap.node_state(0)["lat_deg"]
    assert fw["state"]["alt_agl_m"] == pytest.approx(300.0, abs=5.0)


def test_get_node(api_client, api_runtime):
    api_client.post("/api/sim/start")
    time_advances(api_client)
    api_client.post("/api/sim/pause")
    r = api_client.get("/api/nodes/quad")
    assert r.status_code == 200
    body = r.json()
    snap = api_runtime.runner.latest
    assert INFO_KEYS | {"frame", "state", "autopilot", "mavlink"} == set(body)
    assert body["autopilot"] is None and body["mavlink"] is None  # stock F450: no autopilot, no endpoint
    assert body["frame"] == snap.frame and body["index"] == 2
    assert body["state"] == snap.node_state(2)
    assert body["state"]["time_s"] > 0


def test_get_unknown_node_is_404(api_client):
    r = api_client.get("/api/nodes/nobody")
    assert r.status_code == 404
    assert "nobody" in r.json()["detail"]


def test_node_state_model_matches_snapshot(api_runtime):
    """NodeState (the REST schema) and Snapshot.node_state must not drift apart."""
    assert set(NodeState.model_fields) == set(api_runtime.runner.latest.node_state(0))


# -- errors and lifespan -------------------------------------------------------------
def test_error_mapping():
    assert status_of(ScenarioError("x", [])) == 422
    assert status_of(ModelError("m")) == 422
    assert status_of(SimStateError("s")) == 409
    assert status_of(NotFoundError("n")) == 404
    assert status_of(IMFlySimError("e")) == 400

    class Custom(SimStateError):
        pass

    assert status_of(Custom("c")) == 409


def test_lifespan_creates_and_closes_runtime(api_settings):
    app = create_app(api_settings)
    with TestClient(app) as client:
        runtime = app.state.runtime
        assert runtime is not None and runtime.scenario.name == "tiny"
        assert client.get("/api/sim").json()["node_count"] == 3
        assert runtime.runner._thread.is_alive()
    assert app.state.runtime is None
    assert not runtime.runner._thread.is_alive()


def test_lifespan_leaves_a_given_runtime_open(api_settings, api_runtime):
    with TestClient(create_app(api_settings, api_runtime)) as client:
        assert client.get("/api/health").status_code == 200
    assert api_runtime.runner._thread.is_alive()


def test_node_detail_has_mode_armed_mission_progress_and_mavlink_ports(tmp_path):
    from fastapi.testclient import TestClient

    from imflysim.api import create_app
    from imflysim.runtime import Runtime
    from imflysim.settings import Settings
    from mavlink_client import free_offset

    scenario = tmp_path / "ap.yaml"
    scenario.write_text(
        textwrap.dedent("""\
        name: ap
        origin: {lat_deg: 47.0, lon_deg: 8.0, alt_m: 400}
        camps: [{name: blue}]
        groups:
          - name: quad
            count: 2
            model: imfly_quad
            camp: blue
            altitude_m: 0
            mission:
              items:
                - {command: takeoff, alt_m: 15}
                - {command: waypoint, north_m: 40, east_m: 0, alt_m: 15}
                - {command: waypoint, north_m: 40, east_m: 40, alt_m: 15}
                - {command: land}
        """)
    )
    offset = free_offset()
    settings = Settings(scenario=scenario, referee_port=0, mavlink_port_offset=offset)
    runtime = Runtime(settings, speed=5.0)  # paced: flat out, the whole mission is over between two polls
    try:
        with TestClient(create_app(settings, runtime)) as client:
            client.post("/api/sim/start")

            def flying_the_mission():
                body = client.get("/api/nodes/quad-2").json()
                return body if body["autopilot"]["mission_current"] >= 1 else None

            body = wait_for(flying_the_mission, what="the mission to progress")
            client.post("/api/sim/pause")
            assert body["autopilot"]["armed"] is True and body["autopilot"]["mode"] == "mission"
            assert body["autopilot"]["mission_count"] == 4
            assert body["mavlink"] == {
                "system_id": 2,
                "gcs_local_port": 18571 + offset,
                "gcs_remote_port": 14550 + offset,
                "offboard_local_port": 14581 + offset,
                "offboard_remote_port": 14541 + offset,
            }
            listed = {n["node_id"]: n for n in client.get("/api/nodes").json()}
            detail = client.get("/api/nodes/quad-1").json()["autopilot"]
            assert (listed["quad-1"]["mode"], listed["quad-1"]["armed"]) == (detail["mode"], detail["armed"])
    finally:
        runtime.close()
