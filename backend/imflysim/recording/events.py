"""Events: what happened in a run besides the snapshots, one table with a ``kind`` column.

An :class:`Event` is one row of ``events.parquet``: when (the frame and simulated time
of the newest snapshot the recorder had seen, and the wall time), what
(:class:`EventKind`, a ``name``), to which node (``node`` index, −1 for none), from
whom (``source``: a caller's role and camp, a MAVLink link and address) and the rest
as JSON (``detail``). Kinds other subsystems will add rows of (data-link events,
engagements) are declared here already, so the table's meaning is fixed before they
arrive.
"""

from __future__ import annotations

import enum
import json
from collections.abc import Sequence
from dataclasses import dataclass

import pyarrow as pa


class EventKind(str, enum.Enum):
    RUN = "run"
    """Simulation control: start, pause, resume, speed, reset, seek (``name``), by ``source``."""
    CONSOLE = "console"
    """A console action (parameter or mission push, command, endpoint added or removed): who, what, per-node results."""
    MAVLINK_COMMAND = "mavlink_command"
    """A command message an endpoint received (COMMAND_LONG/INT, SET_MODE, PARAM_SET, mission upload …)."""
    CRASH = "crash"
    """A node crashed (``detail.reason``)."""
    DATALINK = "datalink"
    """Reserved for the data-link server (link up/down, jamming)."""
    ENGAGEMENT = "engagement"
    """A shot, a node out, the engagement's end (``name``: ``Shot``, ``NodeOut``, ``EngagementOver``)."""
    SWARM = "swarm"
    """The swarm layer: an onboard algorithm's fault, notice or restart; a formation change; a formation
    metrics sample (``FormationSample``: the RMS and each follower's slot error)."""


COMMAND_MESSAGES = frozenset(
    {
        "COMMAND_LONG",
        "COMMAND_INT",
        "SET_MODE",
        "PARAM_SET",
        "MISSION_COUNT",
        "MISSION_CLEAR_ALL",
        "MISSION_SET_CURRENT",
    }
)
"""Received MAVLink messages recorded as :attr:`EventKind.MAVLINK_COMMAND` events (everything else a client
sends, setpoint streams included, is in the node's tlog)."""


@dataclass(frozen=True)
class Event:
    kind: EventKind
    name: str
    wall_unix_s: float
    frame: int = -1
    time_s: float = float("nan")
    node: int = -1
    node_id: str = ""
    source: str = ""
    detail: dict | None = None


SCHEMA = pa.schema(
    [
        ("frame", pa.int64()),
        ("time_s", pa.float64()),
        ("wall_unix_s", pa.float64()),
        ("kind", pa.string()),
        ("name", pa.string()),
        ("node", pa.int32()),
        ("node_id", pa.string()),
        ("source", pa.string()),
        ("detail", pa.string()),
    ]
)


def encode(events: Sequence[Event]) -> pa.Table:
    return pa.table(
        {
            "frame": pa.array([e.frame for e in events], pa.int64()),
            "time_s": pa.array([e.time_s for e in events], pa.float64()),
            "wall_unix_s": pa.array([e.wall_unix_s for e in events], pa.float64()),
            "kind": pa.array([e.kind.value for e in events], pa.string()),
            "name": pa.array([e.name for e in events], pa.string()),
            "node": pa.array([e.node for e in events], pa.int32()),
            "node_id": pa.array([e.node_id for e in events], pa.string()),
            "source": pa.array([e.source for e in events], pa.string()),
            "detail": pa.array(
                [None if e.detail is None else json.dumps(e.detail, default=str) for e in events], pa.string()
            ),
        },
        schema=SCHEMA,
    )


def decode(table: pa.Table) -> list[Event]:
    rows = table.to_pylist()
    return [
        Event(
            kind=EventKind(r["kind"]),
            name=r["name"],
            wall_unix_s=r["wall_unix_s"],
            frame=r["frame"],
            time_s=r["time_s"],
            node=r["node"],
            node_id=r["node_id"],
            source=r["source"],
            detail=None if r["detail"] is None else json.loads(r["detail"]),
        )
        for r in rows
    ]
