"""``/referee/``: the referee (viser) through the API server's origin, for the referee/admin only.

viser serves its page and its websocket on its own port and has no authentication of its
own; this router forwards both so the referee is at ``http://127.0.0.1:8000/referee/``
under the access policy: every route here needs the admin (the page drives the
simulation). A browser proves it with the cookie the sign-in page sets — its websocket
cannot carry a header — and without one gets the 401 page that links ``/signin``.
viser's own port listens on loopback only unless the server itself does
(``settings.referee_host``).

viser's client opens its websocket at the page URL without the trailing slash
(``ws://host:8000/referee``), offering the ``viser-v<version>`` subprotocol; the proxy
connects upstream with the same subprotocols (``websockets`` client), accepts the browser
with the one viser chose, and pumps frames both ways until either side closes (the close
code is passed on, so a version mismatch still reads as one). Browser → viser messages are
held to :data:`~imflysim.api.limits.REFEREE_MESSAGES` (closed 1009 / 1008 beyond); one
client address holds at most ``settings.max_streams_per_client`` referee sockets (429).
When the access policy changes (a scenario with other tokens) an open socket whose token
is no longer the admin's is closed (1008). HTTP assets go through ``httpx`` with their
encoding untouched (viser gzips).

The referee's port comes from ``app.state.runtime.referee`` (``None`` when
``referee_port`` is 0: the page answers 503 and says so).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging

import anyio
import httpx
import websockets
import websockets.asyncio.client
from fastapi import APIRouter, Request, WebSocket
from fastapi.requests import HTTPConnection
from fastapi.responses import PlainTextResponse, RedirectResponse, Response
from starlette.websockets import WebSocketDisconnect

from imflysim.access import Need
from imflysim.api.auth import CREDENTIAL_KEY, Admin, GuardedRoute, policy_of
from imflysim.api.errors import close_code_of, close_reason
from imflysim.api.limits import REFEREE_MESSAGES, ClientSlots, MessageBudget, message_size
from imflysim.errors import Forbidden, IMFlySimError, NotAuthenticated

log = logging.getLogger(__name__)

router = APIRouter(tags=["referee"], include_in_schema=False, route_class=GuardedRoute)

PASS_HEADERS = ("content-type", "content-encoding", "cache-control", "etag", "last-modified")
POLICY_CHECK_S = 1.0
"""How often an open referee socket checks that its token still reaches the referee."""


def upstream(conn: HTTPConnection) -> tuple[str, int] | None:
    """``(host, port)`` of the running referee, or ``None`` when it is disabled."""
    runtime = conn.app.state.runtime
    referee = runtime.referee if runtime is not None else None
    if referee is None:
        return None
    host = referee.host
    if host in ("", "0.0.0.0"):
        host = "127.0.0.1"
    elif host == "::":
        host = "::1"
    return host, referee.port


def _authority(host: str, port: int) -> str:
    return f"[{host}]:{port}" if ":" in host else f"{host}:{port}"


DISABLED = "The referee is disabled (referee_port is 0); start the server with --referee-port P."


@router.get("/referee")
def referee_redirect(caller: Admin) -> RedirectResponse:
    # The page must end in "/" so its relative URLs and its websocket resolve under /referee.
    return RedirectResponse("/referee/", status_code=307)


@router.get("/referee/{path:path}")
async def referee_http(path: str, request: Request, caller: Admin) -> Response:
    target = upstream(request)
    if target is None:
        return PlainTextResponse(DISABLED, status_code=503)
    url = f"http://{_authority(*target)}/{path}"
    headers = {"accept-encoding": request.headers.get("accept-encoding", "identity")}
    try:
        async with httpx.AsyncClient(timeout=10.0) as client:
            async with client.stream("GET", url, params=request.query_params, headers=headers) as r:
                body = b"".join([chunk async for chunk in r.aiter_raw()])
                passed = {k: v for k, v in r.headers.items() if k.lower() in PASS_HEADERS}
                status = r.status_code
    except httpx.HTTPError as exc:
        return PlainTextResponse(f"The referee at {url} did not answer: {exc}", status_code=502)
    return Response(content=body, status_code=status, headers=passed)


async def _watch_policy(websocket: WebSocket) -> None:
    """Return (raising) once the socket's token no longer reaches the referee."""
    access = websocket.app.state.access
    version = access.version
    credential = websocket.scope.get(CREDENTIAL_KEY)
    while True:
        await asyncio.sleep(POLICY_CHECK_S)
        policy = policy_of(websocket)
        if access.version == version:
            continue
        version = access.version
        caller = policy.resolve(credential)
        if caller is None:
            raise NotAuthenticated("the access tokens changed and this token is no longer valid")
        if not caller.reaches(Need.ADMIN):
            raise Forbidden("the access tokens changed: this token no longer reaches the referee")


@router.websocket("/referee")
@router.websocket("/referee/{path:path}")
async def referee_ws(websocket: WebSocket, caller: Admin, path: str = "") -> None:
    target = upstream(websocket)
    if target is None:
        await websocket.close(code=1013, reason="referee disabled")
        return
    client = websocket.client.host if websocket.client else "unknown"
    slots: ClientSlots = websocket.app.state.referee_slots
    slots.take(client)  # TooMany: refused at the handshake (429)
    try:
        await _proxy(websocket, f"ws://{_authority(*target)}/{path}")
    finally:
        slots.give_back(client)


async def _proxy(websocket: WebSocket, url: str) -> None:
    offered = list(websocket.scope.get("subprotocols") or [])
    try:
        up = await websockets.asyncio.client.connect(
            url,
            subprotocols=offered or None,
            max_size=None,
            compression=None,
            open_timeout=10,
            close_timeout=2,
            ping_interval=None,
        )
    except (TimeoutError, OSError, websockets.exceptions.WebSocketException) as exc:
        log.warning("referee proxy: upstream %s refused: %s", url, exc)
        await websocket.close(code=1011, reason="referee unreachable")
        return
    await websocket.accept(subprotocol=up.subprotocol)
    refused: IMFlySimError | None = None

    async def browser_to_viser() -> None:
        budget = MessageBudget(REFEREE_MESSAGES, "/referee")
        while True:
            message = await websocket.receive()
            if message["type"] == "websocket.disconnect":
                return
            budget.spend(message_size(message))
            data = message.get("bytes")
            if data is None:
                data = message.get("text")
            if data is not None:
                await up.send(data)

    async def viser_to_browser() -> None:
        async for data in up:
            if isinstance(data, bytes):
                await websocket.send_bytes(data)
            else:
                await websocket.send_text(data)

    tasks = [
        asyncio.create_task(browser_to_viser()),
        asyncio.create_task(viser_to_browser()),
        asyncio.create_task(_watch_policy(websocket)),
    ]
    try:
        done, pending = await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
        for t in pending:
            t.cancel()
        for t in pending:
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await t
        for t in done:
            failure = t.exception()
            if isinstance(failure, IMFlySimError):
                refused = failure
            elif failure is not None and not isinstance(
                failure, (WebSocketDisconnect, websockets.exceptions.ConnectionClosed)
            ):
                log.warning("referee proxy: %r", failure)
    finally:
        code = up.close_code if up.close_code not in (None, 1005, 1006) else 1000  # viser's, if it closed first
        # Close upstream even when this task is being cancelled (server shutdown, client gone).
        with anyio.move_on_after(2.0, shield=True), contextlib.suppress(Exception):
            await up.close()
        if up.transport is not None and not up.transport.is_closing():
            up.transport.abort()
        with contextlib.suppress(Exception):
            if refused is not None:
                await websocket.close(code=close_code_of(refused), reason=close_reason(str(refused)))
            else:
                await websocket.close(code=code)
