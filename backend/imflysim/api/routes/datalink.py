"""``/api/datalink``: the data link as it runs — link figures, a node's links, ground stations, jammers.

Read from the coordinator's data link (``sim/datalink.py``) under its lock; the ground
links' datagram counters come from the MAVLink service that passes the datagrams
(``mavlink/ground.py``). A camp's operator or observer sees the links whose nodes are all
of its camp (a ground link row counts as its node's), and only its own nodes; switching a
jammer is the referee's (admin). Handlers are plain ``def``: the lock can be held for a
routing step.
"""

from __future__ import annotations

from fastapi import APIRouter, Path, Query

from imflysim.access import Caller
from imflysim.api.auth import Admin, GuardedRoute, Observer, source_of
from imflysim.api.deps import RuntimeDep
from imflysim.api.errors import responses
from imflysim.errors import Forbidden, NotFoundError, SimStateError
from imflysim.runtime import Runtime
from imflysim.schema.links import DatalinkOverview, JammerSwitch, JammerView, LinkList, LinkRow, NodeLinkView
from imflysim.sim.datalink import SimulationLink

router = APIRouter(prefix="/datalink", tags=["datalink"], route_class=GuardedRoute)

NODE_ID = Path(max_length=64, description="A node id from `GET /api/nodes`")


def _link(runtime: Runtime) -> SimulationLink:
    link = runtime.datalink
    if link is None:
        raise SimStateError("no data link: a replayed run or an empty scenario has none")
    return link


def _check_camp(link: SimulationLink, caller: Caller, camp: str | None) -> None:
    if camp is not None and camp not in link.router.camps:
        raise NotFoundError(f"no camp {camp!r} (camps: {', '.join(link.router.camps)})")
    if caller.camp is not None and camp is not None and camp != caller.camp:
        raise Forbidden(f"camp {camp!r} is another camp's")


def _check_node(link: SimulationLink, caller: Caller, node_id: str) -> str:
    if node_id not in link.router.index:
        raise NotFoundError(f"no node {node_id!r} (GET /api/nodes lists them)")
    camp = link.router.camps[link.router.camp_of[link.router.index[node_id]]]
    if not caller.may_see(camp):
        raise Forbidden(f"node {node_id!r} belongs to another camp")
    return camp


@router.get(
    "", summary="The data link: what is modelled, the ground stations, the jammers", response_model=DatalinkOverview
)
def overview(caller: Observer, runtime: RuntimeDep) -> DatalinkOverview:
    link = _link(runtime)
    time_s = runtime.runner.latest.time_s
    stations = [s for s in link.stations() if caller.camp is None or caller.camp in s["camps"]]
    return DatalinkOverview(
        time_s=time_s,
        inter_uav_modelled=not link.router.ideal,
        ground_link_modelled=not link.ground_link.ideal,
        ground_stations=stations,
        jammers=link.jammers(time_s),
    )


@router.get(
    "/links",
    summary="Per-link figures: sent, delivered, dropped by cause, latency, RSSI, SNR, distance",
    response_model=LinkList,
    responses=responses(NotFoundError, Forbidden, SimStateError),
)
def links(
    caller: Observer,
    runtime: RuntimeDep,
    node: str | None = Query(None, max_length=64, description="Only links with this node at either end"),
    camp: str | None = Query(None, max_length=64, description="Only links with a node of this camp at either end"),
) -> LinkList:
    """Inter-UAV links (``kind`` ``inter_uav``) and each node's ground link, one row per direction
    (``kind`` ``ground``: node → station and station → node). A camp's token sees its camp's links only."""
    link = _link(runtime)
    _check_camp(link, caller, camp)
    if node is not None:
        _check_node(link, caller, node)
    router = link.router
    rows = [dict(r, kind="inter_uav") for r in link.read(lambda r: r.link_stats(node, camp))]
    service = runtime.mavlink
    if service is not None:
        rows += [dict(r, kind="ground") for r in service.ground_link_rows(node, camp)]
    if caller.camp is not None:
        mine = caller.camp

        def visible(row: dict) -> bool:
            ends = [e for e in (row["src"], row["dst"]) if e in router.index]
            return all(router.camps[router.camp_of[router.index[e]]] == mine for e in ends)

        rows = [r for r in rows if visible(r)]
    return LinkList(time_s=runtime.runner.latest.time_s, links=[LinkRow.model_validate(r) for r in rows])


@router.get(
    "/nodes/{node_id}",
    summary="One node's data link: its radio's figures and its ground link",
    response_model=NodeLinkView,
    responses=responses(NotFoundError, Forbidden, SimStateError),
)
def node_links(caller: Observer, runtime: RuntimeDep, node_id: str = NODE_ID) -> NodeLinkView:
    link = _link(runtime)
    camp = _check_node(link, caller, node_id)
    inter = link.read(lambda r: r.node_stats(node_id))
    ground = None if link.ground_link.ideal else link.read_ground(lambda g: g.node_stats(node_id))
    service = runtime.mavlink
    radios = service.ground_radio_status(node_id) if ground is not None and service is not None else None
    if ground is not None and radios is not None:  # the datagrams' radios: their real queues and receive errors
        ground = {**ground, "radio_status": radios}
    return NodeLinkView(node_id=node_id, camp=camp, time_s=runtime.runner.latest.time_s, inter_uav=inter, ground=ground)


@router.put(
    "/jammers/{name}",
    summary="Switch a jammer on or off, or back to its schedule (referee)",
    response_model=JammerView,
    responses=responses(NotFoundError, SimStateError),
)
def switch_jammer(
    caller: Admin, body: JammerSwitch, runtime: RuntimeDep, name: str = Path(max_length=64)
) -> JammerView:
    """Takes effect at the next boundary for the inter-UAV radio and every ground link. An unknown
    jammer is 404 and changes nothing."""
    link = _link(runtime)
    time_s = runtime.runner.latest.time_s
    try:
        runtime.switch_jammer(name, body.active, source=source_of(caller))
    except KeyError:
        raise NotFoundError(f"no jammer {name!r} (jammers: {', '.join(link.jammer_names) or 'none'})") from None
    return JammerView.model_validate(next(j for j in link.jammers(time_s) if j["name"] == name))
