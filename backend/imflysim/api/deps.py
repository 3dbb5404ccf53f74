"""Dependencies: the runtime, settings and shared views of the running app, for REST and WebSocket routes.

All are ``async``: they only read ``app.state``, and FastAPI would run a plain ``def`` dependency in its
thread pool — a thread hop (and GIL hand-offs with the simulation thread) per dependency per request.

Who may call a route is declared with :mod:`imflysim.api.auth` (``Observer``, ``Operator``, ``Admin``, ``PUBLIC``).
"""

from __future__ import annotations

from typing import Annotated

from fastapi import Depends
from fastapi.requests import HTTPConnection

from imflysim.api.auth import AccessControl
from imflysim.api.node_views import NodeViews
from imflysim.api.stream_hub import StreamHub
from imflysim.runtime import Runtime
from imflysim.settings import Settings


async def get_runtime(conn: HTTPConnection) -> Runtime:
    runtime = conn.app.state.runtime
    if runtime is None:
        raise RuntimeError("the app has no runtime (is the lifespan running?)")
    return runtime


async def get_settings(conn: HTTPConnection) -> Settings:
    return conn.app.state.settings


async def get_stream_hub(conn: HTTPConnection) -> StreamHub:
    return conn.app.state.stream_hub


async def get_node_views(conn: HTTPConnection) -> NodeViews:
    return conn.app.state.node_views


async def get_access(conn: HTTPConnection) -> AccessControl:
    return conn.app.state.access


RuntimeDep = Annotated[Runtime, Depends(get_runtime)]
SettingsDep = Annotated[Settings, Depends(get_settings)]
StreamHubDep = Annotated[StreamHub, Depends(get_stream_hub)]
NodeViewsDep = Annotated[NodeViews, Depends(get_node_views)]
AccessDep = Annotated[AccessControl, Depends(get_access)]
