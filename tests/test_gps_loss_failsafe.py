"""PX4's position-loss failsafe, to the end: a vehicle flies into a GPS outage zone and comes down.

JSBSim flies each vehicle on its EKF (docs/autopilot.md, "GPS loss"). Inside the zone the fix is
gone; the EKF dead-reckons for EKF2_NOAID_TOUT (5 s), then the horizontal position is invalid
and PX4's commander falls back to Descend (reported as AUTO.LAND): a multicopter goes down level
at MPC_LAND_SPEED and disarms after landing; a fixed wing circles at FW_GPSF_R holding its
altitude for FW_GPSF_LT, then sinks at 0.5 m/s on the same bank.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from imflysim.autopilot.failsafe import FW_GPSF_SINK_MPS, POSITION_LOSS_TEXT
from imflysim.autopilot.interface import FlightMode, Result
from imflysim.mavlink import px4
from imflysim.sim.client import NodeClient
from imflysim.sim.simulation import Simulation
from scenario_factory import make_scenario


def _zone(north_m: float, radius_m: float) -> dict:
    return {"name": "jammer", "circle": {"center": {"north_m": north_m, "east_m": 0.0}, "radius_m": radius_m}}


class _Flight:
    """Steps a one-vehicle simulation and keeps what the tests look at, per step."""

    def __init__(self, group: dict, zones: list[dict]):
        self.sim = Simulation(make_scenario(groups=[group], environment={"gps_outage_zones": zones}))
        self.node = NodeClient(self.sim, 0)
        self.autopilots = self.sim.shards[0].fleet.groups[0]
        self.frame = self.autopilots.frame
        self.texts: list[tuple[float, int, str]] = []
        self.rows: list[dict] = []

    def step(self) -> dict:
        snap = self.sim.step()
        assert snap.status[0] == 0, snap.crash_reasons
        t = self.sim.time_s
        self.texts += [(t, e.severity, e.text) for e in self.node.drain_events() if e.kind == "statustext"]
        st = snap.states[0]
        north, east, down = (float(c) for c in self.frame.ned(st[0], st[1], st[2]))
        row = {
            "t": t,
            "north": north,
            "east": east,
            "alt": float(st[2]),
            "roll_deg": math.degrees(st[7]),
            "pitch_deg": math.degrees(st[8]),
            "mode": self.node.mode,
            "armed": self.node.armed,
            "landed": self.node.landed,
            "lost": bool(self.autopilots.nav_lost[0]),
        }
        self.rows.append(row)
        return row

    def first(self, text: str) -> float:
        return next(t for t, _, said in self.texts if text in said)


@pytest.mark.slow
def test_a_quadrotor_in_an_outage_zone_descends_level_lands_and_disarms():
    group = {
        "name": "q",
        "model": "imfly_quad",
        "camp": "red",
        "altitude_m": 0,
        "mission": {
            "items": [
                {"command": "takeoff", "alt_m": 15},
                {"command": "waypoint", "north_m": 200, "east_m": 0, "alt_m": 15},
                {"command": "land"},
            ]
        },
    }
    flight = _Flight(group, [_zone(200.0, 90.0)])
    land_speed = flight.autopilots.vehicles[0].params["MPC_LAND_SPEED"]
    while flight.sim.time_s < 150.0:
        row = flight.step()
        if row["mode"] is FlightMode.DESCEND and row["lost"] and flight.node.set_mode(FlightMode.HOLD).ok:
            pytest.fail("Hold was accepted without a horizontal position")
        if not row["armed"] and any(r["armed"] for r in flight.rows):
            break
    rows = flight.rows
    lost = [r for r in rows if r["lost"]]
    assert lost, "the vehicle never lost its horizontal position"
    # the failsafe is PX4's: Descend at once, announced, reported as AUTO.LAND
    descend = [r for r in rows if r["mode"] is FlightMode.DESCEND]
    assert descend and descend[0]["t"] == lost[0]["t"]
    assert any(sev == 2 and text == POSITION_LOSS_TEXT for _, sev, text in flight.texts)
    assert px4.split_custom_mode(px4.custom_mode(FlightMode.DESCEND)) == (px4.MAIN_AUTO, px4.SUB_LAND)
    assert px4.mode_from_px4(px4.MAIN_AUTO, px4.SUB_LAND) is FlightMode.LAND  # a GCS's AUTO.LAND stays Land
    # down level at MPC_LAND_SPEED (the steady part of the descent, 3 s after it began until 2 m above ground)
    t0 = descend[0]["t"]
    steady = [r for r in descend if r["t"] > t0 + 3.0 and r["alt"] > rows[0]["alt"] + 2.0]
    assert len(steady) > 100
    sink = -np.polyfit([r["t"] for r in steady], [r["alt"] for r in steady], 1)[0]
    assert abs(sink - land_speed) < 0.1 * land_speed, sink
    tilt = [math.hypot(r["roll_deg"], r["pitch_deg"]) for r in steady]
    assert np.median(tilt) < 2.0
    # it lands inside the zone (no position: no way out), says so, and disarms after COM_DISARM_LAND
    touchdown = flight.first("landing detected")
    disarmed = flight.first("landed: auto-disarm")
    delay = flight.autopilots.vehicles[0].params["COM_DISARM_LAND"]
    assert delay - 0.1 <= disarmed - touchdown <= delay + 0.2
    end = rows[-1]
    assert not end["armed"] and math.hypot(end["north"] - 200.0, end["east"]) < 90.0
    assert end["mode"] is FlightMode.MISSION  # disarmed, PX4 reports the user-intended mode again
    assert all(r["mode"] is FlightMode.DESCEND for r in rows if t0 <= r["t"] < disarmed - 0.1)


@pytest.mark.slow
def test_a_fixed_wing_in_an_outage_zone_circles_for_fw_gpsf_lt_then_sinks_at_half_a_metre_per_second():
    group = {
        "name": "w",
        "model": "imfly_fw",
        "camp": "red",
        "altitude_m": 60,
        "heading_deg": 0,
        "mission": {
            "items": [
                {"command": "waypoint", "north_m": 400, "east_m": 0, "alt_m": 60},
                {"command": "waypoint", "north_m": 1500, "east_m": 0, "alt_m": 60},
            ],
            "params": {"FW_GPSF_LT": 15, "FW_GPSF_R": 20},
        },
    }
    flight = _Flight(group, [_zone(1000.0, 700.0)])
    while flight.sim.time_s < 90.0:
        flight.step()
        if flight.texts and any("Start descending" in text for _, _, text in flight.texts):
            if flight.sim.time_s > flight.first("Start descending") + 25.0:
                break
    rows = flight.rows
    lost = [r for r in rows if r["lost"]]
    assert lost, "the vehicle never lost its horizontal position"
    t_lost = lost[0]["t"]
    assert any(text == POSITION_LOSS_TEXT for _, _, text in flight.texts)
    t_loiter = flight.first("Start loiter with fixed bank angle")
    t_descend = flight.first("Start descending")
    assert t_loiter == pytest.approx(t_lost, abs=0.05)
    assert t_descend - t_loiter == pytest.approx(15.0, abs=0.1)  # FW_GPSF_LT
    assert all(r["mode"] is FlightMode.DESCEND for r in rows if r["t"] >= t_lost)
    # the loiter: FW_GPSF_R's bank, the altitude held on the barometer
    loiter = [r for r in rows if t_lost + 4.0 < r["t"] < t_descend]
    assert np.median([r["roll_deg"] for r in loiter]) == pytest.approx(20.0, abs=2.0)
    assert np.ptp([r["alt"] for r in loiter]) < 5.0
    # the descent: the same bank, 0.5 m/s down
    down = [r for r in rows if r["t"] > t_descend + 5.0]
    assert len(down) > 300
    sink = -np.polyfit([r["t"] for r in down], [r["alt"] for r in down], 1)[0]
    assert sink == pytest.approx(FW_GPSF_SINK_MPS, abs=0.15)
    assert np.median([r["roll_deg"] for r in down]) == pytest.approx(20.0, abs=2.0)
    # circling: it stays about where it lost its position, well inside the zone
    assert all(math.hypot(r["north"] - 1000.0, r["east"]) < 700.0 for r in rows if r["t"] >= t_lost)


def test_descend_is_not_a_mode_a_ground_station_can_ask_for():
    sim = Simulation(make_scenario(groups=[{"name": "q", "model": "imfly_quad", "camp": "red", "altitude_m": 0}]))
    result = NodeClient(sim, 0).set_mode(FlightMode.DESCEND)
    assert result.result is Result.DENIED and "failsafe" in result.reason
