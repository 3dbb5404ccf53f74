"""PX4 ULog files of a recorded node's flight, for Flight Review and pyulog users.

Written from the ULog specification (PX4 docs, "ULog File Format", format version 1):
a 16-byte header (magic ``ULog\\x01\\x12\\x35``, version, start timestamp), the
definitions (flag bits first, then info, parameters, message formats) and the data
(subscriptions, one ``D`` message per topic per snapshot, logged strings). All
little endian, timestamps in microseconds of simulated time since the run started
(PX4's "time since system start").

What it holds — PX4's topic names with PX4's field names and types (``msg/*.msg``)
for the fields a recording has; the other fields of those topics are left out, which
the format allows (readers look fields up by name):

- ``vehicle_attitude_groundtruth``, ``vehicle_global_position_groundtruth``,
  ``vehicle_local_position_groundtruth``: the JSBSim truth, as PX4 SITL logs its
  simulator's ground truth under these names;
- ``vehicle_attitude``, ``vehicle_global_position``, ``vehicle_local_position``: what
  the autopilot flew on — the run's ``estimates`` table where the snapshots carried
  one, else the truth (IMFlySim's autopilot then flies on truth, ``TruthEstimator``);
  the local frame's reference is where the vehicle started (PX4: the EKF origin);
- ``vehicle_status`` (``nav_state`` from the flight mode, ``arming_state``,
  ``vehicle_type``, ``system_id``) and ``battery_status`` (``remaining``) from the
  autopilot table, where the node has an autopilot;
- the node's events (commands, console actions, crashes) as logged strings.

Not there: parameters beyond the identity ones, sensor topics, controller setpoints,
actuator outputs. So it is a faithful ULog of what is written, not a full PX4 log.
"""

from __future__ import annotations

import json
import struct
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow.compute as pc
import pyarrow.dataset as ds

import imflysim
from imflysim import frames
from imflysim.autopilot.interface import FlightMode
from imflysim.autopilot.status import MODE_NAMES
from imflysim.errors import IMFlySimError
from imflysim.recording import run, segments

MAGIC = b"ULog\x01\x12\x35"
VERSION = 1
SYNC = bytes((0x2F, 0x73, 0x13, 0x20, 0x25, 0x0C, 0xBB, 0x12))
NAV_STATE: dict[FlightMode, int] = {
    # PX4 vehicle_status.nav_state (msg/versioned/VehicleStatus.msg NAVIGATION_STATE_*)
    FlightMode.MANUAL: 0,
    FlightMode.ALTCTL: 1,
    FlightMode.POSCTL: 2,
    FlightMode.MISSION: 3,
    FlightMode.HOLD: 4,
    FlightMode.RTL: 5,
    FlightMode.OFFBOARD: 14,
    FlightMode.STABILIZED: 15,
    FlightMode.TAKEOFF: 17,
    FlightMode.LAND: 18,
    FlightMode.DESCEND: 12,
}
ARMING_STATE_DISARMED, ARMING_STATE_ARMED = 1, 2
VEHICLE_TYPE = {"multicopter": 1, "fixed_wing": 2}
"""vehicle_status.vehicle_type: VEHICLE_TYPE_ROTARY_WING, VEHICLE_TYPE_FIXED_WING."""
MAV_TYPE = {"multicopter": 2, "fixed_wing": 1}
LOG_LEVEL_INFO = ord("6")
_NP = {
    "uint64_t": "<u8",
    "uint32_t": "<u4",
    "uint16_t": "<u2",
    "uint8_t": "u1",
    "int32_t": "<i4",
    "float": "<f4",
    "double": "<f8",
    "bool": "u1",
}


@dataclass(frozen=True)
class Topic:
    name: str
    fields: tuple[tuple[str, str], ...]
    """(ULog type, field name), ``timestamp`` first; arrays as ``float[4]``."""

    def format_text(self) -> str:
        return f"{self.name}:" + "".join(f"{t} {n};" for t, n in self.fields)

    def dtype(self) -> np.dtype:
        parts = []
        for t, n in self.fields:
            base, _, count = t.partition("[")
            parts.append((n, _NP[base], (int(count[:-1]),)) if count else (n, _NP[base]))
        return np.dtype(parts)


ATTITUDE = (("uint64_t", "timestamp"), ("uint64_t", "timestamp_sample"), ("float[4]", "q"))
GLOBAL = (
    ("uint64_t", "timestamp"),
    ("uint64_t", "timestamp_sample"),
    ("double", "lat"),
    ("double", "lon"),
    ("float", "alt"),
    ("bool", "lat_lon_valid"),
    ("bool", "alt_valid"),
)
LOCAL = (
    ("uint64_t", "timestamp"),
    ("uint64_t", "timestamp_sample"),
    ("uint64_t", "ref_timestamp"),
    ("double", "ref_lat"),
    ("double", "ref_lon"),
    ("float", "x"),
    ("float", "y"),
    ("float", "z"),
    ("float", "vx"),
    ("float", "vy"),
    ("float", "vz"),
    ("float", "heading"),
    ("float", "ref_alt"),
    ("bool", "xy_valid"),
    ("bool", "z_valid"),
    ("bool", "v_xy_valid"),
    ("bool", "v_z_valid"),
    ("bool", "xy_global"),
    ("bool", "z_global"),
)
STATUS = Topic(
    "vehicle_status",
    (
        ("uint64_t", "timestamp"),
        ("uint8_t", "arming_state"),
        ("uint8_t", "nav_state"),
        ("uint8_t", "vehicle_type"),
        ("uint8_t", "system_type"),
        ("uint8_t", "system_id"),
        ("uint8_t", "component_id"),
    ),
)
BATTERY = Topic(
    "battery_status", (("uint64_t", "timestamp"), ("float", "remaining"), ("uint8_t", "id"), ("bool", "connected"))
)


class UlogError(IMFlySimError):
    """A ULog could not be written (nothing of it is left half-written)."""


class UlogWriter:
    """Builds one ULog file in memory (see module docstring), written whole by :meth:`save`."""

    def __init__(self, start_us: int):
        self.parts: list[bytes] = [MAGIC, bytes((VERSION,)), struct.pack("<Q", start_us)]
        self._message(b"B", bytes(16) + bytes(24))  # no compat/incompat flags, no appended data
        self._ids: dict[str, int] = {}

    def _message(self, kind: bytes, payload: bytes) -> None:
        if len(payload) > 0xFFFF:
            raise UlogError(f"ULog message {kind!r} of {len(payload)} bytes is over the format's 65535")
        self.parts.append(struct.pack("<HB", len(payload), kind[0]) + payload)

    def info(self, key_type: str, key: str, value: bytes) -> None:
        name = f"{key_type} {key}".encode()
        self._message(b"I", bytes((len(name),)) + name + value)

    def info_text(self, key: str, text: str) -> None:
        data = text.encode()
        self.info(f"char[{len(data)}]", key, data)

    def parameter(self, name: str, value: int | float) -> None:
        if isinstance(value, int):
            key, data = f"int32_t {name}".encode(), struct.pack("<i", value)
        else:
            key, data = f"float {name}".encode(), struct.pack("<f", value)
        self._message(b"P", bytes((len(key),)) + key + data)

    def format(self, topic: Topic) -> None:
        self._message(b"F", topic.format_text().encode())

    def subscribe(self, topic: Topic) -> int:
        msg_id = len(self._ids)
        self._ids[topic.name] = msg_id
        self._message(b"A", struct.pack("<BH", 0, msg_id) + topic.name.encode())
        return msg_id

    def data(self, records: list[tuple[int, np.ndarray]]) -> None:
        """Interleave ``(msg_id, structured records)`` per time step: one ``D`` message each, step by step."""
        if not records:
            return
        steps = len(records[0][1])
        blocks = []
        for msg_id, rec in records:
            size = rec.dtype.itemsize + 2
            head = np.empty(steps, np.dtype([("size", "<u2"), ("kind", "u1"), ("id", "<u2")]))
            head["size"], head["kind"], head["id"] = size, ord("D"), msg_id
            blocks.append(head.view(np.uint8).reshape(steps, -1))
            blocks.append(rec.view(np.uint8).reshape(steps, -1))
        self.parts.append(np.hstack(blocks).tobytes())

    def log(self, timestamp_us: int, text: str, level: int = LOG_LEVEL_INFO) -> None:
        self._message(b"L", struct.pack("<BQ", level, timestamp_us) + text.encode()[:2000])

    def sync(self) -> None:
        self._message(b"S", SYNC)

    def save(self, path: Path) -> None:
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_bytes(b"".join(self.parts))
        tmp.replace(path)


def _quat(roll, pitch, yaw) -> np.ndarray:
    return np.stack(frames.euler_to_quat(roll, pitch, yaw), axis=1)


def _read(run_dir: Path, name: str, columns: list[str]):
    files = segments.table_files(run_dir, name)
    if not files:
        return None
    dataset = ds.dataset([str(f) for f in files], format="parquet")
    have = [c for c in columns if c in dataset.schema.names]
    return dataset.to_table(columns=have).sort_by([("frame", "ascending"), ("node", "ascending")])


def _rows(table, index: int) -> dict[str, np.ndarray] | None:
    if table is None:
        return None
    mask = pc.equal(table.column("node"), index)
    part = table.filter(mask)
    return {c: part.column(c).to_numpy(zero_copy_only=False) for c in part.column_names}


def export_ulogs(
    run_dir: str | Path,
    out: str | Path,
    nodes: Sequence[str] | None = None,
    progress: bool = False,
    overwrite: bool = False,
) -> list[Path]:
    """One ``<out>/<node id>.ulg`` per selected node; the files written."""
    from imflysim.recording.export import ExportError, select_nodes

    run_dir, out = Path(run_dir), Path(out)
    manifest = run.read_manifest(run_dir)
    indices = select_nodes(manifest, nodes)
    targets = [out / f"{manifest.nodes[i].node_id}.ulg" for i in indices]
    existing = [p for p in targets if p.exists()]
    if existing and not overwrite:
        raise ExportError(f"{existing[0]} exists already (pass --overwrite to replace it)")
    truth = _read(
        run_dir,
        "truth",
        [
            "frame",
            "time_s",
            "node",
            "lat_deg",
            "lon_deg",
            "alt_amsl_m",
            "vel_n_mps",
            "vel_e_mps",
            "vel_d_mps",
            "roll_rad",
            "pitch_rad",
            "yaw_rad",
        ],
    )
    if truth is None:
        raise ExportError(f"{run_dir}: the run has no truth table")
    estimate_cols = [
        "frame",
        "time_s",
        "node",
        "lat_deg",
        "lon_deg",
        "alt_amsl_m",
        "vel_ned_mps.0",
        "vel_ned_mps.1",
        "vel_ned_mps.2",
        "euler_rad.0",
        "euler_rad.1",
        "euler_rad.2",
    ]
    estimates = _read(run_dir, "estimates", estimate_cols)
    if estimates is not None and estimates.num_columns < len(estimate_cols):
        estimates = None  # not the estimate table this export knows: fly-on-truth topics come from the truth
    # the status table's battery column is (voltage_v, current_a, remaining 0..1, consumed_mah)
    autopilot = _read(run_dir, "autopilot", ["frame", "time_s", "node", "mode", "armed", "battery.2"])
    events = segments.read_table(run_dir, run.EVENTS)
    event_rows = events.to_pylist() if events is not None else []
    out.mkdir(parents=True, exist_ok=True)
    iterator = list(zip(indices, targets))
    if progress:
        from tqdm import tqdm

        iterator = tqdm(iterator, unit=" node", file=sys.stderr, desc="export ulog")
    for index, target in iterator:
        info = manifest.nodes[index]
        writer = _node_log(
            manifest,
            info,
            _rows(truth, index),
            _rows(estimates, index),
            _rows(autopilot, index),
            [e for e in event_rows if e["node"] == index],
        )
        writer.save(target)
    return targets


def _node_log(
    manifest: run.Manifest, info, truth: dict, estimate: dict | None, autopilot: dict | None, events: list[dict]
) -> UlogWriter:
    t_us = np.round(truth["time_s"] * 1e6).astype(np.uint64)
    writer = UlogWriter(int(t_us[0]) if len(t_us) else 0)
    writer.info_text("sys_name", "IMFlySim")
    writer.info_text("ver_hw", "IMFLYSIM_SITL")
    writer.info_text("ver_sw", imflysim.__version__)
    writer.info_text("sys_os_name", "Linux")
    writer.info_text("sys_uuid", f"imflysim:{manifest.name}:{info.node_id}")
    writer.info_text(
        "imflysim_node",
        json.dumps(
            {
                "node_id": info.node_id,
                "model": info.model,
                "camp": info.camp,
                "group": info.group,
                "scenario": manifest.scenario,
                "seed": manifest.seed,
            }
        ),
    )
    writer.info("int32_t", "time_ref_utc", struct.pack("<i", 0))
    writer.parameter("MAV_SYS_ID", info.index + 1)
    writer.parameter("MAV_TYPE", MAV_TYPE.get(info.vehicle_type, 0))
    flown = (
        estimate
        if estimate is not None
        else {
            "lat_deg": truth["lat_deg"],
            "lon_deg": truth["lon_deg"],
            "alt_amsl_m": truth["alt_amsl_m"],
            "vel_ned_mps.0": truth["vel_n_mps"],
            "vel_ned_mps.1": truth["vel_e_mps"],
            "vel_ned_mps.2": truth["vel_d_mps"],
            "euler_rad.0": truth["roll_rad"],
            "euler_rad.1": truth["pitch_rad"],
            "euler_rad.2": truth["yaw_rad"],
        }
    )
    true = {
        "lat_deg": truth["lat_deg"],
        "lon_deg": truth["lon_deg"],
        "alt_amsl_m": truth["alt_amsl_m"],
        "vel_ned_mps.0": truth["vel_n_mps"],
        "vel_ned_mps.1": truth["vel_e_mps"],
        "vel_ned_mps.2": truth["vel_d_mps"],
        "euler_rad.0": truth["roll_rad"],
        "euler_rad.1": truth["pitch_rad"],
        "euler_rad.2": truth["yaw_rad"],
    }
    topics: list[tuple[Topic, np.ndarray]] = []
    ref = (float(truth["lat_deg"][0]), float(truth["lon_deg"][0]), float(truth["alt_amsl_m"][0]))
    for suffix, source in (("", flown), ("_groundtruth", true)):
        topics.append((Topic(f"vehicle_attitude{suffix}", ATTITUDE), _attitude(t_us, source)))
        topics.append((Topic(f"vehicle_global_position{suffix}", GLOBAL), _global(t_us, source)))
        topics.append((Topic(f"vehicle_local_position{suffix}", LOCAL), _local(t_us, source, ref)))
    if autopilot is not None and len(autopilot["mode"]) == len(t_us) and (autopilot["mode"] >= 0).any():
        topics.append((STATUS, _status(t_us, autopilot, info)))
        topics.append((BATTERY, _battery(t_us, autopilot)))
    for topic, _ in topics:
        writer.format(topic)
    ids = [writer.subscribe(topic) for topic, _ in topics]
    writer.data(list(zip(ids, (records for _, records in topics))))
    for e in events:
        stamp = int(round(e["time_s"] * 1e6)) if e["time_s"] == e["time_s"] else int(t_us[0])
        writer.log(max(stamp, 0), f"{e['kind']} {e['name']} by {e['source']}: {e['detail'] or ''}")
    writer.sync()
    return writer


def _attitude(t_us, s) -> np.ndarray:
    rec = np.zeros(len(t_us), Topic("", ATTITUDE).dtype())
    rec["timestamp"] = rec["timestamp_sample"] = t_us
    rec["q"] = _quat(s["euler_rad.0"], s["euler_rad.1"], s["euler_rad.2"])
    return rec


def _global(t_us, s) -> np.ndarray:
    rec = np.zeros(len(t_us), Topic("", GLOBAL).dtype())
    rec["timestamp"] = rec["timestamp_sample"] = t_us
    rec["lat"], rec["lon"], rec["alt"] = s["lat_deg"], s["lon_deg"], s["alt_amsl_m"]
    rec["lat_lon_valid"] = np.isfinite(s["lat_deg"]) & np.isfinite(s["lon_deg"])
    rec["alt_valid"] = np.isfinite(s["alt_amsl_m"])
    return rec


def _local(t_us, s, ref: tuple[float, float, float]) -> np.ndarray:
    rec = np.zeros(len(t_us), Topic("", LOCAL).dtype())
    rec["timestamp"] = rec["timestamp_sample"] = t_us
    rec["ref_timestamp"] = t_us[0] if len(t_us) else 0
    rec["ref_lat"], rec["ref_lon"], rec["ref_alt"] = ref
    n, e, d = frames.geodetic_to_ned(s["lat_deg"], s["lon_deg"], s["alt_amsl_m"], *ref)
    rec["x"], rec["y"], rec["z"] = n, e, d
    rec["vx"], rec["vy"], rec["vz"] = s["vel_ned_mps.0"], s["vel_ned_mps.1"], s["vel_ned_mps.2"]
    rec["heading"] = np.angle(np.exp(1j * np.asarray(s["euler_rad.2"], float)))  # -π..π
    valid = np.isfinite(np.asarray(n, float))
    rec["xy_valid"] = rec["z_valid"] = rec["xy_global"] = rec["z_global"] = valid
    rec["v_xy_valid"] = rec["v_z_valid"] = np.isfinite(np.asarray(s["vel_ned_mps.0"], float))
    return rec


def _status(t_us, a: dict, info) -> np.ndarray:
    rec = np.zeros(len(t_us), STATUS.dtype())
    rec["timestamp"] = t_us
    modes = [FlightMode(name) for name in MODE_NAMES]
    nav = np.array([NAV_STATE[m] for m in modes] + [0], np.uint8)  # code −1 (no autopilot): MANUAL
    rec["nav_state"] = nav[np.asarray(a["mode"], int)]
    rec["arming_state"] = np.where(np.asarray(a["armed"], bool), ARMING_STATE_ARMED, ARMING_STATE_DISARMED)
    rec["vehicle_type"] = VEHICLE_TYPE.get(info.vehicle_type, 0)
    rec["system_type"] = MAV_TYPE.get(info.vehicle_type, 0)
    rec["system_id"] = info.index + 1
    rec["component_id"] = 1
    return rec


def _battery(t_us, a: dict) -> np.ndarray:
    rec = np.zeros(len(t_us), BATTERY.dtype())
    rec["timestamp"] = t_us
    remaining = np.asarray(a["battery.2"], float)
    rec["remaining"] = np.where(np.isfinite(remaining), remaining, -1.0)
    rec["id"] = 1
    rec["connected"] = np.isfinite(remaining)
    return rec
