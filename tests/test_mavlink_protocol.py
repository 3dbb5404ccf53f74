"""Each MAVLink microservice over real UDP on loopback, against autopilot doubles.

The endpoint is driven with pymavlink as a client would; the autopilot behind it is
:class:`imflysim.mavlink.testing.FakeAutopilot` (state only), the snapshots come from
a real (unstepped) simulation of the tiny scenario. Rate checks count messages over a
window and accept broad ranges — no wall-clock hard thresholds.
"""

from __future__ import annotations

import os
import pickle
import socket
import struct
import time

import pytest
from pymavlink.dialects.v20 import common as mav

import wgs84
from conftest import TINY_YAML
from imflysim.autopilot.interface import Event, FlightMode, LocalOrigin
from imflysim.frames import LocalFrame
from imflysim.mavlink import MavlinkPortError, MavlinkService, node_ports, px4, telemetry
from imflysim.mavlink.testing import FakeAutopilot, FakeShard
from imflysim.sim.scenarios import parse_scenario
from imflysim.sim.simulation import Simulation
from mavlink_client import Client, free_offset, mission_items, upload_mission


@pytest.fixture(scope="module")
def sim():
    return Simulation(parse_scenario(TINY_YAML, "tiny"))


@pytest.fixture
def rig(sim):
    handles = [FakeAutopilot(n.vehicle_type) for n in sim.nodes]
    off = free_offset()
    svc = MavlinkService(
        FakeShard(sim, handles), port_offset=off, start_unix_s=sim.scenario.start_time.timestamp()
    ).start()
    clients: list[Client] = []

    def client(node: int = 0, link: str = "offboard", **kw) -> Client:
        p = svc.ports(node)
        port = {"offboard": p.offboard_local, "gcs": p.gcs_local, "console": p.console_local}[link]
        c = Client(port, target=p.system_id, **kw)
        clients.append(c)
        return c

    yield svc, handles, client
    for c in clients:
        c.close()
    svc.close()


# -- heartbeat and telemetry ----------------------------------------------------------------
def test_heartbeat_says_px4_with_type_mode_and_armed_flag(rig):
    svc, handles, client = rig
    c = client(2)  # node 2 is the quadrotor, nodes 0 and 1 fixed wings
    c.send(mav.MAVLink_heartbeat_message(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3))
    hb = c.wait("HEARTBEAT")
    assert hb.get_srcSystem() == 3 and hb.get_srcComponent() == 1
    assert hb.autopilot == mav.MAV_AUTOPILOT_PX4 and hb.type == mav.MAV_TYPE_QUADROTOR
    assert hb.custom_mode == (4 << 16) | (3 << 24)  # AUTO.LOITER
    assert hb.base_mode & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert not hb.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED
    assert hb.system_status == mav.MAV_STATE_STANDBY and hb.mavlink_version == 3
    assert hb.get_msgbuf()[0] == 0xFD  # MAVLink 2 on the wire
    handles[2].arm()
    hb = c.wait("HEARTBEAT", cond=lambda m: m.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED)
    assert hb is not None and hb.system_status == mav.MAV_STATE_ACTIVE
    fw = client(0)
    fw.send(mav.MAVLink_heartbeat_message(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3))
    assert fw.wait("HEARTBEAT").type == mav.MAV_TYPE_FIXED_WING


def test_one_gap_free_sequence_per_link_with_replies_among_the_streams(rig):
    """Telemetry comes from the streamer process, answers from the I/O thread; both leave
    through the streamer, one sequence per link, as from PX4 (a GCS counts gaps as loss)."""
    svc, _, client = rig
    c = client(1, link="gcs")
    c.send(mav.MAVLink_heartbeat_message(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3))
    assert c.wait("HEARTBEAT") is not None
    c.inbox.clear()
    for _ in range(3):
        c.send(mav.MAVLink_param_request_list_message(2, 1))
    msgs = [m for m in c.collect(2.0) if m.get_srcSystem() == 2 and m.get_srcComponent() == 1]
    types = {m.get_type() for m in msgs}
    assert "PARAM_VALUE" in types and "ATTITUDE" in types  # answers and streams interleaved
    seqs = [m.get_seq() for m in msgs]
    gaps = [(a, b) for a, b in zip(seqs, seqs[1:]) if (b - a) % 256 != 1]
    assert len(msgs) > 50 and not gaps


def test_gcs_link_streams_px4_normal_rates_to_a_listening_gcs(rig, sim):
    svc, _, _ = rig
    gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    gcs.bind(("127.0.0.1", svc.ports(0).gcs_remote))  # QGC listens on 14550 and never speaks first
    gcs.settimeout(0.05)
    parser = mav.MAVLink(None)
    counts: dict[tuple[int, str], int] = {}
    window = 3.0
    end = time.monotonic() + window
    try:
        while time.monotonic() < end:
            try:
                data, addr = gcs.recvfrom(65535)
            except TimeoutError:
                continue
            for m in parser.parse_buffer(data) or []:
                key = (m.get_srcSystem(), m.get_type())
                counts[key] = counts.get(key, 0) + 1
    finally:
        gcs.close()
    for sysid in (1, 2, 3):
        for name, hz in px4.NORMAL_RATES_HZ.items():
            if name in telemetry.SEND_ON_CHANGE:  # sent on change, checked at this rate (its own test)
                continue
            n = counts.get((sysid, name), 0)
            expected = hz * window
            assert 0.4 * expected - 1 <= n <= 1.6 * expected + 2, (sysid, name, n, expected)
        assert counts.get((sysid, "ATTITUDE_QUATERNION"), 0) == 0  # off in PX4's normal mode
    assert svc.stats()[0]["gcs"]["peer"] is None


def test_offboard_link_streams_onboard_set_once_a_client_talks(rig):
    svc, _, client = rig
    c = client(0)
    quiet = c.collect(1.2)
    assert {m.get_type() for m in quiet} <= {"HEARTBEAT"}  # nobody there yet: heartbeats only (if any)
    c.send(mav.MAVLink_heartbeat_message(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3))
    msgs = c.collect(2.0)
    names = {m.get_type() for m in msgs}
    assert {
        "ATTITUDE",
        "ATTITUDE_QUATERNION",
        "LOCAL_POSITION_NED",
        "GLOBAL_POSITION_INT",
        "SYSTEM_TIME",
        "ALTITUDE",
        "VFR_HUD",
        "SYS_STATUS",
    } <= names
    att = sum(m.get_type() == "ATTITUDE" for m in msgs)
    assert 40 <= att <= 320  # 100 Hz nominal over ~2 s
    assert svc.stats()[0]["offboard"]["peer"] == c.sock.getsockname()


def _heartbeat(c: Client) -> None:
    c.send(mav.MAVLink_heartbeat_message(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3))


@pytest.mark.parametrize("link", ["gcs", "offboard", "console"])
def test_a_link_latches_onto_its_first_client_and_a_second_sender_does_not_steal_it(rig, link):
    """PX4 (mavlink_receiver.cpp) latches a UDP link onto the first client that talks to it and keeps
    it: a second sender's messages are handled, but every answer and the stream stay with the first."""
    svc, _, client = rig
    first, second = client(1, link), client(1, link)
    _heartbeat(first)
    assert first.wait("GLOBAL_POSITION_INT", cond=lambda m: m.get_srcSystem() == 2) is not None
    for _ in range(5):  # the second client talks, and keeps talking
        _heartbeat(second)
        second.send(mav.MAVLink_param_request_read_message(2, 1, b"NAV_ACC_RAD", -1))
        time.sleep(0.05)
    _heartbeat(first)
    got = first.collect(1.0)
    assert sum(m.get_type() == "GLOBAL_POSITION_INT" for m in got) >= 2  # the stream stayed with the first
    assert sum(m.get_type() == "PARAM_VALUE" for m in got) >= 1  # the second's requests were handled ...
    assert second.collect(0.5) == []  # ... and answered to the first; nothing ever came to the second
    stats = svc.stats()[1][link]
    assert stats["peer"] == first.sock.getsockname() and stats["rx_other"] >= 10


def test_the_console_link_passes_to_a_new_console_once_the_old_one_fell_silent(sim, monkeypatch):
    """The server restarts a console that died, from new ports: its link gives a client that has been
    silent for CONSOLE_RELATCH_S up to the next one (the GCS and offboard links never do, as PX4)."""
    from imflysim.mavlink import service as mavlink_service

    monkeypatch.setattr(mavlink_service, "CONSOLE_RELATCH_S", 0.5)
    handles = [FakeAutopilot(n.vehicle_type) for n in sim.nodes]
    svc = MavlinkService(FakeShard(sim, handles), port_offset=free_offset()).start()
    p = svc.ports(0)
    old, new, gcs_a, gcs_b = (
        Client(port, target=1) for port in (p.console_local, p.console_local, p.gcs_local, p.gcs_local)
    )
    try:
        for c in (old, gcs_a):
            _heartbeat(c)
            assert c.wait("HEARTBEAT") is not None
        old.close()  # the console died
        gcs_a.close()  # so did the GCS
        time.sleep(0.7)
        for c in (new, gcs_b):
            _heartbeat(c)
        assert new.wait("HEARTBEAT", timeout=2.0) is not None  # the console link took the new console
        assert gcs_b.collect(1.0) == []  # the GCS link stays with its first client, as PX4's does
        assert svc.stats()[0]["console"]["peer"] == new.sock.getsockname()
    finally:
        for c in (new, gcs_b):
            c.close()
        svc.close()


def test_the_console_link_is_silent_until_a_client_talks(rig):
    svc, _, client = rig
    c = client(0, "console")
    assert c.collect(1.2) == []  # no default remote: nothing is sent before the console's first message
    _heartbeat(c)
    msgs = c.collect(2.5)
    names = {m.get_type() for m in msgs}
    assert names == set(px4.CONSOLE_RATES_HZ)  # what the console reads, at PX4's GCS rates
    assert not {"ATTITUDE", "LOCAL_POSITION_NED", "ALTITUDE"} & names  # it reads none of these
    gpi = sum(m.get_type() == "GLOBAL_POSITION_INT" for m in msgs)
    assert 0.4 * 5 * 2.5 <= gpi <= 1.6 * 5 * 2.5 + 2  # 5 Hz, as on the GCS link
    assert svc.link_status(0)["console_peer"] and not svc.link_status(0)["gcs_peer"]


def test_telemetry_content_matches_the_snapshot(rig, sim):
    svc, handles, client = rig
    c = client(2)
    c.send(mav.MAVLink_heartbeat_message(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3))
    snap = sim.latest
    st = snap.node_state(2)
    gpi = c.wait("GLOBAL_POSITION_INT")
    assert gpi.lat == pytest.approx(st["lat_deg"] * 1e7, abs=2) and gpi.lon == pytest.approx(st["lon_deg"] * 1e7, abs=2)
    assert gpi.alt == pytest.approx(st["alt_amsl_m"] * 1000, abs=2)
    assert gpi.relative_alt == pytest.approx((st["alt_amsl_m"] - 400.0) * 1000, abs=2)  # double's home at 400 m
    assert gpi.time_boot_ms == int(snap.time_s * 1000)
    att = c.wait("ATTITUDE")
    assert att.roll == pytest.approx(st["euler_rad"]["roll"], abs=1e-5)
    assert att.yaw == pytest.approx(st["euler_rad"]["yaw"], abs=1e-5)
    q = c.wait("ATTITUDE_QUATERNION")
    assert [q.q1, q.q2, q.q3, q.q4] == pytest.approx(st["quat_wxyz"], abs=1e-5)
    lp = c.wait("LOCAL_POSITION_NED")
    assert lp.vz == pytest.approx(st["vel_ned_mps"][2], abs=1e-4)
    bat = c.wait("BATTERY_STATUS", timeout=4)
    assert bat.battery_remaining == 87 and bat.voltages[0] == 16200
    home = c.wait("HOME_POSITION", timeout=4)
    assert home.latitude == 470000000 and home.altitude == 400000
    ess = c.wait("EXTENDED_SYS_STATE")
    assert ess.landed_state == mav.MAV_LANDED_STATE_ON_GROUND


def test_set_message_interval_and_request_message(rig):
    svc, _, client = rig
    c = client(1)
    ack = c.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_ATTITUDE, 200_000)  # 5 Hz
    assert ack.result == mav.MAV_RESULT_ACCEPTED
    ack = c.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, -1)  # off
    assert ack.result == mav.MAV_RESULT_ACCEPTED
    c.collect(0.3)
    msgs = c.collect(2.0)
    att = sum(m.get_type() == "ATTITUDE" for m in msgs)
    assert 4 <= att <= 16
    assert not any(m.get_type() == "GLOBAL_POSITION_INT" for m in msgs)
    ack = c.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, 9999, 100_000)
    assert ack.result == mav.MAV_RESULT_UNSUPPORTED
    ack = c.command(mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    assert ack.result == mav.MAV_RESULT_ACCEPTED
    ver = c.wait("AUTOPILOT_VERSION")
    caps = ver.capabilities
    for bit in (
        mav.MAV_PROTOCOL_CAPABILITY_MISSION_INT,
        mav.MAV_PROTOCOL_CAPABILITY_COMMAND_INT,
        mav.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE,
        mav.MAV_PROTOCOL_CAPABILITY_MAVLINK2,
        mav.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED,
        mav.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT,
        mav.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET,
    ):
        assert caps & bit
    assert not caps & (mav.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE | mav.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY)
    assert ver.flight_sw_version >> 24 == 1
    ack = c.command(mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1)
    assert ack.result == mav.MAV_RESULT_ACCEPTED and c.wait("AUTOPILOT_VERSION").uid == ver.uid
    ack = c.command(mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_HOME_POSITION)
    assert ack.result == mav.MAV_RESULT_ACCEPTED and c.wait("HOME_POSITION", timeout=1.0) is not None
    assert (
        c.command(mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_FILE_TRANSFER_PROTOCOL).result
        == mav.MAV_RESULT_UNSUPPORTED
    )


@pytest.mark.slow
def test_gps_global_origin_when_a_link_starts_on_change_and_on_request(rig, sim):
    """PX4's GPS_GLOBAL_ORIGIN stream: checked at 1 Hz, sent when a link starts streaming and
    when the origin moves; MAV_CMD_REQUEST_MESSAGE always gets it. LOCAL_POSITION_NED is
    about that origin (checked with an independent WGS-84 conversion)."""
    svc, handles, client = rig
    c = client(1)
    gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    gcs.bind(("127.0.0.1", svc.ports(1).gcs_remote))
    gcs.settimeout(0.05)
    gcs_parser = mav.MAVLink(None)

    def fields(m):
        return (m.latitude, m.longitude, m.altitude, m.time_usec)

    def origins(msgs):
        return [fields(m) for m in msgs if m.get_type() == "GPS_GLOBAL_ORIGIN"]

    def gcs_collect(seconds: float, until=None):
        out = []
        end = time.monotonic() + seconds
        while time.monotonic() < end and not (until and any(until(m) for m in out)):
            try:
                data, _ = gcs.recvfrom(65535)
            except TimeoutError:
                continue
            out.extend(m for m in gcs_parser.parse_buffer(data) or [] if m.get_srcSystem() == 2)
        return out

    def local_expected(origin):
        st = sim.latest.node_state(1)
        return wgs84.geodetic_to_ned(st["lat_deg"], st["lon_deg"], st["alt_amsl_m"], origin)

    try:
        c.send(mav.MAVLink_heartbeat_message(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3))
        first = c.wait("GPS_GLOBAL_ORIGIN", timeout=5)
        assert first is not None and fields(first) == (470000000, 80000000, 400000, 0)  # the double's home
        msgs = c.collect(2.5)
        assert origins(msgs) == []  # once per link, not at the 1 Hz it is checked at
        lp = [m for m in msgs if m.get_type() == "LOCAL_POSITION_NED"][-1]
        assert (lp.x, lp.y, lp.z) == pytest.approx(local_expected((47.0, 8.0, 400.0)), abs=1e-3)
        gcs_collect(0.5)
        moved = (470010000, 80020000, 410500, 12_500_000)
        handles[1].local_origin = LocalOrigin(LocalFrame(47.001, 8.002, 410.5), 12.5)
        m = c.wait("GPS_GLOBAL_ORIGIN", timeout=5)
        assert m is not None and fields(m) == moved  # sent again: the origin moved
        heard = gcs_collect(5.0, until=lambda m: m.get_type() == "GPS_GLOBAL_ORIGIN")
        assert origins(heard) == [moved]  # on the GCS link too
        msgs = c.collect(2.5)
        assert origins(msgs) == [] and origins(gcs_collect(0.5)) == []
        lp = [m for m in msgs if m.get_type() == "LOCAL_POSITION_NED"][-1]
        assert (lp.x, lp.y, lp.z) == pytest.approx(local_expected((47.001, 8.002, 410.5)), abs=1e-3)
        ack = c.command(mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN)
        assert ack.result == mav.MAV_RESULT_ACCEPTED
        m = c.wait("GPS_GLOBAL_ORIGIN", timeout=1.0)
        assert m is not None and fields(m) == moved
        handles[1].local_origin = None  # no local frame: no local position, no origin
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline:
            names = {m.get_type() for m in c.collect(1.0)}
            if "LOCAL_POSITION_NED" not in names:
                break
        assert "ATTITUDE" in names and not {"LOCAL_POSITION_NED", "GPS_GLOBAL_ORIGIN"} & names
    finally:
        gcs.close()


# -- parameters ------------------------------------------------------------------------------
def test_param_list_read_set_with_bytewise_ints_and_refusals(rig):
    svc, handles, client = rig
    c = client(0)
    c.send(mav.MAVLink_param_request_list_message(1, 1))
    got = {}
    while True:
        m = c.wait("PARAM_VALUE", timeout=2)
        if m is None:
            break
        got[m.param_id] = m
        if len(got) == m.param_count:
            break
    params = handles[0].param_list()
    assert set(got) == {p.name for p in params}
    assert {m.param_index for m in got.values()} == set(range(len(params)))
    assert all(m.param_count == len(params) for m in got.values())
    ci = got["COM_RC_IN_MODE"]
    assert ci.param_type == mav.MAV_PARAM_TYPE_INT32
    assert struct.unpack("<i", struct.pack("<f", ci.param_value))[0] == 1  # bytewise, PX4 style
    assert got["MPC_XY_CRUISE"].param_type == mav.MAV_PARAM_TYPE_REAL32 and got["MPC_XY_CRUISE"].param_value == 5.0

    c.send(mav.MAVLink_param_request_read_message(c.target, 1, b"NAV_ACC_RAD", -1))
    assert c.wait("PARAM_VALUE").param_value == 10.0
    c.send(mav.MAVLink_param_request_read_message(c.target, 1, b"", 1))
    assert c.wait("PARAM_VALUE").param_id == "MIS_TAKEOFF_ALT"

    c.send(mav.MAVLink_param_set_message(c.target, 1, b"MPC_XY_CRUISE", 12.5, mav.MAV_PARAM_TYPE_REAL32))
    echo = c.wait("PARAM_VALUE")
    assert echo.param_id == "MPC_XY_CRUISE" and echo.param_value == 12.5
    assert handles[0].param_get("MPC_XY_CRUISE").value == 12.5
    wire = struct.unpack("<f", struct.pack("<i", 3))[0]
    c.send(mav.MAVLink_param_set_message(c.target, 1, b"COM_RC_IN_MODE", wire, mav.MAV_PARAM_TYPE_INT32))
    echo = c.wait("PARAM_VALUE")
    assert struct.unpack("<i", struct.pack("<f", echo.param_value))[0] == 3
    assert handles[0].param_get("COM_RC_IN_MODE").value == 3

    # out of range: refused, the current value echoed, the reason in a STATUSTEXT
    c.send(mav.MAVLink_param_set_message(c.target, 1, b"MPC_XY_CRUISE", 99.0, mav.MAV_PARAM_TYPE_REAL32))
    echo = c.wait("PARAM_VALUE")
    assert echo.param_value == 12.5 and handles[0].param_get("MPC_XY_CRUISE").value == 12.5
    assert "outside" in c.wait("STATUSTEXT").text
    # unknown name: no PARAM_VALUE, a STATUSTEXT
    c.send(mav.MAVLink_param_set_message(c.target, 1, b"NO_SUCH_PARAM", 1.0, mav.MAV_PARAM_TYPE_REAL32))
    assert "unknown" in c.wait("STATUSTEXT").text
    assert c.wait("PARAM_VALUE", timeout=0.5) is None
    # a request for another system is not ours
    c.send(mav.MAVLink_param_request_read_message(7, 1, b"NAV_ACC_RAD", -1))
    assert c.wait("PARAM_VALUE", timeout=0.5) is None


# -- missions --------------------------------------------------------------------------------


def test_mission_upload_download_clear_and_set_current(rig):
    svc, handles, client = rig
    c = client(2)
    ack = upload_mission(c, mission_items(5, target=3))
    assert ack.type == mav.MAV_MISSION_ACCEPTED and ack.target_system == 255
    stored = handles[2].mission_items()
    assert len(stored) == 5 and stored[3].lat_deg == pytest.approx(47.003) and stored[3].alt_m == 33.0
    assert stored[0].frame == mav.MAV_FRAME_GLOBAL_RELATIVE_ALT

    c.send(mav.MAVLink_mission_request_list_message(c.target, 1, 0))
    count = c.wait("MISSION_COUNT")
    assert count.count == 5
    for k in range(5):
        c.send(mav.MAVLink_mission_request_int_message(c.target, 1, k, 0))
        it = c.wait("MISSION_ITEM_INT")
        assert it.seq == k and it.x == int((47.0 + 0.001 * k) * 1e7) and it.z == 30.0 + k
    c.send(mav.MAVLink_mission_request_message(c.target, 1, 2, 0))  # the float protocol too
    it = c.wait("MISSION_ITEM")
    assert it.x == pytest.approx(47.002) and it.command == mav.MAV_CMD_NAV_WAYPOINT
    c.send(mav.MAVLink_mission_request_int_message(c.target, 1, 9, 0))
    assert c.wait("MISSION_ACK").type == mav.MAV_MISSION_INVALID_SEQUENCE
    c.send(mav.MAVLink_mission_ack_message(c.target, 1, 0, 0))

    c.send(mav.MAVLink_mission_set_current_message(c.target, 1, 3))
    assert c.wait("MISSION_CURRENT", cond=lambda m: m.seq == 3) is not None
    assert c.command(mav.MAV_CMD_MISSION_START, 0, 0).result == mav.MAV_RESULT_ACCEPTED
    assert handles[2].mode is FlightMode.MISSION

    c.send(mav.MAVLink_mission_clear_all_message(c.target, 1, 0))
    assert c.wait("MISSION_ACK").type == mav.MAV_MISSION_ACCEPTED and handles[2].mission_items() == []
    assert c.command(mav.MAV_CMD_MISSION_START, 0, 0).result == mav.MAV_RESULT_DENIED  # nothing to fly


def test_mission_upload_with_float_items(rig):
    svc, handles, client = rig
    c = client(1)
    items = [
        mav.MAVLink_mission_item_message(
            c.target,
            1,
            k,
            mav.MAV_FRAME_GLOBAL_RELATIVE_ALT,
            mav.MAV_CMD_NAV_WAYPOINT,
            0,
            1,
            0,
            0,
            0,
            0,
            47.0 + 0.01 * k,
            8.0,
            50.0,
            0,
        )
        for k in range(3)
    ]
    c.send(mav.MAVLink_mission_count_message(c.target, 1, 3, 0))
    first = c.wait(("MISSION_REQUEST_INT", "MISSION_REQUEST"))
    c.send(items[first.seq])
    for _ in range(2):
        req = c.wait("MISSION_REQUEST")  # answered in kind after a float item
        c.send(items[req.seq])
    assert c.wait("MISSION_ACK").type == mav.MAV_MISSION_ACCEPTED
    assert handles[1].mission_items()[2].lat_deg == pytest.approx(47.02)


def test_bad_missions_are_refused_and_change_nothing(rig):
    svc, handles, client = rig
    c = client(0)
    assert upload_mission(c, mission_items(2)).type == mav.MAV_MISSION_ACCEPTED
    before = handles[0].mission_items()
    assert upload_mission(c, mission_items(3, frame=mav.MAV_FRAME_LOCAL_NED)).type == mav.MAV_MISSION_UNSUPPORTED_FRAME
    assert upload_mission(c, mission_items(3, cmd=mav.MAV_CMD_DO_SET_SERVO)).type == mav.MAV_MISSION_INVALID
    assert "Mission rejected" in c.wait("STATUSTEXT").text  # PX4's words
    c.send(mav.MAVLink_mission_count_message(c.target, 1, 5000, 0))
    assert c.wait("MISSION_ACK").type == mav.MAV_MISSION_NO_SPACE
    # out of sequence: ignored, as PX4 does (the item asked for is asked for again); then the client gives up
    items = mission_items(3)
    c.send(mav.MAVLink_mission_count_message(c.target, 1, 3, 0))
    assert c.wait("MISSION_REQUEST_INT").seq == 0
    c.send(items[2])
    again = c.wait(("MISSION_REQUEST_INT", "MISSION_ACK"))
    assert again.get_type() == "MISSION_REQUEST_INT" and again.seq == 0
    c.send(mav.MAVLink_mission_ack_message(c.target, 1, mav.MAV_MISSION_OPERATION_CANCELLED, 0))
    c.send(mav.MAVLink_param_request_read_message(c.target, 1, b"NAV_ACC_RAD", -1))  # answered after the cancel
    assert c.wait("PARAM_VALUE") is not None
    assert c.wait(("MISSION_REQUEST_INT", "MISSION_ACK"), timeout=1.2) is None  # the transfer is over (PX4)
    assert handles[0].mission_items() == before
    # fence and rally: unsupported, never silently dropped
    for mt in (mav.MAV_MISSION_TYPE_FENCE, mav.MAV_MISSION_TYPE_RALLY):
        c.send(mav.MAVLink_mission_count_message(c.target, 1, 4, mt))
        ack = c.wait("MISSION_ACK")
        assert ack.type == mav.MAV_MISSION_UNSUPPORTED and ack.mission_type == mt
        c.send(mav.MAVLink_mission_request_list_message(c.target, 1, mt))
        assert c.wait("MISSION_ACK").type == mav.MAV_MISSION_UNSUPPORTED
        c.send(mav.MAVLink_mission_clear_all_message(c.target, 1, mt))
        assert c.wait("MISSION_ACK").type == mav.MAV_MISSION_UNSUPPORTED
    assert handles[0].mission_items() == before


def test_partial_upload_is_retried_then_cancelled(rig):
    svc, handles, client = rig
    c = client(0)
    assert upload_mission(c, mission_items(2)).type == mav.MAV_MISSION_ACCEPTED
    items = mission_items(4)
    c.send(mav.MAVLink_mission_count_message(c.target, 1, 4, 0))
    assert c.wait("MISSION_REQUEST_INT").seq == 0
    c.send(items[0])
    seen = []
    ack = None
    deadline = time.monotonic() + 5 + 4
    while time.monotonic() < deadline:  # the client goes silent: requests for seq 1 repeat, then a cancel (after 5 s)
        m = c.wait(("MISSION_REQUEST_INT", "MISSION_ACK"), timeout=1.5)
        if m is None:
            continue
        if m.get_type() == "MISSION_ACK":
            ack = m
            break
        seen.append(m.seq)
    assert ack is not None and ack.type == mav.MAV_MISSION_OPERATION_CANCELLED
    assert seen and set(seen) == {1} and len(seen) >= 3
    assert len(handles[0].mission_items()) == 2  # the old mission stays


# -- commands --------------------------------------------------------------------------------
def test_commands_are_acked_with_the_autopilot_result(rig):
    svc, handles, client = rig
    c = client(2)
    h = handles[2]
    h.ready = False
    ack = c.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert ack.result == mav.MAV_RESULT_DENIED and ack.target_system == 255
    assert "not ready" in c.wait("STATUSTEXT").text
    assert c.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1, 21196).result == mav.MAV_RESULT_ACCEPTED
    assert h.calls[-1] == ("arm", True) and h.armed
    h.ready = True
    assert (
        c.command(mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, float("nan"), float("nan"), float("nan"), 420.0).result
        == mav.MAV_RESULT_ACCEPTED
    )
    assert h.calls[-1] == ("takeoff", pytest.approx(20.0))  # AMSL → above home
    assert c.command(mav.MAV_CMD_NAV_LAND).result == mav.MAV_RESULT_ACCEPTED and h.mode is FlightMode.LAND
    assert c.command(mav.MAV_CMD_NAV_RETURN_TO_LAUNCH).result == mav.MAV_RESULT_ACCEPTED and h.mode is FlightMode.RTL
    ack = c.command(mav.MAV_CMD_DO_SET_MODE, mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4, 3)
    assert ack.result == mav.MAV_RESULT_ACCEPTED and h.mode is FlightMode.HOLD
    ack = c.command(mav.MAV_CMD_DO_SET_MODE, mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 5)  # ACRO
    assert ack.result == mav.MAV_RESULT_UNSUPPORTED
    ack = c.command(mav.MAV_CMD_DO_SET_MODE, mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 1)  # MANUAL: the double denies
    assert ack.result == mav.MAV_RESULT_DENIED
    assert c.command(mav.MAV_CMD_DO_CHANGE_SPEED, 1, 7.5).result == mav.MAV_RESULT_ACCEPTED
    assert h.calls[-1] == ("change_speed", 7.5)
    assert (
        c.command(mav.MAV_CMD_DO_REPOSITION, -1, 1, 0, float("nan"), 47.01, 8.02, 450).result == mav.MAV_RESULT_ACCEPTED
    )
    assert h.calls[-1] == ("reposition", pytest.approx(47.01), pytest.approx(8.02), 450.0, None)
    c.send(
        mav.MAVLink_command_int_message(
            3,
            1,
            mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
            mav.MAV_CMD_DO_REPOSITION,
            0,
            0,
            6.0,
            1,
            0,
            float("nan"),
            470100000,
            80200000,
            30.0,
        )
    )
    assert c.wait("COMMAND_ACK", cond=lambda m: m.command == mav.MAV_CMD_DO_REPOSITION).result == 0
    assert h.calls[-1] == ("reposition", pytest.approx(47.01), pytest.approx(8.02), pytest.approx(430.0), 6.0)
    assert c.command(mav.MAV_CMD_DO_SET_ROI_LOCATION).result == mav.MAV_RESULT_UNSUPPORTED
    assert c.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 0).result == mav.MAV_RESULT_ACCEPTED and not h.armed
    # SET_MODE message (pymavlink's set_mode)
    c.send(mav.MAVLink_set_mode_message(3, mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, px4.custom_mode(FlightMode.RTL)))
    assert c.wait("COMMAND_ACK", cond=lambda m: m.command == mav.MAV_CMD_DO_SET_MODE).result == 0
    assert h.mode is FlightMode.RTL
    # a command for another system is not answered
    c.send(mav.MAVLink_command_long_message(9, 1, mav.MAV_CMD_NAV_LAND, 0, 0, 0, 0, 0, 0, 0, 0))
    assert c.wait("COMMAND_ACK", timeout=0.5) is None


# -- offboard --------------------------------------------------------------------------------
def test_offboard_setpoints_are_forwarded_and_offboard_needs_a_stream(rig):
    svc, handles, client = rig
    c = client(2)
    h = handles[2]
    ack = c.command(mav.MAV_CMD_DO_SET_MODE, mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 6)
    assert ack.result == mav.MAV_RESULT_DENIED  # no setpoint stream yet (PX4's rule, enforced by the autopilot)
    pos_only = 0b100111111000  # position and yaw
    c.send(
        mav.MAVLink_set_position_target_local_ned_message(
            0, 3, 1, mav.MAV_FRAME_LOCAL_NED, pos_only, 10, -5, -20, 0, 0, 0, 0, 0, 0, 1.5, 0
        )
    )
    vel_alt = 0b110111100011  # vx, vy and z
    c.send(
        mav.MAVLink_set_position_target_local_ned_message(
            0, 3, 1, mav.MAV_FRAME_LOCAL_NED, vel_alt, 0, 0, -15, 2, 1, 0, 0, 0, 0, 0, 0
        )
    )
    c.send(
        mav.MAVLink_set_position_target_global_int_message(
            0,
            3,
            1,
            mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
            pos_only,
            470010000,
            80020000,
            25.0,
            0,
            0,
            0,
            0,
            0,
            0,
            0.5,
            0,
        )
    )
    c.send(mav.MAVLink_set_attitude_target_message(0, 3, 1, 0b00000111, [1, 0, 0, 0], 0, 0, 0, 0.6))
    c.send(
        mav.MAVLink_set_position_target_local_ned_message(
            0, 3, 1, mav.MAV_FRAME_MISSION, pos_only, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0
        )
    )
    deadline = time.monotonic() + 3
    while len(h.setpoints) < 4 and time.monotonic() < deadline:
        time.sleep(0.02)
    s1, s2, s3, s4 = h.setpoints[:4]
    assert s1.position_ned_m == (10.0, -5.0, -20.0) and s1.yaw_rad == 1.5 and s1.velocity_ned_mps is None
    assert s1.yaw_rate_radps is None
    assert s2.velocity_ned_mps == (2.0, 1.0, 0.0) and s2.position_ned_m is None  # no NaN for the autopilot
    assert s3.global_position == (pytest.approx(47.001), pytest.approx(8.002), pytest.approx(425.0))
    assert s4.attitude_wxyz == (1.0, 0.0, 0.0, 0.0) and s4.thrust == pytest.approx(0.6) and s4.body_rates_radps is None
    assert c.command(mav.MAV_CMD_DO_SET_MODE, mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 6).result == 0
    assert h.mode is FlightMode.OFFBOARD
    hb = c.wait("HEARTBEAT", cond=lambda m: m.custom_mode == 6 << 16)
    assert hb is not None
    assert svc.stats()[2]["node"]["offboard_rejected"] == 1


# -- time ------------------------------------------------------------------------------------
def test_timesync_and_system_time_are_sim_time(rig, sim):
    svc, handles, client = rig
    c = client(0)
    c.send(mav.MAVLink_timesync_message(0, 123456789))
    ts = c.wait("TIMESYNC")
    assert ts.ts1 == 123456789 and ts.tc1 == int(round(sim.latest.time_s * 1e9))
    st = c.wait("SYSTEM_TIME")
    assert st.time_boot_ms == int(sim.latest.time_s * 1000)
    assert st.time_unix_usec == int(sim.scenario.start_time.timestamp() * 1e6) + int(sim.latest.time_s * 1e6)


# -- events ----------------------------------------------------------------------------------
def test_autopilot_events_become_mission_item_reached_and_statustext(rig):
    svc, handles, client = rig
    c = client(1)
    c.send(mav.MAVLink_heartbeat_message(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3))
    c.wait("HEARTBEAT")
    handles[1].emit(Event("mission_item_reached", seq=2))
    handles[1].emit(Event("statustext", severity=4, text="Battery low"))
    assert c.wait("MISSION_ITEM_REACHED").seq == 2
    st = c.wait("STATUSTEXT")
    assert st.text == "Battery low" and st.severity == 4 and st.id == 0  # id 0: the only chunk


def _texts(msgs) -> list[tuple[int, int, str]]:
    """(id, severity, text) of every STATUSTEXT text in ``msgs``, chunks joined as the MAVLink
    definition says: the chunks of one id in chunk_seq order, the last the one under 50 bytes."""
    out, parts = [], {}
    for m in msgs:
        if m.get_type() != "STATUSTEXT":
            continue
        if m.id == 0:
            out.append((0, m.severity, m.text))
            continue
        chunks = parts.setdefault(m.id, {})
        assert m.chunk_seq not in chunks, "a chunk twice"
        chunks[m.chunk_seq] = m.text
        if len(m.text) < 50:
            assert sorted(chunks) == list(range(len(chunks))), "a chunk missing"
            out.append((m.id, m.severity, "".join(chunks[k] for k in sorted(chunks))))
            del parts[m.id]
    return out + [(i, -1, "".join(ch[k] for k in sorted(ch))) for i, ch in parts.items()]


def test_a_long_statustext_goes_out_in_chunks_as_px4_sends_it(rig):
    """PX4 sends a text longer than STATUSTEXT's 50 bytes as chunks sharing an id (chunk_seq 0, 1, …),
    each full but the last; a client joins them. A text of exactly 100 bytes is two full chunks."""
    svc, handles, client = rig
    c = client(1)
    _heartbeat(c)
    c.wait("HEARTBEAT")
    long_text = "Preflight Fail: " + "".join(f"sensor {k} inconsistent; " for k in range(5))
    assert len(long_text) > 100
    hundred = "x" * 99 + "!"
    handles[1].emit(Event("statustext", severity=3, text=long_text))
    handles[1].emit(Event("statustext", severity=6, text=hundred))
    handles[1].emit(Event("statustext", severity=6, text="done"))
    msgs = []
    deadline = time.monotonic() + 3
    while sum(m.get_type() == "STATUSTEXT" and m.text == "done" for m in msgs) == 0 and time.monotonic() < deadline:
        msgs += c.collect(0.1)
    texts = _texts(msgs)
    ids = [i for i, _, _ in texts]
    assert [t for _, _, t in texts] == [long_text, "done", hundred]  # the 100-byte one has no short chunk
    assert texts[0][1] == 3 and ids[1] == 0 and ids[0] != 0 and ids[2] not in (0, ids[0])
    chunks = [m for m in msgs if m.get_type() == "STATUSTEXT" and m.id == ids[0]]
    assert [m.chunk_seq for m in chunks] == list(range(len(chunks))) and len(chunks) == len(long_text) // 50 + 1
    assert all(len(m.text) == 50 for m in chunks[:-1])


def test_a_refused_parameter_is_explained_whole_and_names_the_parameter_once():
    """The real parameter table's reasons begin with the name: the STATUSTEXT says it once, however long."""
    from console_stub import free_stub_endpoints

    svc, autopilots, _ = free_stub_endpoints(1)
    c = Client(svc.ports(0).offboard_local, target=1)
    try:
        for name, value in (("MPC_XY_VEL_MAX", 500.0), ("BAT1_N_CELLS", 2.5)):
            c.inbox.clear()
            c.send(mav.MAVLink_param_set_message(1, 1, name.encode(), value, mav.MAV_PARAM_TYPE_REAL32))
            assert c.wait("PARAM_VALUE") is not None
            msgs = c.collect(0.5)
            texts = [t for _, _, t in _texts(msgs)]
            reason = autopilots[0].params.check(name, value)
            assert reason.startswith(name)
            assert texts == [f"param {reason}"] and texts[0].count(name) == 1, texts
        assert len(texts[0]) > 50  # "param BAT1_N_CELLS is an integer parameter; 2.5 is not an integer"
    finally:
        c.close()
        svc.close()


# -- MAVLink FTP ------------------------------------------------------------------------------------
def _ftp(c: Client, opcode: int, data: bytes = b"", seq: int = 7, session: int = 3, offset: int = 0, size=None):
    payload = struct.pack("<HBBBBBBI", seq, session, opcode, len(data) if size is None else size, 0, 0, 0, offset)
    c.send(mav.MAVLink_file_transfer_protocol_message(0, c.target, 1, (payload + data).ljust(251, b"\0")))
    m = c.wait("FILE_TRANSFER_PROTOCOL", timeout=2.0)
    if m is None:
        return None
    reply = bytes(m.payload)
    r_seq, r_session, r_opcode, r_size, r_req, _, _, r_offset = struct.unpack_from("<HBBBBBBI", reply)
    assert (m.target_system, m.target_component) == (255, 190)  # to the sender
    assert r_seq == (seq + 1) % 65536 and r_req == opcode and r_session == session and r_offset == offset
    assert reply[12 + r_size :] == bytes(251 - 12 - r_size)
    return r_opcode, reply[12 : 12 + r_size]


def test_mavftp_requests_get_px4s_answers_for_an_empty_read_only_file_system(rig):
    """PX4's FTP server (mavlink_ftp.cpp) answers every request at once: the request's header with
    seq + 1 and req_opcode, ACK (128) or NAK (129) with the error in data[0]. Nothing exists here."""
    _, _, client = rig
    c = client(0)
    ack, nak = 128, 129
    assert _ftp(c, 3, b"/") == (nak, bytes([6]))  # ListDirectory of the root: empty, EOF
    assert _ftp(c, 3, b"") == (nak, bytes([6]))
    assert _ftp(c, 3, b"/fs/microsd/log\0") == (nak, bytes([10]))  # another directory: FileNotFound
    assert _ftp(c, 4, b"/etc/extras/component_general.json.xz") == (nak, bytes([10]))  # OpenFileRO
    assert _ftp(c, 4, b"@PARAM/param.pck", seq=65535) == (nak, bytes([10]))  # the sequence wraps
    for opcode in (8, 10, 12, 13, 14):  # remove file / directory, truncate, rename, CRC32
        assert _ftp(c, opcode, b"/x") == (nak, bytes([10])), opcode
    for opcode in (6, 9, 11):  # create file, create directory, open for writing: write protected
        assert _ftp(c, opcode, b"/x") == (nak, bytes([9])), opcode
    for opcode in (1, 5, 7, 15):  # terminate, read, write, burst read: no session is open
        assert _ftp(c, opcode, offset=512) == (nak, bytes([4])), opcode
    assert _ftp(c, 2) == (ack, b"") and _ftp(c, 0) == (ack, b"")  # reset sessions, none
    assert _ftp(c, 77) == (nak, bytes([7]))  # unknown command
    assert _ftp(c, 4, b"/x", size=240) == (nak, bytes([3]))  # more data than a payload holds
    assert _ftp(c, 4, b"/x", seq=9) == _ftp(c, 4, b"/x", seq=9)  # a repeated request, the same answer
    assert _ftp(c, nak, bytes([10])) is None  # a reply is not answered


@pytest.mark.slow
def test_mavftp_client_of_pymavlink_and_mavproxy_gets_answers_not_timeouts(rig):
    """pymavlink's MAVFTP (MAVProxy's ftp module): a listing of the root is empty, a missing file or
    directory is FileNotFound, each answered — a timeout would be RemoteReplyTimeout."""
    from pymavlink import mavutil
    from pymavlink.mavftp import MAVFTP, FtpError

    svc, _, _ = rig
    conn = mavutil.mavlink_connection(
        f"udpout:127.0.0.1:{svc.ports(1).offboard_local}", source_system=255, source_component=190
    )
    try:
        conn.mav.heartbeat_send(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        assert conn.wait_heartbeat(timeout=5) is not None
        ftp = MAVFTP(conn, target_system=2, target_component=1)
        listing = ftp.cmd_list(["/"])
        assert listing.error_code == FtpError.Success and listing.directory_listing == []
        assert ftp.cmd_list(["/fs/microsd/log"]).error_code == FtpError.FileNotFound
        ftp.cmd_get(["@PARAM/param.pck"])  # what MAVProxy tries before PARAM_REQUEST_LIST
        assert ftp.process_ftp_reply("OpenFileRO").error_code == FtpError.FileNotFound
    finally:
        conn.close()


# -- robustness and lifecycle -------------------------------------------------------------------
def test_malformed_packets_are_counted_and_dropped(rig):
    svc, handles, client = rig
    c = client(0)
    good = mav.MAVLink_command_long_message(1, 1, mav.MAV_CMD_NAV_LAND, 0, 0, 0, 0, 0, 0, 0, 0).pack(c.mav)
    bad_crc = good[:-2] + bytes([good[-2] ^ 0xFF, good[-1]])
    c.raw(bad_crc)
    c.raw(os.urandom(7) + b"\xfd\x09garbage" + os.urandom(40))
    c.raw(b"\x00" * 300)
    assert c.wait("COMMAND_ACK", timeout=0.5) is None
    assert c.command(mav.MAV_CMD_NAV_LAND).result == mav.MAV_RESULT_ACCEPTED  # the link still works
    off = svc.stats()[0]["offboard"]
    assert off["rx_malformed"] >= 2
    assert off["rx_messages"] >= 1


def test_a_silent_or_closed_client_stalls_nothing(rig, sim):
    svc, handles, client = rig
    # a client that asks for everything, then vanishes (socket closed: ICMP unreachable on every send)
    gone = client(0)
    for _ in range(10):
        gone.send(
            mav.MAVLink_command_long_message(
                1, 1, mav.MAV_CMD_SET_MESSAGE_INTERVAL, 0, mav.MAVLINK_MSG_ID_ATTITUDE, 1000, 0, 0, 0, 0, 0
            )
        )
    gone.send(mav.MAVLink_param_request_list_message(1, 1))
    gone.close()
    # a client that never reads (its receive buffer fills)
    deaf = client(1)
    deaf.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1024)
    deaf.send(
        mav.MAVLink_command_long_message(
            2, 1, mav.MAV_CMD_SET_MESSAGE_INTERVAL, 0, mav.MAVLINK_MSG_ID_ATTITUDE, 1000, 0, 0, 0, 0, 0
        )
    )
    t0 = time.perf_counter()
    for _ in range(30):
        sim.step()
    step_s = time.perf_counter() - t0
    live = client(2)
    assert live.command(mav.MAV_CMD_NAV_LAND).result == mav.MAV_RESULT_ACCEPTED
    assert step_s < 30.0  # the simulation just steps; nothing here waits on the network
    assert svc.loops > 0 and svc.handler_errors == 0


def test_ports_are_freed_on_close_and_busy_ports_are_named(sim):
    handles = [FakeAutopilot(n.vehicle_type) for n in sim.nodes]
    off = free_offset()
    svc = MavlinkService(FakeShard(sim, handles), port_offset=off).start()
    p = svc.ports(0)
    with pytest.raises(MavlinkPortError, match=f"127.0.0.1:{p.gcs_local}.*in use"):
        MavlinkService(FakeShard(sim, handles), port_offset=off).start()
    svc.close()
    for port in (p.gcs_local, p.offboard_local, p.console_local):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", port))  # free again
        s.close()
    again = MavlinkService(FakeShard(sim, handles), port_offset=off).start()
    again.close()


def test_rebind_swaps_autopilots_keeps_peers_and_resizes(sim):
    handles = [FakeAutopilot(n.vehicle_type) for n in sim.nodes]
    off = free_offset()
    svc = MavlinkService(FakeShard(sim, handles), port_offset=off).start()
    try:
        c = Client(svc.ports(0).offboard_local, target=1)
        assert c.command(mav.MAV_CMD_NAV_LAND).result == 0 and handles[0].mode is FlightMode.LAND
        fresh = [FakeAutopilot(n.vehicle_type) for n in sim.nodes[:2]]
        svc.rebind(FakeShard(sim, fresh))
        deadline = time.monotonic() + 2
        while len(svc.endpoints) != 2 and time.monotonic() < deadline:
            time.sleep(0.01)
        assert c.command(mav.MAV_CMD_NAV_RETURN_TO_LAUNCH).result == 0
        assert fresh[0].mode is FlightMode.RTL and handles[0].mode is FlightMode.LAND
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", svc.ports(2).offboard_local))  # node 2's ports were released
        s.close()
        svc.rebind(FakeShard(sim, [*fresh, FakeAutopilot()]))
        c2 = Client(svc.ports(2).offboard_local, target=3)
        assert c2.command(mav.MAV_CMD_NAV_LAND).result == 0
        c.close()
        c2.close()
    finally:
        svc.close()


def test_nodes_past_254_use_the_next_port_block():
    assert node_ports(0).gcs_remote == 14550 and node_ports(253).system_id == 254
    p = node_ports(254)
    assert p.system_id == 1 and p.gcs_remote == 15550 and p.offboard_local == 15580 and p.console_local == 16060
    assert node_ports(300, 7).offboard_remote == 14540 + 46 + 1000 + 7
    assert node_ports(5, 7).console_local == 15060 + 5 + 7


def test_console_ports_meet_no_other_port_of_any_node():
    """Four MAVLink networks (1,016 nodes): a console port is no other link's local or remote port."""
    ports = [node_ports(i) for i in range(4 * 254)]
    console = [p.console_local for p in ports]
    others = {q for p in ports for q in (p.gcs_local, p.offboard_local, p.offboard_remote, p.gcs_remote)}
    assert len(set(console)) == len(console) and not set(console) & others


def test_losing_the_streamer_process_leaves_the_simulation_flying(sim, caplog):
    handles = [FakeAutopilot(n.vehicle_type) for n in sim.nodes]
    off = free_offset()
    svc = MavlinkService(FakeShard(sim, handles), port_offset=off).start()
    p = svc.ports(0)
    svc._streamer.process.kill()
    svc._streamer.process.join(5)
    c = Client(p.offboard_local, target=1)
    c.command(mav.MAV_CMD_NAV_LAND, timeout=0.5)  # no answer can leave now; nothing may break
    frame = sim.frame
    for _ in range(5):
        sim.step()
    assert sim.frame > frame and handles[0].mode is FlightMode.LAND  # the command still reached the autopilot
    svc.close()
    c.close()
    assert any("streamer process lost" in r.getMessage() for r in caplog.records)
    for port in (p.gcs_local, p.offboard_local):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", port))
        s.close()


def test_the_streamer_reports_every_link_of_a_large_swarm():
    """1,000 nodes: 3,000 sockets (GCS, offboard and console links) handed over in chunks, every
    link's counters reported."""
    from console_stub import free_stub_endpoints

    svc, _, _ = free_stub_endpoints(1000)
    try:
        deadline = time.monotonic() + 10
        while len(svc._streamer.counters) < 3000 and time.monotonic() < deadline:
            time.sleep(0.1)
        assert len(svc._streamer.counters) == 3000
        assert set(svc.totals()) >= {"tx_messages", "tx_datagrams", "tx_dropped", "rx_datagrams"}
        assert svc._thread.is_alive() and not svc._streamer.closed
    finally:
        svc.close()


@pytest.mark.slow
def test_streamer_reports_fit_control_messages_and_never_wait():
    """Reports are split to fit a control message (an oversized one could not be read),
    and a report the parent has no room for is dropped rather than waited for."""
    from types import SimpleNamespace

    from imflysim.mavlink.link import LinkCounters
    from imflysim.mavlink.streamer import MAX_MESSAGE, _Streamer

    ours, theirs = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    try:
        streamer = _Streamer(ours, board=None, start_unix_s=0.0)
        streamer.links = {
            i: SimpleNamespace(counters=LinkCounters(tx_messages=i, tx_datagrams=i, tx_dropped=1))
            for i in range(10_000)
        }
        streamer.report(1.5)
        theirs.setblocking(False)
        got: dict = {}
        while True:
            try:
                data = theirs.recv(1 << 20)
            except BlockingIOError:
                break
            assert len(data) <= MAX_MESSAGE
            kind, counters, cpu = pickle.loads(data)
            assert kind == "report" and cpu == 1.5
            got.update(counters)
        assert len(got) == 10_000 and got[7] == (7, 7, 1, 0)
        for _ in range(200):  # nobody reads: the socket fills up, and report() still returns at once
            streamer.report(2.0)
    finally:
        ours.close()
        theirs.close()


def test_a_swarm_that_grows_on_rebind_streams_from_every_node(sim):
    """The snapshot board is sized for the nodes at start; a bigger scenario gets a bigger one."""
    handles = [FakeAutopilot(n.vehicle_type) for n in sim.nodes]
    off = free_offset()
    svc = MavlinkService(FakeShard(sim, handles[:1]), port_offset=off).start()  # a one-node scenario
    try:
        time.sleep(0.2)
        svc.rebind(FakeShard(sim, handles))
        deadline = time.monotonic() + 2
        while len(svc.endpoints) != 3 and time.monotonic() < deadline:
            time.sleep(0.01)
        c = Client(svc.ports(2).gcs_local, target=3)
        c.send(mav.MAVLink_heartbeat_message(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3))
        hb = c.wait("HEARTBEAT", cond=lambda m: m.get_srcSystem() == 3)
        att = c.wait("ATTITUDE", cond=lambda m: m.get_srcSystem() == 3)
        assert hb is not None and att is not None
        c.close()
        # and again after a scenario without node 2: its endpoint is new, not the old one's ghost
        svc.rebind(FakeShard(sim, handles[:2]))
        time.sleep(0.3)
        svc.rebind(FakeShard(sim, handles))
        c = Client(svc.ports(2).gcs_local, target=3)
        c.send(mav.MAVLink_heartbeat_message(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3))
        assert c.wait("ATTITUDE", cond=lambda m: m.get_srcSystem() == 3) is not None
        c.close()
    finally:
        svc.close()
