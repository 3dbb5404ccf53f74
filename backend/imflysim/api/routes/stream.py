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

import json
import logging

from fastapi import APIRouter, Query, WebSocket

from imflysim.api.auth import CREDENTIAL_KEY, GuardedRoute, Observer
from imflysim.api.deps import SettingsDep, StreamHubDep
from imflysim.api.stream import clamp_hz
from imflysim.api.stream_hub import Subscriber, next_tick
from imflysim.api.websocket_session import run_until_either_ends, watch_client

__all__ = ["router", "next_tick"]

router = APIRouter(tags=["stream"], route_class=GuardedRoute)
log = logging.getLogger(__name__)

"""What a send to a client that went away can raise (Starlette, uvicorn, websockets)."""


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
    try:
        await ws.accept()
        await run_until_either_ends(
            ws, [lambda: _send_loop(ws, sub), lambda: watch_client(ws, "/api/stream")], "stream connection"
        )
    finally:
        hub.leave(sub)
