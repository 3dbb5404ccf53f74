"""Cheap reads under load (issue 12, section 2), by what the server does rather than how fast: a snapshot's node list
is serialised once however many ask, a stream frame is encoded once per camp view however many clients get it, a
client that reads nothing has frames dropped for it (latest value wins) while the others go on and the server holds
no more for it, and clients that connect and leave leave nothing behind (file descriptors, objects, tasks).
Real JSBSim, a real uvicorn server and real websocket clients; no wall-clock thresholds (timeouts only say "never")."""

from __future__ import annotations

import asyncio
import base64
import contextlib
import gc
import json
import os
import socket
import threading
import time
from collections.abc import Iterator

import numpy as np
import pytest
from fastapi.testclient import TestClient
from pydantic import SecretStr, TypeAdapter

from imflysim.api import create_app
from imflysim.api.app import server_config
from imflysim.api.stream import decode_frame
from imflysim.runtime import Runtime
from imflysim.schema.api import CompactState, NodeSummary

TIMEOUT_S = 60.0
ADMIN, RED = "admin-load-tok", "red-load-tok"


def wait_for(predicate, what: str, timeout_s: float = TIMEOUT_S):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(0.01)
    raise AssertionError(f"timed out waiting for {what}")


# -- REST: once per snapshot --------------------------------------------------------------------
def _reference_summaries(snapshot, places: tuple[dict, ...] = ()) -> list[dict]:
    """The node list built the way the route used to: a NodeSummary model per node, from node_state, with
    ``places`` (where each node runs and answers: ``Runtime.node_places``, checked in tests/test_workers_api.py)."""
    out = []
    for info in snapshot.nodes:
        st = snapshot.node_state(info.index)
        ap = snapshot.node_autopilot(info.index)
        out.append(
            NodeSummary(
                node_id=info.node_id,
                index=info.index,
                group=info.group,
                camp=info.camp,
                color=info.color,
                model=info.model,
                vehicle_type=info.vehicle_type,
                link=info.link,
                flown_by=info.flown_by(ap is not None).value,
                control_names=list(info.control_names),
                status=st["status"],
                mode=ap["mode"] if ap else None,
                armed=ap["armed"] if ap else None,
                state=CompactState(
                    vel_d_mps=st["vel_ned_mps"][2], **{k: st[k] for k in CompactState.model_fields if k != "vel_d_mps"}
                ),
                **(places[info.index] if info.index < len(places) else {}),
            ).model_dump(mode="json")
        )
    return out


def test_the_node_list_is_serialised_once_per_snapshot_and_is_the_models_json(api_client, api_runtime):
    views = api_client.app.state.node_views
    api_runtime.runner.run_until(1.0)
    snapshot = api_runtime.runner.latest
    builds = views.builds
    bodies = [api_client.get("/api/nodes").content for _ in range(5)]
    assert views.builds == builds + 1, "five requests, one snapshot: one serialisation"
    assert len(set(bodies)) == 1
    listed = TypeAdapter(list[NodeSummary]).validate_json(bodies[0])  # the schema the OpenAPI promises
    places = api_runtime.node_places(snapshot)
    assert [p["shard"] for p in places] == [0] * len(snapshot.nodes)
    assert [n.model_dump(mode="json") for n in listed] == _reference_summaries(snapshot, places)
    api_runtime.runner.run_until(1.5)
    latest = api_runtime.runner.latest
    assert api_client.get("/api/nodes").json() == _reference_summaries(latest, api_runtime.node_places(latest))
    assert views.builds == builds + 2


def test_a_camps_list_is_cut_from_the_same_serialisation(api_settings):
    settings = api_settings.model_copy(
        update={"mavlink": False, "admin_token": SecretStr(ADMIN), "operator_tokens": {"red": SecretStr(RED)}}
    )
    runtime = Runtime(settings, speed=None)
    try:
        with TestClient(create_app(settings, runtime)) as client:
            views = client.app.state.node_views
            everyone = client.get("/api/nodes", headers={"Authorization": f"Bearer {ADMIN}"}).json()
            builds = views.builds
            red = client.get("/api/nodes", headers={"Authorization": f"Bearer {RED}"}).json()
            assert views.builds == builds
            assert red == [n for n in everyone if n["camp"] == "red"]
            detail = client.get("/api/nodes/quad", headers={"Authorization": f"Bearer {RED}"})
            assert detail.content == client.get("/api/nodes/quad", headers={"Authorization": f"Bearer {ADMIN}"}).content
            assert detail.json()["state"] == runtime.runner.latest.node_state(2)
    finally:
        runtime.close()


# -- the stream: once per view --------------------------------------------------------------------------------
def test_stream_frames_are_encoded_once_per_camp_view(api_settings):
    settings = api_settings.model_copy(
        update={"mavlink": False, "admin_token": SecretStr(ADMIN), "operator_tokens": {"red": SecretStr(RED)}}
    )
    runtime = Runtime(settings, speed=None)
    try:
        with TestClient(create_app(settings, runtime)) as client:
            hub = client.app.state.stream_hub
            runtime.start()
            with contextlib.ExitStack() as stack:
                sockets = [
                    stack.enter_context(
                        client.websocket_connect("/api/stream?hz=60", headers={"Authorization": f"Bearer {token}"})
                    )
                    for token in [ADMIN, RED] * 3
                ]
                encodes_before = hub.encodes
                for ws in sockets:
                    ws.receive_text()
                for _ in range(25):
                    for k, ws in enumerate(sockets):
                        frame = decode_frame(ws.receive_bytes())
                        assert frame.node_count == (3 if k % 2 == 0 else 1)
                offered = sum(s.offered for s in hub.subscribers())
                encodes = hub.encodes - encodes_before
            assert offered >= 6 * 25
            # three clients per view share each encoding (an encoding a client joined to is counted as well)
            assert encodes <= offered / 2, (encodes, offered)
    finally:
        runtime.close()


# -- a real server ---------------------------------------------------------------------------------------------
@contextlib.contextmanager
def served(settings, runtime) -> Iterator[tuple[object, int]]:
    import uvicorn

    app = create_app(settings, runtime)
    server = uvicorn.Server(server_config(app, settings.model_copy(update={"port": 0}), log_level="warning"))
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    try:
        wait_for(lambda: server.started and server.servers, "uvicorn to start")
        yield app, server.servers[0].sockets[0].getsockname()[1]
    finally:
        server.should_exit = True
        thread.join(TIMEOUT_S)


def _handshake(port: int, path: str = "/api/stream?hz=60", rcvbuf: int = 4096) -> socket.socket:
    """A websocket client that completes the handshake and then reads nothing."""
    s = socket.socket()
    s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, rcvbuf)
    s.connect(("127.0.0.1", port))
    key = base64.b64encode(os.urandom(16)).decode()
    s.sendall(
        (
            f"GET {path} HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
            f"Sec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n\r\n"
        ).encode()
    )
    head = b""
    while b"\r\n\r\n" not in head:
        head += s.recv(1)
    assert head.startswith(b"HTTP/1.1 101"), head
    return s


def _shrink_server_send_buffer(client: socket.socket) -> None:
    """Give the server's end of ``client``'s connection a small kernel send buffer (as a slow link would),
    so the buffers fill in a second instead of the megabytes TCP autotuning allows."""
    from uvicorn.protocols.websockets.websockets_sansio_impl import WebSocketsSansIOProtocol

    port = client.getsockname()[1]
    gc.collect()
    for p in gc.get_objects():
        if isinstance(p, WebSocketsSansIOProtocol) and p.transport is not None:
            if p.transport.get_extra_info("peername")[1] == port:
                p.transport.get_extra_info("socket").setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 4096)
                return
    raise AssertionError("no server connection for the slow client")


def _transports_buffered() -> list[int]:
    """Bytes waiting in each live websocket connection's transport (the server side's send buffer)."""
    from uvicorn.protocols.websockets.websockets_sansio_impl import WebSocketsSansIOProtocol

    gc.collect()
    return [
        p.transport.get_write_buffer_size()
        for p in gc.get_objects()
        if isinstance(p, WebSocketsSansIOProtocol) and p.transport is not None and not p.transport.is_closing()
    ]


SWARM = {
    "name": "swarm",
    "origin": {"lat_deg": 47.0, "lon_deg": 8.0, "alt_m": 400.0},
    "camps": [{"name": "blue"}],
    "groups": [
        {
            "name": "q",
            "count": 60,
            "model": "F450",
            "camp": "blue",
            "altitude_m": 30,
            "layout": {"type": "grid", "spacing_m": 5},
        }
    ],
}
"""60 quadcopters: frames of 5 kB, so a client that reads nothing fills its buffers within seconds."""


@pytest.mark.slow
def test_a_client_that_reads_nothing_loses_frames_not_the_others_and_is_held_to_one(api_settings):
    from websockets.sync.client import connect

    from imflysim.sim.scenarios import validate_scenario

    runtime = Runtime(api_settings, validate_scenario(SWARM), speed=1.0)
    runtime.start()
    try:
        with served(api_settings, runtime) as (app, port):
            hub = app.state.stream_hub
            with connect(
                f"ws://127.0.0.1:{port}/api/stream?hz=60", open_timeout=TIMEOUT_S, compression=None, ping_interval=None
            ) as fast:
                received = [0]
                stop = threading.Event()

                def read() -> None:  # the well-behaved client: reads everything, always
                    while not stop.is_set():
                        with contextlib.suppress(TimeoutError):
                            if isinstance(fast.recv(timeout=0.5), bytes):
                                received[0] += 1

                reader = threading.Thread(target=read, daemon=True)
                reader.start()
                wait_for(lambda: received[0] > 0, "the fast client's first frame")
                (fast_sub,) = hub.subscribers()
                slow_socket = _handshake(port)
                _shrink_server_send_buffer(slow_socket)
                try:
                    wait_for(lambda: len(hub.subscribers()) == 2, "both clients in the hub")
                    (slow,) = [s for s in hub.subscribers() if s is not fast_sub]
                    # the slow client's buffers fill; from then on its frames are dropped, the newest kept
                    wait_for(lambda: slow.dropped >= 20, "frames to be dropped for the slow client")
                    buffered_early = max(_transports_buffered())
                    frame_bytes = len(hub.frame(runtime.runner.latest, "running"))
                    received_early, sent_slow = received[0], slow.sent
                    wait_for(lambda: slow.dropped >= 80, "more frames to be dropped for the slow client")
                    # meanwhile the other client got (nearly) every frame it was offered
                    assert received[0] - received_early >= 40
                    assert fast_sub.dropped <= fast_sub.offered // 4, (fast_sub.dropped, fast_sub.offered)
                    # and the server holds no more for the slow one than before: its transport buffer stopped
                    # growing (flow control's limit plus a frame), its mailbox holds one frame at most
                    buffered_late = max(_transports_buffered())
                    assert buffered_late <= max(buffered_early, 64 * 1024) + frame_bytes, (
                        buffered_early,
                        buffered_late,
                    )
                    assert slow.sent <= sent_slow + 1
                finally:
                    slow_socket.close()
                    stop.set()
                    reader.join(TIMEOUT_S)
            wait_for(lambda: hub.subscriber_count == 0, "both to leave the hub")
    finally:
        runtime.close()


@pytest.mark.slow
def test_clients_that_connect_and_leave_leave_nothing_behind(api_settings, api_runtime):
    import websockets.asyncio.client
    from uvicorn.protocols.websockets.websockets_sansio_impl import WebSocketsSansIOProtocol

    from imflysim.api.stream_hub import Subscriber

    api_runtime.set_speed(1.0)
    api_runtime.start()
    settings = api_settings.model_copy(update={"max_streams_per_client": 500})

    def live(cls) -> int:
        gc.collect()
        return sum(1 for o in gc.get_objects() if isinstance(o, cls))

    async def round_of(port: int, n: int) -> None:
        async def one() -> None:
            async with websockets.asyncio.client.connect(
                f"ws://127.0.0.1:{port}/api/stream?hz=30", compression=None, open_timeout=TIMEOUT_S
            ) as ws:
                json.loads(await ws.recv())
                decode_frame(await ws.recv())

        await asyncio.gather(*(one() for _ in range(n)))

    with served(settings, api_runtime) as (app, port):
        hub = app.state.stream_hub
        asyncio.run(round_of(port, 20))  # warm: first-use allocations, caches
        wait_for(lambda: hub.subscriber_count == 0 and hub.ticker_count == 0, "the warm-up round to leave")
        fds = len(os.listdir("/proc/self/fd"))
        protocols, subscribers = live(WebSocketsSansIOProtocol), live(Subscriber)
        for _ in range(3):
            asyncio.run(round_of(port, 200))
            wait_for(
                lambda: hub.subscriber_count == 0 and hub.ticker_count == 0 and hub.slots.held() == 0,
                "the round's clients to leave the hub",
            )
            wait_for(lambda: len(os.listdir("/proc/self/fd")) <= fds, f"file descriptors back to {fds}")
            wait_for(
                lambda: live(WebSocketsSansIOProtocol) <= protocols and live(Subscriber) <= subscribers,
                "connection objects to be freed",
            )


@pytest.mark.parametrize("hz", [60.0])
def test_a_stream_frame_is_the_snapshot_for_every_view(api_client, api_runtime, hz):
    """The encode-once path (columns shared, rows cut per view) gives the same bytes as encoding the view alone."""
    from imflysim.api.stream import encode_frame
    from imflysim.api.stream_hub import StreamHub

    api_runtime.runner.run_until(1.0)
    snap = api_runtime.runner.latest
    hub = StreamHub()
    rows = np.array([2], dtype=np.intp)
    alone = encode_frame(snap, "paused", hub.current_table_id(snap), rows)
    assert hub.frame(snap, "paused", "red") == alone
    assert hub.frame(snap, "paused", None) == encode_frame(snap, "paused", hub.current_table_id(snap))
    frame = decode_frame(alone)
    assert frame.node_count == 1 and frame.column("lat_deg")[0] == snap.col("lat_deg")[2]
