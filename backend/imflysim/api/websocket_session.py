"""One WebSocket session's shape, shared by the snapshot stream, the camera stream and the companion socket.

A session runs a few parts at once (a sender, a reader of what the client sends); the first to end ends
them all: the client going away is not an error, an :class:`~imflysim.errors.IMFlySimError` (a limit, a
token that no longer reaches the data, the node gone) closes the socket with its code and reason
(``errors.close_code_of``), anything else closes it with 1011 and is logged.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
from collections.abc import Awaitable, Callable, Sequence

import anyio
from fastapi import WebSocket, WebSocketDisconnect
from starlette.websockets import WebSocketState

from imflysim.api.errors import close_code_of, close_reason
from imflysim.api.limits import STREAM_MESSAGES, MessageBudget, message_size
from imflysim.errors import IMFlySimError

log = logging.getLogger(__name__)

CLOSED = (WebSocketDisconnect, RuntimeError, OSError, asyncio.IncompleteReadError)
"""What sending to or reading from a socket the client has left raises."""


async def watch_client(ws: WebSocket, route: str) -> None:
    """Read (and hold to their size and rate) what the client sends, until it goes away."""
    budget = MessageBudget(STREAM_MESSAGES, route)
    while True:
        message = await ws.receive()
        if message["type"] == "websocket.disconnect":
            return
        budget.spend(message_size(message))


async def run_until_either_ends(ws: WebSocket, parts: Sequence[Callable[[], Awaitable[None]]], what: str) -> None:
    """Run ``parts`` together until one ends (see module docstring), then close ``ws`` if it is still open;
    ``what`` names the session in the log."""
    close_code, reason = 1000, ""

    async def until_either_ends(part: Callable[[], Awaitable[None]]) -> None:
        nonlocal close_code, reason
        try:
            await part()
        except CLOSED:
            pass  # the client went away: not an error
        except IMFlySimError as exc:
            close_code, reason = close_code_of(exc), close_reason(str(exc))
        except Exception:
            close_code = 1011
            log.exception("%s failed", what)
        finally:
            tasks.cancel_scope.cancel()  # one ending (client gone, or a failure) ends the others

    async with anyio.create_task_group() as tasks:
        for part in parts:
            tasks.start_soon(until_either_ends, part)
    if ws.client_state is WebSocketState.CONNECTED and ws.application_state is WebSocketState.CONNECTED:
        with contextlib.suppress(*CLOSED):
            await ws.close(code=close_code, reason=reason)
