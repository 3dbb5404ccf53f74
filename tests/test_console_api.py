"""``/api/console/…`` over TestClient against real nodes (tiny.yaml: 2 fixed wings, 1 quad), and the auth rules."""

from __future__ import annotations

import importlib.util
import json
import logging
from pathlib import Path

import pytest

from console_helpers import CONSOLE_YAML, start_endpoints
from imflysim.api.auth import UnsafeBindError, check_bind, is_loopback
from imflysim.settings import PROJECT_ROOT, Settings

DATA = Path(__file__).parent / "data" / "console"
SQUARE = (DATA / "square.waypoints").read_text()


# estimator: truth — the console's answers are checked from t = 0 (home, ready to arm); the EKF's
# alignment delay is tests/test_estimator.py's


@pytest.fixture
def api_settings(tmp_path):
    """Our own models (they fly the autopilot the endpoints speak for): 2 blue fixed wings, 1 red quad."""
    (tmp_path / "console.yaml").write_text(CONSOLE_YAML)
    return Settings(scenario=tmp_path / "console.yaml", scenarios_dir=tmp_path, referee_port=0, mavlink=False)


@pytest.fixture
def api_runtime(api_settings):
    from imflysim.runtime import Runtime

    runtime = Runtime(api_settings, speed=1.0)
    yield runtime
    runtime.close()


def _client(settings, runtime):
    from fastapi.testclient import TestClient

    from imflysim.api import create_app

    if getattr(runtime, "mavlink", None) is None:
        start_endpoints(runtime)
        runtime.set_speed(1.0)
        runtime.start()
    return TestClient(create_app(settings, runtime))


@pytest.fixture
def client(api_settings, api_runtime):
    with _client(api_settings, api_runtime) as c:
        c.get("/api/console/nodes")
        svc = c.app.state.console
        assert svc.wait_connected(timeout_s=10) == []
        yield c


def test_nodes_show_link_and_telemetry(client):
    nodes = client.get("/api/console/nodes").json()
    assert [n["node_id"] for n in nodes] == ["fw-1", "fw-2", "quad"]
    assert {n["camp"] for n in nodes} == {"blue", "red"}
    fw = nodes[0]
    assert fw["link"]["state"] == "connected" and fw["link"]["system_id"] == 1
    one = client.get("/api/console/nodes/quad").json()
    assert one["link"]["system_id"] == 3
    assert client.get("/api/console/nodes/nope").status_code == 404


def test_params_push_and_downloads(client):
    res = client.post(
        "/api/console/params", json={"nodes": "all", "params": {"NAV_ACC_RAD": 5.5, "RTL_RETURN_ALT": 999}}
    )
    assert res.status_code == 200
    body = res.json()
    assert [r["node_id"] for r in body["results"]] == ["fw-1", "fw-2", "quad"]
    for r in body["results"]:
        o = {p["name"]: p for p in r["params"]}
        assert (
            r["status"] == "partial"
            and o["NAV_ACC_RAD"]["status"] == "ok"
            and o["RTL_RETURN_ALT"]["status"] == "refused"
        )
    for fmt, needle in (("params", "\tNAV_ACC_RAD\t5.5\t9"), ("txt", "NAV_ACC_RAD=5.5"), ("yaml", "NAV_ACC_RAD: 5.5")):
        r = client.get(f"/api/console/nodes/quad/params?format={fmt}")
        assert r.status_code == 200 and needle in r.text, (fmt, r.text[:300])
        assert "attachment" in r.headers["content-disposition"]
    read = client.post("/api/console/params/read", json={"nodes": ["fw-1", "quad"], "names": ["NAV_ACC_RAD"]}).json()
    assert [r["values"]["NAV_ACC_RAD"]["value"] for r in read["results"]] == [5.5, 5.5]


def test_mission_push_from_file_and_download_in_each_format(client):
    res = client.post(
        "/api/console/mission",
        json={
            "nodes": ["fw-1", "fw-2"],
            "format": "wpl",
            "content": SQUARE,
            "formation": {"type": "pattern", "pattern": "echelon"},
            "altitude_separation_m": 5,
        },
    )
    assert res.status_code == 200, res.text
    body = res.json()
    assert body["ok_count"] == 2 and body["item_count"] == 6
    lead = client.get("/api/console/nodes/fw-1/mission?format=json").json()["items"]
    wing = client.get("/api/console/nodes/fw-2/mission?format=json").json()["items"]
    assert wing[1]["alt_m"] == lead[1]["alt_m"] + 5 and wing[1]["lat_deg"] != lead[1]["lat_deg"]
    from imflysim.console import mission_files

    for fmt in ("wpl", "plan", "csv"):
        text = client.get(f"/api/console/nodes/fw-1/mission?format={fmt}").text
        items, _ = mission_files.parse(fmt, text)
        assert any(round(it.lat_deg, 6) == round(lead[1]["lat_deg"], 6) for it in items), fmt


def test_invalid_file_is_refused_with_line_and_field_and_nothing_is_pushed(client):
    before = client.get("/api/console/nodes/quad/mission?format=json").json()["items"]
    bad = SQUARE.replace("47.399000", "north", 1)
    res = client.post("/api/console/mission", json={"nodes": "all", "format": "wpl", "content": bad})
    assert res.status_code == 422
    (problem,) = res.json()["detail"]["problems"]
    assert problem["path"] == "line 6" and "latitude 'north' is not a number" in problem["message"]
    assert client.get("/api/console/nodes/quad/mission?format=json").json()["items"] == before
    res = client.post("/api/console/files/params", json={"format": "txt", "content": "A=1\nB=x\n"})
    assert res.status_code == 422 and res.json()["detail"]["problems"][0]["path"] == "line 2, field value"
    # the caller's name for the text is where the message says the problem is
    res = client.post("/api/console/files/params", json={"format": "txt", "content": "B=x\n", "filename": "gains.txt"})
    assert res.status_code == 422 and res.json()["detail"]["source"] == "gains.txt"
    res = client.post(
        "/api/console/files/mission", json={"format": "wpl", "content": bad, "filename": "square.waypoints"}
    )
    assert res.status_code == 422 and res.json()["detail"]["source"] == "square.waypoints"


def test_plan_geofence_reported_ignored(client):
    plan = (DATA / "survey.plan").read_text()
    res = client.post("/api/console/files/mission", json={"format": "plan", "content": plan}).json()
    assert len(res["items"]) == 5 and any("geoFence" in s for s in res["ignored"])
    assert res["home"] == {"lat_deg": 47.397742, "lon_deg": 8.545594, "alt_amsl_m": 488}
    out = client.post(
        "/api/console/files/mission/export", json={"format": "plan", "items": res["items"], "home": res["home"]}
    ).json()
    assert out["filename"] == "mission.plan" and '"fileType": "Plan"' in out["content"]
    assert json.loads(out["content"])["mission"]["plannedHomePosition"] == [47.397742, 8.545594, 488]


def test_param_types_of_a_file_go_with_the_push_and_a_mismatch_is_refused(client):
    """A .params file's MAV_PARAM_TYPE reaches the push; the node's own type decides (QGC skips a mismatch)."""
    text = (
        "1\t1\tNAV_ACC_RAD\t6.000000000000000000\t9\n"  # REAL32, whole-valued
        "1\t1\tBAT1_N_CELLS\t4\t6\n"  # INT32
        "1\t1\tMIS_TAKEOFF_ALT\t5\t6\n"
    )  # the file says INT32; the node's is REAL32
    parsed = client.post("/api/console/files/params", json={"format": "params", "content": text}).json()
    assert parsed["types"] == {"NAV_ACC_RAD": 9, "BAT1_N_CELLS": 6, "MIS_TAKEOFF_ALT": 6}
    before = client.post("/api/console/params/read", json={"nodes": ["quad"], "names": ["MIS_TAKEOFF_ALT"]}).json()
    res = client.post(
        "/api/console/params", json={"nodes": ["quad"], "params": parsed["params"], "types": parsed["types"]}
    ).json()
    out = {p["name"]: p for p in res["results"][0]["params"]}
    assert out["NAV_ACC_RAD"]["status"] == "ok" and out["NAV_ACC_RAD"]["value"] == 6.0
    assert out["BAT1_N_CELLS"]["status"] == "ok" and out["BAT1_N_CELLS"]["value"] == 4
    assert out["MIS_TAKEOFF_ALT"]["status"] == "refused"
    assert (
        out["MIS_TAKEOFF_ALT"]["message"] == "type mismatch: the file says INT32 (6), the node has REAL32 (9); not sent"
    )
    after = client.post(
        "/api/console/params/read",
        json={"nodes": ["quad"], "names": ["MIS_TAKEOFF_ALT", "NAV_ACC_RAD", "BAT1_N_CELLS"]},
    ).json()
    values = after["results"][0]["values"]
    assert values["MIS_TAKEOFF_ALT"] == before["results"][0]["values"]["MIS_TAKEOFF_ALT"]  # unchanged
    assert (values["NAV_ACC_RAD"]["mav_type"], values["BAT1_N_CELLS"]["mav_type"]) == (9, 6)
    # export writes the file's codes, whole-valued REAL32 included; a node's download writes the node's
    out = client.post(
        "/api/console/files/params/export",
        json={"format": "params", "params": parsed["params"], "types": parsed["types"]},
    ).json()["content"]
    assert "\tNAV_ACC_RAD\t6.0\t9\n" in out and "\tBAT1_N_CELLS\t4\t6\n" in out and "\tMIS_TAKEOFF_ALT\t5\t6\n" in out
    node_file = client.get("/api/console/nodes/quad/params?format=params").text
    assert "\tNAV_ACC_RAD\t6.0\t9\n" in node_file and "\tBAT1_N_CELLS\t4\t6\n" in node_file
    bad = client.post("/api/console/params", json={"nodes": ["quad"], "params": {"NAV_ACC_RAD": 6}, "types": {"X": 9}})
    assert bad.status_code == 422 and "types names parameters that params does not: X" in bad.text


def _near(plan_text: str, lat_deg: float, lon_deg: float) -> str:
    """A real .plan moved so that its home is at (lat, lon): the same mission, beside our nodes."""
    plan = json.loads(plan_text)
    home = plan["mission"]["plannedHomePosition"]
    d_lat, d_lon = lat_deg - home[0], lon_deg - home[1]
    for it in plan["mission"]["items"]:
        if it["params"][4] or it["params"][5]:
            it["params"][4] += d_lat
            it["params"][5] += d_lon
    plan["mission"]["plannedHomePosition"] = [lat_deg, lon_deg, home[2]]
    return json.dumps(plan)


def test_a_real_plan_pushed_keeps_its_nan_yaw_says_what_is_stepped_over_and_downloads_with_the_nodes_home(client):
    quad = client.get("/api/console/nodes/quad").json()["telemetry"]
    plan = _near((DATA.parent / "mavsdk" / "qgroundcontrol_sample.plan").read_text(), quad["lat_deg"], quad["lon_deg"])
    res = client.post("/api/console/mission", json={"nodes": ["quad"], "format": "plan", "content": plan}).json()
    assert res["ok_count"] == 1, res  # verified by download: the null yaw came back as null
    assert any(s.startswith("IMAGE_START_CAPTURE (2000) at item 2") for s in res["ignored"]), res["ignored"]
    node = client.get("/api/console/nodes/quad/mission?format=json").json()
    assert [it["param4"] for it in node["items"][:2]] == [None, None]  # NaN yaw, not 0 (north)
    home = node["home"]
    t = client.get("/api/console/nodes/quad").json()["telemetry"]
    assert home == {"lat_deg": t["home_lat_deg"], "lon_deg": t["home_lon_deg"], "alt_amsl_m": t["home_alt_amsl_m"]}
    wpl = client.get("/api/console/nodes/quad/mission?format=wpl").text.splitlines()
    assert [float(x) for x in wpl[1].split("\t")[8:11]] == pytest.approx(
        [home["lat_deg"], home["lon_deg"], home["alt_amsl_m"]], abs=1e-3
    )
    assert wpl[2].split("\t")[7] == "nan"
    plan_out = json.loads(client.get("/api/console/nodes/quad/mission?format=plan").text)
    assert plan_out["mission"]["plannedHomePosition"] == [home["lat_deg"], home["lon_deg"], home["alt_amsl_m"]]
    items = client.post("/api/console/mission", json={"nodes": ["quad"], "items": node["items"]}).json()
    assert items["ok_count"] == 1 and any("IMAGE_START_CAPTURE (2000)" in s for s in items["ignored"])
    refused = client.post("/api/console/files/mission/export", json={"format": "wpl", "items": node["items"]})
    assert refused.status_code == 422 and refused.json()["detail"]["problems"][0]["path"] == "home"


def test_commands_per_node(client):
    res = client.post("/api/console/command", json={"nodes": ["quad"], "command": "set_mode", "args": {"mode": "hold"}})
    assert res.status_code == 200 and res.json()["results"][0]["node_id"] == "quad"
    bad = client.post("/api/console/command", json={"nodes": ["quad"], "command": "goto", "args": {"lat_deg": 1}})
    assert bad.status_code == 400 and "goto needs lat_deg and lon_deg" in bad.json()["detail"]
    assert client.post("/api/console/command", json={"nodes": ["quad"], "command": "loop"}).status_code == 422


def test_external_endpoint_by_address(client):
    res = client.post("/api/console/nodes", json={"node_id": "px4-sitl", "port": 9, "camp": "red", "system_id": 1})
    assert res.status_code == 200 and res.json()["external"] and res.json()["link"]["state"] == "waiting"
    r = client.post(
        "/api/console/command", json={"nodes": ["px4-sitl", "quad"], "command": "hold", "timeout_s": 0.1, "retries": 0}
    ).json()
    assert [x["status"] for x in r["results"]][0] == "no_answer"
    assert client.delete("/api/console/nodes/px4-sitl").json()["node_id"] == "px4-sitl"
    assert client.delete("/api/console/nodes/quad").status_code == 400


def test_the_console_runs_in_its_own_process_and_a_dead_one_is_replaced(client):
    import os
    import time

    from imflysim.console.process import ConsoleGone
    from imflysim.errors import NotFoundError

    svc = client.app.state.console
    assert svc.alive and svc.process.pid != os.getpid()
    with pytest.raises(NotFoundError):  # the child's exceptions reach the caller as themselves
        svc.nodes(["nope"])
    svc.process.kill()
    deadline = time.monotonic() + 10
    while svc.alive and time.monotonic() < deadline:
        time.sleep(0.02)
    with pytest.raises(ConsoleGone):
        svc.node_ids()
    assert client.get("/api/console/nodes").status_code == 200  # the next request starts a new console
    fresh = client.app.state.console
    assert fresh is not svc and fresh.alive and fresh.wait_connected(timeout_s=10) == []
    res = client.post("/api/console/params", json={"nodes": ["quad"], "params": {"NAV_ACC_RAD": 4.5}}).json()
    assert res["ok_count"] == 1


# -- auth -------------------------------------------------------------------------------------
def _with_tokens(settings: Settings) -> Settings:
    return Settings(
        scenario=settings.scenario,
        scenarios_dir=settings.scenarios_dir,
        referee_port=0,
        mavlink=False,
        admin_token="admin-secret-1",
        operator_tokens={"blue": "blue-secret-2", "red": "red-secret-3"},
    )


def test_auth_rules(api_settings, api_runtime, caplog):
    caplog.set_level(logging.DEBUG)
    settings = _with_tokens(api_settings)
    with _client(settings, api_runtime) as c:

        def get(path, token=None):
            return c.get(path, headers={"Authorization": f"Bearer {token}"} if token else {})

        assert get("/api/console/nodes").status_code == 401
        assert get("/api/console/nodes", "wrong").status_code == 401
        assert get("/api/console/nodes").headers["www-authenticate"] == "Bearer"
        blue = get("/api/console/nodes", "blue-secret-2").json()
        assert [n["node_id"] for n in blue] == ["fw-1", "fw-2"]
        assert [n["node_id"] for n in get("/api/console/nodes", "admin-secret-1").json()] == ["fw-1", "fw-2", "quad"]
        assert get("/api/console/whoami", "red-secret-3").json() == {"role": "operator", "camp": "red", "auth": True}
        assert get("/api/console/nodes/quad", "blue-secret-2").status_code == 403
        h = {"Authorization": "Bearer blue-secret-2"}
        r = c.post("/api/console/command", headers=h, json={"nodes": ["fw-1", "quad"], "command": "hold"})
        assert r.status_code == 403 and "quad" in r.json()["detail"]
        r = c.post("/api/console/command", headers=h, json={"nodes": "all", "command": "hold", "timeout_s": 0.2})
        assert [x["node_id"] for x in r.json()["results"]] == ["fw-1", "fw-2"]
        # a camp by name: the caller's own, not another's; an unknown one is named in the 404
        r = c.post(
            "/api/console/command", headers=h, json={"nodes": {"camp": "blue"}, "command": "hold", "timeout_s": 0.2}
        )
        assert r.status_code == 200 and [x["node_id"] for x in r.json()["results"]] == ["fw-1", "fw-2"]
        r = c.post("/api/console/command", headers=h, json={"nodes": {"camp": "red"}, "command": "hold"})
        assert r.status_code == 403 and "red" in r.json()["detail"]
        admin = {"Authorization": "Bearer admin-secret-1"}
        r = c.post(
            "/api/console/command", headers=admin, json={"nodes": {"camp": "red"}, "command": "hold", "timeout_s": 0.2}
        )
        assert r.status_code == 200 and [x["node_id"] for x in r.json()["results"]] == ["quad"]
        r = c.post(
            "/api/console/params", headers=admin, json={"nodes": {"camp": "green"}, "params": {"NAV_ACC_RAD": 3}}
        )
        assert r.status_code == 404 and "no camp 'green' (camps: blue, red)" in r.json()["detail"]
        r = c.post("/api/console/command", headers=admin, json={"nodes": {"camp": "red", "x": 1}, "command": "hold"})
        assert r.status_code == 422
        assert c.post("/api/console/nodes", headers=h, json={"node_id": "x", "port": 9}).status_code == 403
        assert (
            c.get("/api/console/nodes/quad/mission", headers={"Authorization": "Bearer red-secret-3"}).status_code
            == 200
        )
    for secret in ("admin-secret-1", "blue-secret-2", "red-secret-3"):
        assert secret not in caplog.text and secret not in repr(settings) and secret not in str(settings.model_dump())


def test_map_tiles_are_a_setting_and_a_bad_template_is_refused(client):
    assert client.get("/api/console/map").json() == {
        "tiles_url": "https://tile.openstreetmap.org/{z}/{x}/{y}.png",
        "attribution": "© OpenStreetMap contributors",
    }
    assert Settings(map_tiles_url="", referee_port=0).map_tiles_url == ""  # no tiles switch on the page
    with pytest.raises(ValueError, match=r"map_tiles_url must contain .*\{y\} missing"):
        Settings(map_tiles_url="http://tiles.local/{z}/{x}.png", referee_port=0)


def test_open_console_only_on_loopback():
    assert is_loopback("127.0.0.1") and is_loopback("::1") and is_loopback("localhost") and is_loopback("127.3.4.5")
    assert not is_loopback("0.0.0.0") and not is_loopback("192.168.1.5") and not is_loopback("example.org")
    check_bind(Settings(host="127.0.0.1", referee_port=0))
    with pytest.raises(UnsafeBindError, match="refusing to bind 0.0.0.0"):
        check_bind(Settings(host="0.0.0.0", referee_port=0))
    check_bind(Settings(host="0.0.0.0", referee_port=0, admin_token="x"))
    check_bind(Settings(host="0.0.0.0", referee_port=0, operator_tokens={"red": "y"}))


def test_typescript_types_follow_the_openapi_schema():
    spec = importlib.util.spec_from_file_location("gen_openapi", PROJECT_ROOT / "frontend" / "gen_openapi.py")
    gen = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(gen)
    committed = (PROJECT_ROOT / "frontend" / "openapi.json").read_text()
    assert committed == gen.text(), "the console API changed: run `cd frontend && npm run gen` and commit"


def test_console_process_calls_from_many_threads_and_bad_arguments():
    """Calls from several threads at once each get their own answer; arguments that cannot
    travel fail at the caller, and the process goes on."""
    import concurrent.futures

    from imflysim.console.process import ConsoleProcess

    with ConsoleProcess() as console:
        for k in range(8):
            console.add_external(f"x{k}", "127.0.0.1", 9 + k, camp=f"c{k % 3}")
        with concurrent.futures.ThreadPoolExecutor(8) as pool:
            camps = list(pool.map(console.camp_of, [f"x{k}" for k in range(8)] * 5))
        assert camps == [f"c{k % 3}" for k in range(8)] * 5
        import pickle

        with pytest.raises((pickle.PicklingError, AttributeError, TypeError)):
            console.call("nodes", [lambda: None])  # a lambda does not pickle
        assert console._pending == {}  # nothing left waiting for an answer that cannot come
        with pytest.raises(AttributeError):
            console.call("close")  # only the service's public operations
        assert len(console.node_ids()) == 8 and console.alive
