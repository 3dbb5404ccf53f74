"""MAVLink reports what PX4 reports: sensor messages from the sensor models, navigation from the estimate.

A real simulation (EKF on the nodes' sensors) is flown until the estimates converge; its
snapshot is served over real UDP by the MAVLink service, read with pymavlink.
"""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import common as mav

from imflysim.mavlink import MavlinkService
from imflysim.sim.simulation import Simulation
from imflysim.sim.snapshot import SENSOR_INDEX as S
from mavlink_client import Client, free_offset
from scenario_factory import make_scenario


@pytest.fixture(scope="module")
def flown():
    groups = [
        {"name": "quad", "model": "imfly_quad", "camp": "red", "altitude_m": 30},
        {"name": "wing", "model": "imfly_fw", "camp": "red", "altitude_m": 120, "layout": {"center": {"east_m": 300}}},
    ]
    sim = Simulation(make_scenario(groups=groups))
    while not sim.latest.estimates.valid.all():
        assert sim.time_s < 15.0
        sim.step()
    return sim


@pytest.fixture
def link(flown):
    svc = MavlinkService(flown, port_offset=free_offset()).start()
    clients = []

    def client(node: int) -> Client:
        p = svc.ports(node)
        c = Client(p.offboard_local, target=p.system_id)
        c.send(mav.MAVLink_heartbeat_message(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3))
        clients.append(c)
        return c

    yield flown.latest, client
    for c in clients:
        c.close()
    svc.close()


def test_sensor_messages_carry_the_sensor_models_samples(link):
    snap, client = link
    c = client(0)
    row = snap.sensor_rows[0]
    gps = c.wait("GPS_RAW_INT", 5.0)
    assert gps.fix_type == mav.GPS_FIX_TYPE_3D_FIX and gps.satellites_visible == int(row[S["gps_satellites"]])
    assert gps.lat == int(row[S["gps_lat_deg"]] * 1e7) and gps.time_usec == int(row[S["gps_time_s"]] * 1e6)
    assert gps.lat != int(snap.states[0, 0] * 1e7)  # the receiver's fix, not the vehicle's position
    assert gps.eph == round(row[S["gps_hdop"]] * 100) and gps.h_acc == round(row[S["gps_eph_m"]] * 1000)
    imu = c.wait("HIGHRES_IMU", 5.0)
    assert imu.zacc == pytest.approx(row[S["imu_accel_z_mps2"]], abs=1e-5) and imu.zacc == pytest.approx(-9.8, abs=1.5)
    assert imu.xmag == pytest.approx(row[S["mag_x_gauss"]], abs=1e-6)
    assert imu.abs_pressure == pytest.approx(row[S["baro_pressure_pa"]] / 100.0, rel=1e-6)
    assert imu.pressure_alt == pytest.approx(row[S["baro_alt_m"]], abs=1e-3)
    assert imu.fields_updated & 0b1111111111 == 0b1111000000 | 0b111111  # accel, gyro, mag, baro; no pitot
    pressure = c.wait("SCALED_PRESSURE", 5.0)
    assert pressure.press_abs == pytest.approx(row[S["baro_pressure_pa"]] / 100.0, rel=1e-6)
    assert c.command(mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_SCALED_IMU).result == mav.MAV_RESULT_ACCEPTED
    scaled = c.wait("SCALED_IMU", 5.0)
    assert scaled.zacc == round(row[S["imu_accel_z_mps2"]] * 1000 / 9.80665)


def test_navigation_messages_carry_the_estimate_and_status_its_health(link):
    snap, client = link
    c = client(0)
    row = snap.sensor_rows[0]
    pos = c.wait("GLOBAL_POSITION_INT", 5.0)
    assert pos.lat == int(row[S["est_lat_deg"]] * 1e7) and pos.alt == int(row[S["est_alt_amsl_m"]] * 1000)
    att = c.wait("ATTITUDE", 5.0)
    assert att.yaw == pytest.approx(row[S["est_yaw_rad"]], abs=1e-6)
    status = c.wait("ESTIMATOR_STATUS", 5.0)
    assert status.flags & mav.ESTIMATOR_POS_HORIZ_ABS and status.flags & mav.ESTIMATOR_ATTITUDE
    assert status.pos_horiz_accuracy == pytest.approx(row[S["est_pos_h_std_m"]], rel=1e-5)
    sys = c.wait("SYS_STATUS", 5.0)
    for bit in (
        mav.MAV_SYS_STATUS_SENSOR_GPS,
        mav.MAV_SYS_STATUS_SENSOR_3D_MAG,
        mav.MAV_SYS_STATUS_AHRS,
        mav.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE,
    ):
        assert sys.onboard_control_sensors_present & bit and sys.onboard_control_sensors_health & bit
    assert not sys.onboard_control_sensors_present & mav.MAV_SYS_STATUS_SENSOR_DIFFERENTIAL_PRESSURE
    wing = client(1)
    sys = wing.wait("SYS_STATUS", 5.0)
    assert sys.onboard_control_sensors_present & mav.MAV_SYS_STATUS_SENSOR_DIFFERENTIAL_PRESSURE
    hud = wing.wait("VFR_HUD", 5.0)
    assert hud.airspeed == pytest.approx(snap.sensor_rows[1][S["airspeed_indicated_mps"]], abs=1e-4)
    assert math.isfinite(hud.airspeed)
