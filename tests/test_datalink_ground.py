"""The ground link, one MAVLink datagram at a time: coverage lost and regained, SiK's TDM
windows, the serial buffer, RADIO_STATUS as the radio scales it, jamming, terrain, camps,
and the same draws whichever process owns a node's link."""

from __future__ import annotations

import pickle

import numpy as np
import pytest

from datalink_helpers import groundlink, hill, nodes, positions, spec
from imflysim.datalink.ground import Direction, LinkState
from imflysim.datalink.propagation import SPEED_OF_LIGHT_MPS
from imflysim.datalink.sik import SIK_COMPONENT_ID, SIK_SYSTEM_ID, RadioSide, rssi_register, txbuf_percent
from imflysim.schema.datalink import DropCause, sik_tdm_timing

STATION = {"name": "gcs", "position": {"north_m": 0.0, "east_m": 0.0}, "antenna_height_m": 2.0}
TDM = sik_tdm_timing(64_000.0)
PERIOD_S = 2 * (TDM["window_s"] + TDM["silence_s"])


def _link(*members, stations=(STATION,), **sections):
    return groundlink(spec(ground_stations=list(stations), **sections), nodes(*members))


def test_a_node_flown_out_of_range_loses_its_link_and_gets_it_back():
    link = _link(("uav", "red"))
    events = []
    track = [(1000.0, True), (15_000.0, True), (45_000.0, False), (3000.0, True)]  # 40 km hard range
    time_s = 0.0
    delivered = []
    for north, reachable in track:
        events += link.update(time_s, positions([north], 0.0, 120.0))
        got = [link.transmit(0, d, 30, time_s + 0.01 * k) for k in range(20) for d in Direction]
        delivered.append(sum(g.delivered for g in got))
        if not reachable:
            assert {g.cause for g in got} == {DropCause.RANGE} and link.node_stats("uav")["station"] is None
        time_s += 10.0
    assert [(e.time_s, e.state) for e in events] == [
        (0.0, LinkState.CONNECTED),
        (20.0, LinkState.LOST),
        (30.0, LinkState.CONNECTED),
    ]
    assert delivered[0] == 40 and delivered[2] == 0 and delivered[3] == 40
    assert link.node_stats("uav")["unreachable"] == {"down": 20, "up": 20}


def test_sik_sends_only_in_its_own_tdm_windows():
    link = _link(("uav", "red"))
    link.update(0.0, positions([500.0], 0.0, 100.0))
    rng = np.random.default_rng(2)
    sends = 1.0 + 0.5 * np.arange(2000) + rng.uniform(0.0, 0.25, 2000)  # one at a time: no queueing
    airtime = (21 + 14) * 8 / 64_000.0  # a 21-byte HEARTBEAT in one SiK frame
    latency = []
    for t in sends:
        got = link.transmit(0, Direction.DOWN, 21, float(t))
        assert got.delivered
        end = got.arrival_time_s - 500.0 / SPEED_OF_LIGHT_MPS
        phase = end % PERIOD_S
        assert phase <= TDM["window_s"] + 1e-9  # the node's radio sends in [kT, kT + W)
        latency.append(got.arrival_time_s - t)
    # alone, a datagram waits for its radio's window when it comes outside it
    outside = 1.0 - TDM["window_s"] / PERIOD_S
    expected = airtime + outside * (PERIOD_S - TDM["window_s"]) / 2
    assert np.mean(latency) == pytest.approx(expected, rel=0.05)
    up = link.transmit(0, Direction.UP, 21, 300.0)  # the station's windows are the other half
    assert TDM["window_s"] + TDM["silence_s"] - 1e-9 <= (up.arrival_time_s - 500.0 / SPEED_OF_LIGHT_MPS) % PERIOD_S


def test_the_serial_buffer_fills_and_txbuf_reports_it_as_sik_does():
    link = _link(("uav", "red"))
    link.update(0.0, positions([500.0], 0.0, 100.0))
    got = [link.transmit(0, Direction.DOWN, 100, 1.0) for _ in range(25)]
    accepted = sum(g.cause != DropCause.QUEUE for g in got)
    assert accepted == 18  # 18 × 100 bytes fit the 1850-byte serial buffer, the 19th does not
    assert [g.cause for g in got[18:]] == [DropCause.QUEUE] * 7
    status = link.radio_status(0, RadioSide.AIR, 1.0)
    assert status.txbuf == txbuf_percent(1800, 1850) == 2
    ends = sorted(g.arrival_time_s for g in got if g.delivered)
    half = ends[len(ends) // 2]
    waiting = sum(e > half for e in ends) * 100
    assert link.radio_status(0, RadioSide.AIR, half).txbuf == txbuf_percent(waiting, 1850)
    assert link.radio_status(0, RadioSide.AIR, ends[-1] + 1.0).txbuf == 100
    assert link.radio_status(0, RadioSide.GROUND, 1.0).txbuf == 100  # the ground radio's buffer is empty
    assert (SIK_SYSTEM_ID, SIK_COMPONENT_ID) == (51, 68)  # '3', 'D': how QGroundControl knows a SiK radio


def test_radio_status_rssi_noise_and_errors_follow_the_firmware():
    link = _link(("uav", "red"), ground_link={"propagation": {"model": "two_ray", "shadowing_sigma_db": 0.0}})
    here = positions([3000.0], 0.0, 100.0)
    link.update(0.0, here)
    down = link.node_stats("uav")["downlink"]["rssi_dbm"]
    up = link.node_stats("uav")["uplink"]["rssi_dbm"]
    noise = link.radio_status(0, RadioSide.GROUND, 0.0).noise
    assert noise == rssi_register(link.stations[0].radio.noise_dbm)  # thermal noise only
    # the pair's TDM packets keep both ends hearing each other: tdm.c's filter, integer arithmetic
    ground = air = 0
    ground = (rssi_register(down) + 7 * ground) // 8
    air = (rssi_register(up) + 7 * air) // 8
    for k in range(1, 40):
        link.update(0.1 * k, here)
        ground = (rssi_register(down) + 7 * ground) // 8
        air = (rssi_register(up) + 7 * air) // 8
    g, a = link.radio_status(0, RadioSide.GROUND, 3.9), link.radio_status(0, RadioSide.AIR, 3.9)
    assert (g.rssi, g.remrssi, a.rssi, a.remrssi) == (ground, air, air, ground)
    assert (g.remnoise, a.remnoise) == (a.noise, g.noise)
    assert g.rxerrors == 0 and g.fixed == 0
    assert rssi_register(down) - 7 <= g.rssi <= rssi_register(down)  # the filter settles just under the level
    # out of range: after a second without packets the radios read only the channel
    link.update(4.0, positions([45_000.0], 0.0, 100.0))
    assert link.radio_status(0, RadioSide.AIR, 5.5).rssi == link.radio_status(0, RadioSide.AIR, 5.5).noise
    # on the edge of coverage some packets are seen but fail their CRC: rx errors
    probe = _link(("uav", "red"), ground_link={"propagation": {"model": "two_ray", "shadowing_sigma_db": 0.0}})
    probe.update(0.0, positions([4000.0], 0.0, 100.0))
    sik = probe.nodes[0].radio
    edge_dbm = sik.noise_dbm + sik.modem.snr_for_packet_error(0.5, 30)
    power_dbm = 20.0 + edge_dbm - probe.node_stats("uav")["downlink"]["rssi_dbm"]
    weak = {"preset": "sik_915", "tx_power_dbm": power_dbm}
    edge = _link(
        ("uav", "red"),
        ground_link={"radio": weak, "propagation": {"model": "two_ray", "shadowing_sigma_db": 0.0}},
        stations=({**STATION, "radio": weak},),
    )
    edge.update(0.0, positions([4000.0], 0.0, 100.0))
    got = [edge.transmit(0, Direction.DOWN, 30, 1.0 + 0.3 * k) for k in range(400)]
    lost = sum(not g.delivered for g in got)
    assert 140 < lost < 260 and {g.cause for g in got if not g.delivered} == {DropCause.SNR}
    assert 0 < edge.radio_status(0, RadioSide.GROUND, 200.0).rxerrors <= lost


def test_jamming_cuts_the_ground_link_until_switched_off():
    jammer = {
        "name": "spot",
        "position": {"north_m": 2000.0, "east_m": 0.0},
        "height_m": 10.0,
        "eirp_dbm": 40.0,
        "frequency_hz": 915e6,
        "bandwidth_hz": 500e3,
    }
    link = _link(("uav", "red"), jammers=[jammer])
    assert link.update(0.0, positions([2500.0], 0.0, 100.0)) == []  # never connected, so nothing lost
    assert link.node_stats("uav")["connected"] is False
    got = [link.transmit(0, Direction.UP, 30, 0.5 + 0.01 * k) for k in range(20)]
    assert {g.cause for g in got} == {DropCause.JAMMING}
    assert link.radio_status(0, RadioSide.AIR, 1.0).noise > rssi_register(link.nodes[0].radio.noise_dbm) + 20
    link.switch_jammer("spot", False)
    assert [e.state for e in link.update(1.0, positions([2500.0], 0.0, 100.0))] == [LinkState.CONNECTED]
    assert all(link.transmit(0, Direction.UP, 30, 1.5 + 0.01 * k).delivered for k in range(20))


def test_terrain_between_station_and_node():
    heightmap = hill(1000.0, 0.0, 400.0, 200.0)
    link = groundlink(
        spec(ground_stations=[STATION], line_of_sight={"mode": "block"}), nodes(("uav", "red")), heightmap=heightmap
    )
    link.update(0.0, positions([2000.0], 0.0, 80.0, ground=heightmap))
    got = [link.transmit(0, Direction.DOWN, 30, 0.5 + 0.01 * k) for k in range(10)]
    assert {g.cause for g in got} == {DropCause.LINE_OF_SIGHT}
    link.update(1.0, positions([2000.0], 0.0, 1500.0, ground=heightmap))
    assert all(link.transmit(0, Direction.DOWN, 30, 1.5 + 0.01 * k).delivered for k in range(10))


def test_stations_serve_their_camps():
    link = _link(
        ("r", "red"),
        ("b", "blue"),
        stations=(
            {**STATION, "camps": ["red"]},
            {**STATION, "name": "far", "camps": ["blue"], "position": {"north_m": 50_000.0, "east_m": 0.0}},
        ),
    )
    link.update(0.0, positions([1000.0, 1000.0], 0.0, 100.0))
    assert link.node_stats("r")["station"] == "gcs" and link.node_stats("b")["station"] is None
    assert link.transmit(1, Direction.DOWN, 30, 0.5).cause == DropCause.RANGE
    rows = link.link_stats(camp="red")
    assert rows == [] and link.transmit(0, Direction.DOWN, 30, 0.6).delivered
    [row] = link.link_stats(node_id="r")
    assert (row["src"], row["dst"], row["sent"], row["delivered"]) == ("r", "gcs", 1, 1)


def test_the_same_draws_in_any_process_and_for_any_subset_of_nodes():
    members = [("a", "red"), ("b", "red"), ("c", "red")]
    where = positions([6000.0, 9000.0, 12_000.0], [0.0, 500.0, -500.0], [60.0, 80.0, 100.0])
    weak = {
        "radio": {"preset": "sik_915", "tx_power_dbm": 5.0},  # b on the edge, a new shadowing per packet
        "propagation": {"model": "two_ray", "shadowing_sigma_db": 6.0, "shadowing_correlation_s": 0.0},
    }
    full = _link(*members, ground_link=weak)
    full.update(0.0, where)
    alone = _link(("b", "red"), ground_link=weak)
    alone.update(0.0, positions([9000.0], [500.0], [80.0]))
    copy = pickle.loads(pickle.dumps(full))  # a shard in another process

    def send(link, node):
        return [
            (g.delivered, g.cause, g.arrival_time_s)
            for g in (link.transmit(node, Direction(k % 2), 40 + k % 50, 1.0 + 0.05 * k) for k in range(300))
        ]

    ours = send(full, 1)
    assert ours == send(alone, 0) == send(copy, 1)
    assert any(not ok for ok, _, _ in ours) and any(ok for ok, _, _ in ours)  # a link with losses


def test_no_stations_no_model():
    link = groundlink(spec(), nodes(("uav", "red")))
    assert link.ideal
    link.update(0.0, positions([1e6], 0.0, 100.0))
    got = link.transmit(0, Direction.DOWN, 30, 2.0)
    assert got.delivered and got.arrival_time_s == 2.0 and link.node_stats("uav")["distance_m"] is None
