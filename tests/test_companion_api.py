"""A node's outside companion computer over REST and WebSocket (issue 16): messages sent on the node's radio through
the data link (the radio model: latency, camp channels), a bounded inbox with a cursor, the camera's detections,
the WebSocket that pushes both and takes sends; the access rules; bad bodies refused with the field, nothing changed.
A real runtime (JSBSim quadrotors, the autopilot), stepped by the test.
"""

from __future__ import annotations

import json
from collections.abc import Iterator

import pytest
from fastapi.testclient import TestClient
from pydantic import SecretStr
from starlette.testclient import WebSocketDenialResponse

from imflysim.api import create_app
from imflysim.runtime import Runtime
from scenario_factory import make_scenario

ADMIN, OBSERVER, RED, BLUE = "admin-tok-cmp", "observer-tok-cmp", "red-tok-cmp", "blue-tok-cmp"


def bearer(token: str) -> dict[str, str]:
    return {"Authorization": f"Bearer {token}"}


def _quads(name: str, camp: str, north: float, count: int = 1, **extra) -> dict:
    return {
        "name": name,
        "count": count,
        "model": "imfly_quad",
        "camp": camp,
        "altitude_m": 30,
        "heading_deg": 0,
        "estimator": "truth",
        "layout": {"type": "line", "spacing_m": 10, "center": {"north_m": north, "east_m": 0}},
        **extra,
    }


SCENARIO = dict(
    groups=[
        # a-1 looks north along the horizon at b, 120 m ahead
        _quads("a", "red", 0.0, 2, cameras=[{"kind": "eo", "mount": {"gimbal_pitch_deg": 0.0}}]),
        _quads("b", "blue", 120.0),
    ],
    datalink={},  # the radio model: per-camp channels, latency on the air
)


@pytest.fixture
def companion_api(api_settings) -> Iterator[tuple[TestClient, Runtime]]:
    settings = api_settings.model_copy(
        update={
            "mavlink": False,
            "admin_token": SecretStr(ADMIN),
            "observer_token": SecretStr(OBSERVER),
            "operator_tokens": {"red": SecretStr(RED), "blue": SecretStr(BLUE)},
        }
    )
    runtime = Runtime(settings, speed=None)
    runtime.apply_scenario(make_scenario(**SCENARIO))
    try:
        with TestClient(create_app(settings, runtime)) as client:
            yield client, runtime
    finally:
        runtime.close()


def _step(runtime: Runtime, snapshots: int) -> None:
    sim = runtime.runner.simulation
    for _ in range(snapshots):
        runtime.runner.latest = sim.step()


def test_a_posted_message_reaches_its_addressee_through_the_data_link_and_the_inbox_pages_by_cursor(companion_api):
    client, runtime = companion_api
    first = client.get("/api/nodes/a-2/messages", headers=bearer(RED)).json()
    assert first == {"node": "a-2", "cursor": 0, "missed": 0, "messages": []}
    client.get("/api/nodes/b/messages", headers=bearer(BLUE))  # b's inbox is open too
    r = client.post(
        "/api/nodes/a-1/messages",
        json={"text": "hello a-2", "kind": "unicast", "destination": "a-2"},
        headers=bearer(RED),
    )
    assert r.status_code == 200, r.text
    assert r.json() == {"node": "a-1", "bytes": 9, "kind": "unicast", "destination": "a-2", "status": "queued"}
    r = client.post("/api/nodes/a-1/messages", json={"payload_b64": "AAEC/w=="}, headers=bearer(ADMIN))
    assert r.status_code == 200, r.text
    _step(runtime, 6)
    page = client.get("/api/nodes/a-2/messages", headers=bearer(RED)).json()
    assert [m["seq"] for m in page["messages"]] == [1, 2] and page["cursor"] == 2 and page["missed"] == 0
    # both went out at one boundary; each radio's time on the air is drawn within the period, so either may be first
    by_payload = {m["payload_b64"]: m for m in page["messages"]}
    assert {m["sender"] for m in page["messages"]} == {"a-1"} and by_payload["AAEC/w=="]["text"] is None
    hello = by_payload["aGVsbG8gYS0y"]
    assert hello["text"] == "hello a-2"
    assert hello["receive_time_s"] > hello["send_time_s"]  # on the air, through the radio model
    assert hello["rssi_dbm"] is not None and hello["snr_db"] > 0
    again = client.get("/api/nodes/a-2/messages", params={"since": 2}, headers=bearer(OBSERVER)).json()
    assert again["messages"] == [] and again["cursor"] == 2
    # the broadcast stayed on red's channel: blue's b heard nothing of it
    assert client.get("/api/nodes/b/messages", headers=bearer(BLUE)).json()["messages"] == []
    stats = runtime.runner.simulation.datalink.read(lambda link: int(link.messages_sent.sum()))
    assert stats == 2


def test_the_inbox_is_bounded_and_says_how_many_a_reader_missed(companion_api, monkeypatch):
    client, runtime = companion_api
    monkeypatch.setattr("imflysim.sim.companion.INBOX_LIMIT", 3)
    client.get("/api/nodes/a-2/messages", headers=bearer(RED))
    for k in range(5):  # one a boundary: they arrive in order
        client.post(
            "/api/nodes/a-1/messages", json={"text": f"m{k}", "kind": "group", "destination": "a"}, headers=bearer(RED)
        )
        _step(runtime, 1)
    _step(runtime, 5)
    page = client.get("/api/nodes/a-2/messages", params={"since": 0}, headers=bearer(RED)).json()
    assert [m["text"] for m in page["messages"]] == ["m2", "m3", "m4"]
    assert page["missed"] == 2 and page["cursor"] == 5
    limited = client.get("/api/nodes/a-2/messages", params={"since": 3, "limit": 1}, headers=bearer(RED)).json()
    assert [m["text"] for m in limited["messages"]] == ["m3"] and limited["cursor"] == 4 and limited["missed"] == 0


def test_the_cameras_detections_are_served_with_a_cursor(companion_api):
    client, runtime = companion_api
    assert client.get("/api/nodes/a-1/detections", headers=bearer(RED)).json()["fixes"] == []
    _step(runtime, 5)
    page = client.get("/api/nodes/a-1/detections", headers=bearer(RED)).json()
    assert page["camera"] is True and page["missed"] == 0
    assert [f["seq"] for f in page["fixes"]] == list(range(1, 6)) and page["cursor"] == 5
    seen = page["fixes"][-1]["detections"]
    assert [d["target_id"] for d in seen] == ["b"] and seen[0]["target_camp"] == "blue"
    assert abs(seen[0]["range_m"] - 120.0) < 10.0
    assert min(seen[0]["bearing_deg"], 360.0 - seen[0]["bearing_deg"]) < 5.0
    # b has no camera: nothing, and it says why
    blue = client.get("/api/nodes/b/detections", headers=bearer(BLUE)).json()
    assert blue["camera"] is False and blue["fixes"] == []


BAD_BODIES = [
    ({}, "give exactly one of text and payload_b64"),
    ({"text": "x", "payload_b64": "eA=="}, "give exactly one of text and payload_b64"),
    ({"payload_b64": "not base64!"}, "payload_b64 is not valid base64"),
    ({"text": "x", "kind": "unicast"}, "destination"),
    ({"text": "x", "destination": "a-2"}, "destination: a broadcast has none"),
    ({"text": "x", "kind": "unicast", "destination": "nobody"}, "'nobody', which is not a node"),
    ({"text": "x", "kind": "camp", "destination": "green"}, "camp 'green' does not exist"),
    ({"text": "x", "kind": "shout"}, "kind"),
    ({"text": "x", "size_bytes": -1}, "size_bytes"),
    ({"text": "x", "colour": "red"}, "colour"),
]


@pytest.mark.parametrize("body, says", BAD_BODIES)
def test_a_bad_body_is_422_naming_the_field_and_sends_nothing(companion_api, body, says):
    client, runtime = companion_api
    r = client.post("/api/nodes/a-1/messages", json=body, headers=bearer(RED))
    assert r.status_code == 422, r.text
    assert says in r.text
    sim = runtime.runner.simulation
    _step(runtime, 3)
    assert sim.datalink.read(lambda link: int(link.messages_sent.sum())) == 0


@pytest.mark.parametrize(
    "token, node, get_status, post_status",
    [
        (RED, "b", 403, 403),  # another camp's node
        (BLUE, "b", 200, 200),
        (OBSERVER, "a-1", 200, 403),  # an observer reads, never sends
        (ADMIN, "b", 200, 200),
        (RED, "zz-9", 404, 404),
    ],
)
def test_camps_read_and_send_only_for_their_own_nodes(companion_api, token, node, get_status, post_status):
    client, runtime = companion_api
    assert client.get(f"/api/nodes/{node}/messages", headers=bearer(token)).status_code == get_status
    assert client.get(f"/api/nodes/{node}/detections", headers=bearer(token)).status_code == get_status
    r = client.post(f"/api/nodes/{node}/messages", json={"text": "x"}, headers=bearer(token))
    assert r.status_code == post_status, r.text
    _step(runtime, 3)
    sent = runtime.runner.simulation.datalink.read(lambda link: int(link.messages_sent.sum()))
    assert sent == (1 if post_status == 200 else 0)


def test_the_websocket_pushes_deliveries_and_detections_and_takes_sends(companion_api):
    client, runtime = companion_api
    with client.websocket_connect("/api/nodes/a-1/companion", headers=bearer(RED)) as ws:
        hello = json.loads(ws.receive_text())
        assert hello == {"type": "hello", "node": "a-1", "camera": True, "messages_cursor": 0, "detections_cursor": 0}
        ws.send_text(json.dumps({"type": "send", "id": 7, "text": "ping", "kind": "unicast", "destination": "a-2"}))
        assert json.loads(ws.receive_text()) == {
            "type": "sent",
            "id": 7,
            "node": "a-1",
            "bytes": 4,
            "kind": "unicast",
            "destination": "a-2",
            "status": "queued",
        }
        ws.send_text(json.dumps({"type": "send", "id": 8, "text": "x", "kind": "unicast", "destination": "nobody"}))
        error = json.loads(ws.receive_text())
        assert error["type"] == "error" and error["id"] == 8 and error["detail"][0]["loc"] == ["body", "destination"]
        ws.send_text("not json")
        assert json.loads(ws.receive_text())["type"] == "error"
        r = client.post(
            "/api/nodes/a-2/messages",
            json={"text": "pong", "kind": "unicast", "destination": "a-1"},
            headers=bearer(RED),
        )
        assert r.status_code == 200
        _step(runtime, 6)
        frames: dict[str, dict] = {}
        while len(frames) < 2:
            frame = json.loads(ws.receive_text())
            frames.setdefault(frame["type"], frame)
        assert [m["text"] for m in frames["messages"]["messages"]] == ["pong"]
        assert frames["messages"]["messages"][0]["sender"] == "a-2"
        assert frames["detections"]["fixes"][0]["detections"][0]["target_id"] == "b"
    inbox = client.get("/api/nodes/a-2/messages", headers=bearer(RED)).json()["messages"]
    assert [m["text"] for m in inbox] == ["ping"]  # what the WebSocket sent went out on a-1's radio


@pytest.mark.parametrize("token, status", [(None, 401), (OBSERVER, 403), (BLUE, 403)])
def test_the_websocket_is_for_the_nodes_camp_operator(companion_api, token, status):
    client, _ = companion_api
    with pytest.raises(WebSocketDenialResponse) as info:
        with client.websocket_connect("/api/nodes/a-1/companion", headers=bearer(token) if token else {}):
            pass
    assert info.value.status_code == status
