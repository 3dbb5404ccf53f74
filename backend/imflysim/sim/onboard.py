"""The onboard computers of a shard: each node's :class:`~imflysim.swarm.runner.OnboardRunner`, run in the shard.

A node whose ``NodeSpec.onboard`` is set (``swarm/setup.py``: its group has an ``onboard`` block, or a
``formation``) gets its runner built inside the shard from that plain data, so it runs wherever the
shard runs (this process, a worker, a Ray actor). At every snapshot boundary, after the physics frames
and the autopilots' outer loops, :meth:`ShardOnboard.step` steps the runners that are due (each at its
``rate_hz`` on simulated time, from the first boundary) with what the node knows:

- its own estimate (the autopilot's: position, velocity and attitude, as the swarm's common frame —
  north-east-down about the scenario origin — and lat/lon/alt; truth for a node without an estimate),
  its airspeed, the autopilot's mode, armed and landed state;
- its group's latest sensor samples (``SensorFrame`` and its row);
- the data-link deliveries handed to the shard with the step (``inbox``) and the detections the
  coordinator made from the previous snapshot (``detections``);
- the ground's commands (:class:`ToOnboard`, :class:`RestartOnboard`, through the command queue).

Its :class:`~imflysim.swarm.actions.Actions` become autopilot commands applied at once, at the same
boundary, before the next frames: position, velocity and attitude setpoints an ``Offboard`` setpoint
(positions carried into the node's local frame, as MAVLink's offboard path takes them), a fixed wing's
``GuidanceSetpoint`` an ``Offboard`` setpoint with ``guidance`` (IMFlySim's own, docs/swarm.md),
``SetMode`` and ``MissionStart`` the autopilot's own commands. ``Send`` becomes an
``OutgoingMessage`` in the shard's outbox; the runners' events (faults, notices, restarts) travel in
the sample. Everything in and out is plain data.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from imflysim.autopilot import commands as ap
from imflysim.autopilot.interface import FLIGHT_MODES, CommandResult, FixedWingGuidance, OffboardSetpoint, Result
from imflysim.datalink.messages import Deliveries, Delivery, OutgoingMessage
from imflysim.frames import FrameChange, LocalFrame, euler_to_quat
from imflysim.physics.fdm import FIELD_INDEX
from imflysim.sensors.suite import SensorFrame
from imflysim.swarm.actions import (
    Actions,
    AttitudeSetpoint,
    GuidanceSetpoint,
    MissionStart,
    PositionSetpoint,
    SetMode,
    VelocitySetpoint,
)
from imflysim.swarm.observation import Detection, OnboardCommand, OwnState
from imflysim.swarm.runner import OnboardEvent, OnboardRunner, RunnerStats
from imflysim.swarm.setup import build_runner, onboard_setups

log = logging.getLogger(__name__)

_LAT, _LON, _ALT = FIELD_INDEX["lat_deg"], FIELD_INDEX["lon_deg"], FIELD_INDEX["alt_amsl_m"]
_VN, _VE, _VD = FIELD_INDEX["vel_n_mps"], FIELD_INDEX["vel_e_mps"], FIELD_INDEX["vel_d_mps"]
_ROLL, _PITCH, _YAW = FIELD_INDEX["roll_rad"], FIELD_INDEX["pitch_rad"], FIELD_INDEX["yaw_rad"]
_CAS = FIELD_INDEX["airspeed_mps"]

ACCEPTED = CommandResult(Result.ACCEPTED)


@dataclass(frozen=True)
class ToOnboard:
    """Boundary command: hand a ground command (``SetFormation``, ``Resume``) to the node's onboard computer.
    Result: ACCEPTED, or DENIED when the node runs no onboard algorithm."""

    command: OnboardCommand


@dataclass(frozen=True)
class RestartOnboard:
    """Boundary command: a fresh instance of the node's algorithm (after a fault). Result as :class:`ToOnboard`."""


@dataclass(frozen=True)
class HaltOnboard:
    """Boundary command: switch the node's onboard computer off for good (a node out of an engagement: it
    no longer steps, beacons or commands). Result as :class:`ToOnboard`."""


ONBOARD_BOUNDARY_COMMANDS = (ToOnboard, RestartOnboard, HaltOnboard)


@dataclass(frozen=True)
class OnboardStatus:
    """One runner's state for the snapshot (``GET /api/swarm/…``)."""

    node_index: int
    stats: RunnerStats


@dataclass(frozen=True)
class OnboardStep:
    """What a boundary's onboard step gives the shard."""

    commands: tuple[tuple[int, object], ...]
    """(shard row, autopilot command), in order."""
    outbox: tuple[OutgoingMessage, ...]
    events: tuple[tuple[int, OnboardEvent], ...]
    """(node index, event)."""


class ShardOnboard:
    """The runners of one shard's nodes (see the module docstring)."""

    def __init__(self, specs: Sequence, origin: tuple[float, float, float]):
        self.frame = LocalFrame(*origin)
        self.rows = [k for k, s in enumerate(specs) if s.onboard is not None]
        self.node_index = {k: int(specs[k].info.index) for k in self.rows}
        self.node_ids = {k: specs[k].info.node_id for k in self.rows}
        self._row_of_index = {i: k for k, i in self.node_index.items()}
        self.runners: dict[int, OnboardRunner] = {k: build_runner(specs[k].onboard) for k in self.rows}
        self._to_local: dict[int, tuple[tuple[float, ...], FrameChange]] = {}
        """Row → (local origin, the change from the common frame to it)."""
        self.time_s = 0.0
        """The latest boundary's simulated time."""
        self.halted: set[int] = set()
        """Rows whose onboard computer is off (:class:`HaltOnboard`)."""
        self._changed: set[int] = set(self.rows)
        """Rows whose statistics may have changed since the last ``statuses(changed_only=True)``."""

    def __len__(self) -> int:
        return len(self.rows)

    # -- ground commands (applied with the boundary's requests)
    def command(self, node_index: int, command) -> CommandResult:
        row = self._row_of_index.get(node_index)
        if row is None:
            return CommandResult(Result.DENIED, "the node runs no onboard algorithm")
        runner = self.runners[row]
        self._changed.add(row)
        match command:
            case ToOnboard(command=inner):
                runner.command(inner)
            case RestartOnboard() if row not in self.halted:
                runner.restart(self.time_s)
            case HaltOnboard():
                self.halted.add(row)
        return ACCEPTED

    # -- the boundary's step
    def step(
        self,
        time_s: float,
        states: np.ndarray,
        estimates,
        table,
        sensors,
        inbox: Deliveries | Sequence[Delivery] | None = None,
        detections: Mapping[int, tuple[Detection, ...]] | None = None,
    ) -> OnboardStep:
        """Step the due runners at ``time_s`` (see the module docstring); ``states`` are the shard's rows."""
        self.time_s = time_s
        if inbox is not None and len(inbox):
            self._deliver(inbox)
        due = [k for k in self.rows if k not in self.halted and self.runners[k].due(time_s)]
        if not due:
            return OnboardStep((), (), ())
        self._changed.update(due)
        own = self._own_states(due, time_s, states, estimates, table)
        sensor_rows = _sensor_rows(sensors)
        commands: list[tuple[int, object]] = []
        outbox: list[OutgoingMessage] = []
        events: list[tuple[int, OnboardEvent]] = []
        for k, state in zip(due, own):
            index = self.node_index[k]
            frame: SensorFrame | None = None
            srow = 0
            if k in sensor_rows:
                frame, srow = sensor_rows[k]
            seen = () if detections is None else detections.get(index, ())
            out = self.runners[k].step(time_s, state, seen, frame, srow)
            events.extend((index, e) for e in out.events)
            self._actions(k, state, out.actions, time_s, table, commands, outbox)
        return OnboardStep(tuple(commands), tuple(outbox), tuple(events))

    def statuses(self, changed_only: bool = False) -> tuple[OnboardStatus, ...]:
        """Each runner's statistics; with ``changed_only`` those of the runners whose statistics may have
        changed since the previous call with it (they stepped, were commanded or dropped deliveries): what
        the shard's sample carries (the coordinator keeps the latest of each)."""
        if changed_only:
            rows, self._changed = sorted(self._changed), set()
        else:
            rows = self.rows
        return tuple(OnboardStatus(self.node_index[k], self.runners[k].stats()) for k in rows)

    def _deliver(self, inbox) -> None:
        if isinstance(inbox, Deliveries):  # one sort for the whole inbox; each runner keeps its share as columns
            for index, rows in inbox.by_receiver():
                row = self._row_of_index.get(index)
                if row is not None and self.runners[row].deliver(rows):
                    self._changed.add(row)  # its inbox overflowed: its statistics changed
            return
        by_row: dict[int, list[Delivery]] = {}
        for d in inbox:
            row = next((k for k, node_id in self.node_ids.items() if node_id == d.receiver), None)
            if row is not None:
                by_row.setdefault(row, []).append(d)
        for row, items in by_row.items():
            self.runners[row].deliver(items)

    def _own_states(self, rows: list[int], time_s: float, states, estimates, table) -> list[OwnState]:
        r = np.array(rows, dtype=np.intp)
        truth = states[r]
        lat, lon, alt = truth[:, _LAT].copy(), truth[:, _LON].copy(), truth[:, _ALT].copy()
        vel = truth[:, [_VN, _VE, _VD]].copy()
        euler = truth[:, [_ROLL, _PITCH, _YAW]].copy()
        if estimates is not None:
            have = (np.asarray(estimates.kind)[r] > 0) & np.isfinite(np.asarray(estimates.lat_deg)[r])
            if have.any():
                lat[have] = np.asarray(estimates.lat_deg)[r][have]
                lon[have] = np.asarray(estimates.lon_deg)[r][have]
                alt[have] = np.asarray(estimates.alt_amsl_m)[r][have]
                vel[have] = np.asarray(estimates.vel_ned_mps)[r][have]
                euler[have] = np.asarray(estimates.euler_rad)[r][have]
        n, e, d = self.frame.ned(lat, lon, alt)
        n, e, d = np.atleast_1d(n), np.atleast_1d(e), np.atleast_1d(d)
        qw, qx, qy, qz = euler_to_quat(euler[:, 0], euler[:, 1], euler[:, 2])
        qw, qx, qy, qz = (np.atleast_1d(q) for q in (qw, qx, qy, qz))
        out = []
        for j, k in enumerate(rows):
            mode = armed = None
            in_air = True
            if table is not None and int(table.mode[k]) >= 0:
                mode = FLIGHT_MODES[int(table.mode[k])]
                armed = bool(table.armed[k])
                in_air = not bool(table.landed[k])
            out.append(
                OwnState(
                    time_s,
                    (float(n[j]), float(e[j]), float(d[j])),
                    (float(vel[j, 0]), float(vel[j, 1]), float(vel[j, 2])),
                    (float(qw[j]), float(qx[j]), float(qy[j]), float(qz[j])),
                    float(lat[j]),
                    float(lon[j]),
                    float(alt[j]),
                    float(truth[j, _CAS]),
                    mode,
                    bool(armed),
                    in_air,
                )
            )
        return out

    def _change_to_local(self, row: int, table) -> FrameChange | None:
        """The change from the common frame to the node's local frame (``None`` before it has one)."""
        if table is None:
            return None
        origin = tuple(table.local_origin[row, :3].tolist())
        if not all(math.isfinite(v) for v in origin):
            return None
        cached = self._to_local.get(row)
        if cached is None or cached[0] != origin:
            cached = (origin, self.frame.change_to(LocalFrame(*origin)))
            self._to_local[row] = cached
        return cached[1]

    def _actions(self, row: int, own: OwnState, actions: Actions, time_s: float, table, commands, outbox) -> None:
        sp = actions.setpoint
        if sp is not None:
            setpoint = self._offboard(row, sp, table)
            if setpoint is not None:
                commands.append((row, ap.Offboard(setpoint)))
        for c in actions.commands:
            match c:
                case SetMode(mode=mode):
                    commands.append((row, ap.SetMode(mode)))
                case MissionStart(first=first):
                    commands.append((row, ap.MissionStart(first)))
        node_id = self.node_ids[row]
        for m in actions.messages:
            outbox.append(OutgoingMessage(node_id, m.payload, time_s, m.kind, m.destination))

    def _offboard(self, row: int, sp, table) -> OffboardSetpoint | None:
        match sp:
            case PositionSetpoint(position_ned_m=p, velocity_ned_mps=v, yaw_rad=yaw):
                change = self._change_to_local(row, table)
                if change is None:
                    lat, lon, alt = self.frame.geodetic(*p)
                    return OffboardSetpoint(global_position=(float(lat), float(lon), float(alt)), yaw_rad=yaw)
                local = tuple(float(c) for c in change.apply(*p))
                vel = None if v is None else tuple(float(c) for c in change.rotate(*v))
                return OffboardSetpoint(position_ned_m=local, velocity_ned_mps=vel, yaw_rad=yaw)  # type: ignore[arg-type]
            case VelocitySetpoint(velocity_ned_mps=v, yaw_rad=yaw, yaw_rate_radps=rate):
                change = self._change_to_local(row, table)
                vel = v if change is None else tuple(float(c) for c in change.rotate(*v))
                return OffboardSetpoint(velocity_ned_mps=vel, yaw_rad=yaw, yaw_rate_radps=rate)  # type: ignore[arg-type]
            case AttitudeSetpoint(quat_wxyz=q, thrust=thrust):
                return OffboardSetpoint(attitude_wxyz=q, thrust=thrust)
            case GuidanceSetpoint(airspeed_mps=speed, course_rad=course, down_m=down):
                return OffboardSetpoint(guidance=FixedWingGuidance(speed, course, down))
        return None


def _sensor_rows(sensors) -> dict[int, tuple[SensorFrame, int]]:
    """Shard row → (its group's latest ``SensorFrame``, its row in it)."""
    if sensors is None:
        return {}
    out: dict[int, tuple[SensorFrame, int]] = {}
    for rows, frame in sensors.groups:
        for j, k in enumerate(np.asarray(rows).tolist()):
            out[int(k)] = (frame, j)
    return out


def attach_onboard(scenario, specs: list) -> list:
    """``specs`` with each node's ``onboard`` setup (``swarm/setup.py``) filled in."""
    types = {s.info.group: s.info.vehicle_type for s in specs}
    seeds = {s.info.node_id: s.seed for s in specs}
    setups = onboard_setups(scenario, types, seeds)
    if not setups:
        return specs
    return [dataclasses.replace(s, onboard=setups.get(s.info.node_id)) for s in specs]
