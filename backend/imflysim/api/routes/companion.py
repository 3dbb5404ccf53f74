"""A node's outside companion computer over REST and WebSocket: send data-link messages, read what the data link
delivered and what the node's camera detects (docs/swarm.md, "From outside").

- ``POST /api/nodes/{node_id}/messages``: the node sends a message on its radio at the next snapshot boundary,
  through the boundary's ``SendMessage`` — the onboard slot's path — so the data link's loss, latency, range and
  camp channels apply. Its camp's operator (or the admin).
- ``GET /api/nodes/{node_id}/messages?since=N``: the deliveries to the node after its ``seq`` N (a bounded inbox,
  ``sim/companion.py``; it opens at the first request for the node). Anyone who may see the node's camp.
- ``GET /api/nodes/{node_id}/detections?since=N``: the node's camera's detection fixes after N.
- ``WS /api/nodes/{node_id}/companion``: pushes ``messages`` and ``detections`` frames (JSON) as they arrive and
  takes ``send`` frames (the POST's body with ``"type": "send"`` and an optional ``id``), answered ``sent`` or
  ``error``. Its camp's operator (or the admin).

Bad bodies get 422 naming the field (over the WebSocket: an ``error`` frame) and change nothing. Flying the node
is its MAVLink endpoint's business (Offboard, as a companion computer talks to PX4), not this API's.
"""

from __future__ import annotations

import asyncio
import base64
import json
import logging
import math

from fastapi import APIRouter, Query, WebSocket
from fastapi.exceptions import RequestValidationError
from pydantic import ValidationError

from imflysim.api.auth import GuardedRoute, Observer, Operator
from imflysim.api.deps import RuntimeDep, visible_node_index
from imflysim.api.errors import responses
from imflysim.api.limits import COMPANION_MESSAGES, MessageBudget, message_size
from imflysim.api.websocket_session import run_until_either_ends
from imflysim.datalink.messages import MessageKind
from imflysim.errors import Forbidden, NotFoundError, SimStateError
from imflysim.schema.companion import (
    DetectionPage,
    InboxPage,
    MessageKindName,
    MessageSend,
    MessageSent,
)
from imflysim.sim.boundary import SendMessage
from imflysim.sim.companion import READ_LIMIT, DetectionFix, InboxMessage, Page

router = APIRouter(tags=["companion"], route_class=GuardedRoute)
log = logging.getLogger(__name__)

PUSH_PERIOD_S = 0.05
"""How often (wall time) the WebSocket looks for new deliveries and detections."""
KINDS = {
    MessageKindName.BROADCAST: MessageKind.BROADCAST,
    MessageKindName.CAMP: MessageKind.CAMP,
    MessageKindName.GROUP: MessageKind.GROUP,
    MessageKindName.UNICAST: MessageKind.UNICAST,
}


def _simulation(runtime):
    sim = getattr(runtime.runner, "simulation", None)
    if sim is None:
        raise SimStateError("this server replays a recorded run: its nodes have no radio")
    return sim


def _num(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def message_json(m: InboxMessage) -> dict:
    try:
        text: str | None = m.payload.decode()
    except UnicodeDecodeError:
        text = None
    return {
        "seq": m.seq,
        "sender": m.sender,
        "send_time_s": m.send_time_s,
        "receive_time_s": m.receive_time_s,
        "rssi_dbm": _num(m.rssi_dbm),
        "snr_db": _num(m.snr_db),
        "payload_b64": base64.b64encode(m.payload).decode(),
        "text": text,
    }


def fix_json(f: DetectionFix) -> dict:
    return {
        "seq": f.seq,
        "time_s": f.time_s,
        "detections": [
            {
                "target_id": d.target_id,
                "target_camp": d.target_camp,
                "bearing_deg": math.degrees(d.bearing_rad) % 360.0,
                "elevation_deg": math.degrees(d.elevation_rad),
                "range_m": d.range_m,
            }
            for d in f.detections
        ],
    }


def _send(sim, index: int, node_id: str, body: MessageSend) -> dict:
    """Queue ``body`` as node ``index``'s message; a destination the data link does not know is a 422 on
    ``destination`` (nothing queued)."""
    command = SendMessage(body.payload(), KINDS[body.kind], body.destination, body.size_bytes)
    try:
        sim.submit(index, command)
    except ValueError as exc:
        raise RequestValidationError(
            [{"type": "value_error", "loc": ("body", "destination"), "msg": str(exc), "input": body.destination}]
        ) from None
    return {
        "node": node_id,
        "bytes": len(command.payload),
        "kind": body.kind.value,
        "destination": body.destination,
        "status": "queued",
    }


def _operated_node(caller, runtime, node_id: str) -> int:
    return visible_node_index(caller, runtime.runner.latest, node_id)


@router.post(
    "/nodes/{node_id}/messages",
    summary="Send a data-link message from the node (its radio, at the next boundary)",
    response_model=MessageSent,
    responses=responses(NotFoundError, Forbidden, SimStateError),
)
def post_message(node_id: str, body: MessageSend, caller: Operator, runtime: RuntimeDep) -> dict:
    sim = _simulation(runtime)
    index = _operated_node(caller, runtime, node_id)
    sim.companion.open(index)  # its answers are kept from now on
    return _send(sim, index, node_id, body)


def _page_json(node_id: str, page: Page) -> dict:
    return {"node": node_id, "cursor": page.cursor, "missed": page.missed}


@router.get(
    "/nodes/{node_id}/messages",
    summary="What the data link delivered to the node (a bounded inbox, after seq `since`)",
    response_model=InboxPage,
    responses=responses(NotFoundError, Forbidden, SimStateError),
)
def get_messages(
    node_id: str,
    caller: Observer,
    runtime: RuntimeDep,
    since: int = Query(0, ge=0, description="The last seq you have (0: everything kept)"),
    limit: int = Query(READ_LIMIT, ge=1, le=READ_LIMIT),
) -> dict:
    sim = _simulation(runtime)
    index = visible_node_index(caller, runtime.runner.latest, node_id)
    page = sim.companion.messages(index, since, limit)
    return {**_page_json(node_id, page), "messages": [message_json(m) for m in page.entries]}


@router.get(
    "/nodes/{node_id}/detections",
    summary="What the node's camera detected (bearing, elevation, range with noise), after seq `since`",
    response_model=DetectionPage,
    responses=responses(NotFoundError, Forbidden, SimStateError),
)
def get_detections(
    node_id: str,
    caller: Observer,
    runtime: RuntimeDep,
    since: int = Query(0, ge=0, description="The last seq you have (0: everything kept)"),
    limit: int = Query(READ_LIMIT, ge=1, le=READ_LIMIT),
) -> dict:
    sim = _simulation(runtime)
    index = visible_node_index(caller, runtime.runner.latest, node_id)
    page = sim.companion.detections(index, since, limit)
    return {
        **_page_json(node_id, page),
        "camera": sim.companion.has_camera(index),
        "fixes": [fix_json(f) for f in page.entries],
    }


def _problems(exc: ValidationError | RequestValidationError) -> list[dict]:
    return [{"loc": list(e["loc"]), "msg": e["msg"]} for e in exc.errors()]


async def _receive_sends(ws: WebSocket, sim, index: int, node_id: str) -> None:
    budget = MessageBudget(COMPANION_MESSAGES, "/api/nodes/{node_id}/companion")
    while True:
        message = await ws.receive()
        if message["type"] == "websocket.disconnect":
            return
        budget.spend(message_size(message))
        text = message.get("text")
        ident = None
        try:
            data = json.loads(text) if text is not None else None
            if not isinstance(data, dict) or data.get("type") != "send":
                raise RequestValidationError(
                    [{"type": "value_error", "loc": ("type",), "msg": 'a text frame {"type": "send", …} is expected'}]
                )
            ident = data.pop("id", None)
            data.pop("type")
            body = MessageSend.model_validate(data)
            sent = _send(sim, index, node_id, body)
            await ws.send_text(json.dumps({"type": "sent", "id": ident, **sent}))
        except json.JSONDecodeError as exc:
            await ws.send_text(json.dumps({"type": "error", "id": ident, "detail": f"not JSON: {exc}"}))
        except (ValidationError, RequestValidationError) as exc:
            await ws.send_text(json.dumps({"type": "error", "id": ident, "detail": _problems(exc)}))


async def _push(ws: WebSocket, sim, index: int, since_messages: int, since_detections: int) -> None:
    board = sim.companion
    seen = -1
    while True:
        if board.version != seen:
            seen = board.version
            page = board.messages(index, since_messages)
            while page.entries or page.missed:
                since_messages = page.cursor
                frame = {"type": "messages", "cursor": page.cursor, "missed": page.missed}
                await ws.send_text(json.dumps({**frame, "messages": [message_json(m) for m in page.entries]}))
                page = board.messages(index, since_messages)
            fixes = board.detections(index, since_detections)
            if fixes.entries:
                since_detections = fixes.cursor
                frame = {"type": "detections", "cursor": fixes.cursor, "missed": fixes.missed}
                await ws.send_text(json.dumps({**frame, "fixes": [fix_json(f) for f in fixes.entries]}))
        await asyncio.sleep(PUSH_PERIOD_S)


@router.websocket("/nodes/{node_id}/companion", name="companion")
async def companion(
    ws: WebSocket,
    node_id: str,
    caller: Operator,
    runtime: RuntimeDep,
    messages_since: int | None = Query(None, ge=0, description="Push deliveries after this seq (default: from now)"),
    detections_since: int | None = Query(None, ge=0, description="Push detections after this seq (default: now)"),
) -> None:
    """The node's companion link: pushes deliveries and detections, takes sends (see the module docstring)."""
    sim = _simulation(runtime)
    index = _operated_node(caller, runtime, node_id)  # 404 / 403 at the handshake
    sim.companion.open(index)
    last_message, last_fix = sim.companion.latest_seq(index)
    slots = ws.app.state.companion_slots
    client = ws.client.host if ws.client else "unknown"
    slots.take(client)  # TooMany: refused, 429
    try:
        await _serve(ws, sim, index, node_id, last_message, last_fix, messages_since, detections_since)
    finally:
        slots.give_back(client)


async def _serve(ws: WebSocket, sim, index, node_id, last_message, last_fix, messages_since, detections_since) -> None:
    await ws.accept()
    await ws.send_text(
        json.dumps(
            {
                "type": "hello",
                "node": node_id,
                "camera": sim.companion.has_camera(index),
                "messages_cursor": last_message,
                "detections_cursor": last_fix,
            }
        )
    )

    start_m = last_message if messages_since is None else messages_since
    start_d = last_fix if detections_since is None else detections_since
    await run_until_either_ends(
        ws,
        [lambda: _push(ws, sim, index, start_m, start_d), lambda: _receive_sends(ws, sim, index, node_id)],
        f"companion connection of {node_id}",
    )
