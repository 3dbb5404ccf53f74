"""The inter-UAV data link end to end: delivery against distance, latency, queues, the shared
medium, camp channels, jamming, terrain, determinism and the statistics it keeps."""

from __future__ import annotations

import math
import pickle
import zlib

import numpy as np
import pytest

from datalink_helpers import broadcast, datalink, hill, nodes, positions, spec, unicast
from imflysim.datalink.messages import DROP_CAUSES, MessageKind, OutgoingMessage
from imflysim.datalink.propagation import SPEED_OF_LIGHT_MPS, free_space_loss_db
from imflysim.physics.terrain import Heightmap
from imflysim.schema.datalink import DropCause

WIFI = {"preset": "wifi_mesh_2g4"}
AIRTIME_100B_S = 250e-6  # 802.11g 6 Mbps, 100 + 64 bytes (test_datalink_model)
BASE_S = 95.5e-6


def _run(link, messages, until_s: float, step_s: float = 1 / 30):
    """Step the link to ``until_s``, each message in its step; all deliveries and drops."""
    messages = sorted(messages, key=lambda m: m.time_s)
    deliveries, drops, k, t = [], [], 0, link.time_s
    while t < until_s - 1e-12:
        t = min(t + step_s, until_s)
        batch = []
        while k < len(messages) and messages[k].time_s <= t:
            batch.append(messages[k])
            k += 1
        result = link.step(t, batch)
        deliveries += list(result.deliveries)
        drops += list(result.drops)
    return deliveries, drops


def _quiet(sigma_db: float = 0.0, correlation_s: float = 2.0, **radio):
    return spec(
        inter_uav={
            "radio": {**WIFI, **radio},
            "propagation": {
                "model": "log_distance",
                "exponent": 2.0,
                "shadowing_sigma_db": sigma_db,
                "shadowing_correlation_s": correlation_s,
            },
        }
    )


def test_delivery_ratio_against_distance_matches_the_model():
    # one sender, receivers on a line at the waterfall's distances; every broadcast is an
    # independent trial per receiver (shadowing drawn per packet, σ = 3 dB)
    distances = np.array([1200.0, 1900.0, 2600.0, 3400.0, 4300.0, 5200.0])
    members = nodes(("tx", "red"), *((f"rx{k}", "red") for k in range(len(distances))))
    link = datalink(_quiet(sigma_db=3.0, correlation_s=0.0, max_range_m=8000.0), members)
    link.update_positions(positions(np.r_[0.0, distances], 0.0, 100.0))
    count = 600
    deliveries, drops = _run(link, [broadcast("tx", 0.01 * k) for k in range(count)], 0.01 * count + 0.1)
    assert {d.cause for d in drops} <= {DropCause.SNR}
    # the model's curve, computed here from its parts: EIRP and gains at the horizon, free space,
    # thermal noise, the 6 Mbps curve, averaged over the shadowing
    radio = link.radios[0]
    rssi = radio.spec.tx_power_dbm + 2 * radio.spec.antenna.gain_dbi - free_space_loss_db(distances, radio.frequency_hz)
    units, _ = radio.units_and_airtime(np.array([100]))
    z, w = np.polynomial.hermite_e.hermegauss(60)
    w = w / w.sum()
    expected = np.array(
        [
            np.sum(w * (1.0 - radio.modem.packet_error(r + 3.0 * z - radio.noise_dbm, np.full(z.size, units[0]))))
            for r in rssi
        ]
    )
    assert expected.max() > 0.9 and expected.min() < 0.1  # the distances span the waterfall
    got = np.array([sum(d.receiver == f"rx{k}" for d in deliveries) / count for k in range(len(distances))])
    tolerance = 4.0 * np.sqrt(expected * (1 - expected) / count) + 0.01
    assert np.all(np.abs(got - expected) <= tolerance), (got.round(3), expected.round(3))


def test_latency_is_queueing_airtime_propagation_and_base():
    members = nodes(("a", "red"), ("b", "red"))
    link = datalink(_quiet(), members)
    link.update_positions(positions([0.0, 900.0], 0.0, 100.0))
    [only], _ = _run(link, [unicast("a", "b", 0.5)], 1.0)
    assert only.receive_time_s - only.send_time_s == pytest.approx(
        AIRTIME_100B_S + BASE_S + 900.0 / SPEED_OF_LIGHT_MPS, rel=1e-9
    )
    # Poisson arrivals at half the radio's capacity: the mean wait is M/D/1's ρT / (2(1 − ρ))
    rng = np.random.default_rng(5)
    rho, count = 0.5, 16000
    times = 1.0 + np.cumsum(rng.exponential(AIRTIME_100B_S / rho, count))
    deliveries, drops = _run(link, [unicast("a", "b", float(t)) for t in times], float(times[-1]) + 0.1)
    assert not drops and len(deliveries) == count
    latency = np.array([d.receive_time_s - d.send_time_s for d in deliveries])
    wait = latency - (AIRTIME_100B_S + BASE_S + 900.0 / SPEED_OF_LIGHT_MPS)
    assert wait.min() >= -1e-12
    assert wait.mean() == pytest.approx(rho * AIRTIME_100B_S / (2 * (1 - rho)), rel=0.15)
    [row] = link.link_stats(node_id="b")
    recent = latency[-32:] * 1e3
    assert row["latency_ms_p50"] == pytest.approx(np.percentile(recent, 50), abs=1e-3)
    assert row["latency_ms_p95"] == pytest.approx(np.percentile(recent, 95), abs=1e-3)


def test_a_saturated_queue_drops_what_does_not_fit():
    members = nodes(("a", "red"), ("b", "red"), ("c", "red"))
    link = datalink(_quiet(queue_limit_bytes=1000), members)
    link.update_positions(positions([0.0, 300.0, -300.0], 0.0, 100.0))
    burst = [broadcast("a", 0.5) for _ in range(25)] + [broadcast("a", 0.9) for _ in range(25)]
    deliveries, drops = _run(link, burst, 1.5)
    # 1000 bytes hold ten 100-byte messages not yet sent (the one on the air counts): ten go, fifteen
    # drop, in each burst; the ten leave one after the other
    fifo = [(k + 1) * AIRTIME_100B_S + BASE_S + 300.0 / SPEED_OF_LIGHT_MPS for k in range(10)]
    for receiver in ("b", "c"):
        for burst_s in (0.5, 0.9):
            got = sorted(
                d.receive_time_s - d.send_time_s
                for d in deliveries
                if d.receiver == receiver and d.send_time_s == burst_s
            )
            assert got == pytest.approx(fifo, rel=1e-9)
        assert sum(d.receiver == receiver and d.cause == DropCause.QUEUE for d in drops) == 30
    assert len(drops) == 60
    assert link.node_stats("a")["queue_drops"] == 30 and link.node_stats("a")["messages_sent"] == 50


def test_simultaneous_transmissions_collide_unless_one_captures():
    members = nodes(("near", "red"), ("far", "red"), ("rx", "red"), ("twin", "red"))
    link = datalink(_quiet(), members)
    # equal powers at rx: both lost; a sender 20 dB stronger than the other: it captures
    link.update_positions(positions([-500.0, 500.0, 0.0, 5000.0], 0.0, 100.0))
    deliveries, drops = _run(link, [unicast("near", "rx", 0.5), unicast("far", "rx", 0.5)], 1.0)
    assert not deliveries and sorted(d.cause for d in drops) == [DropCause.COLLISION] * 2
    link.update_positions(positions([-50.0, 500.0, 0.0, 5000.0], 0.0, 100.0))
    deliveries, drops = _run(link, [unicast("near", "rx", 1.5), unicast("far", "rx", 1.5 + 1e-4)], 2.0)
    assert [(d.sender, d.receiver) for d in deliveries] == [("near", "rx")]
    assert [(d.sender, d.cause) for d in drops] == [("far", DropCause.COLLISION)]
    # half duplex: a receiver that is transmitting hears nothing
    deliveries, drops = _run(link, [unicast("near", "rx", 2.5), unicast("rx", "twin", 2.5 + 1e-4)], 3.0)
    assert ("near", "rx", DropCause.COLLISION) in [(d.sender, d.receiver, d.cause) for d in drops]
    # apart in time, all is well
    deliveries, drops = _run(link, [unicast("near", "rx", 3.5), unicast("far", "rx", 3.6)], 4.0)
    assert len(deliveries) == 2 and not drops


def test_camps_have_their_own_channels_unless_the_scenario_says_otherwise():
    members = nodes(("r1", "red"), ("r2", "red"), ("b1", "blue"), ("b2", "blue"))
    # r1 and b1 side by side, r2 and b2 side by side 400 m away: every receiver hears both at one level
    where = positions([0.0, 400.0, 0.0, 400.0], [0.0, 0.0, 5.0, 5.0], 100.0)
    link = datalink(_quiet(), members)
    link.update_positions(where)
    # at the same instant on two channels: no collision; each camp hears only its own
    deliveries, drops = _run(link, [broadcast("r1", 0.5), broadcast("b1", 0.5)], 1.0)
    assert sorted((d.sender, d.receiver) for d in deliveries) == [("b1", "b2"), ("r1", "r2")] and not drops
    _, drops = _run(link, [unicast("r1", "b2", 1.5)], 2.0)
    assert [(d.sender, d.receiver, d.cause) for d in drops] == [("r1", "b2", DropCause.CHANNEL)]
    shared = datalink(spec(inter_uav={"radio": WIFI, "channels": "shared"}), members)
    shared.update_positions(where)
    deliveries, drops = _run(shared, [broadcast("r1", 0.5), broadcast("b1", 0.5)], 1.0)
    assert not deliveries and {d.cause for d in drops} == {DropCause.COLLISION}  # one channel, one collision
    deliveries, _ = _run(shared, [broadcast("r1", 1.5)], 2.0)
    assert sorted(d.receiver for d in deliveries) == ["b1", "b2", "r2"]


def test_multicast_reaches_the_members_only():
    members = nodes(("r1", "red"), ("r2", "red"), ("r3", "red"))
    link = datalink(spec(inter_uav={"radio": WIFI}), members, camps=("red",))
    link.update_positions(positions([0.0, 200.0, 400.0], 0.0, 100.0))
    group = OutgoingMessage("r1", b"form up", 0.5, MessageKind.GROUP, "red-group")
    camp = OutgoingMessage("r2", b"rtl", 0.6, MessageKind.CAMP, "red")
    deliveries, _ = _run(link, [group, camp], 1.0)
    assert sorted((d.sender, d.receiver, d.payload) for d in deliveries) == [
        ("r1", "r2", b"form up"),
        ("r1", "r3", b"form up"),
        ("r2", "r1", b"rtl"),
        ("r2", "r3", b"rtl"),
    ]
    with pytest.raises(ValueError, match="camp 'blue' does not exist"):
        link.step(1.1, [OutgoingMessage("r1", b"x", 1.05, MessageKind.CAMP, "blue")])
    with pytest.raises(ValueError, match="unicast to 'ghost', which is not a node"):
        link.step(1.1, [unicast("r1", "ghost", 1.05)])
    with pytest.raises(ValueError, match="outside this step"):
        link.step(1.2, [broadcast("r1", 0.2)])
    assert link.time_s == pytest.approx(1.0)  # refused steps changed nothing


def test_a_jamming_zone_and_its_switch():
    jammer = {
        "name": "box",
        "position": {"north_m": 1000.0, "east_m": 0.0},
        "height_m": 75.0,
        "radius_m": 300.0,
        "noise_rise_db": 40.0,
        "start_s": 2.0,
    }
    members = nodes(("tx", "red"), ("inside", "red"), ("outside", "red"))
    link = datalink(spec(inter_uav={"radio": WIFI}, jammers=[jammer]), members)
    link.update_positions(positions([0.0, 1000.0, -1000.0], 0.0, 100.0))

    def window(t0: float) -> tuple[dict, dict]:
        deliveries, drops = _run(link, [broadcast("tx", t0 + 0.02 * k) for k in range(20)], t0 + 0.5)
        got = {r: sum(d.receiver == r for d in deliveries) for r in ("inside", "outside")}
        lost = {r: {d.cause for d in drops if d.receiver == r} for r in ("inside", "outside")}
        return got, lost

    assert window(0.5)[0] == {"inside": 20, "outside": 20}  # before start_s
    got, lost = window(2.5)
    assert got == {"inside": 0, "outside": 20} and lost["inside"] == {DropCause.JAMMING}
    link.switch_jammer("box", False)
    assert window(3.5)[0] == {"inside": 20, "outside": 20}
    link.switch_jammer("box", None)
    assert window(4.5)[0]["inside"] == 0
    with pytest.raises(KeyError, match="no jammer 'nope'"):
        link.switch_jammer("nope", True)


def test_a_jammer_hits_only_its_band():
    def jammer(frequency_hz: float) -> dict:
        return {
            "name": "j",
            "position": {"north_m": 0.0, "east_m": 600.0},
            "eirp_dbm": 50.0,
            "frequency_hz": frequency_hz,
            "bandwidth_hz": 20e6,
        }

    members = nodes(("tx", "red"), ("rx", "red"))
    for frequency_hz, jammed in ((915e6, False), (2.437e9, True)):
        link = datalink(spec(inter_uav={"radio": WIFI}, jammers=[jammer(frequency_hz)]), members)
        link.update_positions(positions([0.0, 800.0], 0.0, 100.0))
        deliveries, drops = _run(link, [broadcast("tx", 0.1 * k + 0.05) for k in range(5)], 1.0)
        assert (len(deliveries), {d.cause for d in drops}) == ((0, {DropCause.JAMMING}) if jammed else (5, set()))


def _hill(height_m: float) -> Heightmap:
    return hill(600.0, 0.0, height_m, 150.0)


@pytest.mark.parametrize("mode", ["block", "diffraction"])
def test_terrain_blocks_the_link_until_the_nodes_climb(mode):
    members = nodes(("a", "red"), ("b", "red"))
    hill = _hill(300.0)
    link = datalink(spec(inter_uav={"radio": WIFI}, line_of_sight={"mode": mode}), members, heightmap=hill)
    low = positions([0.0, 1200.0], 0.0, 60.0, ground=hill)
    link.update_positions(low)
    deliveries, drops = _run(link, [broadcast("a", 0.1 * k + 0.05) for k in range(10)], 1.1)
    assert not deliveries and {d.cause for d in drops} == {DropCause.LINE_OF_SIGHT}
    flat = datalink(spec(inter_uav={"radio": WIFI}, line_of_sight={"mode": mode}), members)
    flat.update_positions(positions([0.0, 1200.0], 0.0, 60.0))
    assert len(_run(flat, [broadcast("a", 0.1 * k + 0.05) for k in range(10)], 1.1)[0]) == 10  # no hill: fine
    link.update_positions(positions([0.0, 1200.0], 0.0, 500.0, ground=hill))  # above the hill
    deliveries, drops = _run(link, [broadcast("a", 1.1 + 0.1 * k + 0.05) for k in range(10)], 2.2)
    assert len(deliveries) == 10 and not drops


def test_deterministic_per_seed_and_free_of_arrival_order():
    members = nodes(*((f"n{k}", "red" if k % 2 else "blue") for k in range(12)))
    rng = np.random.default_rng(3)
    where = positions(rng.uniform(-2500, 2500, 12), rng.uniform(-2500, 2500, 12), rng.uniform(50, 150, 12))
    messages = [broadcast(f"n{k % 12}", 0.003 * k) for k in range(300)]

    def run(seed: int, shuffle: bool = False):
        link = datalink(spec(inter_uav={"radio": WIFI}), members, seed=seed)
        link.update_positions(where)
        out = []
        for step in range(1, 31):
            t = step / 30
            batch = [m for m in messages if (step - 1) / 30 < m.time_s <= t or (step == 1 and m.time_s == 0.0)]
            if shuffle:  # shards deliver their messages in any order
                batch = [batch[i] for i in rng.permutation(len(batch))]
            r = link.step(t, batch)
            out.append(pickle.loads(pickle.dumps(r)))  # results travel between processes
        return out

    def flat(results) -> list:
        return [
            (
                tuple(r.deliveries.sender),
                tuple(r.deliveries.receiver),
                tuple(r.deliveries.receive_time_s),
                tuple(r.deliveries.rssi_dbm),
                tuple(r.drops.cause),
                tuple(r.drops.receiver),
            )
            for r in results
        ]

    first, again, shuffled, other = run(7), run(7), run(7, shuffle=True), run(8)
    assert flat(first) == flat(again) == flat(shuffled)
    assert flat(first) != flat(other)
    assert sum(len(r.deliveries) for r in first) > 500 and sum(len(r.drops) for r in first) > 10


def test_ranges_positions_and_the_ideal_link():
    members = nodes(("a", "red"), ("b", "red"), ("c", "red"))
    link = datalink(spec(inter_uav={"radio": {**WIFI, "max_range_m": 1000.0}}), members)
    link.update_positions(positions([0.0, 1500.0, np.nan], 0.0, 100.0))
    deliveries, drops = _run(link, [unicast("a", "b", 0.5), broadcast("a", 0.6), broadcast("c", 0.7)], 1.0)
    assert not deliveries  # b is beyond the hard range, c has no position (sends into the void)
    assert [(d.receiver, d.cause) for d in drops] == [("b", DropCause.RANGE)]
    ideal = datalink(spec(enabled=False), members)
    result = ideal.step(0.5, [broadcast("a", 0.4), unicast("c", "b", 0.45)])
    assert sorted((d.sender, d.receiver, d.receive_time_s) for d in result.deliveries) == [
        ("a", "b", 0.4),
        ("a", "c", 0.4),
        ("c", "b", 0.45),
    ]


def test_link_and_node_statistics_have_the_issue_shape():
    members = nodes(("r1", "red"), ("r2", "red"), ("b1", "blue"), ("b2", "blue"))
    link = datalink(spec(inter_uav={"radio": WIFI}), members)
    link.update_positions(positions([0.0, 500.0, 100.0, 700.0], 0.0, 100.0))
    _run(
        link,
        [broadcast(s, 0.05 * k + 0.01 * j) for k in range(20) for j, s in enumerate(("r1", "r2", "b1", "b2"))]
        + [unicast("r1", "b1", 1.2)],
        1.5,
    )
    rows = link.link_stats()
    assert {(r["src"], r["dst"]) for r in rows} == {
        ("r1", "r2"),
        ("r2", "r1"),
        ("b1", "b2"),
        ("b2", "b1"),
        ("r1", "b1"),
    }
    keys = {
        "src",
        "dst",
        "sent",
        "delivered",
        "dropped",
        "latency_ms_p50",
        "latency_ms_p95",
        "rssi_dbm",
        "snr_db",
        "distance_m",
        "throughput_bps",
    }
    for row in rows:
        assert set(row) == keys
    r12 = next(r for r in rows if (r["src"], r["dst"]) == ("r1", "r2"))
    assert r12["sent"] == 20 and r12["delivered"] + sum(r12["dropped"].values()) == 20
    assert r12["distance_m"] == pytest.approx(500.0, abs=0.5) and -90 < r12["rssi_dbm"] < -40
    assert r12["throughput_bps"] > 0 and r12["latency_ms_p50"] == pytest.approx(0.347, abs=0.01)
    cross = next(r for r in rows if (r["src"], r["dst"]) == ("r1", "b1"))
    assert cross["dropped"] == {"channel": 1} and cross["latency_ms_p50"] is None
    assert {(r["src"], r["dst"]) for r in link.link_stats(node_id="b2")} == {("b1", "b2"), ("b2", "b1")}
    assert {(r["src"], r["dst"]) for r in link.link_stats(camp="blue")} == {("b1", "b2"), ("b2", "b1"), ("r1", "b1")}
    node = link.node_stats("r1")
    assert node["messages_sent"] == 21 and node["out"]["links"] == 2 and node["in"]["links"] == 1
    assert node["channel"] == 0 and link.node_stats("b1")["channel"] == 1
    with pytest.raises(KeyError):
        link.node_stats("ghost")
    assert math.isfinite(node["in"]["latency_ms_p50"])


def test_every_addressed_reception_is_decided_once():
    # mixed traffic over many steps: bursts that queue, large messages in several frames,
    # unicasts across channels, multicasts; every (message, addressee in range) ends as one
    # delivery or one drop, and the statistics add up
    rng = np.random.default_rng(21)
    members = nodes(*((f"n{k}", "red" if k % 3 else "blue") for k in range(15)))
    link = datalink(spec(inter_uav={"radio": {**WIFI, "queue_limit_bytes": 4000, "max_range_m": 3000.0}}), members)
    where = positions(rng.uniform(-1500, 1500, 15), rng.uniform(-1500, 1500, 15), rng.uniform(50, 150, 15))
    link.update_positions(where)
    messages = []
    for k in range(600):
        sender = f"n{rng.integers(0, 15)}"
        t = float(rng.uniform(0.0, 3.0))
        size = int(rng.choice([10, 100, 1400, 3000]))
        kind = rng.choice(["b", "u", "c", "g"], p=[0.6, 0.2, 0.1, 0.1])
        if kind == "b":
            messages.append(OutgoingMessage(sender, bytes([k % 256]) * size, t))
        elif kind == "u":
            messages.append(
                OutgoingMessage(
                    sender, bytes(size), t, MessageKind.UNICAST, f"n{(int(sender[1:]) + 1 + rng.integers(0, 14)) % 15}"
                )
            )
        else:
            camp = "red" if kind == "c" else "blue-group"
            messages.append(
                OutgoingMessage(sender, bytes(size), t, MessageKind.CAMP if kind == "c" else MessageKind.GROUP, camp)
            )
    deliveries, drops = _run(link, messages, 4.0)
    outcomes = [(d.sender, d.receiver, d.send_time_s) for d in deliveries] + [
        (d.sender, d.receiver, d.send_time_s) for d in drops
    ]
    assert len(outcomes) == len(set(outcomes))  # nothing decided twice (send times are distinct)
    camp_of = {m.node_id: m.camp for m in members}
    expected = 0
    north, east, down = where.north_m, where.east_m, where.down_m
    for m in messages:
        s = int(m.sender[1:])
        for r in range(15):
            if r == s:
                continue
            addressed = (
                m.kind == MessageKind.BROADCAST
                or (m.kind == MessageKind.UNICAST and m.destination == f"n{r}")
                or (m.kind == MessageKind.CAMP and camp_of[f"n{r}"] == m.destination)
                or (m.kind == MessageKind.GROUP and camp_of[f"n{r}"] + "-group" == m.destination)
            )
            same_channel = camp_of[f"n{r}"] == camp_of[m.sender]
            near = math.dist((north[s], east[s], down[s]), (north[r], east[r], down[r])) <= 3000.0
            expected += addressed and ((same_channel and near) or m.kind == MessageKind.UNICAST)
    assert len(outcomes) == expected
    assert {d.cause for d in drops} >= {DropCause.QUEUE, DropCause.CHANNEL}
    for row in link.link_stats():
        assert row["sent"] == row["delivered"] + sum(row["dropped"].values())
    assert sum(r["sent"] for r in link.link_stats()) == expected
    assert link._air.data["uid"].size == 0 and len(link._payloads) == 0  # nothing left behind


def _swarm_run():
    """A swarm of 60 nodes in two camps (one shared channel, so the camps collide), moving, each sending a
    beacon at 10 Hz for 4.5 s (past two shadowing knots) with a jamming zone switched on halfway, a hill in
    block mode and some unicasts: what every part of the router decides. Integer outcomes only."""
    n = 60
    rng = np.random.default_rng(11)
    members = nodes(*((f"n{k}", "red" if k % 2 else "blue") for k in range(n)))
    jammer = {
        "name": "box",
        "position": {"north_m": 400.0, "east_m": -300.0},
        "height_m": 100.0,
        "radius_m": 600.0,
        "noise_rise_db": 25.0,
        "start_s": 2.0,
    }
    datalink_spec = spec(
        inter_uav={
            "radio": {**WIFI, "max_range_m": 2500.0},
            "propagation": {"model": "log_distance", "exponent": 2.2, "shadowing_sigma_db": 4.0},
            "channels": "shared",
        },
        jammers=[jammer],
        line_of_sight={"mode": "block"},
    )
    terrain = hill(0.0, 0.0, 120.0, 150.0, resolution_m=40.0)
    link = datalink(datalink_spec, members, heightmap=terrain)
    north0, east0 = rng.uniform(-1500, 1500, n), rng.uniform(-1500, 1500, n)
    height, heading = rng.uniform(40, 150, n), rng.uniform(0, 2 * np.pi, n)
    phase = rng.uniform(0, 0.1, n)
    delivered, drops, pairs = 0, {}, []
    for step in range(1, 136):
        t_prev, t = (step - 1) / 30, step / 30
        link.update_positions(
            positions(north0 + 15 * t * np.cos(heading), east0 + 15 * t * np.sin(heading), height, terrain)
        )
        fire = np.flatnonzero(np.floor((t - phase) / 0.1) > np.floor((t_prev - phase) / 0.1))
        times = phase[fire] + np.floor((t - phase[fire]) / 0.1) * 0.1
        batch = [broadcast(f"n{k}", float(s)) for k, s in zip(fire.tolist(), times.tolist())]
        batch += [unicast(f"n{k}", f"n{(k * 7 + 3) % n}", float(s)) for k, s in zip(fire[:3].tolist(), times[:3])]
        result = link.step(t, batch)
        delivered += len(result.deliveries)
        pairs += list(zip(result.deliveries.sender.tolist(), result.deliveries.receiver.tolist()))
        for c in result.drops.cause.tolist():
            drops[DROP_CAUSES[c].value] = drops.get(DROP_CAUSES[c].value, 0) + 1
    return delivered, drops, zlib.crc32(np.array(pairs, dtype=np.int64).tobytes())


def test_the_compiled_router_decides_what_the_numpy_router_decided():
    # pinned from the numpy implementation (before the kernels of datalink/kernels.py): the same receptions,
    # the same fates, the same order of deliveries
    delivered, drops, crc = _swarm_run()
    assert (delivered, crc) == (43088, 2066558405)
    assert drops == {"snr": 72400, "collision": 13163, "line_of_sight": 1119, "range": 45, "jamming": 4322}
