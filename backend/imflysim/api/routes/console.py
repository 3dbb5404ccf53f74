"""``/api/console/…``: the ground station over REST, and the web console page at ``/console/``.

Every fan-out answers with a result per node. The routes reach nodes only through
the console process (:class:`~imflysim.console.process.ConsoleProcess`, a
:class:`~imflysim.console.ConsoleService` over MAVLink); the runtime is read only for
the scenario's node list (ids, camps, indices → ports). Who may do what
(:mod:`imflysim.api.auth`): any token reads its camp's nodes and files; pushes and
commands need a camp operator's or the admin's; external endpoints the admin's. Files that do not parse are refused
(422, with line and
field) before anything is sent. When the server records, every push, command and endpoint change is an event of
the run (who, what, each node's result: docs/recording.md); a replay server's console is read-only (409).
"""

from __future__ import annotations

import asyncio
import threading
import time
from pathlib import Path
from typing import Literal

from fastapi import APIRouter, FastAPI, Query
from fastapi.requests import HTTPConnection
from fastapi.responses import HTMLResponse, PlainTextResponse, RedirectResponse, Response
from fastapi.staticfiles import StaticFiles

from imflysim.api.auth import (
    PUBLIC,
    Admin,
    CallerDep,
    Declared,
    GuardedRoute,
    Need,
    Operator,
    policy_of,
    select,
    source_of,
)
from imflysim.api.errors import responses
from imflysim.api.limits import check_mission_size
from imflysim.autopilot.interface import MissionItem
from imflysim.console import NodeSpec, mission_files, param_files
from imflysim.console.commands import CommandArgsError
from imflysim.console.process import ConsoleProcess
from imflysim.errors import FileFormatError, IMFlySimError, NotFoundError, SimStateError
from imflysim.recording.events import EventKind
from imflysim.runtime import Runtime
from imflysim.schema.api import NodeMavlink
from imflysim.schema.console import (
    CommandRequest,
    CommandResponse,
    ConsoleNode,
    ExternalNodeRequest,
    FileText,
    HomePosition,
    MapConfig,
    MissionExportRequest,
    MissionFile,
    MissionFileRequest,
    MissionItemModel,
    MissionPushRequest,
    MissionPushResponse,
    NodeMission,
    NodeParamValues,
    ParamExportRequest,
    ParamFile,
    ParamFileRequest,
    ParamPushRequest,
    ParamPushResponse,
    ParamReadRequest,
    ParamReadResponse,
    WhoAmI,
)
from imflysim.schema.px4 import AutopilotKind
from imflysim.settings import Settings

router = APIRouter(prefix="/console", tags=["console"], route_class=GuardedRoute)
_lock = threading.Lock()
ERRORS = responses(FileFormatError, NotFoundError, IMFlySimError)
AUTH = {401: {"description": "No or a wrong console token"}, 403: {"description": "Another camp's node"}}
HOME_WAIT_S = 3.0
"""How long a WPL/.plan download waits for a node's first HOME_POSITION (PX4 and our nodes send one every 2 s)."""


# -- the service -----------------------------------------------------------------------
def port_offset(runtime: Runtime) -> int:
    """The MAVLink port offset of the runtime's nodes (0 unless the runtime's MAVLink service says)."""
    mav = getattr(runtime, "mavlink", None)
    return int(getattr(mav, "port_offset", 0) or 0)


def console_of(conn: HTTPConnection) -> ConsoleProcess:
    """The app's console process, following the scenario's nodes (see :func:`ensure_console`)."""
    return ensure_console(conn.app)


def ensure_console(app) -> ConsoleProcess:
    """The app's console (a :class:`ConsoleProcess`, closed with the runtime), started when
    missing or gone, and told the scenario's current nodes when they changed."""
    runtime = app.state.runtime
    with _lock:
        svc = getattr(app.state, "console", None)
        if svc is None or getattr(app.state, "console_runtime", None) is not runtime or not svc.alive:
            svc = ConsoleProcess(port_offset=port_offset(runtime))
            runtime.add_service(svc)
            app.state.console, app.state.console_runtime, app.state.console_nodes = svc, runtime, None
        nodes = runtime.runner.latest.nodes
        keys = runtime.signing_keys(nodes)  # the console signs with each node's key
        hosts = runtime.endpoint_hosts(nodes)  # a node whose shard's host binds its endpoint: that machine
        sitl = [n.autopilot is AutopilotKind.PX4 and n.link == "sil" for n in nodes]  # PX4's own GCS port
        key = tuple((n.node_id, n.index, n.camp, k, h, p) for n, k, h, p in zip(nodes, keys, hosts, sitl))
        if key != app.state.console_nodes:
            svc.sync_nodes(
                [NodeSpec(n.node_id, n.index, n.camp, n.group, k, h, p) for n, k, h, p in zip(nodes, keys, hosts, sitl)]
            )
            app.state.console_nodes = key
    return svc


def _writable(conn: HTTPConnection) -> None:
    """Refuse a push or command on a replay server (a recorded run has nobody to talk to, and changes nothing)."""
    runtime = conn.app.state.runtime
    if runtime is not None and runtime.replay is not None:
        raise SimStateError("the console is read-only while the server replays a recorded run")


RECORDED_TEXT_CHARS = 4096
"""A request's file content longer than this is recorded by its length only (the events table stays small)."""


def _record(conn: HTTPConnection, caller, action: str, ids: list[str], request: dict, response=None) -> None:
    """The console action as an event of the recorded run: who, what, to whom, each node's result."""
    runtime = conn.app.state.runtime
    if runtime is None or runtime.recorder is None:
        return
    content = request.get("content")
    if isinstance(content, str) and len(content) > RECORDED_TEXT_CHARS:
        request = {**request, "content": f"<{len(content)} characters>"}
    results = None
    if response is not None and getattr(response, "results", None) is not None:
        results = [{"node_id": r.node_id, "status": r.status, "message": r.message} for r in response.results]
    runtime.record_event(
        EventKind.CONSOLE,
        action,
        source=source_of(caller),
        detail={"nodes": ids, "request": request, "results": results},
    )


def _items(models: list[MissionItemModel]) -> list[MissionItem]:
    return [MissionItem(seq=k, **m.model_dump()) for k, m in enumerate(models)]


def _models(items: list[MissionItem]) -> list[MissionItemModel]:
    return [
        MissionItemModel(
            command=it.command,
            frame=it.frame,
            param1=it.param1,
            param2=it.param2,
            param3=it.param3,
            param4=it.param4,
            lat_deg=it.lat_deg,
            lon_deg=it.lon_deg,
            alt_m=it.alt_m,
            autocontinue=it.autocontinue,
        )
        for it in items
    ]


def _home_model(home: tuple[float, float, float] | None) -> HomePosition | None:
    return HomePosition(lat_deg=home[0], lon_deg=home[1], alt_amsl_m=home[2]) if home else None


def _home(model: HomePosition | None) -> tuple[float, float, float] | None:
    return (model.lat_deg, model.lon_deg, model.alt_amsl_m) if model else None


def _one(caller, svc: ConsoleProcess, node_id: str) -> str:
    return select(caller, [node_id], svc.camps())[0]


@router.get("/map", summary="The page's map settings (optional online tiles)", response_model=MapConfig, responses=AUTH)
def map_config(caller: CallerDep, conn: HTTPConnection) -> MapConfig:
    settings = conn.app.state.settings
    return MapConfig(tiles_url=settings.map_tiles_url or None, attribution=settings.map_tiles_attribution)


# -- nodes -------------------------------------------------------------------------------
@router.get("/whoami", summary="The caller's role and camp", response_model=WhoAmI, responses=AUTH)
def whoami(caller: CallerDep, conn: HTTPConnection) -> WhoAmI:
    return WhoAmI(role=caller.role.value, camp=caller.camp, auth=policy_of(conn).enabled)


@router.get(
    "/nodes",
    summary="Link state and telemetry of every node the caller may see",
    response_model=list[ConsoleNode],
    responses=AUTH,
)
def list_nodes(caller: CallerDep, conn: HTTPConnection) -> list[ConsoleNode]:
    svc = console_of(conn)
    return _placed(conn, [n for n in svc.nodes() if caller.may_see(n.camp)])


def _placed(conn: HTTPConnection, nodes: list[ConsoleNode]) -> list[ConsoleNode]:
    """The nodes with where the simulation runs them: shard host, machine, MAVLink ports (``GET /api/nodes``)."""
    runtime = conn.app.state.runtime
    snap = runtime.runner.latest
    places = runtime.node_places(snap)
    if not places:
        return nodes
    index = {n.node_id: n.index for n in snap.nodes}
    out = []
    for n in nodes:
        i = index.get(n.node_id) if not n.external else None
        if i is None or i >= len(places) or not places[i]:
            out.append(n)
            continue
        p = places[i]
        mavlink = NodeMavlink(**p["mavlink"]) if p.get("mavlink") else None
        update = {"shard": p["shard"], "shard_host": p["shard_host"], "host": p.get("host"), "mavlink": mavlink}
        out.append(n.model_copy(update=update))
    return out


@router.get(
    "/nodes/{node_id}",
    summary="One node's link and telemetry",
    response_model=ConsoleNode,
    responses={**AUTH, **responses(NotFoundError)},
)
def get_node(node_id: str, caller: CallerDep, conn: HTTPConnection) -> ConsoleNode:
    svc = console_of(conn)
    return _placed(conn, svc.nodes([_one(caller, svc, node_id)]))[0]


@router.post(
    "/nodes",
    summary="Add an external MAVLink endpoint (e.g. PX4 SITL) by address (admin)",
    response_model=ConsoleNode,
    responses={**AUTH, **responses(IMFlySimError)},
)
def add_node(body: ExternalNodeRequest, caller: Admin, conn: HTTPConnection) -> ConsoleNode:
    _writable(conn)
    svc = console_of(conn)
    svc.add_external(body.node_id, body.host, body.port, body.camp, body.system_id)
    _record(conn, caller, "add_node", [body.node_id], body.model_dump(mode="json"))
    return svc.nodes([body.node_id])[0]


@router.delete(
    "/nodes/{node_id}",
    summary="Remove an external endpoint (admin); answers its last state",
    response_model=ConsoleNode,
    responses={**AUTH, **responses(NotFoundError, IMFlySimError)},
)
def remove_node(node_id: str, caller: Admin, conn: HTTPConnection) -> ConsoleNode:
    _writable(conn)
    svc = console_of(conn)
    if not svc.identity(node_id).external:
        raise IMFlySimError(f"{node_id} is a scenario node; only external endpoints can be removed")
    last = svc.nodes([node_id])[0]
    svc.remove(node_id)
    _record(conn, caller, "remove_node", [node_id], {"node_id": node_id})
    return last


# -- parameters ---------------------------------------------------------------------------
@router.post(
    "/params",
    summary="Push parameters to many nodes in parallel, each value read back",
    response_model=ParamPushResponse,
    responses={**AUTH, **ERRORS},
)
async def push_params(body: ParamPushRequest, caller: Operator, conn: HTTPConnection) -> ParamPushResponse:
    _writable(conn)
    svc = console_of(conn)
    ids = select(caller, body.nodes, svc.camps())
    result = await svc.acall(
        "push_params",
        ids,
        body.params,
        types=body.types,
        read_back=body.read_back,
        timeout_s=body.timeout_s,
        retries=body.retries,
    )
    _record(conn, caller, "push_params", ids, body.model_dump(mode="json"), result)
    return result


@router.post(
    "/params/read",
    summary="Read parameters (by name, or all) from many nodes",
    response_model=ParamReadResponse,
    responses={**AUTH, **ERRORS},
)
async def read_params(body: ParamReadRequest, caller: CallerDep, conn: HTTPConnection) -> ParamReadResponse:
    svc = console_of(conn)
    ids = select(caller, body.nodes, svc.camps())
    return await svc.acall("read_params", ids, body.names, timeout_s=body.timeout_s, retries=body.retries)


@router.get(
    "/nodes/{node_id}/params",
    summary="Download a node's parameters as a file (or JSON)",
    responses={
        **AUTH,
        **ERRORS,
        200: {
            "model": NodeParamValues,
            "description": "The file (text) or, with format=json, the values",
            "content": {"text/plain": {"schema": {"type": "string"}}},
        },
    },
)
async def download_params(
    node_id: str,
    caller: CallerDep,
    conn: HTTPConnection,
    format: Literal["params", "parm", "txt", "yaml", "json"] = Query("params"),
) -> Response:
    svc = console_of(conn)
    nid = _one(caller, svc, node_id)
    res = (await svc.acall("read_params", [nid], None)).results[0]
    if res.status in ("no_answer", "error"):
        raise IMFlySimError(f"{nid}: cannot read its parameters: {res.message}")
    if format == "json":
        return Response(res.model_dump_json(), media_type="application/json")
    values = {n: (v.value, v.mav_type) for n, v in res.values.items()}
    who = svc.identity(nid)
    text = param_files.write(format, values, who.system_id or 1, who.component_id, title=nid)
    return _file(text, f"{nid}.{param_files.EXTENSIONS[format]}")


# -- missions -------------------------------------------------------------------------------
@router.post(
    "/mission",
    summary="Push one mission to many nodes in parallel (formation offsets optional)",
    response_model=MissionPushResponse,
    responses={**AUTH, **ERRORS},
)
async def push_mission(body: MissionPushRequest, caller: Operator, conn: HTTPConnection) -> MissionPushResponse:
    _writable(conn)
    svc = console_of(conn)
    ids = select(caller, body.nodes, svc.camps())
    ignored: list[str] = []
    if body.content is not None:
        if body.items is not None:
            raise IMFlySimError("send either content (a file) or items, not both")
        if body.format is None:
            raise IMFlySimError("content needs a format: wpl, plan or csv")
        got = mission_files.read(body.format, body.content, f"<{body.format} content>")
        check_mission_size(len(got.items), f"<{body.format} content>")
        items, ignored = got.items, got.notes
    elif body.items is not None:
        items = _items(body.items)
        ignored = mission_files.stepped_over(items)
    else:
        raise IMFlySimError("send a mission: content (with format) or items")
    result = await svc.acall(
        "push_mission",
        ids,
        items,
        formation_=body.formation,
        altitude_separation_m=body.altitude_separation_m,
        verify=body.verify,
        timeout_s=body.timeout_s,
        retries=body.retries,
        ignored=ignored,
    )
    _record(conn, caller, "push_mission", ids, body.model_dump(mode="json"), result)
    return result


@router.get(
    "/nodes/{node_id}/mission",
    summary="Download a node's mission as a file (or JSON)",
    responses={
        **AUTH,
        **ERRORS,
        200: {
            "model": NodeMission,
            "description": "The file (text) or, with format=json, the items",
            "content": {"text/plain": {"schema": {"type": "string"}}},
        },
    },
)
async def download_mission(
    node_id: str, caller: CallerDep, conn: HTTPConnection, format: Literal["wpl", "plan", "csv", "json"] = Query("wpl")
) -> Response:
    svc = console_of(conn)
    nid = _one(caller, svc, node_id)
    items = await svc.acall("download_mission", nid)  # IMFlySimError when it cannot be read
    home = svc.identity(nid).home
    deadline = time.monotonic() + HOME_WAIT_S
    while home is None and format in ("wpl", "plan") and time.monotonic() < deadline:
        await asyncio.sleep(0.1)
        home = svc.identity(nid).home
    if format == "json":
        return Response(
            NodeMission(node_id=nid, items=_models(items), home=_home_model(home)).model_dump_json(),
            media_type="application/json",
        )
    if home is None and format in ("wpl", "plan"):
        raise IMFlySimError(
            f"{nid} has not reported its home position (HOME_POSITION) yet, and a {format} file "
            f"needs it; try again in a few seconds"
        )
    return _file(mission_files.write(format, items, home), f"{nid}.{mission_files.EXTENSIONS[format]}")


def _file(text: str, filename: str) -> Response:
    return PlainTextResponse(text, headers={"Content-Disposition": f'attachment; filename="{filename}"'})


# -- commands -----------------------------------------------------------------------------------
@router.post(
    "/command",
    summary="A command to one node, a selection or a camp",
    response_model=CommandResponse,
    responses={**AUTH, **ERRORS},
)
async def command(body: CommandRequest, caller: Operator, conn: HTTPConnection) -> CommandResponse:
    _writable(conn)
    svc = console_of(conn)
    ids = select(caller, body.nodes, svc.camps())
    try:
        result = await svc.acall(
            "command", ids, body.command, body.args, timeout_s=body.timeout_s, retries=body.retries
        )
    except CommandArgsError as exc:
        raise IMFlySimError(f"{body.command}: {exc}") from None
    _record(conn, caller, "command", ids, body.model_dump(mode="json"), result)
    return result


# -- files (no nodes involved) -------------------------------------------------------------------
@router.post(
    "/files/mission",
    summary="Parse a mission file (WPL, .plan, CSV) into items",
    response_model=MissionFile,
    responses={**AUTH, **ERRORS},
)
def parse_mission_file(body: MissionFileRequest, caller: CallerDep) -> MissionFile:
    got = mission_files.read(body.format, body.content, body.filename or f"<{body.format} file>")
    check_mission_size(len(got.items), body.filename or f"<{body.format} file>")
    return MissionFile(items=_models(got.items), home=_home_model(got.home), ignored=got.notes)


@router.post(
    "/files/mission/export",
    summary="Write items as a mission file",
    response_model=FileText,
    responses={**AUTH, **ERRORS},
)
def export_mission_file(body: MissionExportRequest, caller: CallerDep) -> FileText:
    text = mission_files.write(body.format, _items(body.items), _home(body.home))
    return FileText(content=text, filename=f"mission.{mission_files.EXTENSIONS[body.format]}")


@router.post(
    "/files/params",
    summary="Parse a parameter file (.params, .parm/.param, NAME=value, YAML)",
    response_model=ParamFile,
    responses={**AUTH, **ERRORS},
)
def parse_param_file(body: ParamFileRequest, caller: CallerDep) -> ParamFile:
    values, types = param_files.parse(body.format, body.content, body.filename or f"<{body.format} file>")
    return ParamFile(params=values, types=types)


@router.post(
    "/files/params/export", summary="Write parameters as a file", response_model=FileText, responses={**AUTH, **ERRORS}
)
def export_param_file(body: ParamExportRequest, caller: CallerDep) -> FileText:
    values = {n: (v, body.types.get(n) or param_files.default_type(v)) for n, v in body.params.items()}
    return FileText(
        content=param_files.write(body.format, values), filename=f"params.{param_files.EXTENSIONS[body.format]}"
    )


# -- the page -------------------------------------------------------------------------------------
NOT_BUILT = """<!doctype html><meta charset="utf-8"><title>IMFlySim console</title>
<h1>The console is not built</h1><p>Run <code>make frontend</code> (or <code>make run</code>), then reload.
The REST API is at <a href="/docs">/docs</a>.</p>"""


def install_page(app: FastAPI, settings: Settings) -> None:
    """Serve the built web console (frontend/dist) at ``/console/``."""
    dist = Path(settings.frontend_dir) / "dist"

    @app.get("/console", include_in_schema=False, dependencies=[PUBLIC])
    def console_redirect() -> RedirectResponse:
        return RedirectResponse("/console/")

    if (dist / "index.html").is_file():
        app.mount("/console", Declared(StaticFiles(directory=dist, html=True), Need.PUBLIC), name="console")
    else:

        @app.get("/console/", include_in_schema=False, dependencies=[PUBLIC])
        def console_not_built() -> HTMLResponse:
            return HTMLResponse(NOT_BUILT, status_code=503)
