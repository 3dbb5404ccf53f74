"""A protocol peer that behaves as PX4's ``simulator_mavlink`` client does — for tests, CI and the launcher check.

It is no autopilot: it connects to the simulator over TCP (retrying every 0.5 ms, as
PX4 does), sends a HEARTBEAT and SET_MESSAGE_INTERVAL(HIL_STATE_QUATERNION, 5000 µs),
waits for HIL_SENSOR and answers each HIL_SENSOR with id 0 with one HIL_ACTUATOR_CONTROLS
(``mode`` 1 | 128 when armed, ``flags`` bit 0 = lockstep), computed only from what it
received before (so runs are reproducible). What it received is recorded
(:class:`PeerRecord`) for the tests to check: message counts and times, HIL_SENSOR
``fields_updated``, the order of arrival.

Policies: ``disarmed`` (zeros, not armed), ``hover`` (a quadrotor altitude hold on the
HIL_STATE_QUATERNION truth: equal motor commands around the hover command) and
``constant`` (fixed controls). Fault injection: stop answering after N sensor messages
(``stall_after``), send a bad answer at sensor N (``bad_answer_at``), answer without the
lockstep flag.

``python -m imflysim.px4sim.peer --port 4560 --policy hover`` runs it standalone (the
launcher test's stand-in for the ``px4`` executable uses it).
"""

from __future__ import annotations

import argparse
import math
import os
import select
import socket
import threading
import time
from collections import Counter
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import common as mav

CONNECT_RETRY_S = 0.0005
"""PX4 retries its TCP connect every 500 µs (SimulatorMavlink.cpp ``system_usleep(500)``)."""
STATE_INTERVAL_US = 5000
"""The HIL_STATE_QUATERNION interval PX4 asks for."""


@dataclass
class PeerRecord:
    """What the peer saw."""

    counts: Counter = field(default_factory=Counter)
    sensor_times_us: list[int] = field(default_factory=list)
    sensor_fields: list[int] = field(default_factory=list)
    gps_times_usec: list[int] = field(default_factory=list)
    gps_sensor_index: list[int] = field(default_factory=list)
    """For each HIL_GPS: how many HIL_SENSOR had arrived before it."""
    state_times_us: list[int] = field(default_factory=list)
    state_trace: list[tuple[int, int, int, tuple[float, ...]]] = field(default_factory=list)
    """(time_usec, alt mm, vz cm/s, attitude quaternion) of each HIL_STATE_QUATERNION."""
    system_times: list[tuple[int, int]] = field(default_factory=list)
    answers: int = 0
    connect_attempts: int = 0
    bad_data: int = 0
    last_state: object = None
    last_gps: object = None
    rc: list[tuple[int, tuple[int, ...], int]] = field(default_factory=list)
    """Every RC_CHANNELS: (time_boot_ms, the chancount channels, rssi), as PX4 publishes them to input_rc."""
    diff_pressures_pa: list[tuple[int, float]] = field(default_factory=list)
    """(time_usec, Pa) of each HIL_SENSOR with the DIFF_PRESS bit: ``diff_pressure`` × 100, as PX4 reads it (hPa)."""
    true_airspeeds_mps: list[tuple[int, float]] = field(default_factory=list)
    """(time_usec, m/s) of each HIL_STATE_QUATERNION's true airspeed (cm/s there)."""
    distances: list[tuple[int, object]] = field(default_factory=list)
    """(time_boot_ms, message) of each DISTANCE_SENSOR (PX4's ``publish_distance_topic``)."""


class Px4Peer:
    """A PX4 ``simulator_mavlink`` stand-in (run it in a thread with :meth:`start`, or :meth:`run`)."""

    def __init__(
        self,
        port: int,
        host: str = "127.0.0.1",
        policy: str = "hover",
        system_id: int = 1,
        target_alt_agl_m: float = 10.0,
        hover_command: float = 0.514,
        constant: tuple[float, ...] = (),
        lockstep: bool = True,
        stall_after: int | None = None,
        bad_answer_at: int | None = None,
        connect_timeout_s: float = 30.0,
    ):
        if policy not in ("disarmed", "hover", "constant"):
            raise ValueError(f"unknown policy {policy!r} (disarmed, hover, constant)")
        self.host, self.port, self.policy = host, port, policy
        self.target_alt_agl_m = target_alt_agl_m
        self.hover_command = hover_command
        self.constant = tuple(constant) + (0.0,) * (16 - len(constant))
        self.lockstep = lockstep
        self.stall_after = stall_after
        self.bad_answer_at = bad_answer_at
        self.connect_timeout_s = connect_timeout_s
        self.mav = mav.MAVLink(None, srcSystem=system_id, srcComponent=mav.MAV_COMP_ID_AUTOPILOT1)
        self.mav.robust_parsing = True
        self.record = PeerRecord()
        self.sock: socket.socket | None = None
        self.ground_alt_mm: int | None = None
        self.error: BaseException | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    # -- lifecycle -------------------------------------------------------------------
    def start(self) -> Px4Peer:
        self._thread = threading.Thread(
            target=self._catching, args=(self.run,), name=f"px4-peer-{self.port}", daemon=True
        )
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=10)
        if self.sock is not None:
            self.sock.close()
            self.sock = None

    def connect(self) -> None:
        """Connect as PX4 does: a new socket per attempt, every 0.5 ms, until the simulator listens."""
        deadline = time.monotonic() + self.connect_timeout_s
        while not self._stop.is_set():
            sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            self.record.connect_attempts += 1
            try:
                sock.connect((self.host, self.port))
            except OSError:
                sock.close()
                if time.monotonic() > deadline:
                    raise TimeoutError(
                        f"no simulator on TCP {self.host}:{self.port} after {self.connect_timeout_s} s"
                    ) from None
                time.sleep(CONNECT_RETRY_S)
                continue
            self.sock = sock
            return

    def run(self) -> None:
        """Connect over TCP as PX4 does, then serve the simulator."""
        self.connect()
        if self.sock is not None:
            self.serve(_SocketStream(self.sock))

    def run_on_fd(self, fd: int) -> None:
        """Serve the simulator over a file descriptor (HITL tests: a pseudo-terminal's master side)."""
        self.serve(_FdStream(fd))

    def start_on_fd(self, fd: int) -> Px4Peer:
        self._thread = threading.Thread(target=self._catching, args=(self.run_on_fd, fd), daemon=True)
        self._thread.start()
        return self

    def _catching(self, fn, *args) -> None:
        try:
            fn(*args)
        except BaseException as exc:
            self.error = exc

    def serve(self, stream) -> None:
        heartbeat = mav.MAVLink_heartbeat_message(mav.MAV_TYPE_QUADROTOR, mav.MAV_AUTOPILOT_PX4, 0, 0, 0, 3)
        request = mav.MAVLink_command_long_message(
            0,
            0,
            mav.MAV_CMD_SET_MESSAGE_INTERVAL,
            0,
            mav.MAVLINK_MSG_ID_HIL_STATE_QUATERNION,
            STATE_INTERVAL_US,
            0,
            0,
            0,
            0,
            0,
        )
        stream.send(heartbeat.pack(self.mav) + request.pack(self.mav))
        while not self._stop.is_set():
            data = stream.recv(0.2)
            if data is None:
                return
            out = b""
            for msg in self.mav.parse_buffer(data) or []:
                answer = self._handle(msg)
                if answer is not None:
                    out += answer
            if out and not stream.send(out):
                return

    # -- messages --------------------------------------------------------------------
    def _handle(self, msg) -> bytes | None:
        rec = self.record
        kind = msg.get_type()
        rec.counts[kind] += 1
        if kind == "BAD_DATA":
            rec.bad_data += 1
        elif kind == "HIL_GPS":
            rec.gps_times_usec.append(msg.time_usec)
            rec.gps_sensor_index.append(len(rec.sensor_times_us))
            rec.last_gps = msg
        elif kind == "HIL_STATE_QUATERNION":
            rec.state_times_us.append(msg.time_usec)
            rec.state_trace.append((msg.time_usec, msg.alt, msg.vz, tuple(msg.attitude_quaternion)))
            rec.true_airspeeds_mps.append((msg.time_usec, msg.true_airspeed / 100.0))
            rec.last_state = msg
            if self.ground_alt_mm is None:
                self.ground_alt_mm = msg.alt
        elif kind == "RC_CHANNELS":
            raw = tuple(getattr(msg, f"chan{k}_raw") for k in range(1, 19))
            rec.rc.append((msg.time_boot_ms, raw[: msg.chancount], msg.rssi))
        elif kind == "DISTANCE_SENSOR":
            rec.distances.append((msg.time_boot_ms, msg))
        elif kind == "SYSTEM_TIME":
            rec.system_times.append((msg.time_unix_usec, msg.time_boot_ms))
        elif kind == "HIL_SENSOR" and msg.id == 0:
            rec.sensor_times_us.append(msg.time_usec)
            rec.sensor_fields.append(msg.fields_updated)
            if msg.fields_updated & mav.HIL_SENSOR_UPDATED_DIFF_PRESSURE:
                rec.diff_pressures_pa.append((msg.time_usec, msg.diff_pressure * 100.0))
            n = len(rec.sensor_times_us)
            if self.stall_after is not None and n > self.stall_after:
                return None
            rec.answers += 1
            return self._answer(msg.time_usec, bad=self.bad_answer_at == n).pack(self.mav)
        return None

    def _answer(self, time_usec: int, bad: bool) -> mav.MAVLink_hil_actuator_controls_message:
        armed = self.policy != "disarmed"
        if self.policy == "constant":
            controls = list(self.constant)
        elif self.policy == "hover":
            controls = [self._hover()] * 4 + [0.0] * 12
        else:
            controls = [0.0] * 16
        if bad:
            controls = [math.nan] + [5.0] * 15
        mode = 1 | (mav.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0)
        return mav.MAVLink_hil_actuator_controls_message(time_usec, controls, mode, 1 if self.lockstep else 0)

    def _hover(self) -> float:
        state = self.record.last_state
        if state is None or self.ground_alt_mm is None:
            return self.hover_command
        alt_agl_m = (state.alt - self.ground_alt_mm) / 1000.0
        climb_mps = -state.vz / 100.0
        command = self.hover_command + 0.06 * (self.target_alt_agl_m - alt_agl_m) - 0.12 * climb_mps
        return min(max(command, 0.0), 1.0)


class _SocketStream:
    def __init__(self, sock: socket.socket):
        self.sock = sock
        sock.settimeout(0.2)

    def recv(self, _timeout_s: float) -> bytes | None:
        """Bytes (``b""`` when nothing came in time); ``None`` once the connection is gone."""
        try:
            data = self.sock.recv(65536)
        except TimeoutError:
            return b""
        except OSError:
            return None
        return data or None

    def send(self, data: bytes) -> bool:
        try:
            self.sock.sendall(data)
        except OSError:
            return False
        return True


class _FdStream:
    def __init__(self, fd: int):
        self.fd = fd

    def recv(self, timeout_s: float) -> bytes | None:
        readable, _, _ = select.select([self.fd], [], [], timeout_s)
        if not readable:
            return b""
        try:
            return os.read(self.fd, 65536) or None
        except OSError:
            return None

    def send(self, data: bytes) -> bool:
        try:
            while data:
                data = data[os.write(self.fd, data) :]
        except OSError:
            return False
        return True


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m imflysim.px4sim.peer", description=__doc__.splitlines()[0])
    p.add_argument("--host", default="127.0.0.1")
    p.add_argument("--port", type=int, required=True)
    p.add_argument("--policy", default="hover", choices=("disarmed", "hover", "constant"))
    p.add_argument("--system-id", type=int, default=1)
    p.add_argument("--target-alt", type=float, default=10.0, help="hover: altitude above the start (m)")
    args = p.parse_args(argv)
    peer = Px4Peer(args.port, args.host, args.policy, args.system_id, args.target_alt)
    try:
        peer.run()
    except KeyboardInterrupt:
        pass
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
