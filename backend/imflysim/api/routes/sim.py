"""``/api/sim``: the simulation's state and the control actions.

Every action returns the new :class:`SimStatus`; an action invalid in the current
state is a :class:`SimStateError` (409). Any token may read the status; only the
referee/admin controls the simulation. Handlers are plain ``def`` so they run in
the thread pool: the runner's lock can be held for a physics step. On a replay server
(``imflysim replay``) the same routes play, pause, pace and rewind the recording, and
``seek`` moves it to a time; each action is recorded with who did it when the server records.
"""

from __future__ import annotations

from fastapi import APIRouter, Path

from imflysim.api.auth import Admin, GuardedRoute, Observer, source_of
from imflysim.api.deps import RuntimeDep
from imflysim.api.errors import responses
from imflysim.errors import IMFlySimError, NotFoundError, ScenarioError, SimStateError
from imflysim.runtime import Runtime
from imflysim.schema.api import SeekRequest, SimStatus, SpeedRequest, WeatherRequest, WeatherState, WorkerList

router = APIRouter(prefix="/sim", tags=["simulation"], route_class=GuardedRoute)


def status(runtime: Runtime) -> SimStatus:
    return SimStatus.model_validate(runtime.status())


@router.get("", summary="Simulation state, time, speed and node count", response_model=SimStatus)
def get_status(caller: Observer, runtime: RuntimeDep) -> SimStatus:
    return status(runtime)


@router.post("/start", summary="Start a ready simulation", response_model=SimStatus, responses=responses(SimStateError))
def start(caller: Admin, runtime: RuntimeDep) -> SimStatus:
    runtime.start(source=source_of(caller))
    return status(runtime)


@router.post(
    "/pause", summary="Pause a running simulation", response_model=SimStatus, responses=responses(SimStateError)
)
def pause(caller: Admin, runtime: RuntimeDep) -> SimStatus:
    runtime.pause(source=source_of(caller))
    return status(runtime)


@router.post(
    "/resume", summary="Resume a paused simulation", response_model=SimStatus, responses=responses(SimStateError)
)
def resume(caller: Admin, runtime: RuntimeDep) -> SimStatus:
    runtime.resume(source=source_of(caller))
    return status(runtime)


@router.post("/reset", summary="Rebuild every node of the scenario; state becomes ready", response_model=SimStatus)
def reset(caller: Admin, runtime: RuntimeDep) -> SimStatus:
    runtime.reset(source=source_of(caller))
    return status(runtime)


@router.put(
    "/speed", summary='Set the speed: ×k real time, or "max"/null for as fast as possible', response_model=SimStatus
)
def set_speed(caller: Admin, body: SpeedRequest, runtime: RuntimeDep) -> SimStatus:
    runtime.set_speed(body.multiplier, source=source_of(caller))
    return status(runtime)


@router.post(
    "/seek",
    summary="Show a replayed run at a simulated time (replay servers only)",
    response_model=SimStatus,
    responses=responses(SimStateError, IMFlySimError),
)
def seek(caller: Admin, body: SeekRequest, runtime: RuntimeDep) -> SimStatus:
    runtime.seek(body.time_s, source=source_of(caller))
    return status(runtime)


@router.put(
    "/weather",
    summary="Change the weather while running: a preset, the wind (profile, gusts), turbulence",
    response_model=WeatherState,
    responses=responses(ScenarioError),
)
def set_weather(caller: Admin, body: WeatherRequest, runtime: RuntimeDep) -> WeatherState:
    """Takes effect at the next snapshot for every node (the same fields as a scenario's ``environment``;
    omitted ones take their defaults or the preset's). A bad value is refused and changes nothing."""
    return WeatherState.model_validate(
        runtime.set_weather(body.model_dump(exclude_unset=True), source=source_of(caller))
    )


@router.get(
    "/workers",
    summary="The shard hosts (worker processes): id, pid, host, nodes, alive, step cost; and their faults",
    response_model=WorkerList,
    responses=responses(SimStateError),
)
def get_workers(caller: Observer, runtime: RuntimeDep) -> WorkerList:
    """A worker that died or missed the barrier is ``alive: false`` with its reason, its nodes ``lost`` in
    ``GET /api/nodes``; ``faults`` lists what happened, in order."""
    return WorkerList.model_validate(runtime.workers())


@router.post(
    "/workers/{worker_id}/restart",
    summary="Rebuild a shard host (a lost worker): its nodes fly again from their scenario start",
    response_model=WorkerList,
    responses=responses(NotFoundError, SimStateError),
)
def restart_worker(
    caller: Admin, runtime: RuntimeDep, worker_id: int = Path(ge=0, le=100_000, description="A worker id")
) -> WorkerList:
    """The shard is built again from its nodes' specs in a new worker, its clock joined at the current
    frame; the rest of the swarm is untouched. ``POST /api/sim/reset`` rebuilds every worker."""
    return WorkerList.model_validate(runtime.restart_worker(worker_id, source=source_of(caller)))
