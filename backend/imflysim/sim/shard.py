"""A shard: a set of nodes stepped together.

It takes plain data (:class:`NodeSpec` lists, frame counts, the commands of a
snapshot boundary as :class:`~imflysim.sim.boundary.Request` lists) and returns plain
data (:class:`ShardSample`: states, the autopilot status table, the commands' replies,
the boundary's events), so the same class runs in this process, in a worker process
or in a Ray actor. :meth:`Shard.step` applies the boundary's commands first, then flies
the frames: a command is applied at a fixed frame count. The inner loop is the bare
``FGFDMExec.run`` of each active node; states are read only at sample time, and the
crash checks run on the whole shard at once:

- a non-finite state (the FDM diverged);
- ground contact while descending faster than the model's ``max_descent_mps``
  (an impact beyond the gear's limits);
- the centre of gravity below the terrain.

A crashed node is frozen: it is no longer stepped and keeps its last valid state.

With sensors (``sim/sensing.py``) the shard also reads each node's IMU truth after every
frame (six property reads a node) and, at each sample, steps the sensor models and gives
their inputs to the autopilots' estimators; the samples travel in the :class:`ShardSample`.

Nodes flown by real PX4 (``NodeSpec.px4``) make the shard step frame by frame: each
frame the shard steps the PX4 nodes PX4 does not hold, :class:`~imflysim.px4sim.lockstep.Px4Nodes`
sends them their sensor data, the shard steps its other nodes while PX4 computes, and waits
for every PX4's actuator controls before the next frame (docs/px4.md). A PX4 node whose
PX4 is lost is frozen with :attr:`NodeStatus.LOST`.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from itertools import chain

import numpy as np

from imflysim.autopilot.commands import no_autopilot_answer
from imflysim.autopilot.estimator import EstimatorKind
from imflysim.autopilot.fleet import EstimateTable, Fleet, supports
from imflysim.autopilot.group import Member
from imflysim.autopilot.interface import CommandResult, Result
from imflysim.autopilot.status import AutopilotTable
from imflysim.datalink.messages import Deliveries, OutgoingMessage
from imflysim.frames import LocalFrame
from imflysim.physics.environment import Environment
from imflysim.physics.fdm import AIR_FIELDS, FIELD_INDEX, IMU_WIDTH, STATE_FIELDS, STATE_SCALE
from imflysim.physics.terrain import Heightmap
from imflysim.px4sim.lockstep import Px4Node, Px4Nodes
from imflysim.sim.boundary import Freeze, NodeEvent, Reply, Request, SendMessage, SetActuators, SetRcChannels
from imflysim.sim.node import Node, NodeSpec, NodeStatus
from imflysim.sim.onboard import ONBOARD_BOUNDARY_COMMANDS, OnboardStatus, ShardOnboard
from imflysim.sim.sensing import SensorContext, SensorSample, ShardSensors

log = logging.getLogger(__name__)

_VD, _WOW, _AGL = FIELD_INDEX["vel_d_mps"], FIELD_INDEX["on_ground"], FIELD_INDEX["alt_agl_m"]
BELOW_TERRAIN_M = -1.0
"""A CG this far below the terrain means the FDM went through the ground."""
_BELOW_TERRAIN_FT = float(BELOW_TERRAIN_M / STATE_SCALE[_AGL])  # the same limit in the raw (JSBSim) unit
_WIDTH = len(STATE_FIELDS)
_READ_WIDTH = _WIDTH + IMU_WIDTH + len(AIR_FIELDS)
"""What :meth:`Shard.step`'s last sweep reads of a sensing node: its state row, IMU truth and air data."""
if IMU_WIDTH != 6:  # pragma: no cover - a table change that the sweeps' unpacking must follow
    raise ImportError(f"Shard.step's sweeps unpack six IMU getters a node; physics.fdm has {IMU_WIDTH}")


def _floats(values: Iterable[float], count: int) -> np.ndarray:
    """The ``count`` property reads ``values`` as a float64 array: ``np.fromiter`` with its length given costs
    ≈ 0.6× ``np.array`` of the list (which first discovers the list's shape and type; docs/benchmarks.md §9)."""
    return np.fromiter(values, np.float64, count)


@dataclass(frozen=True)
class ShardSample:
    """States of a shard's nodes after a step: ``states[k]`` is node ``indices[k]``."""

    indices: np.ndarray
    states: np.ndarray
    status: np.ndarray
    crash_reasons: dict[int, str]
    autopilot: AutopilotTable | None = None
    """Autopilot status rows (same order as ``indices``), when the shard flies autopilots."""
    replies: tuple[Reply, ...] = ()
    """The results of the boundary's commands."""
    events: tuple[NodeEvent, ...] = ()
    """What the autopilots reported since the previous sample, in order."""
    sensors: SensorSample | None = None
    """The sensor models' latest samples (group rows are shard rows), when the shard has sensors."""
    estimates: EstimateTable | None = None
    """The autopilots' estimates (same order as ``indices``)."""
    outbox: tuple[OutgoingMessage, ...] = ()
    """The data-link messages the shard's nodes sent since the previous sample, in send order."""
    onboard_events: tuple = ()
    """(node index, ``OnboardFault`` / ``OnboardNotice`` / ``OnboardRestarted``) of this boundary."""
    onboard: tuple[OnboardStatus, ...] = ()
    """The state and statistics of each onboard runner that stepped, was commanded or dropped deliveries at
    this boundary (every runner at the first step; the coordinator keeps each one's latest)."""


class Shard:
    def __init__(
        self,
        specs: list[NodeSpec],
        dt_s: float,
        origin: tuple[float, float, float] | None = None,
        outer_period_s: float | None = None,
        sensor_context: SensorContext | None = None,
        terrain: Heightmap | None = None,
    ):
        self.dt_s = dt_s
        self.terrain = terrain
        """The heightmap under the nodes (``None``: flat); each node's JSBSim terrain follows it per snapshot."""
        self._terrain_frame = LocalFrame(*origin) if terrain is not None and origin is not None else None
        self.time_s = 0.0
        self.frame = 0
        self.nodes = [Node(spec, dt_s) for spec in specs]
        self.indices = np.array([s.info.index for s in specs], dtype=np.int32)
        self._row_of = {int(index): k for k, index in enumerate(self.indices)}
        self._max_descent = np.array([n.model.max_descent_mps for n in self.nodes])
        self._states = np.array([n.fdm.read_raw() for n in self.nodes]).reshape(-1, len(STATE_FIELDS)) * STATE_SCALE
        self._status = np.zeros(len(self.nodes), dtype=np.int8)
        self._reasons: dict[int, str] = {}
        self._air: np.ndarray | None = None
        """The last air-data rows of every node (JSBSim units)."""
        self._pending_sensors: tuple[float, int, list | None, np.ndarray] | None = None
        """(start time, frames, IMU reads, the nodes read) of the frames just flown, for the next :meth:`sample`."""
        self.sensors: ShardSensors | None = None
        if sensor_context is not None and any(s.sensors is not None for s in specs):
            self.sensors = ShardSensors(specs, sensor_context)
        self._reads_imu = self.sensors is not None and self.sensors.reads_imu
        self._environments = [spec.environment for spec in specs]
        """Each node's environment (a weather change while running replaces them)."""
        self._gust_phase_s = np.array([e.gust_phase_s(s.seed) for e, s in zip(self._environments, specs)])
        self._pending_environment: Environment | None = None
        """A weather change to apply at the next step that flies frames (:meth:`step`'s ``environment``)."""
        self._wind_varies = any(e.varies for e in self._environments)
        self._outbox: list[OutgoingMessage] = []
        """Data-link messages sent since the last sample (they leave with it)."""
        self.inbox: Deliveries = Deliveries.empty()
        """The data-link messages delivered to this shard's nodes at the last boundary (receiver: node
        index); :meth:`deliveries_for` is one node's share."""
        self._refresh_active()
        px4 = [
            Px4Node(k, n.spec.info.node_id, n.spec.seed, n.model, n.fdm, n.spec.px4, dt_s)
            for k, n in enumerate(self.nodes)
            if n.spec.px4 is not None
        ]
        self.px4: Px4Nodes | None = Px4Nodes(px4) if px4 else None
        # the autopilots: every node whose model carries the IMFlySim inner loops
        members = [
            Member(
                k,
                n.spec.info.node_id,
                n.model,
                n.fdm,
                n.spec.initial.alt_agl_m > 0.5,
                n.spec.estimator if n.spec.sensors is not None else EstimatorKind.TRUTH,
                n.spec.sensors.gps.latency_s if n.spec.sensors is not None else 0.0,
            )
            for k, n in enumerate(self.nodes)
            if n.spec.autopilot and supports(n.fdm)
        ]
        self.fleet: Fleet | None = None
        self._sensor_sample: SensorSample | None = None
        if self.sensors is not None:
            self._sensor_sample = self.sensors.sample(0.0, self._states, self._read_air(), np.zeros((0, 0, 6)), [])
        self.onboard: ShardOnboard | None = None
        """The nodes' onboard algorithms (``sim/onboard.py``), when any node runs one."""
        if any(s.onboard is not None for s in specs):
            self.onboard = ShardOnboard(specs, origin or (specs[0].initial.lat_deg, specs[0].initial.lon_deg, 0.0))
        if members:
            ref = origin or (specs[0].initial.lat_deg, specs[0].initial.lon_deg, 0.0)
            self.fleet = Fleet(members, len(self.nodes), ref, outer_period_s or 4 * dt_s, terrain)
            self.fleet.update(
                self._states,
                self._status,
                0.0,
                0.0,
                None if self._sensor_sample is None else self._sensor_sample.inputs,
            )

    def _refresh_active(self) -> None:
        self._active = np.array([k for k, n in enumerate(self.nodes) if n.status is NodeStatus.ACTIVE], dtype=np.intp)
        self._all_active = self._active.size == len(self.nodes)
        self._runs = [self.nodes[k].fdm.run for k in self._active]
        self._runs_backward = self._runs[::-1]
        fdms = [self.nodes[k].fdm for k in self._active]
        # one flat list of property getters for the whole shard: a single comprehension per sample
        self._getters = [g for fdm in fdms for g in fdm.state_getters]
        self._imu_getters = [g for fdm in fdms for g in fdm.imu_getters] if self._reads_imu else []
        self._air_getters = [g for fdm in fdms for g in fdm.air_getters]
        # What the last sweep reads of each node right after its step, while it is in the CPU caches: its state
        # row and, when the shard senses, its IMU truth and air data too (``_READ_WIDTH`` values a node).
        # Read later, after the whole sweep, each node's memory has to come back from the caches' far end:
        # docs/benchmarks.md §9 ("Per-vehicle cost").
        if self._reads_imu:
            self._node_getters = [fdm.state_getters + fdm.imu_getters + fdm.air_getters for fdm in fdms]
            # the other sweeps read the IMU truth node by node too, as (run, its six getters) tuples that the sweep
            # unpacks and calls in one tuple display (a comprehension a node is a function frame of its own: the
            # display takes ≈ 0.6× its time; docs/benchmarks.md §9, "The shard's reads"); a backward sweep reads
            # each node's getters in reverse, so that its frame is the forward frame reversed (one ``list.reverse``)
            self._imu_sweep = [(fdm.run, *fdm.imu_getters) for fdm in fdms]
            self._imu_sweep_backward = [(fdm.run, *fdm.imu_getters[::-1]) for fdm in reversed(fdms)]
        else:
            self._node_getters = [fdm.state_getters for fdm in fdms]
            self._imu_sweep = self._imu_sweep_backward = []

    def _read_air(self, raw: np.ndarray | None = None, rows: np.ndarray | None = None) -> np.ndarray:
        """Air data and mass of every node (JSBSim units; crashed nodes keep their last values); ``raw``: the
        rows ``rows`` when :meth:`step` has read them already (the nodes active then)."""
        width = len(AIR_FIELDS)
        if raw is None or rows is None:
            getters = self._air_getters
            raw, rows = _floats([g() for g in getters], len(getters)).reshape(-1, width), self._active
        everyone = rows.size == len(self.nodes)
        if everyone or self._air is None:
            air = raw if everyone else np.zeros((len(self.nodes), width))
        else:
            air = self._air.copy()
        if not everyone:
            air[rows] = raw
        self._air = air
        return air

    def step(
        self,
        frames: int,
        requests: Sequence[Request] = (),
        inbox: Deliveries | None = None,
        detections: dict | None = None,
        environment: Environment | None = None,
        inbox_source: Callable[[], Deliveries | None] | None = None,
    ) -> ShardSample:
        """Take the data-link messages delivered to the nodes by the last boundary (``inbox``; ``None``:
        none), apply the boundary's ``requests`` (in order), advance every active node ``frames``
        physics steps, then sample. ``frames`` 0: apply and sample only (a paused simulation).
        After the frames the onboard algorithms that are due step (``sim/onboard.py``) with ``inbox``
        (data-link deliveries to the shard's nodes) and ``detections`` (node index → its detections).
        ``environment``: a weather change for every node, applied at this boundary (before the
        frames; with ``frames`` 0 it waits for the next step that flies). ``inbox_source``: the inbox
        comes later, from this call, made once the frames have flown, when the onboard step needs it (a
        worker's coordinator routes the data link while the frames fly: ``sim/hosting.py``); the step
        is the same as with that inbox given.

        Frames sweep the nodes backwards and forwards in turn, ending forwards: the node
        stepped last is stepped first in the next frame, while its memory is still in
        the CPU caches (a dozen JSBSim models just fill a core's L2; going round in one
        direction evicts each model just before it is needed again). Each node's reads
        come right after its step, while it is hot: its IMU truth in every sweep (when the
        shard senses), its state row (and air data) in the last. Nodes are independent
        within a frame, so the order changes no result.
        """
        if inbox is not None:
            self.inbox = inbox
        if environment is not None:
            self._pending_environment = environment
        replies = self._apply(requests) if requests else ()
        if frames < 1:
            if inbox_source is not None:
                self._late_inbox(inbox_source)
            return self.sample(replies=replies)
        pending, self._pending_environment = self._pending_environment, None
        if pending is not None:
            self._apply_environment(pending)
        if self.px4 is not None:
            sample = self._step_with_px4(frames, replies)
            return self._step_onboard(sample, self._late_inbox(inbox_source) if inbox_source else inbox, detections)
        forward, backward = self._runs, self._runs_backward
        imu: list[list[float]] | None = None
        if self._reads_imu:
            imu = []
            for j in range(frames - 1, 0, -1):
                frame: list[float] = []
                add = frame.extend
                for run, g0, g1, g2, g3, g4, g5 in self._imu_sweep_backward if j & 1 else self._imu_sweep:
                    run()
                    add((g0(), g1(), g2(), g3(), g4(), g5()))
                if j & 1:
                    frame.reverse()
                imu.append(frame)
        else:
            for j in range(frames - 1, 0, -1):
                for run in backward if j & 1 else forward:
                    run()
        raw: list[float] = []
        extend = raw.extend
        for run, getters in zip(forward, self._node_getters):
            run()
            extend([g() for g in getters])
        t0 = self.time_s
        self.time_s += frames * self.dt_s
        if self.sensors is not None:
            self._pending_sensors = (t0, frames, imu, self._active)
        self.frame += frames
        sample = self.sample(outer_dt_s=frames * self.dt_s, raw=raw, replies=replies)
        return self._step_onboard(sample, self._late_inbox(inbox_source) if inbox_source else inbox, detections)

    def _late_inbox(self, source: Callable[[], Deliveries | None]) -> Deliveries | None:
        """The inbox of a step whose inbox follows (:meth:`step`'s ``inbox_source``), kept as :attr:`inbox`."""
        inbox = source()
        if inbox is not None:
            self.inbox = inbox
        return inbox

    def _step_onboard(self, sample: ShardSample, inbox, detections) -> ShardSample:
        """Step the due onboard algorithms on ``sample``; apply their commands now; add their messages and events."""
        onboard = self.onboard
        if onboard is None:
            return sample
        out = onboard.step(
            self.time_s, self._states, sample.estimates, sample.autopilot, self._sensor_sample, inbox, detections
        )
        for row, command in out.commands:
            if self.fleet is None or self.nodes[row].status is not NodeStatus.ACTIVE:
                continue
            try:
                self.fleet.execute(row, command)
            except Exception:  # a bad setpoint from user code must not stop the shard
                log.exception("node %d: onboard %r failed", int(self.indices[row]), command)
        return dataclasses.replace(
            sample,
            outbox=sample.outbox + out.outbox,
            onboard_events=out.events,
            onboard=onboard.statuses(changed_only=True),
        )

    def _apply(self, requests: Sequence[Request]) -> tuple[Reply, ...]:
        """Apply each request to its node at this frame; a command that fails answers FAILED (the others
        and the shard go on)."""
        replies = []
        for request in requests:
            row = self._row_of[request.node_index]
            command = request.command
            try:
                match command:
                    case SetActuators(values=values):
                        self.set_actuators(row, values)
                        result = None
                    case SetRcChannels(channels=channels):
                        result = self._set_rc(row, channels)
                    case SendMessage():
                        self.send(row, command)
                        result = None
                    case Freeze(reason=reason):
                        self._mark_lost([(row, reason)], NodeStatus.OUT)
                        result = None
                    case _ if isinstance(command, ONBOARD_BOUNDARY_COMMANDS):
                        result = (
                            CommandResult(Result.DENIED, "the node runs no onboard algorithm")
                            if self.onboard is None
                            else self.onboard.command(request.node_index, command)
                        )
                    case _ if self.fleet is None:
                        result = no_autopilot_answer(command)
                    case _:
                        result = self.fleet.execute(row, command)
            except Exception as exc:  # a command's bug or bad value must not stop the shard
                log.exception("node %d: %r failed", request.node_index, command)
                result = CommandResult(Result.FAILED, f"{type(exc).__name__}: {exc}")
            replies.append(Reply(request.request_id, request.node_index, self.frame, result))
        return tuple(replies)

    # -- the data link ------------------------------------------------------------------
    def send(self, row: int, message: SendMessage) -> None:
        """Node ``row`` (of this shard) sends ``message`` now; it leaves with the next sample's outbox."""
        node_id = self.nodes[row].spec.info.node_id
        self._outbox.append(
            OutgoingMessage(
                node_id, bytes(message.payload), self.time_s, message.kind, message.destination, message.size_bytes
            )
        )

    def deliveries_for(self, row: int) -> Deliveries:
        """What node ``row`` (of this shard) received at the last boundary (sender, payload, send and
        receive time, RSSI, SNR): what its onboard algorithm reads."""
        return self.inbox.for_receiver(int(self.indices[row]))

    def _step_with_px4(self, frames: int, replies: tuple[Reply, ...]) -> ShardSample:
        """Frame by frame: step the PX4 nodes PX4 does not hold and send them their sensor data, step the other
        nodes while PX4 computes its answers, then wait for them (lockstep). The other nodes do not depend on
        the PX4 nodes within a frame, so the order changes no result; it only overlaps their physics with PX4."""
        px4 = self.px4
        imu: list[list[float]] | None = [] if self._reads_imu else None
        read = self._active

        def split() -> tuple[list[int], list]:
            """The active PX4 rows, and the other active nodes' steps."""
            rows = [int(k) for k in self._active if k in px4.rows]
            return rows, [self.nodes[k].fdm.run for k in self._active if k not in px4.rows]

        px4_rows, other_runs = split()
        for _ in range(frames):
            held = px4.before_frame()
            advanced = set()
            for k in px4_rows:
                if k not in held:
                    self.nodes[k].fdm.run()
                    advanced.add(k)
            waiting = px4.send_frame(advanced)
            for run in other_runs:
                run()
            if imu is not None:
                imu.append([g() for g in self._imu_getters])
            lost = px4.finish_frame(waiting, advanced)
            if lost:
                self._mark_lost(lost)
                imu = None  # the rows read changed: the sensors step once on the sample instead
                px4_rows, other_runs = split()
        t0 = self.time_s
        self.time_s += frames * self.dt_s
        if self.sensors is not None:
            self._pending_sensors = (t0, frames, imu, read)
        self.frame += frames
        return self.sample(outer_dt_s=frames * self.dt_s, replies=replies)

    def _mark_lost(self, lost: list[tuple[int, str]], how: NodeStatus = NodeStatus.LOST) -> None:
        status = self._status.copy()
        for k, reason in lost:
            self.nodes[k].crash(reason, how)
            status[k] = how
            self._reasons[int(self.indices[k])] = reason
        self._status = status
        self._refresh_active()

    def close(self) -> None:
        """Release what the nodes hold outside the process (PX4 links)."""
        if self.px4 is not None:
            self.px4.close()

    def sample(
        self, outer_dt_s: float | None = None, raw: list[float] | None = None, replies: tuple[Reply, ...] = ()
    ) -> ShardSample:
        """Read the active nodes' states, run the crash checks, return plain data.

        Arrays handed out are never written again (snapshots stay immutable). With
        ``outer_dt_s`` (from :meth:`step`) the autopilots' outer loops run on the sampled
        states before the sample is returned; ``raw`` is a state read :meth:`step` already
        made (the active nodes' rows, JSBSim units, concatenated).
        """
        active = self._active
        last_imu = last_air = None
        stride = _WIDTH
        if active.size:
            if raw is None:
                raw = [g() for g in self._getters]
            elif self._reads_imu:  # step's read: each node's state row, its last frame's IMU truth, its air data
                stride = _READ_WIDTH
            if stride == _WIDTH:
                rows = _floats(raw, len(raw)).reshape(active.size, _WIDTH)
                rows *= STATE_SCALE
            else:
                block = _floats(raw, len(raw)).reshape(active.size, _READ_WIDTH)
                rows = block[:, :_WIDTH] * STATE_SCALE
                last_imu, last_air = block[:, _WIDTH : _WIDTH + IMU_WIDTH], block[:, _WIDTH + IMU_WIDTH :]
            # the common case, checked on the raw values in plain Python (a dozen numpy
            # calls cost more than the reads here): all airborne and finite, above the
            # terrain — nobody can have crashed
            if (
                self._all_active
                and math.isfinite(sum(raw))  # (with step's IMU and air values too: a NaN there takes the long way)
                and max(raw[_WOW::stride]) < 0.5
                and min(raw[_AGL::stride]) >= _BELOW_TERRAIN_FT
            ):
                self._states = rows
            else:
                previous = self._states if self._all_active else self._states[active]
                descent = np.maximum(previous[:, _VD], rows[:, _VD])
                impact = (rows[:, _WOW] > 0.5) & (descent > self._max_descent[active])
                below = rows[:, _AGL] < BELOW_TERRAIN_M
                finite = np.isfinite(rows).all(axis=1)
                self._crash_checks(rows, finite, impact & finite, below & finite, descent)
        pending = self._pending_sensors
        if pending is not None and outer_dt_s is not None:
            self._pending_sensors = None
            t0, frames, imu, read = pending
            n = len(self.nodes)
            if imu is not None and last_imu is not None:  # step's frames: the last one came with the state rows
                imu_read = np.empty((frames, read.size, IMU_WIDTH))
                if frames > 1:
                    imu_read[:-1] = _floats(chain.from_iterable(imu), (frames - 1) * read.size * IMU_WIDTH).reshape(
                        frames - 1, read.size, IMU_WIDTH
                    )
                imu_read[-1] = last_imu
            elif imu is not None:
                imu_read = _floats(chain.from_iterable(imu), frames * read.size * IMU_WIDTH).reshape(
                    frames, read.size, IMU_WIDTH
                )
            if imu is None:
                imu_raw = np.zeros((0, n, IMU_WIDTH))
            elif read.size == n:
                imu_raw = imu_read
            else:
                imu_raw = np.zeros((frames, n, IMU_WIDTH))
                imu_raw[:, read] = imu_read
            times = [t0 + (j + 1) * self.dt_s for j in range(frames)] if imu is not None else []
            air = self._read_air(last_air, read)
            self._sensor_sample = self.sensors.sample(self.time_s, self._states, air, imu_raw, times)
        if outer_dt_s is not None:
            self._update_wind()
            self._update_terrain()
        table = estimates = None
        events: tuple[NodeEvent, ...] = ()
        if self.fleet is not None:
            if outer_dt_s is not None:
                self.fleet.update(
                    self._states,
                    self._status,
                    self.time_s,
                    outer_dt_s,
                    None if self._sensor_sample is None else self._sensor_sample.inputs,
                )
            table = self.fleet.table()
            estimates = self.fleet.estimate_table()
            drained = self.fleet.drain_events()
            if drained:
                indices = self.indices
                events = tuple(NodeEvent(int(indices[row]), ev) for row, ev in drained)
        outbox: tuple[OutgoingMessage, ...] = ()
        if self._outbox:
            outbox, self._outbox = tuple(self._outbox), []
        return ShardSample(
            self.indices,
            self._states,
            self._status,
            dict(self._reasons),
            table,
            replies=replies,
            events=events,
            sensors=self._sensor_sample,
            estimates=estimates,
            outbox=outbox,
        )

    # -- the wind ---------------------------------------------------------------------
    def _update_wind(self) -> None:
        """Set a height- or time-dependent wind into each node's atmosphere for the next snapshot period."""
        if not self._wind_varies:
            return
        agl = self._states[:, _AGL]
        for k in self._active.tolist():
            env = self._environments[k]
            if env.varies:
                wind = env.wind_ned_at(agl[k], self.time_s, self._gust_phase_s[k])
                self.nodes[k].fdm.set_wind_ned((float(wind[0]), float(wind[1]), float(wind[2])))

    def _update_terrain(self) -> None:
        """Put each node's JSBSim terrain at the heightmap's height under it for the next snapshot period."""
        if self.terrain is None or self._terrain_frame is None or not self._active.size:
            return
        st = self._states[self._active]
        n, e, _ = self._terrain_frame.ned(st[:, 0], st[:, 1], st[:, 2])
        heights = np.atleast_1d(self.terrain.elevation_m(n, e)).tolist()
        for k, h in zip(self._active.tolist(), heights):
            self.nodes[k].fdm.set_terrain_elevation(h)

    def _apply_environment(self, environment: Environment) -> None:
        self._environments = [environment] * len(self.nodes)
        self._wind_varies = environment.varies
        agl = self._states[:, _AGL]
        for k, node in enumerate(self.nodes):
            node.fdm.set_turbulence(environment)
            wind = environment.wind_ned_at(agl[k], self.time_s, self._gust_phase_s[k])
            node.fdm.set_wind_ned((float(wind[0]), float(wind[1]), float(wind[2])))

    def _crash_checks(self, rows, finite, impact, below, descent) -> None:
        active = self._active
        states = self._states.copy()
        keep = finite & ~below  # an impact keeps the state at impact; a divergence the last valid one
        states[active[keep]] = rows[keep]
        self._states = states
        bad = ~finite | impact | below
        if not bad.any():
            return
        status = self._status.copy()
        for j in np.nonzero(bad)[0]:
            k = int(active[j])
            if not finite[j]:
                reason = "flight dynamics diverged (non-finite state)"
            elif impact[j]:
                reason = f"ground impact at {descent[j]:.1f} m/s descent (limit {self._max_descent[k]:.1f} m/s)"
            else:
                reason = "went below the terrain"
            self.nodes[k].crash(reason)
            status[k] = NodeStatus.CRASHED
            self._reasons[int(self.indices[k])] = reason
        self._status = status
        self._refresh_active()

    def _set_rc(self, row: int, channels: tuple[int, ...]) -> CommandResult:
        node = self.px4.by_row.get(row) if self.px4 is not None else None
        if node is None:
            return CommandResult(Result.FAILED, "not flown by PX4: RC input goes to PX4 nodes (autopilot: px4)")
        try:
            node.set_rc(channels)
        except ValueError as exc:
            return CommandResult(Result.FAILED, str(exc))
        return CommandResult(Result.ACCEPTED)

    def set_actuators(self, local_index: int, values) -> None:
        """Command one node's actuators (PX4 output order); its autopilot stops driving them."""
        if self.fleet is not None:
            self.fleet.set_direct(local_index)
        self.nodes[local_index].fdm.set_actuators(values)
