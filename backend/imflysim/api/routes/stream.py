"""``WS /api/stream``: the latest snapshot at a fixed rate, as binary frames (docs/stream.md).

The connection joins the :class:`~imflysim.api.stream_hub.StreamHub`, which encodes each
snapshot once per camp view and offers it (latest value wins); this route's sender task
sends what it is offered, the node table (JSON text) first and again whenever the node
set changes. A camp's operator or observer gets its camp's nodes only. Client messages
are reserved: they are read only to hold them to their size and rate
(:data:`~imflysim.api.limits.STREAM_MESSAGES`; closed 1009 / 1008 beyond). A client past
``settings.max_streams_per_client`` is refused at the handshake (429). A client that goes
away ends its connection quietly. Nothing here touches JSBSim.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging

import anyio
from fastapi import APIRouter, Query, WebSocket, WebSocketDisconnect
from starlette.websockets import WebSocketState

from imflysim.api.auth import CREDENTIAL_KEY, GuardedRoute, Observer
from imflysim.api.deps import SettingsDep, StreamHubDep
from imflysim.api.errors import close_code_of, close_reason
from imflysim.api.limits import STREAM_MESSAGES, MessageBudget, message_size
from imflysim.api.stream import clamp_hz
from imflysim.api.stream_hub import Subscriber, next_tick
from imflysim.errors import IMFlySimError

__all__ = ["router", "next_tick"]

router = APIRouter(tags=["stream"], route_class=GuardedRoute)
log = logging.getLogger(__name__)

_CLOSED = (WebSocketDisconnect, RuntimeError, OSError, asyncio.IncompleteReadError)
"""What a send to a client that went away can raise (Starlette, uvicorn, websockets)."""


async def _watch_client(ws: WebSocket) -> None:
    """Read client messages until the client disconnects; too big or too many ends the stream."""
    budget = MessageBudget(STREAM_MESSAGES, "/api/stream")
    while True:
        message = await ws.receive()
        if message["type"] == "websocket.disconnect":
            return
        budget.spend(message_size(message))


async def _send_loop(ws: WebSocket, sub: Subscriber) -> None:
    while (outgoing := await sub.next()) is not None:
        if outgoing.table_id != sub.table_sent:
            await ws.send_text(outgoing.table)
            sub.table_sent = outgoing.table_id
        events = sub.take_events()
        if events:
            await ws.send_text(json.dumps({"type": "datalink_events", "events": events}))
        swarm_events = sub.take_swarm_events()
        if swarm_events:
            await ws.send_text(json.dumps({"type": "swarm_events", "events": swarm_events}))
        await ws.send_bytes(outgoing.frame)
        sub.sent += 1
    if sub.failed is not None:
        raise sub.failed
    if sub.ended is not None:
        raise sub.ended


def _client_address(ws: WebSocket) -> str:
    return ws.client.host if ws.client else "unknown"


@router.websocket("/stream", name="stream")
async def stream(
    ws: WebSocket,
    caller: Observer,
    settings: SettingsDep,
    hub: StreamHubDep,
    hz: float | None = Query(
        None, allow_inf_nan=False, description="Frame rate, clamped to 1..60; default settings.stream_hz"
    ),
) -> None:
    """Snapshot stream: a JSON node table, then binary frames (docs/stream.md)."""
    rate = clamp_hz(settings.stream_hz if hz is None else hz)
    sub = hub.join(rate, caller, ws.scope.get(CREDENTIAL_KEY), _client_address(ws))  # TooMany: refused, 429
    close_code, reason = 1000, ""
    try:
        await ws.accept()

        async def until_either_ends(part) -> None:
            nonlocal close_code, reason
            try:
                await part()
            except _CLOSED:
                pass  # the client went away: not an error
            except IMFlySimError as exc:  # a limit, or the token no longer reaches the stream
                close_code, reason = close_code_of(exc), close_reason(str(exc))
            except Exception:
                close_code = 1011
                log.exception("stream connection failed")
            finally:
                tasks.cancel_scope.cancel()  # one ending (client gone, or a failure) ends both

        async with anyio.create_task_group() as tasks:
            tasks.start_soon(until_either_ends, lambda: _send_loop(ws, sub))
            tasks.start_soon(until_either_ends, lambda: _watch_client(ws))
    finally:
        hub.leave(sub)
    if ws.client_state is WebSocketState.CONNECTED and ws.application_state is WebSocketState.CONNECTED:
        with contextlib.suppress(*_CLOSED):
            await ws.close(code=close_code, reason=reason)
