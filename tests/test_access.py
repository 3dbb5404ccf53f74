"""One access policy on every surface (issue 12): the route walk, the camp-isolation matrix over REST, the stream
and the referee proxy, tokens from the settings and the scenario, the sign-in cookie, and the bind rules.

The app runs a real runtime (tiny.yaml: two blue Cessnas fw-1, fw-2 and a red quadcopter, real JSBSim) and, where
the referee is asked for, a real viser server behind the proxy.
"""

from __future__ import annotations

import json
import logging
import socket
from collections.abc import Iterator

import numpy as np
import pytest
from fastapi import APIRouter, FastAPI, WebSocket
from fastapi.routing import APIWebSocketRoute
from fastapi.testclient import TestClient
from starlette.testclient import WebSocketDenialResponse

from conftest import PAIR_YAML, TINY_YAML
from imflysim.access import Need, Policy, Role
from imflysim.api import create_app
from imflysim.api.auth import (
    COOKIE,
    GuardedRoute,
    Observer,
    UnsafeBindError,
    check_bind,
    check_routes,
    rule_of,
    served_routes,
)
from imflysim.api.stream import decode_frame
from imflysim.errors import ScenarioError
from imflysim.runtime import Runtime
from imflysim.schema.scenario import Access
from imflysim.settings import Settings
from imflysim.sim.scenarios import parse_scenario

ADMIN, OBSERVER, RED, BLUE, RED_OBSERVER = (
    "admin-tok-0123",
    "observer-tok-4567",
    "red-tok-89ab",
    "blue-tok-cdef",
    "redobs-tok-1",
)
TOKENS = {
    "admin_token": ADMIN,
    "observer_token": OBSERVER,
    "operator_tokens": {"red": RED, "blue": BLUE},
    "observer_tokens": {"red": RED_OBSERVER},
}
CALLERS = {"none": None, "observer": OBSERVER, "red": RED, "blue": BLUE, "admin": ADMIN}
"""The matrix's rows: no token, an all-camps observer, the two camp operators, the admin."""
ALL, BLUE_NODES, RED_NODES = ["fw-1", "fw-2", "quad"], ["fw-1", "fw-2"], ["quad"]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def bearer(token: str | None) -> dict[str, str]:
    return {"Authorization": f"Bearer {token}"} if token else {}


@pytest.fixture
def secured_settings(api_settings) -> Settings:
    return api_settings.model_copy(update={"mavlink": False, **{k: _secret(v) for k, v in TOKENS.items()}})


def _secret(value):
    from pydantic import SecretStr

    return {k: SecretStr(v) for k, v in value.items()} if isinstance(value, dict) else SecretStr(value)


@pytest.fixture
def secured(secured_settings) -> Iterator[tuple[TestClient, Runtime]]:
    """Tokens configured; the runtime at speed "max", not started; no referee."""
    runtime = Runtime(secured_settings, speed=None)
    try:
        with TestClient(create_app(secured_settings, runtime)) as client:
            yield client, runtime
    finally:
        runtime.close()


@pytest.fixture
def refereed(secured_settings) -> Iterator[tuple[TestClient, Runtime]]:
    """Tokens configured and a real referee (viser) behind the proxy."""
    settings = secured_settings.model_copy(update={"referee_port": free_port()})
    runtime = Runtime(settings, speed=None)
    try:
        with TestClient(create_app(settings, runtime)) as client:
            yield client, runtime
    finally:
        runtime.close()


# -- the route walk -------------------------------------------------------------------------------
def test_every_route_in_the_openapi_and_every_websocket_declares_its_need(secured):
    client, _ = secured
    app = client.app
    served = served_routes(app)
    by_operation = {
        (path, method): route for path, route in served for method in (getattr(route, "methods", None) or ())
    }
    spec = client.get("/openapi.json").json()
    operations = [(path, method.upper()) for path, item in spec["paths"].items() for method in item]
    assert len(operations) >= 30
    for path, method in operations:
        route = by_operation.get((path, method))
        assert route is not None, f"{method} {path} is in the OpenAPI but not served"
        need = rule_of(route)
        assert need is not None, f"{method} {path} declares no access rule"
        if need > Need.PUBLIC:  # and says so in its description
            assert {"401", "403"} <= set(spec["paths"][path][method.lower()]["responses"]), f"{method} {path}"
    websockets = [(path, route) for path, route in served if isinstance(route, APIWebSocketRoute)]
    assert {path for path, _ in websockets} == {
        "/api/stream",
        "/api/nodes/{node_id}/companion",
        "/api/nodes/{node_id}/camera/stream",
        "/referee",
        "/referee/{path:path}",
    }
    for path, route in websockets:
        assert rule_of(route) is not None, f"WS {path} declares no access rule"
    for path, route in served:  # and the rest (pages, the console's static files, the referee's assets)
        assert rule_of(route) is not None, f"{path} declares no access rule"
    needs = {path: rule_of(route) for path, route in served}
    assert needs["/api/health"] is Need.PUBLIC and needs["/api/sim/start"] is Need.ADMIN
    assert needs["/api/console/command"] is Need.OPERATE and needs["/api/nodes"] is Need.OBSERVE
    assert needs["/referee/{path:path}"] is Need.ADMIN and needs["/api/stream"] is Need.OBSERVE
    assert needs["/api/nodes/{node_id}/companion"] is Need.OPERATE
    assert needs["/api/nodes/{node_id}/camera/stream"] is Need.OBSERVE
    assert needs["/api/nodes/{node_id}/detections"] is Need.OBSERVE


def test_a_route_without_a_rule_is_refused():
    router = APIRouter(route_class=GuardedRoute)
    with pytest.raises(RuntimeError, match="declares no access rule"):

        @router.get("/open-by-mistake")
        def open_by_mistake() -> dict:
            return {}

    app = FastAPI()
    ws_router = APIRouter(route_class=GuardedRoute)

    @ws_router.websocket("/ws-by-mistake")
    async def ws_by_mistake(ws: WebSocket) -> None:
        await ws.accept()

    @ws_router.websocket("/ws-declared")
    async def ws_declared(ws: WebSocket, caller: Observer) -> None:
        await ws.accept()

    app.include_router(ws_router, prefix="/x")
    with pytest.raises(RuntimeError, match=r"/x/ws-by-mistake\): no access rule") as info:
        check_routes(app)
    assert "ws-declared" not in str(info.value)


def _concrete(path: str) -> str:
    return path.replace("{node_id}", "quad").replace("{path:path}", "")


def test_every_route_refuses_no_token_and_a_role_that_does_not_reach_it(secured):
    client, runtime = secured
    scenario, snapshot = runtime.scenario, runtime.runner.latest
    below = {Need.OBSERVE: [], Need.OPERATE: [OBSERVER, RED_OBSERVER], Need.ADMIN: [OBSERVER, RED_OBSERVER, RED]}
    checked = 0
    for path, route in served_routes(client.app):
        need = rule_of(route)
        url = _concrete(path)
        if isinstance(route, APIWebSocketRoute):
            if need is Need.PUBLIC:
                continue
            for token, status in [(None, 401), ("not-a-token", 401)] + [(t, 403) for t in below[need]]:
                with pytest.raises(WebSocketDenialResponse) as info:
                    with client.websocket_connect(url, headers=bearer(token)):
                        pass
                assert info.value.status_code == status, (url, token)
                checked += 1
            continue
        for method in sorted(getattr(route, "methods", None) or ()):
            if method == "HEAD":
                continue
            if need is Need.PUBLIC:
                r = client.request(method, url)
                assert r.status_code not in (401, 403), (method, url)
                continue
            for token, status in [(None, 401), ("not-a-token", 401)] + [(t, 403) for t in below[need]]:
                r = client.request(method, url, headers=bearer(token), json={})
                assert r.status_code == status, (method, url, token, r.text)
                assert "detail" in r.json()
                if status == 401:
                    assert r.headers["www-authenticate"] == "Bearer"
                checked += 1
    assert checked > 60
    # nothing was changed by any of it
    assert runtime.scenario is scenario and runtime.runner.latest is snapshot and runtime.runner.state.value == "ready"


# -- the camp-isolation matrix --------------------------------------------------------------------
REST_MATRIX = {
    # caller: (GET /api/nodes ids, GET /api/nodes/quad, GET /api/scenario groups, POST /api/sim/pause)
    "none": (401, 401, 401, 401),
    "observer": (ALL, 200, ["fw", "quad"], 403),
    "red": (RED_NODES, 200, ["quad"], 403),
    "blue": (BLUE_NODES, 403, ["fw"], 403),
    "admin": (ALL, 200, ["fw", "quad"], 409),  # reached: only the state (ready) refuses a pause
}


@pytest.mark.parametrize("who", list(CALLERS))
def test_camp_isolation_over_rest(secured, who):
    client, runtime = secured
    nodes, quad, groups, pause = REST_MATRIX[who]
    h = bearer(CALLERS[who])
    r = client.get("/api/nodes", headers=h)
    assert (r.status_code if nodes == 401 else [n["node_id"] for n in r.json()]) == nodes
    assert client.get("/api/nodes/quad", headers=h).status_code == quad
    # a camera of another camp's node is 403 before anything else (this scenario's quad has none: 404)
    camera = client.get("/api/nodes/quad/camera/labels", params={"kind": "eo"}, headers=h).status_code
    assert camera == {200: 404}.get(quad, quad)
    with pytest.raises(WebSocketDenialResponse) as info:  # and its camera stream, the same way
        with client.websocket_connect("/api/nodes/quad/camera/stream?kind=eo", headers=h):
            pass
    assert info.value.status_code == {200: 404}.get(quad, quad)
    r = client.get("/api/scenario", headers=h)
    assert (r.status_code if groups == 401 else [g["name"] for g in r.json()["groups"]]) == groups
    if groups != 401:
        assert "access" not in r.json() and not any(t in r.text for t in (ADMIN, RED, BLUE, OBSERVER))
    assert client.post("/api/sim/pause", headers=h).status_code == pause
    r = client.get("/api/session", headers=h)
    if who == "none":
        assert r.status_code == 401
    else:
        assert r.json() == {
            "role": {"observer": "observer", "admin": "admin"}.get(who, "operator"),
            "camp": who if who in ("red", "blue") else None,
            "auth": True,
        }
    assert runtime.runner.state.value == "ready"


STREAM_MATRIX = {"none": 401, "observer": ALL, "red": RED_NODES, "blue": BLUE_NODES, "admin": ALL}


@pytest.mark.parametrize("who", list(CALLERS))
def test_camp_isolation_over_the_stream(secured, who):
    client, runtime = secured
    runtime.runner.run_until(1.0)  # the nodes have moved: columns differ node to node
    expected = STREAM_MATRIX[who]
    if expected == 401:
        with pytest.raises(WebSocketDenialResponse) as info:
            with client.websocket_connect("/api/stream", headers=bearer(CALLERS[who])):
                pass
        assert info.value.status_code == 401 and "token" in info.value.json()["detail"]
        return
    with client.websocket_connect("/api/stream", headers=bearer(CALLERS[who])) as ws:
        table = json.loads(ws.receive_text())
        frame = decode_frame(ws.receive_bytes())
    assert [n["node_id"] for n in table["nodes"]] == expected
    assert {c["name"] for c in table["camps"]} == {n["camp"] for n in table["nodes"]}
    snap = runtime.runner.latest
    rows = [snap.index_of(n) for n in expected]
    assert frame.node_count == len(expected) and frame.table_id == table["table_id"]
    np.testing.assert_array_equal(frame.column("lat_deg"), snap.col("lat_deg")[rows])
    np.testing.assert_array_equal(frame.column("lon_deg"), snap.col("lon_deg")[rows])
    np.testing.assert_allclose(frame.column("north_m", table["fields"]), snap.ned_m[rows, 0], rtol=1e-6, atol=1e-3)
    np.testing.assert_array_equal(frame.status, snap.status[rows])


REFEREE_MATRIX = {"none": 401, "observer": 403, "red": 403, "blue": 403, "admin": 200}


@pytest.mark.parametrize("who", list(CALLERS))
def test_camp_isolation_over_the_referee_proxy(refereed, who):
    import viser

    client, _ = refereed
    status = REFEREE_MATRIX[who]
    h = bearer(CALLERS[who])
    r = client.get("/referee/", headers=h)
    assert r.status_code == status
    if status == 200:
        assert "<title>Viser</title>" in r.text
    protocol = f"viser-v{viser.__version__}"
    if status != 200:
        with pytest.raises(WebSocketDenialResponse) as info:
            with client.websocket_connect("/referee", subprotocols=[protocol], headers=h):
                pass
        assert info.value.status_code == status
        return
    with client.websocket_connect("/referee", subprotocols=[protocol], headers=h) as ws:
        assert ws.accepted_subprotocol == protocol
        assert len(ws.receive_bytes()) > 16
    # the same through the sign-in cookie, as a browser does it
    cookie = {"cookie": f"{COOKIE}={ADMIN}"}
    assert client.get("/referee/", headers=cookie).status_code == 200
    with client.websocket_connect("/referee", subprotocols=[protocol], headers=cookie) as ws:
        assert len(ws.receive_bytes()) > 16


def test_a_browser_without_a_session_is_sent_to_the_sign_in_page(refereed):
    client, _ = refereed
    r = client.get("/referee/", headers={"accept": "text/html,*/*"})
    assert r.status_code == 401 and r.headers["content-type"].startswith("text/html")
    assert 'href="/signin?next=%2Freferee%2F"' in r.text and 'http-equiv="refresh"' in r.text
    r = client.get("/referee/", headers={"accept": "text/html", **bearer(RED)})
    assert r.status_code == 403 and "operator of camp red" in r.text


def test_the_referee_listens_on_loopback_only_off_a_loopback_server():
    assert Settings(host="0.0.0.0", admin_token="x", referee_port=0).referee_host == "127.0.0.1"
    assert Settings(host="::", admin_token="x", referee_port=0).referee_host == "::1"
    assert Settings(host="192.168.1.7", admin_token="x", referee_port=0).referee_host == "127.0.0.1"
    assert Settings(host="127.0.0.2", referee_port=0).referee_host == "127.0.0.2"


def test_the_referee_binds_loopback_when_the_server_is_on_the_network(tmp_path):
    """A real referee of a server on 0.0.0.0 (with a token): viser's own port takes loopback only."""
    port = free_port()
    settings = Settings(host="0.0.0.0", referee_port=port, mavlink=False, admin_token="a-token", scenarios_dir=tmp_path)
    runtime = Runtime(settings, parse_scenario(TINY_YAML), speed=None)
    try:
        assert runtime.referee.host == "127.0.0.1"
        lan = _non_loopback_address()
        if lan is not None:  # the referee's port is not reachable from the machine's network address
            with socket.socket() as s:
                s.settimeout(2)
                assert s.connect_ex((lan, port)) != 0
        with socket.create_connection(("127.0.0.1", port), timeout=5):
            pass
    finally:
        runtime.close()


def _non_loopback_address() -> str | None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.connect(("10.255.255.255", 1))  # no packet is sent: just picks the outgoing interface
            address = s.getsockname()[0]
        except OSError:
            return None
    return None if address.startswith("127.") else address


# -- tokens: settings, scenario, logging -----------------------------------------------------------
def test_policy_resolves_every_role_and_nothing_else():
    settings = Settings(referee_port=0, **TOKENS)
    policy = Policy(settings)
    assert policy.enabled
    assert policy.resolve(ADMIN).role is Role.ADMIN and policy.resolve(ADMIN).camp is None
    assert (policy.resolve(RED).role, policy.resolve(RED).camp) == (Role.OPERATOR, "red")
    assert (policy.resolve(OBSERVER).role, policy.resolve(OBSERVER).camp) == (Role.OBSERVER, None)
    assert (policy.resolve(RED_OBSERVER).role, policy.resolve(RED_OBSERVER).camp) == (Role.OBSERVER, "red")
    for wrong in (None, "", "admin-tok-012", ADMIN + " ", ADMIN.upper(), "x" * 5000):
        assert policy.resolve(wrong) is None
    assert not Policy(Settings(referee_port=0)).enabled
    assert Policy(Settings(referee_port=0)).resolve(None).role is Role.ADMIN  # open: a local user's simulator


def test_a_token_for_two_roles_or_an_empty_token_is_refused_without_naming_it():
    with pytest.raises(ValueError, match=r"operator_tokens\['red'\] is the same token as admin_token") as info:
        Settings(referee_port=0, admin_token="same-tok", operator_tokens={"red": "same-tok"})
    assert "same-tok" not in str(info.value)
    with pytest.raises(ValueError, match="observer_token is empty"):
        Settings(referee_port=0, observer_token=" ")


SCENARIO_WITH_TOKENS = (
    TINY_YAML
    + """\
access:
  admin_token: scen-admin-tok
  operator_tokens: {red: scen-red-tok}
"""
)


def test_scenario_tokens_add_to_the_settings_and_never_leave_the_server(api_settings, caplog):
    caplog.set_level(logging.DEBUG)
    settings = api_settings.model_copy(update={"mavlink": False, "admin_token": _secret(ADMIN)})
    runtime = Runtime(settings, parse_scenario(SCENARIO_WITH_TOKENS), speed=None)
    try:
        with TestClient(create_app(settings, runtime)) as client:
            assert [n["node_id"] for n in client.get("/api/nodes", headers=bearer("scen-red-tok")).json()] == RED_NODES
            assert client.get("/api/nodes", headers=bearer("scen-admin-tok")).status_code == 200
            assert client.get("/api/nodes", headers=bearer(ADMIN)).status_code == 200  # the settings' still
            r = client.get("/api/scenario", headers=bearer(ADMIN))
            assert "access" not in r.json() and "scen-" not in r.text
            assert "scen-" not in runtime.scenario.model_dump_json() and "scen-" not in repr(runtime.scenario)
            # another scenario without the section: its tokens are gone with it
            r = client.put(
                "/api/scenario", content=TINY_YAML, headers={"content-type": "application/yaml", **bearer(ADMIN)}
            )
            assert r.status_code == 200
            assert client.get("/api/nodes", headers=bearer("scen-red-tok")).status_code == 401
    finally:
        runtime.close()
    assert "scen-red-tok" not in caplog.text and "scen-admin-tok" not in caplog.text and ADMIN not in caplog.text


def test_a_scenario_token_that_is_another_roles_setting_is_refused_and_changes_nothing(secured):
    client, runtime = secured
    before = runtime.scenario
    clash = TINY_YAML + f"access: {{operator_tokens: {{blue: {RED}}}}}\n"
    r = client.put("/api/scenario", content=clash, headers={"content-type": "application/yaml", **bearer(ADMIN)})
    assert r.status_code == 422
    problem = r.json()["detail"]["problems"][0]
    assert (
        problem["path"] == "access"
        and "scenario access.operator_tokens.blue is the same token as" in problem["message"]
    )
    assert RED not in r.text and runtime.scenario is before
    bad_camp = TINY_YAML + "access: {operator_tokens: {green: a-token}}\n"
    r = client.put("/api/scenario", content=bad_camp, headers={"content-type": "application/yaml", **bearer(ADMIN)})
    assert r.status_code == 422 and "names camp 'green'" in r.text and runtime.scenario is before


def test_a_network_server_cannot_load_its_way_out_of_its_tokens(api_settings):
    """Bound off loopback with tokens only from its scenario, a server refuses a scenario without them."""
    settings = api_settings.model_copy(update={"host": "0.0.0.0", "mavlink": False})
    with pytest.raises(UnsafeBindError, match="refusing to bind 0.0.0.0"):
        check_bind(settings, parse_scenario(TINY_YAML))
    scenario = parse_scenario(SCENARIO_WITH_TOKENS)
    check_bind(settings, scenario)
    runtime = Runtime(settings, scenario, speed=None)
    try:
        with pytest.raises(ScenarioError, match="listens on 0.0.0.0 and has no token left") as info:
            runtime.apply_scenario_text(PAIR_YAML)
        assert info.value.problems[0][0] == "access"
        assert runtime.scenario is scenario
    finally:
        runtime.close()


def test_a_stream_ends_when_its_token_goes_and_follows_its_camp(api_settings):
    """The access tokens change with the scenario: an open stream whose token is gone is closed (1008)."""
    settings = api_settings.model_copy(update={"mavlink": False, "admin_token": _secret(ADMIN)})
    runtime = Runtime(settings, parse_scenario(SCENARIO_WITH_TOKENS), speed=None)
    try:
        with TestClient(create_app(settings, runtime)) as client:
            with client.websocket_connect("/api/stream?hz=60", headers=bearer("scen-red-tok")) as ws:
                assert [n["node_id"] for n in json.loads(ws.receive_text())["nodes"]] == RED_NODES
                runtime.apply_scenario_text(PAIR_YAML)  # no access section: scen-red-tok is no longer a token
                while (message := ws.receive())["type"] != "websocket.close":
                    pass
                assert message["code"] == 1008 and "no longer valid" in message["reason"]
    finally:
        runtime.close()


# -- the sign-in cookie ------------------------------------------------------------------------------
def test_sign_in_sets_a_strict_http_only_cookie_that_works_like_the_header(secured):
    client, runtime = secured
    r = client.post("/api/session", json={"token": "wrong"})
    assert r.status_code == 401 and "set-cookie" not in r.headers
    r = client.post("/api/session", json={"token": BLUE})
    assert r.status_code == 200 and r.json() == {"role": "operator", "camp": "blue", "auth": True}
    cookie = r.headers["set-cookie"].lower()
    assert f"{COOKIE}=" in cookie and "httponly" in cookie and "samesite=strict" in cookie and "path=/" in cookie
    assert [n["node_id"] for n in client.get("/api/nodes").json()] == BLUE_NODES  # the client keeps the cookie
    assert client.get("/api/nodes/quad").status_code == 403
    assert client.delete("/api/session").status_code == 204
    client.cookies.clear()
    assert client.get("/api/nodes").status_code == 401


def test_a_cookie_does_not_act_for_another_sites_page(secured):
    client, runtime = secured
    cookie = {"cookie": f"{COOKIE}={ADMIN}"}
    r = client.post("/api/sim/start", headers={**cookie, "origin": "http://evil.example"})
    assert r.status_code == 403 and "cross-origin" in r.json()["detail"] and runtime.runner.state.value == "ready"
    with pytest.raises(WebSocketDenialResponse) as info:
        with client.websocket_connect("/api/stream", headers={**cookie, "origin": "http://evil.example"}):
            pass
    assert info.value.status_code == 403
    assert client.get("/api/nodes", headers={**cookie, "origin": "http://evil.example"}).status_code == 200  # a read
    r = client.post("/api/sim/start", headers={**cookie, "origin": "http://testserver"})
    assert r.status_code == 200 and r.json()["state"] == "running"


def test_sign_in_refuses_a_malformed_or_oversized_token(secured):
    client, _ = secured
    assert client.post("/api/session", json={"token": "x" * 1025}).status_code == 422
    assert client.post("/api/session", json={"token": ""}).status_code == 422
    assert (
        client.post("/api/session", content=b"{not json", headers={"content-type": "application/json"}).status_code
        == 422
    )


def test_open_without_tokens(api_client):
    assert api_client.get("/api/session").json() == {"role": "admin", "camp": None, "auth": False}
    assert api_client.post("/api/sim/start").status_code == 200


def test_scenario_access_section_schema():
    access = Access(admin_token="a", operator_tokens={"red": "b"})
    assert [name for name, _ in access.tokens()] == ["admin_token", "operator_tokens.red"]
    assert "'a'" not in repr(access) and access.secret_data()["operator_tokens"] == {"red": "b"}
