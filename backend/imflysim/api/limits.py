"""Limits on every input a client controls, in one table, and the small tools that hold them.

=====================================  ==============================================  ==========================
input                                  limit                                           beyond it
=====================================  ==============================================  ==========================
an HTTP request body                   ``settings.max_body_bytes`` (8 MiB)             413, the rest is not read
a mission or parameter file's text     5,000,000 characters (``schema/console.py``)    422
mission items (pushed or parsed)       :data:`MAX_MISSION_ITEMS` (2,000: PX4's)        422
a parameter name                       16 characters (MAVLink's ``param_id``)          422
node ids, parameters in one request    10,000 (``schema/console.MAX_SELECTION``)        422
a websocket message (any surface)      :data:`WS_MAX_BYTES` at the protocol            close 1009
a message to ``/api/stream``           :data:`STREAM_MESSAGES` (4 KiB, 20/s)           close 1009 / 1008
a message to the referee (proxied)     :data:`REFEREE_MESSAGES` (1 MiB, 400/s)         close 1009 / 1008
a message to a node's companion WS     :data:`COMPANION_MESSAGES` (128 KiB, 100/s)     close 1009 / 1008
open streams per client address        ``settings.max_streams_per_client`` (16),       429 at the handshake
                                       each surface counted apart
=====================================  ==============================================  ==========================

Rates are token buckets (a burst of twice the rate, refilled continuously), so a
well-behaved client never meets them. Nothing is changed by a refused input.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

from starlette.types import ASGIApp, Message, Receive, Scope, Send

from imflysim.api.errors import refuse
from imflysim.errors import FileFormatError, TooLarge, TooMany
from imflysim.mavlink.missions import MAX_ITEMS as MAX_MISSION_ITEMS

__all__ = [
    "BodyLimit",
    "COMPANION_MESSAGES",
    "ClientSlots",
    "MAX_MISSION_ITEMS",
    "MessageBudget",
    "MessageLimit",
    "REFEREE_MESSAGES",
    "STREAM_MESSAGES",
    "WS_MAX_BYTES",
    "check_mission_size",
]

WS_MAX_BYTES = (1 << 20) + 4096
"""uvicorn's ``ws_max_size``: no websocket message past this reaches the app (the protocol closes with 1009)."""


@dataclass(frozen=True)
class MessageLimit:
    """Client → server messages on one websocket surface: their size and their rate."""

    max_bytes: int
    per_s: float

    @property
    def burst(self) -> float:
        return 2.0 * self.per_s


STREAM_MESSAGES = MessageLimit(max_bytes=4096, per_s=20.0)
"""``/api/stream`` reads client messages only to refuse abuse (they are reserved)."""
REFEREE_MESSAGES = MessageLimit(max_bytes=1 << 20, per_s=400.0)
"""The referee's browser → viser messages (GUI values, camera moves) through the proxy."""
COMPANION_MESSAGES = MessageLimit(max_bytes=128 << 10, per_s=100.0)
"""``WS /api/nodes/{id}/companion``: data-link sends (a 64 KiB payload in base64 fits)."""


class MessageBudget:
    """One connection's allowance under a :class:`MessageLimit`; :meth:`spend` raises when it is exceeded."""

    def __init__(self, limit: MessageLimit, surface: str, clock: Callable[[], float] = time.monotonic):
        self.limit = limit
        self.surface = surface
        self._clock = clock
        self._tokens = limit.burst
        self._last = clock()

    def spend(self, nbytes: int) -> None:
        if nbytes > self.limit.max_bytes:
            raise TooLarge(
                f"{self.surface}: a message of {nbytes} bytes is larger than the {self.limit.max_bytes}-byte limit"
            )
        now = self._clock()
        self._tokens = min(self.limit.burst, self._tokens + (now - self._last) * self.limit.per_s)
        self._last = now
        if self._tokens < 1.0:
            raise TooMany(f"{self.surface}: more than {self.limit.per_s:g} messages a second")
        self._tokens -= 1.0


def message_size(message: Message) -> int:
    data = message.get("bytes")
    if data is None:
        text = message.get("text")
        return len(text.encode()) if text else 0
    return len(data)


class ClientSlots:
    """Open streams per client address on one surface; :meth:`take` raises :class:`TooMany` past the limit."""

    def __init__(self, limit: int, surface: str):
        self.limit = limit
        self.surface = surface
        self._held: dict[str, int] = {}

    def take(self, client: str) -> None:
        held = self._held.get(client, 0)
        if held >= self.limit:
            raise TooMany(
                f"{self.surface}: {client} already holds {held} streams (the limit is {self.limit}; "
                "settings.max_streams_per_client)"
            )
        self._held[client] = held + 1

    def give_back(self, client: str) -> None:
        held = self._held.get(client, 0) - 1
        if held > 0:
            self._held[client] = held
        else:
            self._held.pop(client, None)

    def held(self, client: str | None = None) -> int:
        return sum(self._held.values()) if client is None else self._held.get(client, 0)


def check_mission_size(count: int, source: str) -> None:
    """A parsed mission file with more items than a node takes is refused like any bad file (422)."""
    if count > MAX_MISSION_ITEMS:
        raise FileFormatError(
            source,
            [
                (
                    "",
                    f"{count} mission items; a node takes at most {MAX_MISSION_ITEMS} "
                    "(PX4's limit); nothing was pushed",
                )
            ],
        )


class BodyLimit:
    """ASGI middleware: a request body larger than ``max_bytes`` is answered 413 and not read further.

    A declared ``Content-Length`` is checked before the route runs; a body without one is
    counted as it arrives, and the route sees the client gone once it passes the limit."""

    def __init__(self, app: ASGIApp, max_bytes: int):
        self.app = app
        self.max_bytes = max_bytes

    def _error(self, scope: Scope, size: str) -> TooLarge:
        return TooLarge(
            f"{scope.get('method', '')} {scope.get('path', '')}: the request body ({size}) is larger "
            f"than the {self.max_bytes}-byte limit (settings.max_body_bytes); nothing was changed"
        )

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        for name, value in scope.get("headers", ()):
            if name == b"content-length":
                try:
                    declared = int(value)
                except ValueError:
                    declared = -1
                if declared > self.max_bytes:
                    await refuse(scope, receive, send, self._error(scope, f"{declared} bytes"))
                    return
        received = 0
        refused = False

        async def counted_receive() -> Message:
            nonlocal received, refused
            if refused:
                return {"type": "http.disconnect"}
            message = await receive()
            if message["type"] == "http.request":
                received += len(message.get("body", b""))
                if received > self.max_bytes:
                    refused = True
                    await refuse(scope, receive, send, self._error(scope, f"over {self.max_bytes} bytes"))
                    return {"type": "http.disconnect"}
            return message

        async def guarded_send(message: Message) -> None:
            if not refused:  # once the 413 went out, the route's own answer is dropped
                await send(message)

        try:
            await self.app(scope, counted_receive, guarded_send)
        except Exception:
            if not refused:
                raise  # the route's own failure; a refused body's aftermath (the client "gone") is expected
