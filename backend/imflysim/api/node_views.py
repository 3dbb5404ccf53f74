"""The REST views of a snapshot (``GET /api/nodes``, ``GET /api/nodes/{id}``), serialised once per snapshot.

A snapshot is immutable and replaced 30 times a second, while REST clients may ask
hundreds of times a second: :class:`NodeViews` builds the JSON of a snapshot's node list
once (one JSON object per node, from whole columns), keeps it until the next snapshot,
and answers each request with the bytes of the nodes the caller may see (the objects of
its camp joined — a camp's list costs a join, not a serialisation). A node's detail is
built on first request and kept for the snapshot likewise. The JSON is exactly the
``NodeSummary`` / ``NodeDetail`` models' (a test validates it against them), non-finite
floats as ``null`` as pydantic writes them. Event-loop only (no locks); nothing here
touches JSBSim.
"""

from __future__ import annotations

import json
import math

import numpy as np

from imflysim.autopilot.status import MODE_NAMES
from imflysim.schema.api import NodeAutopilot, NodeDetail, NodeMavlink, NodeState
from imflysim.sim.node import NodeInfo, NodeStatus
from imflysim.sim.snapshot import Snapshot

COMPACT_FIELDS = (
    "lat_deg",
    "lon_deg",
    "alt_amsl_m",
    "alt_agl_m",
    "heading_deg",
    "groundspeed_mps",
    "airspeed_mps",
    "vel_d_mps",
)
"""``CompactState``'s fields, in its order."""
STATUS_NAMES = {int(s): s.name.lower() for s in NodeStatus}


def info_fields(info: NodeInfo, builtin_flies: bool) -> dict:
    """A node's static facts (``NodeInfoModel``); ``builtin_flies``: the built-in autopilot runs on it."""
    return {
        "node_id": info.node_id,
        "index": info.index,
        "group": info.group,
        "camp": info.camp,
        "color": info.color,
        "model": info.model,
        "vehicle_type": info.vehicle_type,
        "link": info.link,
        "flown_by": info.flown_by(builtin_flies).value,
        "control_names": list(info.control_names),
    }


def _finite(value: float) -> float | None:
    return value if math.isfinite(value) else None


def summaries(snapshot: Snapshot, places: tuple[dict, ...] = ()) -> list[bytes]:
    """One ``NodeSummary`` JSON object per node of ``snapshot``, in node order; ``places[i]``: node ``i``'s
    ``shard``, ``shard_host``, ``host`` and ``mavlink`` fields (``Runtime.node_places``), when given."""
    columns = {name: snapshot.col(name) for name in COMPACT_FIELDS if name != "heading_deg"}
    columns["heading_deg"] = np.degrees(snapshot.col("yaw_rad")) % 360.0
    rows = zip(*(columns[name].tolist() for name in COMPACT_FIELDS))
    status = snapshot.status.tolist()
    table = snapshot.autopilot
    modes = table.mode.tolist() if table is not None else None
    armed = table.armed.tolist() if table is not None else None
    out = []
    for info, values, code in zip(snapshot.nodes, rows, status):
        i = info.index
        has_autopilot = modes is not None and modes[i] >= 0
        node = info_fields(info, has_autopilot)
        node["status"] = STATUS_NAMES[code]
        node["state"] = {name: _finite(v) for name, v in zip(COMPACT_FIELDS, values)}
        node["mode"] = MODE_NAMES[modes[i]] if has_autopilot else None
        node["armed"] = bool(armed[i]) if has_autopilot else None
        if i < len(places):
            node.update(places[i])
        out.append(json.dumps(node, separators=(",", ":"), allow_nan=False).encode())
    return out


class NodeViews:
    """The latest snapshot's node list and node details as JSON bytes, per camp filter."""

    def __init__(self) -> None:
        self._snapshot: Snapshot | None = None
        self._places: tuple[dict, ...] = ()
        self._summaries: list[bytes] = []
        self._lists: dict[str | None, bytes] = {}
        self._details: dict[int, bytes] = {}
        self.builds = 0
        """Node lists serialised so far (one per snapshot that was asked for)."""

    def _current(self, snapshot: Snapshot, places: tuple[dict, ...] | None = None) -> None:
        if snapshot is not self._snapshot or (places is not None and places is not self._places):
            self._snapshot = snapshot
            if places is not None:
                self._places = places
            self._summaries = summaries(snapshot, self._places)
            self._lists.clear()
            self._details.clear()
            self.builds += 1

    def node_list(self, snapshot: Snapshot, camp: str | None, places: tuple[dict, ...] | None = None) -> bytes:
        """The JSON list of ``snapshot``'s nodes of ``camp`` (``None``: every node); ``places``: where each
        node runs and answers (kept until other places are given)."""
        self._current(snapshot, places)
        body = self._lists.get(camp)
        if body is None:
            parts = (
                self._summaries
                if camp is None
                else [part for info, part in zip(snapshot.nodes, self._summaries) if info.camp == camp]
            )
            body = self._lists[camp] = b"[" + b",".join(parts) + b"]"
        return body

    def node_detail(self, snapshot: Snapshot, index: int, mavlink: NodeMavlink | None) -> bytes:
        """One node's ``NodeDetail`` JSON (built once per snapshot)."""
        self._current(snapshot)
        body = self._details.get(index)
        if body is None:
            ap = snapshot.node_autopilot(index)
            code = int(snapshot.status[index])
            detail = NodeDetail(
                **info_fields(snapshot.nodes[index], ap is not None),
                status=STATUS_NAMES[code],
                frame=snapshot.frame,
                state=NodeState.model_validate(snapshot.node_state(index)),
                autopilot=NodeAutopilot(**ap) if ap else None,
                mavlink=mavlink,
            )
            body = self._details[index] = detail.model_dump_json().encode()
        return body
