"""The snapshot stream: the binary codec, and ``WS /api/stream`` over real JSBSim flights."""

from __future__ import annotations

import json
import logging
import threading
import time

import numpy as np
import pytest
from starlette.websockets import WebSocketDisconnect

from conftest import PAIR_YAML
from imflysim.api import create_app
from imflysim.api.stream import (
    FIELDS_F32,
    FIELDS_F64,
    HEADER,
    MAGIC,
    clamp_hz,
    decode_frame,
    encode_frame,
)
from imflysim.api.stream_hub import StreamHub, next_tick
from imflysim.schema.api import StreamNodeTable

F32_EPS = float(np.finfo(np.float32).eps)
TIMEOUT_S = 60.0


def expected_f32(snapshot) -> dict[str, np.ndarray]:
    """What each float32 column should hold, from the snapshot's own (float64) values."""
    cols = {"north_m": snapshot.ned_m[:, 0], "east_m": snapshot.ned_m[:, 1], "down_m": snapshot.ned_m[:, 2]}
    cols.update({name: snapshot.quat_wxyz[:, k] for k, name in enumerate(("quat_w", "quat_x", "quat_y", "quat_z"))})
    cols.update({name: snapshot.col(name) for name in FIELDS_F32 if name not in cols})
    assert set(cols) == set(FIELDS_F32)
    return cols


def assert_frame_matches(frame, snapshot):
    """Decoded ``frame`` is ``snapshot``: float64 exact, float32 within float32 rounding."""
    assert frame.frame == snapshot.frame and frame.time_s == snapshot.time_s
    assert frame.node_count == len(snapshot.nodes)
    np.testing.assert_array_equal(frame.column("lat_deg"), snapshot.col("lat_deg"))
    np.testing.assert_array_equal(frame.column("lon_deg"), snapshot.col("lon_deg"))
    for name, want in expected_f32(snapshot).items():
        got = frame.column(name)
        assert got.dtype == np.float32
        np.testing.assert_allclose(got, want, rtol=F32_EPS, atol=1e-30, err_msg=name)
    np.testing.assert_array_equal(frame.status, snapshot.status)


# -- codec ---------------------------------------------------------------------------
def test_round_trip(api_runtime):
    api_runtime.runner.run_until(2.0)
    snap = api_runtime.runner.latest
    data = encode_frame(snap, "paused", table_id=7)
    n = len(snap.nodes)
    assert len(data) == HEADER.size + n * (8 * len(FIELDS_F64) + 4 * len(FIELDS_F32) + 1)
    assert data[:4] == MAGIC
    frame = decode_frame(data)
    assert frame.version == 1 and frame.state == "paused" and frame.table_id == 7
    assert_frame_matches(frame, snap)
    assert np.all(np.isfinite(frame.f32)) and np.all(np.isfinite(frame.f64))
    # positions are metres about the origin: the quad starts 200 m south, 50 m up
    assert frame.column("north_m")[2] == pytest.approx(-200.0, abs=5.0)
    assert frame.column("down_m")[2] == pytest.approx(-50.0, abs=5.0)


def test_columns_are_aligned_for_typed_arrays(api_runtime):
    """float64 columns start at a multiple of 8 bytes, float32 ones at a multiple of 4 (JS typed arrays)."""
    assert HEADER.size % 8 == 0
    n = len(api_runtime.runner.latest.nodes)
    assert (HEADER.size + 8 * len(FIELDS_F64) * n) % 4 == 0


@pytest.mark.parametrize(
    "mangle, message",
    [
        (lambda d: d[:10], "shorter"),
        (lambda d: b"XXXX" + d[4:], "magic"),
        (lambda d: d[:4] + (99).to_bytes(2, "little") + d[6:], "version"),
        (lambda d: d[:-1], "header says"),
        (lambda d: d + b"\0", "header says"),
    ],
)
def test_decode_rejects_malformed(api_runtime, mangle, message):
    data = encode_frame(api_runtime.runner.latest)
    with pytest.raises(ValueError, match=message):
        decode_frame(mangle(data))


def test_hub_table_id_changes_only_with_the_node_set(api_runtime):
    hub = StreamHub()
    first = hub.current_table_id(api_runtime.runner.latest)
    api_runtime.runner.run_until(0.5)
    assert hub.current_table_id(api_runtime.runner.latest) == first
    api_runtime.reset()  # same scenario: new snapshot objects, same nodes
    assert hub.current_table_id(api_runtime.runner.latest) == first
    api_runtime.apply_scenario_text(PAIR_YAML)
    assert hub.current_table_id(api_runtime.runner.latest) == first + 1


def test_hub_shares_one_encoding(api_runtime):
    hub = StreamHub()
    snap = api_runtime.runner.latest
    assert hub.frame(snap, "ready") is hub.frame(snap, "ready")
    assert decode_frame(hub.frame(snap, "running")).state == "running"


def test_clamp_and_next_tick():
    assert clamp_hz(10) == 10.0 and clamp_hz(0.01) == 1.0 and clamp_hz(500) == 60.0
    assert next_tick(0.0, 0.1, 0.05) == pytest.approx(0.1)
    # a late tick (slow send) skips the missed ticks instead of bursting to catch up
    assert next_tick(0.0, 0.1, 0.35) == pytest.approx(0.4)
    assert next_tick(0.0, 0.1, 0.1) == pytest.approx(0.2)


# -- the WebSocket -----------------------------------------------------------------
def receive(ws):
    """The next message: ("table", StreamNodeTable) or ("frame", Frame)."""
    message = ws.receive()
    assert message["type"] == "websocket.send", message
    if message.get("text") is not None:
        return "table", StreamNodeTable.model_validate(json.loads(message["text"]))
    return "frame", decode_frame(message["bytes"])


def next_frame(ws):
    kind, value = receive(ws)
    assert kind == "frame", value
    return value


def test_stream_starts_with_table_then_the_current_frame(api_client, api_runtime, api_settings):
    with api_client.websocket_connect("/api/stream") as ws:
        kind, table = receive(ws)
        assert kind == "table"
        assert table.hz == api_settings.stream_hz == 20.0
        assert table.scenario == "tiny" and table.format_version == 1
        assert table.fields == list(FIELDS_F32) and table.fields_f64 == list(FIELDS_F64)
        assert [n.node_id for n in table.nodes] == ["fw-1", "fw-2", "quad"]
        assert [(n.camp, n.color, n.model) for n in table.nodes] == [
            ("blue", "#3070ff", "c172x"),
            ("blue", "#3070ff", "c172x"),
            ("red", "#ff3030", "F450"),
        ]
        assert {c.name: c.color for c in table.camps} == {"blue": "#3070ff", "red": "#ff3030"}
        assert (table.origin.lat_deg, table.origin.lon_deg, table.origin.alt_m) == (47.0, 8.0, 400.0)
        frame = next_frame(ws)
        assert frame.table_id == table.table_id and frame.state == "ready"
        assert_frame_matches(frame, api_runtime.runner.latest)  # ready: nothing moves


def test_stream_while_flying(api_client, api_runtime):
    api_client.put("/api/sim/speed", json={"speed": "max"})
    with api_client.websocket_connect("/api/stream?hz=30") as ws:
        assert receive(ws)[0] == "table"
        assert next_frame(ws).frame == 0
        api_client.post("/api/sim/start")
        frames = []
        while len(frames) < 8:
            frame = next_frame(ws)
            if frame.state == "running" and frame.frame > 0:
                frames.append(frame)
        numbers = [f.frame for f in frames]
        assert numbers == sorted(set(numbers)), "frames go forward, one per snapshot at most"
        per_snapshot = api_runtime.runner.simulation.frames_per_snapshot
        assert max(np.diff(numbers)) > per_snapshot, "a slow reader gets the latest snapshot, not every one"
        for f in frames:
            assert f.node_count == 3 and np.all(np.isfinite(f.f32)) and np.all(np.isfinite(f.f64))
            assert f.time_s == pytest.approx(f.frame / 120.0)

        api_client.post("/api/sim/pause")
        while True:  # the paused state arrives as a frame; a step finishing during pause sends one more
            frame = next_frame(ws)
            if frame.state == "paused" and frame.frame == api_runtime.runner.latest.frame:
                break
        assert_frame_matches(frame, api_runtime.runner.latest)


@pytest.mark.parametrize(
    "query, hz", [("?hz=10", 10.0), ("?hz=1", 1.0), ("?hz=0", 1.0), ("?hz=1000", 60.0), ("?hz=2.5", 2.5), ("", 20.0)]
)
def test_stream_rate_parameter(api_client, query, hz):
    with api_client.websocket_connect(f"/api/stream{query}") as ws:
        kind, table = receive(ws)
        assert kind == "table" and table.hz == hz
        assert next_frame(ws).node_count == 3


@pytest.mark.parametrize("query", ["?hz=fast", "?hz=nan", "?hz=inf"])
def test_stream_rejects_bad_rate(api_client, query):
    with pytest.raises(WebSocketDisconnect) as info:
        with api_client.websocket_connect(f"/api/stream{query}") as ws:
            ws.receive()
    assert info.value.code == 1008


def test_scenario_change_sends_a_new_table(api_client):
    api_client.post("/api/sim/start")
    with api_client.websocket_connect("/api/stream?hz=60") as ws:
        _, table = receive(ws)
        assert next_frame(ws).table_id == table.table_id

        # a reset of the same scenario keeps the table
        api_client.post("/api/sim/reset")
        while (frame := next_frame(ws)).frame != 0:
            assert frame.table_id == table.table_id
        assert frame.state == "ready" and frame.table_id == table.table_id

        r = api_client.put("/api/scenario", content=PAIR_YAML, headers={"content-type": "application/yaml"})
        assert r.status_code == 200
        kind, new_table = receive(ws)
        assert kind == "table"
        assert new_table.table_id != table.table_id and new_table.scenario == "pair"
        assert [n.node_id for n in new_table.nodes] == ["lead", "hover"]
        assert (new_table.origin.lat_deg, new_table.origin.lon_deg) == (47.1, 8.1)
        frame = next_frame(ws)
        assert frame.table_id == new_table.table_id and frame.node_count == 2 and frame.frame == 0


def test_closed_clients_do_not_disturb_the_app(api_client, caplog):
    api_client.post("/api/sim/start")
    with caplog.at_level(logging.WARNING):
        for _ in range(5):
            with api_client.websocket_connect("/api/stream?hz=60") as ws:
                receive(ws)
                next_frame(ws)
            # leaving the block closes the socket mid-stream
        assert api_client.get("/api/sim").json()["state"] == "running"
        with api_client.websocket_connect("/api/stream") as ws:
            assert receive(ws)[0] == "table"
    assert not [r for r in caplog.records if r.levelno >= logging.WARNING and r.name.startswith("imflysim")]


def test_stream_over_a_real_server(api_settings, api_runtime, caplog):
    """uvicorn + a websockets client: frames decode, and a client that drops leaves no error."""
    import uvicorn
    from websockets.sync.client import connect

    config = uvicorn.Config(
        create_app(api_settings, api_runtime), host="127.0.0.1", port=0, log_level="warning", lifespan="on"
    )
    server = uvicorn.Server(config)
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    try:
        deadline = time.monotonic() + TIMEOUT_S
        while not (server.started and server.servers):
            assert time.monotonic() < deadline and thread.is_alive(), "uvicorn did not start"
            time.sleep(0.02)
        port = server.servers[0].sockets[0].getsockname()[1]
        api_runtime.start()
        with caplog.at_level(logging.WARNING):
            for _ in range(3):
                with connect(f"ws://127.0.0.1:{port}/api/stream?hz=60", open_timeout=TIMEOUT_S) as ws:
                    table = StreamNodeTable.model_validate(json.loads(ws.recv(timeout=TIMEOUT_S)))
                    frame = decode_frame(ws.recv(timeout=TIMEOUT_S))
                    assert frame.table_id == table.table_id and frame.node_count == len(table.nodes) == 3
                    assert np.all(np.isfinite(frame.f32))
            ws = connect(f"ws://127.0.0.1:{port}/api/stream?hz=60", open_timeout=TIMEOUT_S)
            ws.recv(timeout=TIMEOUT_S)
            ws.socket.close()  # drop without a closing handshake
            with connect(f"ws://127.0.0.1:{port}/api/stream", open_timeout=TIMEOUT_S) as ws2:
                assert json.loads(ws2.recv(timeout=TIMEOUT_S))["type"] == "nodes"
            time.sleep(0.2)
        errors = [r for r in caplog.records if r.levelno >= logging.ERROR]
        assert not errors, [r.getMessage() for r in errors]
    finally:
        server.should_exit = True
        thread.join(timeout=TIMEOUT_S)
    assert not thread.is_alive()


def test_a_failing_stream_is_logged_and_closed(api_client, monkeypatch, caplog):
    def broken(self, snapshot, state, view=None):
        raise ValueError("encoder broke")

    monkeypatch.setattr(StreamHub, "frame", broken)
    with caplog.at_level(logging.ERROR):
        with api_client.websocket_connect("/api/stream") as ws:  # the hub fails to encode its first frame
            message = ws.receive()
            assert message == {"type": "websocket.close", "code": 1011, "reason": ""}
    assert any("stream connection failed" in r.getMessage() for r in caplog.records)
    assert api_client.get("/api/health").status_code == 200
