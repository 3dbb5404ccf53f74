"""A MAVLink client for tests: its own UDP socket to one node port, free port blocks, mission helpers."""

from __future__ import annotations

import itertools
import os
import socket
import time

from pymavlink.dialects.v20 import common as mav

from imflysim.ports import port_block_free

_counter = itertools.count()


def free_offset() -> int:
    """A port offset whose whole block (3 nodes) is free now; distinct per process."""
    for _ in range(200):
        off = 10_000 + (((os.getpid() % 360) * 2 + next(_counter)) % 720) * 50
        if port_block_free(3, off):
            return off
    raise RuntimeError("no free port block")


class Client:
    """A MAVLink client on its own UDP socket, talking to one local port of a node."""

    def __init__(self, port: int, target: int = 1, bind_port: int = 0, sysid: int = 255, compid: int = 190):
        self.target = target
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:  # room for the streams of a flight flown without reading (HIGHRES_IMU alone is 50 datagrams/s)
            self.sock.setsockopt(socket.SOL_SOCKET, getattr(socket, "SO_RCVBUFFORCE", 33), 8 << 20)
        except OSError:
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 8 << 20)
        self.sock.bind(("127.0.0.1", bind_port))
        self.sock.settimeout(0.05)
        self.dest = ("127.0.0.1", port)
        self.mav = mav.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self.mav.robust_parsing = True
        self.inbox: list = []

    def send(self, msg) -> None:
        self.sock.sendto(msg.pack(self.mav), self.dest)
        self.mav.seq = (self.mav.seq + 1) % 256

    def raw(self, data: bytes) -> None:
        self.sock.sendto(data, self.dest)

    def _pull(self) -> None:
        try:
            data, _ = self.sock.recvfrom(65535)
        except (TimeoutError, BlockingIOError):
            return
        self.inbox.extend(self.mav.parse_buffer(data) or [])

    def wait(self, mtype: str | tuple, timeout: float = 3.0, cond=lambda m: True):
        types = (mtype,) if isinstance(mtype, str) else mtype
        deadline = time.monotonic() + timeout
        while True:
            for k, m in enumerate(self.inbox):
                if m.get_type() in types and cond(m):
                    del self.inbox[: k + 1]
                    return m
            if time.monotonic() > deadline:
                return None
            self._pull()

    def drain(self) -> None:
        """Drop what has queued up unread (a test that flew a while without reading: a full receive buffer
        would drop the next answer — the offboard link streams HIGHRES_IMU at 50 Hz, as PX4's onboard mode)."""
        self.sock.setblocking(False)
        try:
            while True:
                self.sock.recv(65535)
        except (BlockingIOError, OSError):
            pass
        finally:
            self.sock.settimeout(0.05)
        self.inbox = []

    def collect(self, seconds: float) -> list:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self._pull()
        out, self.inbox = self.inbox, []
        return out

    def command(self, cmd: int, *params: float, target: int | None = None, timeout: float = 3.0):
        p = list(params) + [0.0] * (7 - len(params))
        self.send(mav.MAVLink_command_long_message(self.target if target is None else target, 1, cmd, 0, *p))
        return self.wait("COMMAND_ACK", timeout, lambda m: m.command == cmd)

    def close(self) -> None:
        self.sock.close()


def mission_items(
    n: int, lat=47.0, lon=8.0, frame=mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, cmd=mav.MAV_CMD_NAV_WAYPOINT, target=1
):
    return [
        mav.MAVLink_mission_item_int_message(
            target,
            1,
            k,
            frame,
            cmd,
            0,
            1,
            0,
            5.0,
            0,
            float("nan"),
            int((lat + 0.001 * k) * 1e7),
            int(lon * 1e7),
            30.0 + k,
            0,
        )
        for k in range(n)
    ]


def upload_mission(c: Client, items, count=None, mission_type=0):
    c.send(mav.MAVLink_mission_count_message(c.target, 1, len(items) if count is None else count, mission_type))
    while True:
        m = c.wait(("MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"))
        if m is None or m.get_type() == "MISSION_ACK":
            return m
        c.send(items[m.seq])
