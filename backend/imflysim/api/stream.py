"""The snapshot stream codec: compact binary frames for ``WS /api/stream`` (docs/stream.md).

A frame is one :class:`~imflysim.sim.snapshot.Snapshot`: a 32-byte little-endian
header, then columns — float64 latitude and longitude, float32 local position,
velocity, attitude and speeds, and one status byte per node. Columns are whole
(every node's value of one field, in node-table order) so a browser reads each with
one typed-array view. :func:`encode_frame` and :func:`decode_frame` are the reference;
:class:`StreamHub` caches the encoded frame and the node table so many clients share
one encoding. Nothing here touches JSBSim: it only reads snapshots.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

import numpy as np

from imflysim.schema.api import StreamCamp, StreamNode, StreamNodeTable, StreamOrigin
from imflysim.schema.scenario import Scenario
from imflysim.sim.snapshot import Snapshot

MAGIC = b"IMFS"
FORMAT_VERSION = 1
HEADER = struct.Struct("<4sHHQdIHH")
"""magic, version u16, flags u16, frame u64, time_s f64, node_count u32, field_count u16, table_id u16."""
assert HEADER.size == 32

FIELDS_F64: tuple[str, ...] = ("lat_deg", "lon_deg")
FIELDS_F32: tuple[str, ...] = (
    "north_m",
    "east_m",
    "down_m",
    "alt_amsl_m",
    "alt_agl_m",
    "vel_n_mps",
    "vel_e_mps",
    "vel_d_mps",
    "quat_w",
    "quat_x",
    "quat_y",
    "quat_z",
    "roll_rad",
    "pitch_rad",
    "yaw_rad",
    "airspeed_mps",
    "groundspeed_mps",
)
"""The float32 columns, in frame order (also listed in the node table's ``fields``)."""

STATE_CODES = {"ready": 0, "running": 1, "paused": 2}
"""Run state in flags bits 0–1."""
STATE_NAMES = {v: k for k, v in STATE_CODES.items()}
FLAG_STATE_MASK = 0x3

HZ_MIN, HZ_MAX = 1.0, 60.0


def clamp_hz(hz: float) -> float:
    """The frame rate a client gets for ``?hz=``: clamped to 1..60."""
    return float(min(max(hz, HZ_MIN), HZ_MAX))


def _f32_columns(snapshot: Snapshot) -> np.ndarray:
    """(len(FIELDS_F32), n) float32 columns of ``snapshot``."""
    n = len(snapshot.nodes)
    out = np.empty((len(FIELDS_F32), n), dtype=np.float32)
    if n == 0:
        return out
    out[0:3] = snapshot.ned_m.T
    for k, name in enumerate(("alt_amsl_m", "alt_agl_m", "vel_n_mps", "vel_e_mps", "vel_d_mps"), start=3):
        out[k] = snapshot.col(name)
    out[8:12] = snapshot.quat_wxyz.T
    for k, name in enumerate(("roll_rad", "pitch_rad", "yaw_rad", "airspeed_mps", "groundspeed_mps"), start=12):
        out[k] = snapshot.col(name)
    return out


@dataclass(frozen=True)
class Columns:
    """A snapshot's frame columns, computed once and shared by every view of it."""

    f64: np.ndarray
    """(len(FIELDS_F64), n) little-endian float64."""
    f32: np.ndarray
    """(len(FIELDS_F32), n) little-endian float32."""
    status: np.ndarray
    """(n,) uint8."""


def columns(snapshot: Snapshot) -> Columns:
    f64 = np.stack([snapshot.col(name) for name in FIELDS_F64]).astype("<f8", copy=False)
    return Columns(f64, _f32_columns(snapshot).astype("<f4", copy=False), np.asarray(snapshot.status).astype(np.uint8))


def encode_frame(
    snapshot: Snapshot,
    state: str = "ready",
    table_id: int = 0,
    rows: np.ndarray | None = None,
    cols: Columns | None = None,
) -> bytes:
    """One binary frame for ``snapshot`` (see docs/stream.md): every node, or the node ``rows`` (in that order)."""
    cols = cols or columns(snapshot)
    f64, f32, status = cols.f64, cols.f32, cols.status
    if rows is not None:
        f64, f32, status = f64[:, rows], f32[:, rows], status[rows]
    header = HEADER.pack(
        MAGIC,
        FORMAT_VERSION,
        STATE_CODES[state] & FLAG_STATE_MASK,
        snapshot.frame,
        snapshot.time_s,
        int(status.shape[0]),
        len(FIELDS_F32),
        table_id & 0xFFFF,
    )
    return b"".join((header, f64.tobytes(), f32.tobytes(), status.tobytes()))


@dataclass(frozen=True)
class Frame:
    """A decoded frame: header values and read-only column arrays."""

    version: int
    flags: int
    frame: int
    time_s: float
    table_id: int
    f64: np.ndarray
    """(len(FIELDS_F64), n) float64."""
    f32: np.ndarray
    """(field_count, n) float32."""
    status: np.ndarray
    """(n,) uint8 node status (0 active, 1 crashed)."""

    @property
    def node_count(self) -> int:
        return int(self.status.shape[0])

    @property
    def state(self) -> str:
        return STATE_NAMES.get(self.flags & FLAG_STATE_MASK, "unknown")

    def column(self, name: str, fields: tuple[str, ...] | list[str] = FIELDS_F32) -> np.ndarray:
        """One column by name (``lat_deg``/``lon_deg`` or a float32 field)."""
        if name in FIELDS_F64:
            return self.f64[FIELDS_F64.index(name)]
        return self.f32[list(fields).index(name)]


def decode_frame(data: bytes) -> Frame:
    """Parse a binary frame; raises ``ValueError`` on anything malformed."""
    if len(data) < HEADER.size:
        raise ValueError(f"frame of {len(data)} bytes is shorter than the {HEADER.size}-byte header")
    magic, version, flags, frame, time_s, n, n_fields, table_id = HEADER.unpack_from(data)
    if magic != MAGIC:
        raise ValueError(f"bad magic {magic!r} (expected {MAGIC!r})")
    if version != FORMAT_VERSION:
        raise ValueError(f"unsupported frame format version {version} (this decoder reads {FORMAT_VERSION})")
    expected = HEADER.size + n * (8 * len(FIELDS_F64) + 4 * n_fields + 1)
    if len(data) != expected:
        raise ValueError(f"frame is {len(data)} bytes; header says {expected} ({n} nodes, {n_fields} fields)")
    offset = HEADER.size
    f64 = np.frombuffer(data, "<f8", len(FIELDS_F64) * n, offset).reshape(len(FIELDS_F64), n)
    offset += f64.nbytes
    f32 = np.frombuffer(data, "<f4", n_fields * n, offset).reshape(n_fields, n)
    offset += f32.nbytes
    status = np.frombuffer(data, np.uint8, n, offset)
    return Frame(version, flags, frame, time_s, table_id, f64, f32, status)


def node_table(
    snapshot: Snapshot, scenario: Scenario, table_id: int, hz: float, camp: str | None = None
) -> StreamNodeTable:
    """The JSON node table that goes with ``snapshot``'s frames: every node, or ``camp``'s only."""
    lat, lon, alt = snapshot.origin
    return StreamNodeTable(
        format_version=FORMAT_VERSION,
        table_id=table_id,
        hz=hz,
        scenario=scenario.name,
        origin=StreamOrigin(lat_deg=lat, lon_deg=lon, alt_m=alt),
        fields_f64=list(FIELDS_F64),
        fields=list(FIELDS_F32),
        camps=[StreamCamp(name=c.name, color=c.color) for c in scenario.camps if camp is None or c.name == camp],
        nodes=[
            StreamNode(
                index=i.index,
                node_id=i.node_id,
                group=i.group,
                camp=i.camp,
                color=i.color,
                model=i.model,
                vehicle_type=i.vehicle_type,
                link=i.link,
            )
            for i in snapshot.nodes
            if camp is None or i.camp == camp
        ],
    )
