"""``/api/swarm`` and ``/api/referee/score``: the swarm layer's views and the operators' formation command.

- ``GET /api/swarm/formations``: every formation the caller's camp may see — its shape, each member's
  slot, each follower's distance from its slot now, the RMS over the formation now, its summary and
  its RMS over time (``sim/swarm.py``; measured on truth).
- ``POST /api/swarm/formation``: change a group's shape, spacing or vertical separation. The camp
  operator of the group's camp (or the admin) only: another camp's operator gets 403. Every member's
  onboard computer gets the change as a ground command (``SetFormation``) at the next boundary.
- ``GET /api/swarm/onboard``: each node's onboard algorithm: running or faulted, its step count and
  CPU time, and its latest fault with the traceback (a camp sees its own nodes).
- ``POST /api/swarm/onboard/{node_id}/restart``: a fresh instance of a faulted algorithm (its camp's operator).
- ``GET /api/referee/score``: the engagement's scoreboard and result so far (404 without an ``engagement``);
  a camp's caller gets the events its camp's nodes took part in only.

Handlers are plain ``def`` (the thread pool): they take the coordinator's lock.
"""

from __future__ import annotations

from fastapi import APIRouter

from imflysim.api.auth import GuardedRoute, Observer, Operator, source_of
from imflysim.api.deps import RuntimeDep, visible_node_index
from imflysim.api.errors import responses
from imflysim.errors import Forbidden, IMFlySimError, NotFoundError, SimStateError
from imflysim.schema.api import (
    FormationChangeResult,
    FormationView,
    OnboardNodeView,
    OnboardRestartResult,
    ScoreView,
)
from imflysim.schema.swarm import FormationRequest
from imflysim.sim.onboard import RestartOnboard
from imflysim.swarm.observation import SetFormation
from imflysim.swarm.shapes import shape_slots

router = APIRouter(tags=["swarm"], route_class=GuardedRoute)


def _simulation(runtime):
    sim = getattr(runtime.runner, "simulation", None)
    if sim is None:
        raise SimStateError("this server replays a recorded run: it has no live swarm layer")
    return sim


def _group_camps(runtime) -> dict[str, str]:
    return {g.name: g.camp for g in runtime.scenario.groups}


@router.get(
    "/swarm/formations",
    summary="Formations: slots, each follower's slot error, RMS over time",
    response_model=list[FormationView],
)
def get_formations(caller: Observer, runtime: RuntimeDep, after_s: float = 0.0) -> list[dict]:
    sim = _simulation(runtime)
    camps = _group_camps(runtime)
    visible = [g for g, camp in camps.items() if caller.may_see(camp)]
    return sim.swarm.formations_view(runtime.runner.latest, after_s, visible)


@router.post(
    "/swarm/formation",
    summary="Change a group's formation (shape, spacing, vertical separation)",
    response_model=FormationChangeResult,
    responses=responses(NotFoundError, Forbidden, IMFlySimError),
)
def post_formation(body: FormationRequest, caller: Operator, runtime: RuntimeDep) -> dict:
    sim = _simulation(runtime)
    camps = _group_camps(runtime)
    if body.group not in camps:
        raise NotFoundError(f"no group {body.group!r} (groups: {', '.join(camps)})")
    if not caller.may_see(camps[body.group]):
        raise Forbidden(f"group {body.group!r} belongs to another camp")
    track = sim.swarm.formations.get(body.group)
    if track is None:
        raise NotFoundError(f"group {body.group!r} flies no formation (give it a formation block)")
    slots = None if body.slots is None else tuple((s.forward_m, s.right_m, s.down_m) for s in body.slots)
    if slots is not None and len(slots) != len(track.order_ids):
        raise IMFlySimError(f"slots: {len(slots)} slots for the {len(track.order_ids)} nodes of {body.group!r}")
    shape = track.shape if body.shape is None else body.shape
    try:
        shape_slots(
            shape, len(track.order_ids), body.spacing_m or track.spacing_m, 0.0, None if slots is None else list(slots)
        )
    except ValueError as exc:
        raise IMFlySimError(f"formation {shape.value}: {exc}") from None
    command = SetFormation(
        None if body.shape is None else body.shape.value, body.spacing_m, body.vertical_separation_m, slots
    )
    event = sim.swarm.set_formation(body.group, command, runtime.runner.latest.time_s, source_of(caller))
    return {
        "group": event.group,
        "shape": event.shape,
        "spacing_m": event.spacing_m,
        "vertical_separation_m": event.vertical_separation_m,
        "time_s": event.time_s,
    }


@router.get(
    "/swarm/onboard",
    summary="Each node's onboard algorithm: state, steps, CPU time, latest fault",
    response_model=list[OnboardNodeView],
)
def get_onboard(caller: Observer, runtime: RuntimeDep) -> list[dict]:
    sim = _simulation(runtime)
    snap = runtime.runner.latest
    out = []
    for index, stats in sorted(sim.swarm.onboard_state.items()):
        info = snap.nodes[index]
        if not caller.may_see(info.camp):
            continue
        fault = sim.swarm.faults.get(index)
        out.append(
            {
                "node": info.node_id,
                "state": stats.state.value,
                "steps": stats.steps,
                "total_cpu_s": stats.total_cpu_s,
                "max_cpu_s": stats.max_cpu_s,
                "faults": stats.faults,
                "inbox_dropped": stats.inbox_dropped,
                "last_fault": None
                if fault is None
                else {
                    "time_s": fault.time_s,
                    "kind": fault.kind.value,
                    "message": fault.message,
                    "traceback": fault.traceback,
                    "safe_mode": fault.safe_mode.value,
                },
            }
        )
    return out


@router.post(
    "/swarm/onboard/{node_id}/restart",
    summary="Restart a node's onboard algorithm (a fresh instance)",
    response_model=OnboardRestartResult,
    responses=responses(NotFoundError, Forbidden),
)
def restart_onboard(node_id: str, caller: Operator, runtime: RuntimeDep) -> dict:
    sim = _simulation(runtime)
    snap = runtime.runner.latest
    index = visible_node_index(caller, snap, node_id)
    if index not in sim.swarm.onboard_state:
        raise NotFoundError(f"node {node_id!r} runs no onboard algorithm")
    sim.submit(index, RestartOnboard())
    return {"node": node_id, "restart": "queued"}


@router.get(
    "/referee/score",
    summary="The engagement's scoreboard and result so far",
    response_model=ScoreView,
    responses=responses(NotFoundError),
)
def get_score(caller: Observer, runtime: RuntimeDep) -> dict:
    sim = _simulation(runtime)
    score = sim.swarm.score(caller.camp)
    if score is None:
        raise NotFoundError("the scenario has no engagement section")
    return score
