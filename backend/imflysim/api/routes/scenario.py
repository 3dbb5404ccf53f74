"""``/api/scenario`` and ``/api/scenarios``: the loaded scenario, loading another one.

``PUT /api/scenario`` takes a JSON body, YAML text, or ``?file=`` naming a shipped
file under ``settings.scenarios_dir``. Loading resets the simulation; a scenario
that does not validate or build is refused (422) and changes nothing.
"""

from __future__ import annotations

import json
from pathlib import Path

from fastapi import APIRouter, HTTPException, Query, Request
from fastapi.responses import Response
from starlette.concurrency import run_in_threadpool

from imflysim.api.auth import Admin, GuardedRoute, Observer, source_of
from imflysim.api.deps import RuntimeDep, SettingsDep
from imflysim.api.errors import responses
from imflysim.api.routes.sim import status
from imflysim.errors import IMFlySimError, NotFoundError, ScenarioError
from imflysim.runtime import Runtime
from imflysim.schema.api import ScenarioApplied, ScenarioFileInfo
from imflysim.schema.scenario import Scenario
from imflysim.settings import Settings
from imflysim.sim.scenarios import load_scenario

router = APIRouter(tags=["scenario"], route_class=GuardedRoute)

SOURCE = "<request>"
FILE_PATTERN = r"^[A-Za-z0-9][A-Za-z0-9_.-]*\.ya?ml$"
JSON_TYPES = {"application/json"}
YAML_TYPES = {"application/yaml", "application/x-yaml", "text/yaml", "text/x-yaml", "text/plain", ""}

_BODY_DOC = {
    "requestBody": {
        "required": False,
        "description": "A scenario as JSON, or as YAML text (application/yaml, text/yaml or text/plain). "
        "Leave empty when loading a shipped file with `?file=`.",
        "content": {
            "application/json": {"schema": {"$ref": "#/components/schemas/Scenario"}},
            "application/yaml": {"schema": {"type": "string"}},
            "text/plain": {"schema": {"type": "string"}},
        },
    }
}


@router.get("/scenario", summary="The loaded scenario (a camp's caller: its camp's groups)", response_model=Scenario)
def get_scenario(caller: Observer, runtime: RuntimeDep) -> Response:
    scenario = runtime.scenario
    if caller.camp is not None:  # a view, not a scenario to load: a camp may have no groups
        scenario = scenario.model_copy(
            update={
                "camps": [c for c in scenario.camps if c.name == caller.camp],
                "groups": [g for g in scenario.groups if g.camp == caller.camp],
            }
        )
    return Response(scenario.model_dump_json(), media_type="application/json")  # never the access section


def shipped_file(settings: Settings, name: str) -> Path:
    """The path of shipped scenario ``name``; never outside ``scenarios_dir``."""
    root = settings.scenarios_dir.resolve()
    path = (root / name).resolve()
    if not path.is_relative_to(root) or path.parent != root:
        raise IMFlySimError(f"scenario file {name!r} is not a file name in the scenarios directory")
    if not path.is_file():
        raise NotFoundError(f"no scenario file {name!r} in the scenarios directory (see GET /api/scenarios)")
    return path


def _apply(
    runtime: Runtime, settings: Settings, file: str | None, body: bytes, content_type: str, by: str = "api"
) -> Scenario:
    """Parse and apply (runs in the thread pool: building nodes loads JSBSim models)."""
    if file is not None:
        if body.strip():
            raise IMFlySimError("send either a scenario body or ?file=, not both")
        return runtime.apply_scenario_file(shipped_file(settings, file), by=by)
    if not body.strip():
        raise ScenarioError(SOURCE, [("", "empty body: send a scenario as JSON or YAML, or use ?file=NAME.yaml")])
    try:
        text = body.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ScenarioError(SOURCE, [("", f"body is not UTF-8 text: {exc.reason} at byte {exc.start}")]) from None
    if content_type in JSON_TYPES:
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise ScenarioError(
                SOURCE, [(f"line {exc.lineno}, column {exc.colno}", f"JSON syntax error: {exc.msg}")]
            ) from None
        return runtime.apply_scenario_data(data, SOURCE, by=by)
    return runtime.apply_scenario_text(text, SOURCE, by=by)


@router.put(
    "/scenario",
    summary="Load a scenario (JSON, YAML or ?file=) and reset the simulation",
    response_model=ScenarioApplied,
    responses={**responses(ScenarioError, NotFoundError, IMFlySimError), 415: {"description": "Unsupported body type"}},
    openapi_extra=_BODY_DOC,
)
async def put_scenario(
    caller: Admin,
    request: Request,
    runtime: RuntimeDep,
    settings: SettingsDep,
    file: str | None = Query(
        None, pattern=FILE_PATTERN, description="A shipped scenario file name, e.g. `default.yaml`"
    ),
) -> ScenarioApplied:
    content_type = request.headers.get("content-type", "").split(";")[0].strip().lower()
    if content_type not in JSON_TYPES | YAML_TYPES:
        raise HTTPException(
            415, f"unsupported content type {content_type!r}: send application/json or application/yaml"
        )
    body = await request.body()
    scenario = await run_in_threadpool(_apply, runtime, settings, file, body, content_type, source_of(caller))
    return ScenarioApplied(scenario=scenario, status=await run_in_threadpool(status, runtime))


def _describe(path: Path, settings: Settings) -> ScenarioFileInfo:
    try:
        sc = load_scenario(path, settings.aircraft_dir)
    except IMFlySimError as exc:
        return ScenarioFileInfo(file=path.name, valid=False, error=str(exc))
    return ScenarioFileInfo(
        file=path.name, name=sc.name, description=sc.description, node_count=sc.node_count, valid=True
    )


@router.get(
    "/scenarios",
    summary="Shipped scenario files (load one with PUT /api/scenario?file=)",
    response_model=list[ScenarioFileInfo],
)
def list_scenarios(caller: Admin, settings: SettingsDep) -> list[ScenarioFileInfo]:
    root = settings.scenarios_dir
    if not root.is_dir():
        return []
    files = sorted(p for p in root.iterdir() if p.is_file() and p.suffix in (".yaml", ".yml"))
    return [_describe(p, settings) for p in files]
