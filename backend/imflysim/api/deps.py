"""Dependencies: the runtime, settings and shared views of the running app, for REST and WebSocket routes.

All are ``async``: they only read ``app.state``, and FastAPI would run a plain ``def`` dependency in its
thread pool — a thread hop (and GIL hand-offs with the simulation thread) per dependency per request.

Who may call a route is declared with :mod:`imflysim.api.auth` (``Observer``, ``Operator``, ``Admin``, ``PUBLIC``);
:func:`visible_node_index` is the camp rule for a route that names one node.
"""

from __future__ import annotations

from typing import Annotated

from fastapi import Depends
from fastapi.requests import HTTPConnection

from imflysim.api.auth import AccessControl
from imflysim.api.node_views import NodeViews
from imflysim.api.stream_hub import StreamHub
from imflysim.errors import Forbidden, NotFoundError
from imflysim.runtime import Runtime
from imflysim.settings import Settings
from imflysim.sim.snapshot import Snapshot


def visible_node_index(caller, snapshot: Snapshot, node_id: str) -> int:
    """The node's index in ``snapshot``: 404 for an unknown id, 403 for a node of a camp the caller may not see."""
    try:
        index = snapshot.index_of(node_id)
    except KeyError:
        raise NotFoundError(f"no node {node_id!r} (GET /api/nodes lists them)") from None
    if not caller.may_see(snapshot.nodes[index].camp):
        raise Forbidden(f"node {node_id!r} belongs to another camp")
    return index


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
