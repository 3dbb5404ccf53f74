"""The ground link under the MAVLink endpoints: real nodes, real UDP, the console and a plain ground station.

With the scenario's ground link modelled, every datagram between a node's endpoint and the
ground crosses the SiK radio model (``mavlink/ground.py``): in range they pass and the ground
radio reports RADIO_STATUS as SiK does (system 51, component 68); out of range nothing
passes, so the console loses its link as in the field and the autopilot, hearing no
ground-station HEARTBEAT for COM_DL_LOSS_T, takes NAV_DLL_ACT; back in range the link returns.
"""

from __future__ import annotations

import socket
import time

import pytest
from pymavlink.dialects.v20 import common as mav

from console_stub import real_swarm
from imflysim.autopilot.interface import FlightMode
from imflysim.console import ConsoleService, NodeSpec
from imflysim.ports import node_ports
from scenario_factory import make_scenario

RANGE_M = 600.0


def _scenario(mission_north_m: float, params: dict | None = None):
    """One fixed wing at the ground station, flying its mission north (the station's radio reaches RANGE_M)."""
    return make_scenario(
        groups=[
            {
                "name": "scout",
                "count": 1,
                "model": "imfly_fw",
                "camp": "red",
                "altitude_m": 100,
                "estimator": "truth",
                "mission": {
                    "items": [  # PX4 refuses a first waypoint past 900 m: legs of at most 800 m
                        {"command": "waypoint", "north_m": min(800.0 * k, mission_north_m), "east_m": 0, "alt_m": 100}
                        for k in range(1, int(-(-mission_north_m // 800)) + 1)
                    ]
                    + [{"command": "waypoint", "north_m": mission_north_m, "east_m": 300, "alt_m": 100}],
                    "params": params or {},
                },
            }
        ],
        datalink={
            "ground_link": {"radio": {"preset": "sik_915", "max_range_m": RANGE_M}},
            "ground_stations": [{"name": "gcs", "position": {"north_m": 0, "east_m": 0}}],
        },
    )


def _gcs_socket(offset: int) -> socket.socket:
    """What QGroundControl would be: listening on the node's GCS remote port (14550 + offset)."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", node_ports(0, offset).gcs_remote))
    sock.settimeout(0.2)
    return sock


def _messages(sock: socket.socket, seconds: float) -> list:
    parser = mav.MAVLink(None)
    parser.robust_parsing = True
    out: list = []
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        try:
            data, _ = sock.recvfrom(65536)
        except TimeoutError:
            continue
        out += [m for m in (parser.parse_buffer(data) or []) if m.get_type() != "BAD_DATA"]
    return out


def test_in_range_every_link_works_and_the_ground_radio_reports_radio_status():
    scenario = _scenario(200.0)
    runner, service, offset = real_swarm(scenario)
    gcs = _gcs_socket(offset)
    console = ConsoleService(port_offset=offset)
    try:
        console.sync_nodes([NodeSpec("scout", 0, "red", "scout")])
        assert console.wait_connected(timeout_s=10) == []
        got = _messages(gcs, 2.5)
        vehicle = [m for m in got if m.get_srcSystem() == 1]
        radio = [m for m in got if m.get_type() == "RADIO_STATUS"]
        assert any(m.get_type() == "HEARTBEAT" for m in vehicle)
        assert radio and all((m.get_srcSystem(), m.get_srcComponent()) == (51, 68) for m in radio)
        # SiK's register: 1.9 × (dBm + 127); a 20 dBm SiK pair 100–300 m apart hears each other far above the noise
        last = radio[-1]
        assert last.rssi > last.noise + 40 and last.remrssi > last.remnoise + 40
        assert service.ground_modelled
        rows = {(r["src"], r["dst"]): r for r in service.ground_link_rows()}
        assert rows[("gcs", "scout")]["delivered"] > 0  # the console's heartbeats, up
    finally:
        console.close()
        gcs.close()
        service.close()
        runner.close()


def test_the_ground_radios_txbuf_is_its_real_fill_while_the_ground_station_sends_a_burst():
    """The ground radio's queue is the MAVLink service's (its UP gate); the streamer sends RADIO_STATUS. Before, the
    streamer's copy of that queue stayed empty: ``txbuf`` read 100 % (all free) whatever was waiting."""
    scenario = _scenario(200.0)
    runner, service, offset = real_swarm(scenario)
    gcs = _gcs_socket(offset)
    try:
        ports = node_ports(0, offset)
        heartbeat = mav.MAVLink_heartbeat_message(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3)
        datagram = heartbeat.pack(mav.MAVLink(None, srcSystem=255, srcComponent=190)) * 8  # ≈ 170 bytes
        quiet = [m.txbuf for m in _messages(gcs, 2.5) if m.get_type() == "RADIO_STATUS"]
        assert quiet and min(quiet) >= 90  # a ground station that sends little: the buffer is free
        busy = []
        end = time.monotonic() + 4.0
        while time.monotonic() < end:
            for _ in range(12):  # ≈ 2 kB every 50 ms of wall time: 5× what a 64 kbps SiK pair carries (at 2×, a
                # full-suite run read 54 % free at best: the queue's fill depends on how the sim keeps up)
                gcs.sendto(datagram, ("127.0.0.1", ports.gcs_local))
            busy += [m.txbuf for m in _messages(gcs, 0.05) if m.get_type() == "RADIO_STATUS"]
        # the queue the ground radio really holds (the old code read 100 % free whatever waited); under the burst it
        # reads about half free at the gate's queue limit (54 and 45 % seen), less between its drops
        assert busy and min(busy) < 75, busy
    finally:
        gcs.close()
        service.close()
        runner.close()


def _wait(predicate, timeout_s: float, what: str) -> None:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if predicate():
            return
        time.sleep(0.1)
    raise AssertionError(f"timed out waiting for {what}")


@pytest.mark.slow
def test_out_of_ground_range_the_console_loses_the_link_px4_returns_and_the_link_comes_back():
    scenario = _scenario(3000.0, {"NAV_DLL_ACT": 2, "COM_DL_LOSS_T": 5})
    runner, service, offset = real_swarm(scenario, speed=4.0)
    console = ConsoleService(port_offset=offset)
    try:
        console.sync_nodes([NodeSpec("scout", 0, "red", "scout")])
        assert console.wait_connected(timeout_s=10) == []

        def state() -> str:
            return console.nodes(["scout"])[0].link.state

        def distance_m() -> float:
            ned = runner.latest.ned_m[0]
            return float((ned[0] ** 2 + ned[1] ** 2) ** 0.5)

        modes: list[FlightMode] = []

        def mode() -> FlightMode:
            m = runner.latest.autopilot_status(0).mode
            if not modes or modes[-1] is not m:
                modes.append(m)
            return m

        # the autopilot's loss (COM_DL_LOSS_T, simulated) can come before the console's (3 s of wall time)
        _wait(lambda: mode() is not None and state() == "lost", 90, "the console to lose the link")
        assert distance_m() > RANGE_M * 0.9, "the link went only once the node was out of range"
        _wait(lambda: mode() is FlightMode.RTL, 30, "NAV_DLL_ACT 2: Return")
        assert modes[-3:] == [FlightMode.MISSION, FlightMode.HOLD, FlightMode.RTL], modes  # COM_FAIL_ACT_T: Hold first
        lost_at = runner.latest.time_s
        _wait(lambda: state() == "connected", 120, "the link to come back")
        assert distance_m() < RANGE_M * 1.1 and runner.latest.time_s > lost_at
        assert console.nodes(["scout"])[0].telemetry.mode == "rtl"  # read over MAVLink again
        rows = {(r["src"], r["dst"]): r for r in service.ground_link_rows()}
        assert rows[("scout", "gcs")]["dropped"].get("range", 0) > 0 or service.totals()["tx_radio_dropped"] > 0
    finally:
        console.close()
        service.close()
        runner.close()


@pytest.mark.slow
def test_out_of_ground_range_with_the_mission_exception_bit_the_node_flies_its_mission_on():
    """COM_DLL_EXCEPT bit 0 (Mission): PX4 takes no data-link-loss action in a mission; it flies on out of contact."""
    scenario = _scenario(3000.0, {"NAV_DLL_ACT": 2, "COM_DL_LOSS_T": 5, "COM_DLL_EXCEPT": 1})
    runner, service, offset = real_swarm(scenario, speed=4.0)
    console = ConsoleService(port_offset=offset)
    try:
        console.sync_nodes([NodeSpec("scout", 0, "red", "scout")])
        assert console.wait_connected(timeout_s=10) == []
        _wait(lambda: console.nodes(["scout"])[0].link.state == "lost", 90, "the console to lose the link")
        lost_at = runner.latest.time_s
        item_at_loss = runner.latest.autopilot_status(0).mission_current
        # past COM_DL_LOSS_T + COM_FAIL_ACT_T and then some: no Hold, no Return, the mission goes on
        _wait(lambda: runner.latest.time_s > lost_at + 20.0, 60, "20 simulated seconds out of contact")
        status = runner.latest.autopilot_status(0)
        assert status.mode is FlightMode.MISSION
        assert status.mission_current > item_at_loss
        ned = runner.latest.ned_m[0]
        assert float((ned[0] ** 2 + ned[1] ** 2) ** 0.5) > RANGE_M * 1.5
    finally:
        console.close()
        service.close()
        runner.close()


@pytest.mark.slow
def test_a_jammer_switched_on_at_the_station_cuts_the_console_link_and_off_restores_it():
    data = _scenario(200.0).model_dump(mode="json", exclude_none=True)
    data["datalink"]["jammers"] = [
        {"name": "noise", "position": {"north_m": 0, "east_m": 0}, "radius_m": 3000, "noise_rise_db": 80}
        | {"start_s": 1e6}
    ]
    scenario = make_scenario(**{k: v for k, v in data.items() if k in ("groups", "datalink")})
    runner, service, offset = real_swarm(scenario)
    console = ConsoleService(port_offset=offset)
    try:
        console.sync_nodes([NodeSpec("scout", 0, "red", "scout")])
        assert console.wait_connected(timeout_s=10) == []

        def state() -> str:
            return console.nodes(["scout"])[0].link.state

        link = runner.simulation.datalink  # the jammer is switched where the ground link's one state is kept
        link.switch_jammer("noise", True, runner.latest.time_s)
        _wait(lambda: state() == "lost", 30, "the jammed link to be lost")
        rows = {(r["src"], r["dst"]): r for r in service.ground_link_rows()}
        assert rows[("gcs", "scout")]["dropped"].get("jamming", 0) > 0
        link.switch_jammer("noise", None, runner.latest.time_s)  # back to its schedule: off
        _wait(lambda: state() == "connected", 30, "the link to come back")
    finally:
        console.close()
        service.close()
        runner.close()
