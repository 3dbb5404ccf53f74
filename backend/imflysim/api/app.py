"""The FastAPI application: :func:`create_app` wires settings, runtime, routes, access and errors.

The app's lifespan creates the :class:`Runtime` from the settings when none is given
(and closes it at shutdown); a runtime passed in belongs to the caller, who closes
it. With MAVLink endpoints on, it starts the console process too, so the console's
links are up before the first page asks. Routes reach the runtime only through :mod:`imflysim.api.deps`.
Every route declares who may call it and checks it (:mod:`imflysim.api.auth`);
request bodies are capped (:class:`~imflysim.api.limits.BodyLimit`). :func:`server_config`
is the uvicorn configuration ``imflysim serve`` (and the load benchmark) run it with.
"""

from __future__ import annotations

import logging
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager

from fastapi import FastAPI
from starlette.concurrency import run_in_threadpool

import imflysim
from imflysim.api import auth, referee_proxy
from imflysim.api.errors import install_error_handlers
from imflysim.api.limits import WS_MAX_BYTES, BodyLimit, ClientSlots
from imflysim.api.node_views import NodeViews
from imflysim.api.routes import (
    camera,
    companion,
    console,
    datalink,
    health,
    nodes,
    pages,
    recordings,
    scenario,
    session,
    sim,
    stream,
    swarm,
)
from imflysim.api.stream_hub import StreamHub
from imflysim.runtime import Runtime
from imflysim.settings import Settings

log = logging.getLogger(__name__)

TAGS = [
    {"name": "health", "description": "Is the server up, and which version."},
    {"name": "session", "description": "Who the caller is; sign in (a cookie for browsers) and out (docs/api.md)."},
    {"name": "simulation", "description": "Start, pause, resume, reset and pace the simulation."},
    {"name": "scenario", "description": "The loaded scenario; load another one (JSON, YAML or a shipped file)."},
    {"name": "nodes", "description": "The simulated UAVs and their latest state."},
    {"name": "stream", "description": "`WS /api/stream`: binary snapshot frames (docs/stream.md)."},
    {
        "name": "camera",
        "description": "Nodes' EO and IR camera frames (PNG) and their ground-truth labels (docs/camera.md).",
    },
    {
        "name": "console",
        "description": (
            "Ground station over MAVLink: parameters, missions, commands; a result per node (docs/console.md)."
        ),
    },
    {"name": "recordings", "description": "Recorded runs: list them, download one as a zip (docs/recording.md)."},
    {
        "name": "datalink",
        "description": "The radio links as they run: figures per link and node, jammers (docs/datalink.md).",
    },
    {
        "name": "swarm",
        "description": "Formations (slots, errors, shape changes), onboard algorithms, the score (docs/swarm.md).",
    },
    {
        "name": "companion",
        "description": "A node's outside companion computer: data-link messages and detections (docs/swarm.md).",
    },
]


def create_app(settings: Settings, runtime: Runtime | None = None) -> FastAPI:
    """The IMFlySim server app. ``uvicorn.run(create_app(settings), host=..., port=...)``."""

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        owned = app.state.runtime is None
        if owned:
            # Building a runtime loads JSBSim models: keep it off the event loop.
            app.state.runtime = await run_in_threadpool(Runtime, settings)
        if app.state.runtime.mavlink is not None:  # the console links to every node from the start
            await run_in_threadpool(console.ensure_console, app)
        try:
            yield
        finally:
            await app.state.stream_hub.close()
            if owned:
                rt, app.state.runtime = app.state.runtime, None
                await run_in_threadpool(rt.close)

    app = FastAPI(
        title="IMFlySim",
        version=imflysim.__version__,
        summary="UAV-swarm simulation server: JSBSim physics per node, REST control and a snapshot stream.",
        openapi_tags=TAGS,
        lifespan=lifespan,
        docs_url=None,  # served by routes/pages.py, which declare their access rule like every route
        redoc_url=None,
        openapi_url=None,
    )
    app.router.route_class = auth.GuardedRoute  # the app's own routes (the console page's) check their rule too
    app.state.settings = settings
    app.state.runtime = runtime
    app.state.access = auth.AccessControl(settings)
    app.state.stream_hub = StreamHub(lambda: app.state.runtime, app.state.access, settings.max_streams_per_client)
    app.state.node_views = NodeViews()
    app.state.referee_slots = ClientSlots(settings.max_streams_per_client, "/referee")
    app.state.companion_slots = ClientSlots(settings.max_streams_per_client, "/api/nodes/{node_id}/companion")
    app.state.camera_slots = ClientSlots(settings.max_streams_per_client, "/api/nodes/{node_id}/camera/stream")
    install_error_handlers(app)
    routers = (health, session, sim, scenario, nodes, camera, stream, console, recordings, datalink, swarm, companion)
    for module in routers:
        app.include_router(module.router, prefix="/api")
    app.include_router(pages.router)
    console.install_page(app, settings)
    app.include_router(referee_proxy.router)
    app.add_middleware(BodyLimit, max_bytes=settings.max_body_bytes)
    auth.check_routes(app)
    return app


def server_config(app: FastAPI, settings: Settings, log_level: str = "info"):
    """The uvicorn configuration the server runs with: no per-message compression (the stream's
    binary frames barely compress, and compressing them per client would undo encoding once for
    all), websocket messages capped at :data:`~imflysim.api.limits.WS_MAX_BYTES`."""
    import uvicorn

    return uvicorn.Config(
        app,
        host=settings.host,
        port=settings.port,
        log_level=log_level,
        ws_per_message_deflate=False,
        ws_max_size=WS_MAX_BYTES,
    )
