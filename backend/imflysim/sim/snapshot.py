"""Immutable snapshots: the state of every node at one instant, SI units.

A :class:`Snapshot` is columnar (one read-only row per node, :data:`STATE_FIELDS`
columns) so the stream, the referee and the recorder read it in bulk; derived
columns (quaternion, local NED position) are computed once, on first use.
:meth:`Snapshot.node_state` gives one node as a plain dict for the REST API.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from imflysim import frames
from imflysim.autopilot.fleet import EstimateTable
from imflysim.autopilot.status import AutopilotTable
from imflysim.datalink.ground import GroundLinkState
from imflysim.physics.fdm import FIELD_INDEX, STATE_FIELDS
from imflysim.sim.boundary import NodeEvent
from imflysim.sim.node import NodeInfo, NodeStatus

__all__ = ["Snapshot", "STATE_FIELDS", "FIELD_INDEX", "SENSOR_FIELDS", "SENSOR_INDEX"]

_ESTIMATE_SOURCES: dict[str, tuple[str, int | None]] = {
    # column: (EstimateTable field, component)
    "est_source": ("kind", None),
    "est_lat_deg": ("lat_deg", None),
    "est_lon_deg": ("lon_deg", None),
    "est_alt_amsl_m": ("alt_amsl_m", None),
    "est_vel_n_mps": ("vel_ned_mps", 0),
    "est_vel_e_mps": ("vel_ned_mps", 1),
    "est_vel_d_mps": ("vel_ned_mps", 2),
    "est_roll_rad": ("euler_rad", 0),
    "est_pitch_rad": ("euler_rad", 1),
    "est_yaw_rad": ("euler_rad", 2),
    "est_converged": ("valid", None),
    "est_position_valid": ("pos_valid", None),
    "est_pos_h_std_m": ("pos_h_std_m", None),
    "est_pos_v_std_m": ("pos_v_std_m", None),
}
_SENSOR_SOURCES: dict[str, tuple[str, str, int | None]] = {
    # column: (sensor, sample field, component)
    "gps_time_s": ("gps", "time_s", None),
    "gps_lat_deg": ("gps", "lat_deg", None),
    "gps_lon_deg": ("gps", "lon_deg", None),
    "gps_alt_amsl_m": ("gps", "alt_amsl_m", None),
    "gps_vel_n_mps": ("gps", "vel_ned_mps", 0),
    "gps_vel_e_mps": ("gps", "vel_ned_mps", 1),
    "gps_vel_d_mps": ("gps", "vel_ned_mps", 2),
    "gps_fix_type": ("gps", "fix_type", None),
    "gps_satellites": ("gps", "satellites", None),
    "gps_eph_m": ("gps", "eph_m", None),
    "gps_epv_m": ("gps", "epv_m", None),
    "gps_hdop": ("gps", "hdop", None),
    "gps_vdop": ("gps", "vdop", None),
    "imu_time_s": ("imu", "accel_time_s", None),
    "imu_accel_x_mps2": ("imu", "accel_body_mps2", 0),
    "imu_accel_y_mps2": ("imu", "accel_body_mps2", 1),
    "imu_accel_z_mps2": ("imu", "accel_body_mps2", 2),
    "imu_gyro_x_radps": ("imu", "gyro_body_radps", 0),
    "imu_gyro_y_radps": ("imu", "gyro_body_radps", 1),
    "imu_gyro_z_radps": ("imu", "gyro_body_radps", 2),
    "baro_time_s": ("baro", "time_s", None),
    "baro_pressure_pa": ("baro", "pressure_pa", None),
    "baro_temperature_c": ("baro", "temperature_c", None),
    "baro_alt_m": ("baro", "alt_m", None),
    "mag_time_s": ("mag", "time_s", None),
    "mag_x_gauss": ("mag", "field_body_gauss", 0),
    "mag_y_gauss": ("mag", "field_body_gauss", 1),
    "mag_z_gauss": ("mag", "field_body_gauss", 2),
    "airspeed_time_s": ("airspeed", "time_s", None),
    "airspeed_diff_pressure_pa": ("airspeed", "diff_pressure_pa", None),
    "airspeed_indicated_mps": ("airspeed", "indicated_airspeed_mps", None),
    "rangefinder_distance_m": ("rangefinder", "distance_m", None),
}
SENSOR_FIELDS: tuple[str, ...] = (*_ESTIMATE_SOURCES, *_SENSOR_SOURCES)
"""Columns of :attr:`Snapshot.sensor_rows`: the estimate (``est_*``; ``est_source`` 0 none, 1 EKF, 2 truth) and
each sensor's latest sample, NaN where a node has none. The recorder writes them beside truth; the telemetry
streamer gets them through its shared-memory board (one table: both read it from here)."""
SENSOR_INDEX = {name: i for i, name in enumerate(SENSOR_FIELDS)}


@dataclass(frozen=True, eq=False)
class Snapshot:
    frame: int
    time_s: float
    nodes: tuple[NodeInfo, ...]
    states: np.ndarray
    """(n_nodes, len(STATE_FIELDS)) float64, read-only."""
    status: np.ndarray
    """(n_nodes,) int8 :class:`NodeStatus` values, read-only."""
    crash_reasons: dict[int, str]
    origin: tuple[float, float, float]
    """(lat_deg, lon_deg, alt_m) of the local frame."""
    autopilot: AutopilotTable | None = None
    """Per-node autopilot status (mode, armed, landed state, home, local origin, mission, battery,
    arming checks), if any (``autopilot/status.py``)."""
    events: tuple[NodeEvent, ...] = ()
    """What the autopilots reported at the boundary that made this snapshot (MISSION_ITEM_REACHED,
    MISSION_CURRENT, STATUSTEXT), in order. A reader that needs every event listens to every
    snapshot (``Simulation.add_listener``)."""
    sensors: tuple = ()
    """``(node indices, SensorFrame)`` per sensor group: each sensor's latest sample (row k is node indices[k])."""
    estimates: EstimateTable | None = None
    """Per-node autopilot estimates (what the autopilot flies on), if any."""
    sensor_table: np.ndarray | None = None
    """:attr:`sensor_rows` given ready-made (the telemetry streamer's copy from shared memory)."""
    swarm_events: tuple = ()
    """The swarm layer's events of this boundary (``sim/swarm.py``): onboard faults, notices and restarts,
    shots, nodes out, the engagement's end, formation changes."""
    ground_link: GroundLinkState | None = None
    """The ground links' state as its one owner (the coordinator's data link) last updated it: what the
    MAVLink gates decide datagrams by (``mavlink/ground.py``); ``None`` when the ground link is not modelled."""

    def __post_init__(self):
        self.states.flags.writeable = False
        self.status.flags.writeable = False

    def col(self, name: str) -> np.ndarray:
        return self.states[:, FIELD_INDEX[name]]

    @functools.cached_property
    def quat_wxyz(self) -> np.ndarray:
        """(n, 4) body(FRD)→NED attitude quaternions, w first."""
        q = np.stack(frames.euler_to_quat(self.col("roll_rad"), self.col("pitch_rad"), self.col("yaw_rad")), axis=1)
        q.flags.writeable = False
        return q

    @functools.cached_property
    def ned_m(self) -> np.ndarray:
        """(n, 3) local NED position about the scenario origin, metres."""
        n, e, d = frames.geodetic_to_ned(self.col("lat_deg"), self.col("lon_deg"), self.col("alt_amsl_m"), *self.origin)
        out = np.stack([np.asarray(n), np.asarray(e), np.asarray(d)], axis=1).reshape(-1, 3)
        out.flags.writeable = False
        return out

    @functools.cached_property
    def sensor_rows(self) -> np.ndarray:
        """(n, len(SENSOR_FIELDS)) estimate and latest sensor samples per node (NaN: none), read-only."""
        if self.sensor_table is not None:
            return self.sensor_table
        out = np.full((len(self.nodes), len(SENSOR_FIELDS)), np.nan)
        e = self.estimates
        if e is not None:
            for c, (field, comp) in enumerate(_ESTIMATE_SOURCES.values()):
                values = np.asarray(getattr(e, field), dtype=float)
                out[:, c] = values if comp is None else values[:, comp]
            out[e.kind == 0, : len(_ESTIMATE_SOURCES)] = np.nan
        base = len(_ESTIMATE_SOURCES)
        for indices, frame in self.sensors:
            for c, (sensor, field, comp) in enumerate(_SENSOR_SOURCES.values()):
                sample = getattr(frame, sensor)
                if sample is None:
                    continue
                values = np.asarray(getattr(sample, field), dtype=float)
                out[indices, base + c] = values if comp is None else values[:, comp]
        out.flags.writeable = False
        return out

    def index_of(self, node_id: str) -> int:
        for info in self.nodes:
            if info.node_id == node_id:
                return info.index
        raise KeyError(node_id)

    def autopilot_status(self, index: int):
        """Node ``index``'s :class:`~imflysim.autopilot.interface.AutopilotStatus` (``None``: no autopilot)."""
        return None if self.autopilot is None else self.autopilot.status(index, self.time_s)

    def node_autopilot(self, index: int) -> dict | None:
        """One node's autopilot status (mode, armed, landed, mission_current/count, battery_pct)."""
        return None if self.autopilot is None else self.autopilot.node(index)

    def node_sensors(self, index: int) -> dict | None:
        """One node's latest sensor samples and estimate as JSON data (``GET /api/nodes/{id}/sensors``),
        ``None`` when the node has no sensors."""
        for indices, frame in self.sensors:
            hit = np.nonzero(indices == index)[0]
            if hit.size:
                out = frame.row(int(hit[0]))
                out["estimate"] = None if self.estimates is None else self.estimates.node(index)
                return out
        return None

    def node_state(self, index: int) -> dict:
        """One node's state as plain SI values (the REST ``NodeState``)."""
        row = self.states[index]
        get = lambda k: float(row[FIELD_INDEX[k]])  # noqa: E731
        info = self.nodes[index]
        ned = self.ned_m[index]
        return {
            "time_s": self.time_s,
            "lat_deg": get("lat_deg"),
            "lon_deg": get("lon_deg"),
            "alt_amsl_m": get("alt_amsl_m"),
            "alt_agl_m": get("alt_agl_m"),
            "position_ned_m": [float(v) for v in ned],
            "vel_ned_mps": [get("vel_n_mps"), get("vel_e_mps"), get("vel_d_mps")],
            "quat_wxyz": [float(v) for v in self.quat_wxyz[index]],
            "euler_rad": {"roll": get("roll_rad"), "pitch": get("pitch_rad"), "yaw": get("yaw_rad")},
            "heading_deg": float(np.degrees(row[FIELD_INDEX["yaw_rad"]]) % 360.0) % 360.0,
            "body_rates_radps": [get("p_radps"), get("q_radps"), get("r_radps")],
            "airspeed_mps": get("airspeed_mps"),
            "true_airspeed_mps": get("tas_mps"),
            "groundspeed_mps": get("groundspeed_mps"),
            "on_ground": bool(row[FIELD_INDEX["on_ground"]] > 0.5),
            "controls": {name: float(row[FIELD_INDEX[f"ctrl{k}"]]) for k, name in enumerate(info.control_names[:4])},
            "status": NodeStatus(int(self.status[index])).name.lower(),
            "crash_reason": self.crash_reasons.get(index, ""),
        }
