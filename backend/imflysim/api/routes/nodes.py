"""``/api/nodes``: the simulated UAVs, read from the latest snapshot (never from the nodes).

Both answer bytes serialised once per snapshot (:mod:`imflysim.api.node_views`); a camp's
operator or observer sees its camp's nodes only (another camp's node is 403).
``PUT /api/nodes/{id}/rc`` moves a PX4 node's RC transmitter: a command through the
shard boundary, like every other change to a node.
"""

from __future__ import annotations

from fastapi import APIRouter, Path
from fastapi.responses import Response

from imflysim.api.auth import GuardedRoute, Observer, Operator, source_of
from imflysim.api.deps import NodeViewsDep, RuntimeDep, visible_node_index
from imflysim.api.errors import responses
from imflysim.errors import IMFlySimError, NotFoundError, SimStateError
from imflysim.schema.api import NodeDetail, NodeMavlink, NodeSensors, NodeSummary, RcRequest, RcState

router = APIRouter(prefix="/nodes", tags=["nodes"], route_class=GuardedRoute)

NODE_ID = Path(max_length=64, description="A node id from `GET /api/nodes`")


@router.get("", summary="Every node (the caller may see) with a compact state", response_model=list[NodeSummary])
async def list_nodes(caller: Observer, runtime: RuntimeDep, views: NodeViewsDep) -> Response:
    """Each node with where it runs (``shard``, ``shard_host``) and where its MAVLink endpoint answers (``host``,
    ``mavlink`` ports), so a ground station reaches it like any PX4 endpoint."""
    snap = runtime.runner.latest
    return Response(views.node_list(snap, caller.camp, runtime.node_places(snap)), media_type="application/json")


def _mavlink(runtime, index: int) -> NodeMavlink | None:
    service = runtime.mavlink
    if service is None or not service.has_endpoint(index):
        return None
    p = service.ports(index)
    return NodeMavlink(
        system_id=p.system_id,
        gcs_local_port=p.gcs_local,
        gcs_remote_port=p.gcs_remote,
        offboard_local_port=p.offboard_local,
        offboard_remote_port=p.offboard_remote,
    )


@router.get(
    "/{node_id}",
    summary="One node: what it is and its latest full state",
    response_model=NodeDetail,
    responses=responses(NotFoundError),
)
async def get_node(caller: Observer, runtime: RuntimeDep, views: NodeViewsDep, node_id: str = NODE_ID) -> Response:
    snap = runtime.runner.latest
    index = visible_node_index(caller, snap, node_id)
    return Response(views.node_detail(snap, index, _mavlink(runtime, index)), media_type="application/json")


@router.get(
    "/{node_id}/sensors",
    summary="One node's latest sensor samples and its estimate",
    response_model=NodeSensors,
    responses=responses(NotFoundError),
)
async def get_node_sensors(caller: Observer, runtime: RuntimeDep, node_id: str = NODE_ID) -> NodeSensors:
    """Each fitted sensor's latest sample with its own ``time_s`` (SI units, the unit in the key), and the
    estimate the autopilot flies on. Read from the latest snapshot; the node state (``GET /api/nodes/{id}``)
    stays ground truth. The same camp rule as the node itself."""
    snap = runtime.runner.latest
    index = visible_node_index(caller, snap, node_id)
    data = snap.node_sensors(index) or {}
    estimate = data.pop("estimate", None)
    if estimate is None and snap.estimates is not None:
        estimate = snap.estimates.node(index)
    if estimate is not None:
        estimate = {**estimate, "time_s": snap.time_s}
    return NodeSensors(node_id=node_id, time_s=snap.time_s, estimate=estimate, **data)


@router.put(
    "/{node_id}/rc",
    summary="Move a PX4 node's RC transmitter: the channels PX4 gets as RC_CHANNELS",
    response_model=RcState,
    responses=responses(NotFoundError, IMFlySimError, SimStateError),
)
def set_rc(caller: Operator, body: RcRequest, runtime: RuntimeDep, node_id: str = NODE_ID) -> RcState:
    """For a node of an ``autopilot: px4`` group with ``px4.rc``; as many channels as its transmitter has.
    The camp rule of the console: an operator moves its camp's nodes only."""
    snap = runtime.runner.latest
    index = visible_node_index(caller, snap, node_id)
    channels = tuple(body.channels)
    result = runtime.set_rc(index, channels, source=source_of(caller))
    if not result.ok:
        raise IMFlySimError(f"node {node_id!r}: {result.reason}")
    return RcState(node_id=node_id, channels=list(channels))
