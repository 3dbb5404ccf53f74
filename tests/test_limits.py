"""Limits on every input a client controls (issue 12): a malformed or oversized input on each surface is answered
with a clear 4xx (or websocket close code) and changes nothing. Real runtime (tiny.yaml, JSBSim); the referee, where
asked for, a real viser server behind the proxy."""

from __future__ import annotations

import json
import socket
from collections.abc import Iterator

import pytest
from fastapi.testclient import TestClient
from starlette.testclient import WebSocketDenialResponse

from conftest import PAIR_YAML
from imflysim.api import create_app
from imflysim.api.limits import MAX_MISSION_ITEMS, REFEREE_MESSAGES, STREAM_MESSAGES, MessageBudget, MessageLimit
from imflysim.errors import TooLarge, TooMany
from imflysim.runtime import Runtime


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _unchanged(runtime, scenario, snapshot) -> bool:
    return runtime.scenario is scenario and runtime.runner.latest is snapshot and runtime.runner.state.value == "ready"


# -- REST ----------------------------------------------------------------------------------------
def test_an_oversized_body_is_413_and_changes_nothing(api_settings):
    settings = api_settings.model_copy(update={"max_body_bytes": 64 * 1024, "mavlink": False})
    runtime = Runtime(settings, speed=None)
    try:
        with TestClient(create_app(settings, runtime)) as client:
            scenario, snapshot = runtime.scenario, runtime.runner.latest
            big = PAIR_YAML + "#" + "x" * (70 * 1024) + "\n"  # a valid scenario, only too big
            r = client.put("/api/scenario", content=big, headers={"content-type": "application/yaml"})
            assert r.status_code == 413
            detail = r.json()["detail"]
            assert "PUT /api/scenario" in detail and "65536-byte limit" in detail and "nothing was changed" in detail
            # the same without a Content-Length (chunked): counted as it arrives
            r = client.put(
                "/api/scenario",
                content=(big[k : k + 4096].encode() for k in range(0, len(big), 4096)),
                headers={"content-type": "application/yaml"},
            )
            assert r.status_code == 413 and "larger than the 65536-byte limit" in r.json()["detail"]
            assert _unchanged(runtime, scenario, snapshot)
            r = client.put("/api/scenario", content=PAIR_YAML, headers={"content-type": "application/yaml"})
            assert r.status_code == 200 and runtime.scenario.name == "pair"  # a body under the limit still goes
    finally:
        runtime.close()


def test_malformed_bodies_say_what_and_where_and_change_nothing(api_client, api_runtime):
    scenario, snapshot = api_runtime.scenario, api_runtime.runner.latest
    r = api_client.put("/api/sim/speed", content=b'{"speed": ', headers={"content-type": "application/json"})
    assert r.status_code == 422 and r.json()["detail"][0]["type"] == "json_invalid"
    r = api_client.put("/api/scenario", content=b'{"name": ', headers={"content-type": "application/json"})
    assert r.status_code == 422 and "JSON syntax error" in r.json()["detail"]["problems"][0]["message"]
    r = api_client.put("/api/scenario", content=b"\xff\xfe", headers={"content-type": "application/yaml"})
    assert r.status_code == 422 and "not UTF-8" in r.text
    r = api_client.get("/api/nodes/" + "n" * 65)
    assert r.status_code == 422 and "64" in r.text
    assert _unchanged(api_runtime, scenario, snapshot)


def _csv_mission(n: int) -> str:
    rows = ["lat,lon,alt"] + [f"{47 + k * 1e-5:.6f},8.0,50" for k in range(n)]
    return "\n".join(rows) + "\n"


def test_a_mission_file_with_more_items_than_a_node_takes_is_refused(api_client):
    r = api_client.post(
        "/api/console/files/mission",
        json={"format": "csv", "content": _csv_mission(MAX_MISSION_ITEMS + 1), "filename": "long.csv"},
    )
    assert r.status_code == 422
    detail = r.json()["detail"]
    assert (
        detail["source"] == "long.csv" and f"{MAX_MISSION_ITEMS + 1} mission items" in detail["problems"][0]["message"]
    )
    r = api_client.post("/api/console/files/mission", json={"format": "csv", "content": _csv_mission(3)})
    assert r.status_code == 200 and len(r.json()["items"]) == 3


def test_parameter_names_and_item_lists_are_held_to_their_limits(api_client):
    r = api_client.post("/api/console/params", json={"nodes": "all", "params": {"A" * 17: 1.0}})
    assert r.status_code == 422 and "16" in r.text
    r = api_client.post("/api/console/params/read", json={"nodes": "all", "names": ["B" * 17]})
    assert r.status_code == 422
    item = {"command": 16, "lat_deg": 47.0, "lon_deg": 8.0, "alt_m": 50.0}
    r = api_client.post("/api/console/mission", json={"nodes": "all", "items": [item] * (MAX_MISSION_ITEMS + 1)})
    assert r.status_code == 422 and str(MAX_MISSION_ITEMS) in r.text


# -- websockets ------------------------------------------------------------------------------------
def test_budget_refuses_a_message_too_big_or_too_fast():
    now = [0.0]
    budget = MessageBudget(MessageLimit(max_bytes=100, per_s=10.0), "/x", clock=lambda: now[0])
    with pytest.raises(TooLarge, match=r"/x: a message of 101 bytes is larger than the 100-byte limit"):
        budget.spend(101)
    for _ in range(20):  # the burst: twice the rate
        budget.spend(10)
    with pytest.raises(TooMany, match="more than 10 messages a second"):
        budget.spend(10)
    now[0] += 0.5  # half a second later, five more
    for _ in range(5):
        budget.spend(10)
    with pytest.raises(TooMany):
        budget.spend(10)


def test_a_stream_message_too_big_is_closed_1009(api_client):
    with api_client.websocket_connect("/api/stream") as ws:
        ws.receive_text()
        ws.send_bytes(b"x" * (STREAM_MESSAGES.max_bytes + 1))
        while (message := ws.receive())["type"] != "websocket.close":
            pass
    assert message["code"] == 1009 and "larger than the 4096-byte limit" in message["reason"]
    assert api_client.get("/api/health").status_code == 200


def test_a_stream_client_that_floods_is_closed_1008(api_client):
    with api_client.websocket_connect("/api/stream") as ws:
        ws.receive_text()
        for _ in range(int(STREAM_MESSAGES.burst) * 50):  # far more than the burst, faster than any refill
            ws.send_text("hi")
        while (message := ws.receive())["type"] != "websocket.close":
            pass
    assert message["code"] == 1008 and "messages a second" in message["reason"]


def test_streams_per_client_are_limited_and_given_back(api_settings):
    settings = api_settings.model_copy(update={"max_streams_per_client": 2, "mavlink": False})
    runtime = Runtime(settings, speed=None)
    try:
        with TestClient(create_app(settings, runtime)) as client:
            hub = client.app.state.stream_hub
            with client.websocket_connect("/api/stream") as a, client.websocket_connect("/api/stream") as b:
                a.receive_text(), b.receive_text()
                with pytest.raises(WebSocketDenialResponse) as info:
                    with client.websocket_connect("/api/stream"):
                        pass
                assert info.value.status_code == 429
                assert "already holds 2 streams (the limit is 2" in info.value.json()["detail"]
                assert hub.slots.held() == 2
            for _ in range(3):  # closed streams give their slot back
                with client.websocket_connect("/api/stream") as c:
                    c.receive_text()
            assert hub.slots.held() == 0 and hub.subscriber_count == 0
    finally:
        runtime.close()


@pytest.fixture
def refereed(api_settings) -> Iterator[tuple[TestClient, Runtime]]:
    settings = api_settings.model_copy(
        update={"referee_port": free_port(), "mavlink": False, "max_streams_per_client": 2}
    )
    runtime = Runtime(settings, speed=None)
    try:
        with TestClient(create_app(settings, runtime)) as client:
            yield client, runtime
    finally:
        runtime.close()


def test_referee_proxy_limits(refereed):
    import viser

    client, runtime = refereed
    protocol = [f"viser-v{viser.__version__}"]
    with client.websocket_connect("/referee", subprotocols=protocol) as ws:
        ws.receive_bytes()
        ws.send_bytes(b"\0" * (REFEREE_MESSAGES.max_bytes + 1))
        while (message := ws.receive())["type"] != "websocket.close":
            pass
    assert message["code"] == 1009 and "/referee: a message of" in message["reason"]
    with (
        client.websocket_connect("/referee", subprotocols=protocol) as a,
        client.websocket_connect("/referee", subprotocols=protocol) as b,
    ):
        a.receive_bytes(), b.receive_bytes()
        with pytest.raises(WebSocketDenialResponse) as info:
            with client.websocket_connect("/referee", subprotocols=protocol):
                pass
        assert info.value.status_code == 429 and "/referee" in info.value.json()["detail"]
    assert client.app.state.referee_slots.held() == 0
    assert runtime.runner.state.value == "ready"
    assert json.loads(client.get("/api/sim").text)["state"] == "ready"


def test_selections_and_parameter_lists_are_held_to_their_limits(api_client):
    from imflysim.schema.console import MAX_SELECTION

    r = api_client.post(
        "/api/console/command", json={"nodes": [f"n{k}" for k in range(MAX_SELECTION + 1)], "command": "hold"}
    )
    assert r.status_code == 422 and str(MAX_SELECTION) in r.text
    r = api_client.post("/api/console/params/read", json={"nodes": "all", "names": ["A"] * (MAX_SELECTION + 1)})
    assert r.status_code == 422
