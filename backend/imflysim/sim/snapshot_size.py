"""What a snapshot holds in memory: the one measure the referee's recent past and a replay's block cache
budget with.

Counted by walking the snapshot (every numpy buffer reachable through its dataclasses, tuples and
dicts, each once, plus a rough cost per Python object), so a field another subsystem adds to
:class:`~imflysim.sim.snapshot.Snapshot` is counted with no change here.
"""

from __future__ import annotations

import dataclasses
import enum

import numpy as np

from imflysim.sim.snapshot import SENSOR_FIELDS, Snapshot

_OBJECT_BYTES = 64
"""What a Python object (a dataclass, a tuple, a small scalar) costs beside its arrays, roughly."""


def _held_bytes(value, seen: set[int]) -> int:
    """Bytes held by ``value``: numpy buffers, plus a rough object cost, through dataclasses, tuples and dicts.

    Arrays are counted once (``seen``), so views and columns shared between snapshots are not counted twice
    within one snapshot; the node list (shared by every snapshot of a run) is not counted at all."""
    if value is None or isinstance(value, (bool, int, float, str, enum.Enum)):
        return 0
    if id(value) in seen:
        return 0
    seen.add(id(value))
    if isinstance(value, np.ndarray):
        base = value if value.base is None else value.base
        if isinstance(base, np.ndarray) and base is not value:
            if id(base) in seen:
                return _OBJECT_BYTES
            seen.add(id(base))
            return base.nbytes + _OBJECT_BYTES
        return value.nbytes + _OBJECT_BYTES
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        fields = [getattr(value, f.name) for f in dataclasses.fields(value)]
        extra = getattr(value, "__dict__", {})  # cached derived columns (functools.cached_property)
        fields += [v for k, v in extra.items() if k not in {f.name for f in dataclasses.fields(value)}]
        return _OBJECT_BYTES + sum(_held_bytes(v, seen) for v in fields)
    if isinstance(value, (tuple, list)):
        return _OBJECT_BYTES + 8 * len(value) + sum(_held_bytes(v, seen) for v in value)
    if isinstance(value, dict):
        return _OBJECT_BYTES + 100 * len(value) + sum(_held_bytes(v, seen) for v in value.values())
    return _OBJECT_BYTES


def snapshot_bytes(snapshot: Snapshot) -> int:
    """Memory one snapshot holds: every array reachable from it (states, status, the autopilot table, the
    estimates, the sensor frames, events) and the columns derived from it so far, but not its node list.

    Counted by walking the snapshot rather than from a list of fields, so a field another subsystem adds is
    counted with no change here (an earlier list missed the estimates, the sensor frames and the derived
    sensor rows: 37 kB where a 100-node snapshot with sensors holds about 90 kB once read, so the buffer
    outgrew its budget more than twice). A derived column not computed yet is counted at its size, since the
    readers compute it on every snapshot they see."""
    seen = {id(snapshot.nodes)}
    n = len(snapshot.nodes)
    derived = {"quat_wxyz": 4, "ned_m": 3}  # columns every reader derives (the referee draws from them)
    if snapshot.estimates is not None or snapshot.sensors:
        derived["sensor_rows"] = len(SENSOR_FIELDS)  # the recorder and the streamer derive it
    not_yet = sum(8 * n * width + _OBJECT_BYTES for name, width in derived.items() if name not in vars(snapshot))
    return _held_bytes(snapshot, seen) + not_yet
