"""A real client library accepts the endpoint as a PX4 vehicle: MAVSDK (``mavsdk`` 4.x).

MAVSDK 4 is the native C++ library behind ctypes (no mavsdk_server process, nothing
downloaded). It listens like a PX4 SITL user does (``udpin://…:14540+offset``),
discovers system 1 from our heartbeats, and then drives the microservices through
its own plugins: Info (AUTOPILOT_VERSION), Telemetry, Param (bytewise ints), Action
(arm, takeoff, RTL: COMMAND_LONG/ACK), MissionRaw (upload/download/start).
"""

from __future__ import annotations

import math
import time

import pytest

from conftest import TINY_YAML
from imflysim.autopilot.interface import FlightMode
from imflysim.mavlink import MavlinkService
from imflysim.mavlink.testing import FakeAutopilot, FakeShard
from imflysim.sim.scenarios import parse_scenario
from imflysim.sim.simulation import Simulation
from mavlink_client import free_offset

mavsdk = pytest.importorskip("mavsdk")
from mavsdk import ComponentType, Configuration, Mavsdk  # noqa: E402
from mavsdk.plugins.action import Action  # noqa: E402
from mavsdk.plugins.info import Info  # noqa: E402
from mavsdk.plugins.mission_raw import MissionItem, MissionRaw  # noqa: E402
from mavsdk.plugins.param import Param  # noqa: E402
from mavsdk.plugins.telemetry import Telemetry  # noqa: E402


@pytest.fixture
def vehicle():
    sim = Simulation(parse_scenario(TINY_YAML, "tiny"))
    handles = [FakeAutopilot(n.vehicle_type) for n in sim.nodes]
    off = free_offset()
    svc = MavlinkService(FakeShard(sim, handles), port_offset=off).start()
    sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    try:
        assert int(sdk.add_any_connection(f"udpin://127.0.0.1:{svc.ports(0).offboard_remote}")) == 0
        system = sdk.first_autopilot(10.0)
        assert system is not None, "MAVSDK saw no autopilot"
        yield sim, svc, handles[0], system
    finally:
        sdk.destroy()
        svc.close()


def test_mavsdk_sees_a_px4_vehicle_and_flies_the_microservices(vehicle):
    sim, svc, h, system = vehicle
    assert system.get_system_id() == 1 and system.is_connected()
    version = Info(system).get_version()
    assert (version.flight_sw_major, version.flight_sw_minor) == (1, 15)

    tel = Telemetry(system)
    deadline = time.monotonic() + 5
    while (math.isnan(tel.position().latitude_deg) or tel.position().latitude_deg == 0) and time.monotonic() < deadline:
        time.sleep(0.05)  # MAVSDK reports NaN until the first GLOBAL_POSITION_INT
    st = sim.latest.node_state(0)
    pos = tel.position()
    assert pos.latitude_deg == pytest.approx(st["lat_deg"], abs=1e-6)
    assert pos.absolute_altitude_m == pytest.approx(st["alt_amsl_m"], abs=0.01)
    assert tel.home().absolute_altitude_m == pytest.approx(400.0, abs=0.01)
    assert tel.armed() is False

    param = Param(system)
    assert param.get_param_float("MPC_XY_CRUISE") == pytest.approx(5.0)
    assert param.get_param_int("COM_RC_IN_MODE") == 1  # PX4's bytewise int encoding
    param.set_param_int("COM_RC_IN_MODE", 2)
    assert h.param_get("COM_RC_IN_MODE").value == 2

    action = Action(system)
    action.arm()
    assert h.armed
    deadline = time.monotonic() + 5
    while not tel.armed() and time.monotonic() < deadline:
        time.sleep(0.05)
    assert tel.armed()  # HEARTBEAT's SAFETY_ARMED, as MAVSDK reads it

    mission = MissionRaw(system)
    items = [
        MissionItem(
            seq=k,
            frame=6,
            command=16,
            current=int(k == 0),
            autocontinue=1,
            param1=0.0,
            param2=5.0,
            param3=0.0,
            param4=math.nan,
            x=int((47.0 + 0.001 * k) * 1e7),
            y=80_000_000,
            z=30.0,
            mission_type=0,
        )
        for k in range(4)
    ]
    mission.upload_mission(items)
    assert [it.lat_deg for it in h.mission_items()] == pytest.approx([47.0, 47.001, 47.002, 47.003])
    down = mission.download_mission()
    assert [it.x for it in down] == [it.x for it in items]
    mission.start_mission()
    assert h.mode is FlightMode.MISSION
    action.return_to_launch()
    assert h.mode is FlightMode.RTL
    assert svc.stats()[0]["offboard"]["rx_malformed"] == 0


def test_mavsdk_reads_the_local_frames_origin(vehicle):
    """MAVSDK's Telemetry.get_gps_global_origin(): MAV_CMD_REQUEST_MESSAGE for GPS_GLOBAL_ORIGIN."""
    sim, svc, h, system = vehicle
    origin = Telemetry(system).get_gps_global_origin()
    frame = h.status().local_origin.frame  # the double's: its home
    assert (origin.latitude_deg, origin.longitude_deg) == pytest.approx((frame.lat_deg, frame.lon_deg), abs=1e-7)
    assert origin.altitude_m == pytest.approx(frame.alt_m, abs=1e-3)


def test_mavsdk_ftp_gets_answers_from_a_vehicle_without_files(vehicle, tmp_path):
    """MAVSDK's Ftp plugin: the root lists empty, a missing directory or file is FILE_DOES_NOT_EXIST,
    writing is FILE_PROTECTED — answers, where silence would end each call in TIMEOUT."""
    from mavsdk.plugins.ftp import Ftp, FtpError, FtpResult

    _, svc, _, system = vehicle
    ftp = Ftp(system)
    assert list(ftp.list_directory("/").entries or []) == []
    with pytest.raises(FtpError) as missing:
        ftp.list_directory("/fs/microsd/log")
    assert missing.value.result == FtpResult.FILE_DOES_NOT_EXIST
    with pytest.raises(FtpError) as mkdir:
        ftp.create_directory("/fs/microsd/new")
    assert mkdir.value.result == FtpResult.FILE_PROTECTED
    with pytest.raises(FtpError) as remove:
        ftp.remove_file("/etc/extras/component_general.json.xz")
    assert remove.value.result == FtpResult.FILE_DOES_NOT_EXIST
    assert svc.stats()[0]["offboard"]["rx_malformed"] == 0
