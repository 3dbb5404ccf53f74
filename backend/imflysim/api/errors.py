"""The one place IMFlySim errors become HTTP responses (and websocket refusals).

============================  ======  =================================================
error                         status  body
============================  ======  =================================================
:class:`ScenarioError`        422     ``{"detail": {"source", "problems": [{"path", "message"}]}}``
:class:`FileFormatError`      422     the same shape (a mission or parameter file; ``path`` names line and field)
:class:`ModelError`           422     ``{"detail": "..."}``
:class:`SimStateError`        409     ``{"detail": "..."}``
:class:`NotFoundError`        404     ``{"detail": "..."}``
:class:`NotAuthenticated`     401     ``{"detail": "..."}``, ``WWW-Authenticate: Bearer``
:class:`Forbidden`            403     ``{"detail": "..."}``
:class:`TooLarge`             413     ``{"detail": "..."}``
:class:`TooMany`              429     ``{"detail": "..."}``
:class:`CameraUnavailable`    503     ``{"detail": "..."}`` (no headless OpenGL on the server)
:class:`IMFlySimError`        400     ``{"detail": "..."}`` (any other deliberate error)
============================  ======  =================================================

A browser asking for a page (``GET`` with ``Accept: text/html``) gets a 401 or 403 as a
short HTML page that links the sign-in page instead (a 401 page goes there at once). A websocket refused before it is
accepted gets the same status as an HTTP denial response (the ASGI
``websocket.http.response`` extension; uvicorn has it), and after it is accepted a
close code (:data:`CLOSE_CODES`). Routes raise these errors and never build error
responses themselves.
"""

from __future__ import annotations

import html
import urllib.parse

from fastapi import FastAPI
from fastapi.requests import HTTPConnection
from fastapi.responses import HTMLResponse, JSONResponse, Response
from starlette.types import Receive, Scope, Send
from starlette.websockets import WebSocket, WebSocketState

from imflysim.errors import (
    CameraUnavailable,
    FileFormatError,
    Forbidden,
    IMFlySimError,
    ModelError,
    NotAuthenticated,
    NotFoundError,
    ScenarioError,
    SimStateError,
    TooLarge,
    TooMany,
)
from imflysim.schema.api import ErrorResponse, ScenarioErrorResponse

STATUS: dict[type[IMFlySimError], int] = {
    ScenarioError: 422,
    FileFormatError: 422,
    ModelError: 422,
    SimStateError: 409,
    NotFoundError: 404,
    NotAuthenticated: 401,
    Forbidden: 403,
    TooLarge: 413,
    TooMany: 429,
    CameraUnavailable: 503,
    IMFlySimError: 400,
}

CLOSE_CODES: dict[type[IMFlySimError], int] = {
    NotAuthenticated: 1008,  # policy violation
    Forbidden: 1008,
    TooMany: 1008,
    TooLarge: 1009,  # message too big
}
"""The websocket close code for an error raised after the socket was accepted (others: 1011)."""


def status_of(exc: IMFlySimError) -> int:
    """The HTTP status for ``exc`` (its nearest class in :data:`STATUS`)."""
    for cls in type(exc).__mro__:
        if cls in STATUS:
            return STATUS[cls]
    return 400


def close_code_of(exc: IMFlySimError) -> int:
    for cls in type(exc).__mro__:
        if cls in CLOSE_CODES:
            return CLOSE_CODES[cls]
    return 1011


def error_body(exc: IMFlySimError) -> dict:
    if isinstance(exc, (ScenarioError, FileFormatError)):
        problems = [{"path": path, "message": message} for path, message in exc.problems]
        return {"detail": {"source": exc.source, "problems": problems}}
    return {"detail": str(exc)}


PAGE = """<!doctype html><meta charset="utf-8"><link rel="icon" href="/favicon.ico" type="image/svg+xml">{refresh}
<title>IMFlySim: {title}</title><style>body{{font:16px/1.5 system-ui,sans-serif;max-width:40rem;margin:3rem auto;
padding:0 1rem}}</style><h1>{title}</h1><p>{detail}</p><p><a id="signin" href="{signin}">Sign in</a> &middot;
<a href="/">IMFlySim</a></p>"""


def _wants_page(scope: Scope, headers) -> bool:
    return scope["type"] == "http" and scope.get("method") == "GET" and "text/html" in headers.get("accept", "")


def response_for(conn: HTTPConnection, exc: IMFlySimError) -> Response:
    status = status_of(exc)
    headers = {"WWW-Authenticate": "Bearer"} if status == 401 else None
    if status in (401, 403) and _wants_page(conn.scope, conn.headers):
        path = conn.url.path + (f"?{conn.url.query}" if conn.url.query else "")
        signin = "/signin?" + urllib.parse.urlencode({"next": path})
        title = "Sign in needed" if status == 401 else "Not for this token"
        refresh = f'<meta http-equiv="refresh" content="0; url={html.escape(signin)}">' if status == 401 else ""
        body = PAGE.format(title=title, detail=html.escape(str(exc)), signin=html.escape(signin), refresh=refresh)
        return HTMLResponse(body, status_code=status, headers=headers)
    return JSONResponse(error_body(exc), status_code=status, headers=headers)


def close_reason(text: str) -> str:
    """``text`` cut to what a websocket close frame carries (123 bytes of UTF-8)."""
    data = text.encode()[:123]
    return data.decode(errors="ignore")


async def refuse(scope: Scope, receive: Receive, send: Send, exc: IMFlySimError) -> None:
    """Answer ``exc`` on a raw ASGI connection: an HTTP response, a websocket denial, or a close."""
    if scope["type"] == "websocket":
        ws = WebSocket(scope, receive, send)
        await _refuse_websocket(ws, exc)
        return
    conn = HTTPConnection(scope, receive)
    await response_for(conn, exc)(scope, receive, send)


async def _refuse_websocket(ws: WebSocket, exc: IMFlySimError) -> None:
    if ws.application_state is WebSocketState.CONNECTING:
        if "websocket.http.response" in ws.scope.get("extensions", {}):
            await ws.send_denial_response(JSONResponse(error_body(exc), status_code=status_of(exc)))
        else:
            await ws.close(code=close_code_of(exc), reason=close_reason(str(exc)))
    elif ws.application_state is WebSocketState.CONNECTED:
        await ws.close(code=close_code_of(exc), reason=close_reason(str(exc)))


async def _handle(conn: HTTPConnection, exc: Exception) -> Response | None:
    assert isinstance(exc, IMFlySimError)
    if isinstance(conn, WebSocket):
        await _refuse_websocket(conn, exc)
        return None
    return response_for(conn, exc)


def install_error_handlers(app: FastAPI) -> None:
    app.add_exception_handler(IMFlySimError, _handle)  # type: ignore[arg-type]  # Starlette routes websockets here too


def responses(*errors: type[IMFlySimError]) -> dict[int | str, dict]:
    """OpenAPI ``responses=`` for the errors a route can raise."""
    out: dict[int | str, dict] = {}
    for cls in errors:
        if STATUS[cls] in out:
            continue
        model = ScenarioErrorResponse if cls in (ScenarioError, FileFormatError) else ErrorResponse
        out[STATUS[cls]] = {"model": model, "description": cls.__doc__.splitlines()[0] if cls.__doc__ else cls.__name__}
    return out
