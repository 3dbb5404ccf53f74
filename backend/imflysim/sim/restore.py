"""A restarted shard's nodes resume where the last snapshot before the crash had them.

A worker that dies takes its shard's state with it; what the coordinator still knows of its
nodes is the last sample the host answered with (states, statuses, the autopilot table) and
what it routed to them (:class:`CommandJournal`: the missions as uploaded, the parameters set,
the last offboard setpoint, a changed cruise speed, a take-off's altitude: the snapshot carries counts and versions,
not these). :func:`restore_records` turns both into one :class:`NodeRestore` per node, plain
picklable data that travels with the :class:`~imflysim.sim.hosting.ShardSetup` (the shard
contract); the new worker builds its shard from the specs as at a start, then
:func:`resume_shard` puts every node back:

- JSBSim at the recorded state (position, velocity over the ground, attitude, body rates;
  the actuators at the recorded control positions, a propeller spun up at its command; the
  mean wind of the node's environment at that height and time), then a settle check: the
  state JSBSim reports after ``run_ic`` must be the recorded one, or the restart fails with
  a clear error naming the node;
- a node that had crashed, was lost or taken out before the worker died stays frozen at its
  recorded state with its reason;
- each autopilot re-aligned and resumed (``autopilot/resume.py``): estimator on the restored
  truth, home, mode, arming, mission and current item, offboard, parameters, battery.

Not restored (a restarted node starts these afresh): JSBSim's integrator history and its FCS
filter states (the motor lags start at their command), the turbulence generator's state, the
sensor models' error and bias states (a new realisation from the node's seed, as at a start),
the EKF's bias estimates (zero; the filter re-learns them within seconds), the controllers'
integrators, the phase inside a mode (a Hold brakes again, a loiter's time starts again), a
data-link or offboard failsafe's timers, an onboard algorithm's memory (it starts again), and
nodes flown by real PX4 (they fly again from their scenario start: PX4 holds its own state).
What it does: a restored node flies on within the snapshot's precision, the autopilot's
transients of a fresh engagement (a metre or so, a second or so) aside.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from imflysim.autopilot import resume as autopilot_resume
from imflysim.autopilot.commands import (
    ChangeSpeed,
    MissionClear,
    MissionUpload,
    Offboard,
    ParamSet,
    ParamSetResult,
    SetMode,
    Takeoff,
)
from imflysim.autopilot.interface import FLIGHT_MODES, CommandResult, FlightMode, MissionItem, OffboardSetpoint
from imflysim.autopilot.mission_state import MISSION_STATES
from imflysim.autopilot.resume import AutopilotResume, TruthAlignment
from imflysim.errors import ModelError
from imflysim.physics.fdm import FIELD_INDEX, IMU_WIDTH, STATE_FIELDS, STATE_SCALE, FlightState
from imflysim.sim.boundary import Reply, Request
from imflysim.sim.node import NodeStatus

if TYPE_CHECKING:
    from imflysim.autopilot.status import AutopilotTable
    from imflysim.sim.shard import Shard, ShardSample

_F = FIELD_INDEX
_CTRL = slice(_F["ctrl0"], _F["ctrl3"] + 1)
SETTLE_POSITION_M = 0.5
SETTLE_VELOCITY_MPS = 0.2
SETTLE_ATTITUDE_RAD = 0.02
"""How far the state JSBSim reports after the restored initial condition may be from the recorded one."""
_EARTH_M_PER_DEG = 111_320.0


@dataclass(frozen=True)
class NodeRestore:
    """One node's state to resume from (plain, picklable data)."""

    index: int
    state: tuple[float, ...]
    """The SI state row (:data:`~imflysim.physics.fdm.STATE_FIELDS`) of the last sample."""
    status: NodeStatus = NodeStatus.ACTIVE
    reason: str = ""
    """Why a node that is not ACTIVE stopped (it stays frozen)."""
    autopilot: AutopilotResume | None = None


class CommandJournal:
    """What the coordinator routed to each node that the snapshot does not carry, kept for a restart.

    :meth:`routed` sees every request as it leaves for its shard, :meth:`answered` every reply; a
    mission upload, a mission clear, a parameter set and a speed change count once accepted, an
    offboard setpoint (not acknowledged) when sent. Stepping thread only."""

    _ANSWERED = (MissionUpload, MissionClear, ParamSet, ChangeSpeed, Takeoff, SetMode)

    def __init__(self) -> None:
        self._waiting: dict[int, Request] = {}
        self.missions: dict[int, tuple[MissionItem, ...]] = {}
        self.params: dict[int, dict[str, float]] = {}
        self.offboard: dict[int, OffboardSetpoint] = {}
        self.cruise_speed_mps: dict[int, float | None] = {}
        self.takeoff_alt_m: dict[int, float | None] = {}

    def routed(self, requests: Sequence[Request]) -> None:
        for r in requests:
            command = r.command
            if isinstance(command, Offboard):
                self.offboard[r.node_index] = command.setpoint
            elif isinstance(command, self._ANSWERED):
                self._waiting[r.request_id] = r

    def answered(self, replies: Sequence[Reply]) -> None:
        for reply in replies:
            request = self._waiting.pop(reply.request_id, None)
            if request is None:
                continue
            node, result = request.node_index, reply.result
            match request.command:
                case MissionUpload(items=items) if isinstance(result, CommandResult) and result.ok:
                    self.missions[node] = items
                case MissionClear() if isinstance(result, CommandResult) and result.ok:
                    self.missions.pop(node, None)
                case ParamSet() if isinstance(result, ParamSetResult) and result.accepted and result.info:
                    self.params.setdefault(node, {})[result.info.name] = result.info.value
                case ChangeSpeed(speed_mps=speed) if isinstance(result, CommandResult) and result.ok:
                    self.cruise_speed_mps[node] = speed if speed > 0 else None
                case Takeoff(alt_m=alt) if isinstance(result, CommandResult) and result.ok:
                    self.takeoff_alt_m[node] = alt if alt is not None and math.isfinite(alt) else None
                case SetMode(mode=FlightMode.TAKEOFF) if isinstance(result, CommandResult) and result.ok:
                    self.takeoff_alt_m[node] = None


def _finite_or_none(values) -> tuple[float, ...] | None:
    out = tuple(float(v) for v in values)
    return out if all(math.isfinite(v) for v in out) else None


def _autopilot_of(
    table: AutopilotTable, k: int, index: int, journal: CommandJournal, datum_shift_m: float
) -> AutopilotResume | None:
    code = int(table.mode[k])
    if code < 0:
        return None
    home = _finite_or_none(table.home[k])
    origin = _finite_or_none(table.local_origin[k])
    return AutopilotResume(
        mode=FLIGHT_MODES[code],
        armed=bool(table.armed[k]),
        landed=bool(table.landed[k]),
        home=None if home is None else (home[0], home[1], home[2]),
        local_origin=None if origin is None else (origin[0], origin[1], origin[2], origin[3]),
        boot_time_s=float(table.boot_time_s[k]),
        consumed_mah=float(table.battery[k, 3]),
        mission=journal.missions.get(index, ()),
        mission_current=int(table.mission_current[k]),
        mission_state=MISSION_STATES[int(table.mission_state[k])],
        params=tuple(journal.params.get(index, {}).items()),
        offboard=journal.offboard.get(index),
        cruise_speed_mps=journal.cruise_speed_mps.get(index),
        takeoff_alt_m=journal.takeoff_alt_m.get(index),
        direct=bool(table.direct[k]),
        datum_shift_m=datum_shift_m,
    )


def restore_records(sample: ShardSample, journal: CommandJournal) -> tuple[NodeRestore, ...]:
    """One :class:`NodeRestore` per node of ``sample`` (a host's last live sample) and ``journal``."""
    out = []
    estimates = sample.estimates
    for k, index in enumerate(int(i) for i in sample.indices):
        status = NodeStatus(int(sample.status[k]))
        table = sample.autopilot
        shift = 0.0
        if estimates is not None and math.isfinite(float(estimates.alt_amsl_m[k])):
            shift = float(sample.states[k, _F["alt_amsl_m"]] - estimates.alt_amsl_m[k])
        out.append(
            NodeRestore(
                index,
                tuple(float(v) for v in sample.states[k]),
                status,
                sample.crash_reasons.get(index, "") if status is not NodeStatus.ACTIVE else "",
                None if table is None else _autopilot_of(table, k, index, journal, shift),
            )
        )
    return tuple(out)


# -- in the shard ---------------------------------------------------------------------------------
def _settle_error(recorded: np.ndarray, now: np.ndarray) -> str:
    """What differs between the recorded state and the state JSBSim reports (empty: it settled)."""
    if not np.all(np.isfinite(now)):
        return "a non-finite state"
    lat = math.radians(recorded[_F["lat_deg"]])
    dn = (now[_F["lat_deg"]] - recorded[_F["lat_deg"]]) * _EARTH_M_PER_DEG
    de = (now[_F["lon_deg"]] - recorded[_F["lon_deg"]]) * _EARTH_M_PER_DEG * math.cos(lat)
    dd = now[_F["alt_amsl_m"]] - recorded[_F["alt_amsl_m"]]
    off = math.sqrt(dn * dn + de * de + dd * dd)
    if off > SETTLE_POSITION_M:
        return f"its position {off:.2f} m away (limit {SETTLE_POSITION_M} m)"
    vel = slice(_F["vel_n_mps"], _F["vel_d_mps"] + 1)
    dv = float(np.linalg.norm(now[vel] - recorded[vel]))
    if dv > SETTLE_VELOCITY_MPS:
        return f"its velocity {dv:.2f} m/s off (limit {SETTLE_VELOCITY_MPS} m/s)"
    att = slice(_F["roll_rad"], _F["yaw_rad"] + 1)
    da = np.abs((now[att] - recorded[att] + math.pi) % (2 * math.pi) - math.pi)
    if float(da.max()) > SETTLE_ATTITUDE_RAD:
        return f"its attitude {math.degrees(float(da.max())):.2f}° off (limit {math.degrees(SETTLE_ATTITUDE_RAD):.1f}°)"
    return ""


def resume_shard(shard: Shard, records: Sequence[NodeRestore]) -> None:
    """Put ``shard``'s nodes (built from their specs, the clock at the restart frame) back at ``records``:
    JSBSim, the statuses, the sensors' clock, the autopilots. Raises :class:`ModelError` naming the node
    when JSBSim does not settle at a recorded state, ``ValueError`` for a record of another shard."""
    t = shard.time_s
    states = shard._states.copy()
    status = shard._status.copy()
    resumed: list[tuple[int, NodeRestore]] = []
    for record in records:
        row = shard._row_of.get(record.index)
        if row is None:
            raise ValueError(f"restore record for node {record.index}: the node is not in this shard")
        if len(record.state) != len(STATE_FIELDS):
            raise ValueError(f"restore record for node {record.index}: {len(record.state)} state values")
        node = shard.nodes[row]
        recorded = np.array(record.state, dtype=float)
        if record.status is not NodeStatus.ACTIVE:
            node.crash(record.reason, record.status)
            status[row] = record.status
            shard._reasons[record.index] = record.reason
            states[row] = recorded
            continue
        if node.spec.px4 is not None:
            continue  # PX4 holds its own state: the node flies again from its start
        airborne = recorded[_F["on_ground"]] < 0.5
        agl = max(float(recorded[_F["alt_agl_m"]]), 0.0)
        wind = shard._environments[row].wind_ned_at(agl, t, shard._gust_phase_s[row]).reshape(-1)
        flight = FlightState(
            lat_deg=float(recorded[_F["lat_deg"]]),
            lon_deg=float(recorded[_F["lon_deg"]]),
            alt_amsl_m=float(recorded[_F["alt_amsl_m"]]),
            roll_rad=float(recorded[_F["roll_rad"]]),
            pitch_rad=float(recorded[_F["pitch_rad"]]),
            yaw_rad=float(recorded[_F["yaw_rad"]]),
            vel_ned_mps=(
                float(recorded[_F["vel_n_mps"]]),
                float(recorded[_F["vel_e_mps"]]),
                float(recorded[_F["vel_d_mps"]]),
            ),
            body_rates_radps=(
                float(recorded[_F["p_radps"]]),
                float(recorded[_F["q_radps"]]),
                float(recorded[_F["r_radps"]]),
            ),
            wind_ned_mps=(float(wind[0]), float(wind[1]), float(wind[2])),
        )
        if shard.terrain is not None:
            node.fdm.set_terrain_elevation(float(recorded[_F["alt_amsl_m"]] - recorded[_F["alt_agl_m"]]))
        fdm = node.fdm
        fdm.resume_flight(flight, fdm.actuators_at(recorded[_CTRL].tolist()), engines_running=airborne)
        now = np.array(fdm.read_raw()) * STATE_SCALE
        error = _settle_error(recorded, now)
        if error:
            raise ModelError(f"node {node.spec.info.node_id}: JSBSim did not settle at the restored state: {error}")
        states[row] = now
        resumed.append((row, record))
    shard._states = states
    shard._status = status
    shard._refresh_active()
    if shard.sensors is not None:  # the sensors' clock at the restart (their first step after it is one period)
        n = len(shard.nodes)
        shard._sensor_sample = shard.sensors.sample(t, states, shard._read_air(), np.zeros((0, n, IMU_WIDTH)), [])
    if shard.fleet is not None:
        _resume_autopilots(shard, resumed)


def _resume_autopilots(shard: Shard, resumed: list[tuple[int, NodeRestore]]) -> None:
    fleet = shard.fleet
    assert fleet is not None
    t, states = shard.time_s, shard._states
    inputs = None if shard._sensor_sample is None else shard._sensor_sample.inputs
    entries: list[_Resuming] = []
    for row, record in resumed:
        hit = fleet._by_row.get(row)
        if hit is None or record.autopilot is None:
            continue
        group, k = hit
        st = states[row]
        baro = float(inputs.baro_alt_m[row]) if inputs is not None else math.nan
        pos = group.frame.ned(st[_F["lat_deg"]], st[_F["lon_deg"]], st[_F["alt_amsl_m"]])
        wind = shard._environments[row].wind_ned_at(max(float(st[_F["alt_agl_m"]]), 0.0), t, shard._gust_phase_s[row])
        truth = TruthAlignment(
            pos_ned_m=(float(pos[0]), float(pos[1]), float(pos[2])),
            vel_ned_mps=(float(st[_F["vel_n_mps"]]), float(st[_F["vel_e_mps"]]), float(st[_F["vel_d_mps"]])),
            euler_rad=(float(st[_F["roll_rad"]]), float(st[_F["pitch_rad"]]), float(st[_F["yaw_rad"]])),
            baro_offset_m=baro - float(st[_F["alt_amsl_m"]]) if math.isfinite(baro) else 0.0,
            wind_ne_mps=(float(wind.reshape(-1)[0]), float(wind.reshape(-1)[1])),
        )
        yaw = math.radians(shard.nodes[row].spec.initial.heading_deg)
        entries.append(_Resuming(group, k, record.autopilot, truth, yaw))
    for group in {id(e.group): e.group for e in entries}.values():
        mine = [e for e in entries if e.group is group]
        autopilot_resume.align_estimator(group, [e.k for e in mine], [e.truth for e in mine], t)
    for e in entries:
        autopilot_resume.prepare(e.group.vehicles[e.k], e.autopilot)
    fleet.update(states, shard._status, t, 0.0, None)  # the estimate at the restored truth
    for e in entries:
        autopilot_resume.resume(e.group.vehicles[e.k], e.autopilot, e.home_yaw_rad)
    fleet.update(states, shard._status, t, 0.0, None)  # the controllers' first outputs (no rate of change)


@dataclass(frozen=True)
class _Resuming:
    """One autopilot being resumed: its group and row there, what it resumes from, the truth it aligns on."""

    group: Any
    k: int
    autopilot: AutopilotResume
    truth: TruthAlignment
    home_yaw_rad: float
