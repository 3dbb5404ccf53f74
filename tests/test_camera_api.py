"""``GET /api/nodes/{node_id}/camera`` and ``/camera/labels`` on a real simulated node (JSBSim, EGL)."""

from __future__ import annotations

import io
import json

import numpy as np
import pytest
from fastapi.testclient import TestClient
from PIL import Image
from starlette.testclient import WebSocketDenialResponse
from starlette.websockets import WebSocketDisconnect

from imflysim.api import create_app
from imflysim.runtime import Runtime
from imflysim.settings import Settings
from scenario_factory import make_scenario


@pytest.fixture
def client(tmp_path):
    scenario = make_scenario(
        groups=[
            {
                "name": "cam",
                "model": "imfly_quad",
                "camp": "blue",
                "altitude_m": 40,
                "cameras": [{"kind": "eo", "width_px": 320, "height_px": 240}, {"kind": "ir"}],
            },
            {
                "name": "wing",
                "count": 2,
                "model": "imfly_fw",
                "camp": "red",
                "altitude_m": 46,
                "layout": {"type": "line", "spacing_m": 10, "center": {"north_m": 40}},
            },
        ]
    )
    settings = Settings(referee_port=0, mavlink=False, scenarios_dir=tmp_path)
    runtime = Runtime(settings, scenario=scenario, speed=None)
    with TestClient(create_app(settings, runtime)) as c:
        yield c, runtime
    runtime.close()


def png(response) -> Image.Image:
    assert response.status_code == 200, response.text
    assert response.headers["content-type"] == "image/png"
    return Image.open(io.BytesIO(response.content))


def test_camera_png_and_its_labels(client):
    c, runtime = client
    r = c.get("/api/nodes/cam/camera", params={"kind": "eo"})
    image = png(r)
    assert image.mode == "RGB" and image.size == (320, 240)
    camera_frame = int(r.headers["x-imflysim-camera-frame"])
    labels = c.get("/api/nodes/cam/camera/labels", params={"kind": "eo", "camera_frame": camera_frame})
    assert labels.status_code == 200
    body = labels.json()
    assert body["camera_frame"] == camera_frame and body["frame"] == int(r.headers["x-imflysim-frame"])
    assert {lb["node_id"] for lb in body["labels"]} == {"wing-1", "wing-2"}
    for lb in body["labels"]:
        x0, y0, x1, y1 = lb["bbox_px"]
        assert x0 <= lb["center_px"][0] <= x1 and y0 <= lb["center_px"][1] <= y1 and lb["camp"] == "red"
    assert runtime.cameras.renders == 1  # the labels came with the frame already rendered

    ir = png(c.get("/api/nodes/cam/camera", params={"kind": "ir"}))
    assert ir.mode == "L" and ir.size == (320, 256)
    radiometric = png(c.get("/api/nodes/cam/camera", params={"kind": "ir", "image": "radiometric"}))
    assert radiometric.mode.startswith("I;16") and radiometric.size == (320, 256)
    kelvin = np.asarray(radiometric).astype(float) / 100.0
    assert 200.0 < kelvin.min() and kelvin.max() < 340.0  # a June morning's sky, ground and airframes
    depth = png(c.get("/api/nodes/cam/camera", params={"kind": "eo", "image": "depth"}))
    assert depth.mode.startswith("I;16") and np.asarray(depth).max() > 0


def test_camera_refuses_bad_requests_clearly(client):
    c, runtime = client
    r = c.get("/api/nodes/cam/camera", params={"kind": "uv"})
    assert r.status_code == 422 and "'eo' or 'ir'" in r.text
    r = c.get("/api/nodes/nobody/camera", params={"kind": "eo"})
    assert r.status_code == 404 and "no node 'nobody'" in r.json()["detail"]
    r = c.get("/api/nodes/wing-1/camera", params={"kind": "ir"})
    assert r.status_code == 404 and "has no ir camera" in r.json()["detail"] and "carries: none" in r.json()["detail"]
    r = c.get("/api/nodes/cam/camera", params={"kind": "eo", "image": "radiometric"})
    assert r.status_code == 400 and "needs kind=ir" in r.json()["detail"]
    r = c.get("/api/nodes/cam/camera", params={"kind": "eo", "image": "x"})
    assert r.status_code == 422
    r = c.get("/api/nodes/cam/camera/labels", params={"kind": "eo", "camera_frame": 12345})
    assert r.status_code == 409 and "is gone" in r.json()["detail"]
    assert c.get("/api/nodes/cam/camera", params={"kind": "eo"}).status_code == 200  # and it goes on


def test_camera_follows_the_simulation(client):
    c, runtime = client
    first = c.get("/api/nodes/cam/camera", params={"kind": "eo"})
    runtime.start()
    deadline_frames = int(first.headers["x-imflysim-frame"]) + 120
    import time

    end = time.monotonic() + 60
    while runtime.runner.latest.frame < deadline_frames:
        assert time.monotonic() < end, "the simulation did not advance"
        time.sleep(0.01)
    second = c.get("/api/nodes/cam/camera", params={"kind": "eo"})
    assert int(second.headers["x-imflysim-frame"]) >= deadline_frames
    assert int(second.headers["x-imflysim-camera-frame"]) > int(first.headers["x-imflysim-camera-frame"])
    assert runtime.cameras.renders == 2


def test_frames_are_drawn_in_the_camera_process_and_a_dead_one_is_replaced(client):
    import os

    c, runtime = client
    assert c.get("/api/nodes/cam/camera", params={"kind": "eo"}).status_code == 200
    process = runtime.cameras._process
    assert process.alive and process.process.pid != os.getpid()
    process.process.kill()
    process.process.join(timeout=10)
    r = c.get("/api/nodes/cam/camera", params={"kind": "ir"})  # another kind: not in any cache
    assert r.status_code == 200 and runtime.cameras._process is not process and runtime.cameras._process.alive


def _stream_frame(ws) -> tuple[dict, bytes]:
    header = json.loads(ws.receive_text())
    data = ws.receive_bytes()
    assert header["type"] == "frame" and header["bytes"] == len(data), header
    return header, data


def test_camera_stream_sends_new_labelled_frames_as_the_simulation_flies(client):
    c, runtime = client
    with c.websocket_connect("/api/nodes/cam/camera/stream?kind=eo&hz=30&encoding=jpeg") as ws:
        header, data = _stream_frame(ws)
        image = Image.open(io.BytesIO(data))
        assert image.format == "JPEG" and image.mode == "RGB" and image.size == (320, 240)
        assert header["node_id"] == "cam" and header["kind"] == "eo" and header["encoding"] == "jpeg"
        assert {lb["node_id"] for lb in header["labels"]} == {"wing-1", "wing-2"}
        first_pixels = np.asarray(image, np.int16)
        runtime.start()
        frames = [header["camera_frame"]]
        for _ in range(4):
            header, data = _stream_frame(ws)
            frames.append(header["camera_frame"])
        assert all(b > a for a, b in zip(frames, frames[1:])), frames  # a new camera frame each time, never twice
        # the wings fly on at ~20 m/s: the picture changes
        later = np.asarray(Image.open(io.BytesIO(data)), np.int16)
        assert np.abs(later - first_pixels).max() > 50
    with c.websocket_connect("/api/nodes/cam/camera/stream?kind=ir&image=radiometric") as ws:
        header, data = _stream_frame(ws)
        radiometric = Image.open(io.BytesIO(data))
        assert radiometric.format == "PNG" and radiometric.mode.startswith("I;16") and header["image"] == "radiometric"
        kelvin = np.asarray(radiometric, np.float64) / 100.0
        assert 150.0 < np.median(kelvin) < 350.0  # centikelvin: a scene of sky and ground


@pytest.mark.parametrize(
    ("query", "status", "words"),
    [
        ("/api/nodes/nobody/camera/stream?kind=eo", 404, "no node 'nobody'"),
        ("/api/nodes/wing-1/camera/stream?kind=eo", 404, "has no eo camera"),
        ("/api/nodes/cam/camera/stream?kind=eo&image=radiometric", 400, "needs kind=ir"),
        ("/api/nodes/cam/camera/stream?kind=ir&image=depth&encoding=jpeg", 400, "preview only"),
    ],
)
def test_camera_stream_refuses_bad_requests_at_the_handshake(client, query, status, words):
    c, runtime = client
    with pytest.raises(WebSocketDenialResponse) as info:
        with c.websocket_connect(query):
            pass
    assert info.value.status_code == status and words in info.value.text, info.value.text
    assert c.app.state.camera_slots.held() == 0 and runtime.cameras.renders == 0  # nothing held, nothing drawn


@pytest.mark.parametrize(
    ("query", "field"),
    [("kind=uv", "kind"), ("kind=eo&hz=0", "hz"), ("kind=eo&hz=nan", "hz"), ("kind=eo&encoding=gif", "encoding")],
)
def test_camera_stream_refuses_bad_query_values_naming_the_field(client, query, field):
    c, runtime = client
    with pytest.raises(WebSocketDisconnect) as info:
        with c.websocket_connect(f"/api/nodes/cam/camera/stream?{query}") as ws:
            ws.receive_text()
    assert info.value.code == 1008 and f"'loc': ['query', '{field}']" in str(info.value.reason), info.value.reason
    assert runtime.cameras.renders == 0


CAMERA_WITH_TOKENS = """\
name: camera-tokens
origin: {lat_deg: 47.0, lon_deg: 8.0, alt_m: 400}
camps: [{name: red}, {name: blue}]
groups:
  - {name: cam, model: imfly_quad, camp: red, altitude_m: 40, cameras: [{kind: eo, width_px: 160, height_px: 120}]}
  - {name: other, model: imfly_quad, camp: blue, altitude_m: 40, layout: {center: {north_m: 10}}}
"""


def test_camera_stream_is_its_camps_and_ends_when_its_token_goes(tmp_path):
    from pydantic import SecretStr

    from imflysim.sim.scenarios import parse_scenario

    # the settings' admin token keeps the access policy on when the scenario's tokens go
    settings = Settings(referee_port=0, mavlink=False, scenarios_dir=tmp_path, admin_token=SecretStr("admin-tok"))
    text = CAMERA_WITH_TOKENS + "access: {operator_tokens: {red: red-tok, blue: blue-tok}}\n"
    runtime = Runtime(settings, scenario=parse_scenario(text), speed=None)
    try:
        with TestClient(create_app(settings, runtime)) as c:
            url = "/api/nodes/cam/camera/stream?kind=eo"
            for token, status in [(None, 401), ("blue-tok", 403)]:  # no token; the other camp's operator
                with pytest.raises(WebSocketDenialResponse) as info:
                    with c.websocket_connect(url, headers={"authorization": f"Bearer {token}"} if token else {}):
                        pass
                assert info.value.status_code == status
            assert runtime.cameras.renders == 0
            with c.websocket_connect(url, headers={"authorization": "Bearer red-tok"}) as ws:
                header, _ = _stream_frame(ws)
                assert header["node_id"] == "cam" and [lb["node_id"] for lb in header["labels"]] == ["other"]
                runtime.apply_scenario_text(CAMERA_WITH_TOKENS)  # no access section: red-tok is no token any more
                while (message := ws.receive())["type"] != "websocket.close":
                    pass
                assert message["code"] == 1008 and "no longer valid" in message["reason"], message
    finally:
        runtime.close()
