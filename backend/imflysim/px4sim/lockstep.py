"""Lockstep with PX4: a shard's PX4 nodes advance one physics step per PX4 answer.

The shard asks :class:`Px4Nodes` three times a frame. :meth:`Px4Nodes.before_frame` accepts
connections and says which PX4 nodes advance in this frame (a node whose PX4 has not
connected yet is held: it is not stepped and its clock does not run). After the
shard has stepped the PX4 nodes' physics, :meth:`Px4Nodes.send_frame` sends each connected PX4
node its sensor data for the new state (HIL_SENSOR; HIL_GPS, HIL_STATE_QUATERNION,
SYSTEM_TIME, DISTANCE_SENSOR and RC_CHANNELS when due); the shard steps its other nodes'
frame while PX4 computes; :meth:`Px4Nodes.finish_frame` waits until every
lockstepped PX4 has answered with HIL_ACTUATOR_CONTROLS, and sets the JSBSim actuators
from the answers through the airframe's mapping (``airframes.py``; :meth:`Px4Nodes.after_frame`
is the last two in one). The next physics step therefore only happens once PX4 has
answered the previous HIL_SENSOR, which is PX4's lockstep: PX4's clock is the node's own
simulated time (``time_usec`` of HIL_SENSOR), so a PX4 node runs at any speed factor
without drift and, fed the same answers, gives the same trajectory.

The first HIL_SENSOR of a connection is awaited for ``stall_report_s``: a peer that answers
at once is in lockstep from its first step (and deterministic from there). PX4 itself
boots first (its startup script waits for the first HIL_SENSOR), so until its first
answer the frames are not awaited, as in PX4's Gazebo and jMAVSim bridges. A
lockstepped node whose PX4 has not answered for ``stall_report_s`` of wall time is
reported (a log line, once per stall); after ``lost_timeout_s`` it is marked lost and the
rest of the swarm goes on without it.
"""

from __future__ import annotations

import logging
import select
import time
from dataclasses import dataclass, field
from datetime import datetime

from imflysim.physics.fdm import JSBSimFDM
from imflysim.physics.models import ModelSpec
from imflysim.physics.truth_reader import TruthReader
from imflysim.px4sim import messages as msgs
from imflysim.px4sim.airframes import ActuatorMapping, airframe
from imflysim.px4sim.link import LinkPhase, Px4Link
from imflysim.px4sim.serial_link import Px4SerialLink
from imflysim.schema.px4 import Px4Spec
from imflysim.schema.sensors import GpsOutageZone, SensorsSpec
from imflysim.sensors.suite import GroupSensors, SensorFrame

log = logging.getLogger(__name__)

SYSTEM_TIME_INTERVAL_US = 1_000_000
_CONNECTED = (LinkPhase.STARTING, LinkPhase.LOCKSTEP, LinkPhase.FREE_RUNNING)


@dataclass(frozen=True)
class Px4NodeSetup:
    """What a shard needs to run one node with PX4 in the loop (plain, picklable data)."""

    spec: Px4Spec
    sensors: SensorsSpec
    group: str
    tcp_port: int
    system_id: int
    start_time: datetime
    origin: tuple[float, float, float]
    outage_zones: tuple[GpsOutageZone, ...] = field(default_factory=tuple)


class Px4Node:
    """One PX4 node of a shard: its link, its sensors, its clock and its actuator mapping."""

    def __init__(
        self, row: int, node_id: str, seed: int, model: ModelSpec, fdm: JSBSimFDM, setup: Px4NodeSetup, dt_s: float
    ):
        self.row = row
        self.node_id = node_id
        self.setup = setup
        self.fdm = fdm
        frame = airframe(setup.spec.airframe, f"group {setup.group!r}")
        self.mapping: ActuatorMapping = frame.mapping_for(model, f"group {setup.group!r}")
        spec = setup.spec
        if spec.serial_port is not None:  # HITL
            self.link: Px4Link = Px4SerialLink(
                node_id, setup.system_id, spec.serial_port, spec.serial_baud, self.mapping.used_channels
            )
        else:
            self.link = Px4Link(node_id, setup.system_id, spec.bind_host, setup.tcp_port, self.mapping.used_channels)
        self.truth = TruthReader(fdm)
        self.sensors = GroupSensors(
            setup.sensors,
            [node_id],
            [seed],
            1.0 / dt_s,
            setup.start_time,
            setup.origin,
            setup.outage_zones,
            fixed_wing=model.type == "fixed_wing",
        )
        self.dt_s = dt_s
        self.frames = 0
        """Physics steps this node has taken since PX4 connected: its clock (``frames × dt``)."""
        self.next_state_us = 0
        self.next_system_time_us = 0
        self.first_sensor = True
        self.previous_frame: SensorFrame | None = None
        self._utc0_us = int(round(setup.start_time.timestamp() * 1e6))
        rc = setup.spec.rc
        self.rc_channels: tuple[int, ...] | None = tuple(rc.channels) if rc is not None else None
        """The RC transmitter's pulse widths (µs) sent as RC_CHANNELS; None: the group has no RC."""
        self._rc_interval_us = int(round(1e6 / rc.rate_hz)) if rc is not None else 0
        self._rc_rssi = rc.rssi if rc is not None else 255
        self.next_rc_us = 0

    def set_rc(self, channels: tuple[int, ...]) -> None:
        """Move the RC transmitter's sticks and switches: the next RC_CHANNELS carry ``channels`` (µs)."""
        if self.rc_channels is None:
            raise ValueError(
                f"node {self.node_id!r}: its group has no RC transmitter (add px4.rc with the channel count)"
            )
        if len(channels) != len(self.rc_channels):
            raise ValueError(
                f"node {self.node_id!r}: its transmitter has {len(self.rc_channels)} channels, got {len(channels)}"
            )
        self.rc_channels = tuple(int(v) for v in channels)

    @property
    def time_us(self) -> int:
        return int(round(self.frames * self.dt_s * 1e6))

    def sensor_messages(self) -> list:
        """The messages due for the node's current state (its clock already advanced).

        HIL_SENSOR goes last: PX4 advances its clock on it, so the GPS fix and the truth of the
        same instant are already there when it does."""
        t_us = self.time_us
        truth, ias = self.truth.read(t_us / 1e6)
        frame = self.sensors.step(truth)
        new = _new_samples(frame, self.previous_frame)
        self.previous_frame = frame
        out = []
        interval = self.link.state_interval_us
        if interval is not None and interval > 0 and t_us >= self.next_state_us:
            out.append(msgs.hil_state_quaternion(t_us, truth, 0, ias))
            self.next_state_us = max(self.next_state_us + interval, t_us - interval)
        if t_us >= self.next_system_time_us:
            out.append(msgs.system_time(self._utc0_us + t_us, t_us // 1000))
            self.next_system_time_us += SYSTEM_TIME_INTERVAL_US
        if self.rc_channels is not None and t_us >= self.next_rc_us:
            out.append(msgs.rc_channels(t_us // 1000, self.rc_channels, self._rc_rssi))
            self.next_rc_us = max(self.next_rc_us + self._rc_interval_us, t_us - self._rc_interval_us)
        distance = msgs.distance_sensor(t_us // 1000, new, 0, self.setup.sensors.rangefinder)
        if distance is not None:
            out.append(distance)
        gps = msgs.hil_gps(self._utc0_us + t_us, new, 0)
        if gps is not None:
            out.append(gps)
        out.append(msgs.hil_sensor(t_us, new, 0, self.first_sensor))
        self.first_sensor = False
        return out


def _new_samples(frame: SensorFrame, previous: SensorFrame | None) -> SensorFrame:
    """``frame`` with the samples that are not new left out: a model with nothing new returns its previous
    sample object again (whose ``fresh`` rows are those of when it was made)."""
    if previous is None:
        return frame

    def new(name: str):
        sample = getattr(frame, name)
        return None if sample is getattr(previous, name) else sample

    return SensorFrame(
        gps=new("gps"),
        imu=new("imu"),
        baro=new("baro"),
        mag=new("mag"),
        airspeed=new("airspeed"),
        rangefinder=new("rangefinder"),
    )


class Px4Nodes:
    """The PX4 nodes of one shard, kept in lockstep with their PX4 instances."""

    def __init__(self, nodes: list[Px4Node]):
        self.nodes = nodes
        self.by_row = {n.row: n for n in nodes}
        self.rows = frozenset(self.by_row)
        """The shard rows of the PX4 nodes."""
        self.opened = False
        self.stall_reports = 0

    def open(self) -> None:
        """Listen for every node's PX4 (at the first step, so a reset's old listeners are gone)."""
        opened = []
        try:
            for n in self.nodes:
                n.link.open()
                opened.append(n)
        except OSError:
            for n in opened:
                n.link.close()
            raise
        self.opened = True

    def close(self) -> None:
        for n in self.nodes:
            n.link.close()
        self.opened = False

    def before_frame(self) -> set[int]:
        """Accept waiting connections; the shard rows held this frame (PX4 not connected, or lost)."""
        if not self.opened:
            self.open()
        held = set()
        for n in self.nodes:
            if n.link.phase is LinkPhase.LISTENING:
                n.link.try_accept()
            if n.link.phase not in _CONNECTED:
                held.add(n.row)
        return held

    def after_frame(self, advanced: set[int]) -> list[tuple[int, str]]:
        """Send sensor data to the nodes that advanced, wait for the lockstepped ones' answers, set the
        actuators. Returns the ``(row, reason)`` of nodes lost in this frame."""
        return self.finish_frame(self.send_frame(advanced), advanced)

    def send_frame(self, advanced: set[int]) -> dict[int, tuple[Px4Node, int]]:
        """The first half of :meth:`after_frame`: send each connected node that advanced its sensor data for
        the new state. Returns the nodes whose answer this frame waits for (row → node, answers before).

        Between the halves PX4 computes its answer; the shard steps its other nodes meanwhile."""
        waiting: dict[int, tuple[Px4Node, int]] = {}
        for n in self.nodes:
            if n.row not in advanced or n.link.phase not in _CONNECTED:
                continue
            n.frames += 1
            answers = n.link.answers
            n.link.send(n.sensor_messages())
            n.link.sent_sensors += 1
            if n.link.phase is LinkPhase.LOCKSTEP or n.link.sent_sensors == 1:
                waiting[n.row] = (n, answers)
        return waiting

    def finish_frame(self, waiting: dict[int, tuple[Px4Node, int]], advanced: set[int]) -> list[tuple[int, str]]:
        """The second half of :meth:`after_frame`: wait for the answers :meth:`send_frame` awaits, set the
        actuators. Returns the ``(row, reason)`` of nodes lost in this frame."""
        self._drain_unawaited()
        self._await(waiting)
        lost = []
        for n in self.nodes:
            if n.link.phase is LinkPhase.LOST:
                if n.row in advanced or n.row in waiting:
                    lost.append((n.row, f"PX4 lost: {n.link.lost_reason}"))
                continue
            if n.link.latest is not None and n.link.phase in (LinkPhase.LOCKSTEP, LinkPhase.FREE_RUNNING):
                n.fdm.set_actuators(n.mapping.actuators(n.link.latest.controls))
        return lost

    def _drain_unawaited(self) -> None:
        """Read whatever the booting or free-running PX4s sent (never blocks)."""
        socks = {
            n.link.conn: n
            for n in self.nodes
            if n.link.conn is not None and n.link.phase in (LinkPhase.STARTING, LinkPhase.FREE_RUNNING)
        }
        while socks:
            readable, _, _ = select.select(list(socks), [], [], 0.0)
            if not readable:
                return
            for sock in readable:
                node = socks[sock]
                node.link.receive()
                if node.link.conn is None:
                    del socks[sock]

    def _await(self, waiting: dict[int, tuple[Px4Node, int]]) -> None:
        """Block until each waiting node has a new answer, or mark it lost after its timeout."""
        start = time.monotonic()
        reported: set[int] = set()
        while waiting:
            for row in [
                r
                for r, (n, before) in waiting.items()
                if n.link.answers > before or n.link.phase in (LinkPhase.LOST, LinkPhase.FREE_RUNNING)
            ]:
                del waiting[row]
            if not waiting:
                return
            now = time.monotonic()
            elapsed = now - start
            deadline = None
            for row, (n, _) in list(waiting.items()):
                spec = n.setup.spec
                if n.link.phase is LinkPhase.STARTING and elapsed >= spec.stall_report_s:
                    log.info(
                        "PX4 node %s: no answer to the first HIL_SENSOR within %g s: PX4 is booting; frames "
                        "are not awaited until its first answer",
                        n.node_id,
                        spec.stall_report_s,
                    )
                    del waiting[row]
                    continue
                if elapsed >= spec.lost_timeout_s:
                    n.link.lose(
                        f"no HIL_ACTUATOR_CONTROLS for {spec.lost_timeout_s:g} s (lockstep timeout) "
                        f"after HIL_SENSOR at t = {n.time_us / 1e6:.3f} s"
                    )
                    del waiting[row]
                    continue
                if elapsed >= spec.stall_report_s and row not in reported:
                    reported.add(row)
                    self.stall_reports += 1
                    log.warning(
                        "PX4 node %s (%s): no answer to HIL_SENSOR at t = %.3f s for %.2f s; "
                        "the swarm waits (lost after %g s)",
                        n.node_id,
                        n.link.where,
                        n.time_us / 1e6,
                        elapsed,
                        spec.lost_timeout_s,
                    )
                limit = spec.stall_report_s if row not in reported else spec.lost_timeout_s
                deadline = limit if deadline is None else min(deadline, limit)
            if not waiting:
                return
            socks = {n.link.conn: n for n, _ in waiting.values() if n.link.conn is not None}
            timeout = max(0.0, (deadline or 0.0) - elapsed)
            readable, _, _ = select.select(list(socks), [], [], timeout)
            for sock in readable:
                socks[sock].link.receive()
