"""The mission protocol when answers lag, cross and repeat (issue 12: a console push that failed under load).

Under load (the machine at 7–10) a 100-node push failed: some node answered MISSION_ACK
INVALID_SEQUENCE, and some downloads never completed. The traces showed round trips of one to two
seconds, and each item requested and sent a dozen times: every duplicate item made the node ask
again at once, so every retry on either side added a copy that lived to the end of the transfer;
after two seconds of silence the console offered the whole mission again mid-transfer, the node took
that as a new upload, and the items still on their way were ahead of it. Here a relay
(``faulty_link.py``) makes the same situations on cue: a lag spike mid-upload, a lag spike in the
verifying download, a link that sends everything twice. The node's side is checked against PX4's
``mavlink_mission.cpp`` with a plain pymavlink client.
"""

from __future__ import annotations

import time

import pytest
from pymavlink.dialects.v20 import common as mav

from console_stub import free_stub_endpoints
from faulty_link import TO_CONSOLE, TO_NODE, console_through_relay, message
from imflysim.autopilot.interface import MissionItem
from imflysim.mavlink import missions as node_missions
from imflysim.ports import node_ports
from mavlink_client import Client


def mission_items(n: int) -> list[MissionItem]:
    out = [MissionItem(seq=0, command=22, lat_deg=47.0, lon_deg=8.0, alt_m=20.0)]
    out += [
        MissionItem(seq=k, command=16, lat_deg=47.0 + 1e-4 * k, lon_deg=8.0 + 1e-4 * (k % 3), alt_m=30.0 + k)
        for k in range(1, n)
    ]
    return out


@pytest.fixture
def linked():
    """One stub node, the console reaching it through a faulty link: (console, relay, autopilot)."""
    with console_through_relay() as parts:
        yield parts


def _stored(autopilot) -> list[tuple]:
    return [(it.command, round(it.lat_deg * 1e7), round(it.lon_deg * 1e7), it.alt_m) for it in autopilot.mission]


def _sent(items) -> list[tuple]:
    return [(it.command, round(it.lat_deg * 1e7), round(it.lon_deg * 1e7), it.alt_m) for it in items]


def test_a_lag_spike_mid_upload_does_not_start_the_transfer_over(linked):
    """The node's answers stop for a second after it asked for item 5 (longer than the console's
    three silent waits of 0.2 s). Before: the console sent MISSION_COUNT again, the node started
    over, the items in flight were ahead of it: MISSION_ACK INVALID_SEQUENCE."""
    console, relay, autopilot = linked
    items = mission_items(12)
    relay.hold(TO_CONSOLE, 1.0, message("MISSION_REQUEST_INT", seq=5))
    res = console.push_mission(["n0"], items, timeout_s=0.2, retries=2)
    assert relay.spikes, "the spike never happened"
    assert res.results[0].status == "ok", res.results
    assert _stored(autopilot) == _sent(items)
    assert relay.counts[TO_NODE]["MISSION_COUNT"] == 1  # the mission was offered once


def test_a_lag_spike_in_the_verifying_download_is_waited_out(linked):
    """The node's items stop for a second as the download begins (the console's three silent waits
    of 0.2 s end before). Before: "items … never came"."""
    console, relay, autopilot = linked
    items = mission_items(12)
    relay.hold(TO_CONSOLE, 1.0, message("MISSION_ITEM_INT", seq=0))
    res = console.push_mission(["n0"], items, timeout_s=0.2, retries=2)
    assert relay.spikes, "the spike never happened"
    assert res.results[0].status == "ok", res.results
    assert res.results[0].message == "uploaded and read back"


def test_a_link_that_sends_everything_twice_costs_twice_not_exponentially(linked):
    """Every datagram arrives twice, both ways. Before: each duplicate item made the node ask again,
    each request was answered, so the copies multiplied by four per item; now the node ignores a
    duplicate item (PX4) and the copies stay a constant few."""
    console, relay, autopilot = linked
    items = mission_items(12)
    relay.duplicate(TO_NODE)
    relay.duplicate(TO_CONSOLE)
    relay.limit = 5000  # before the fix the copies grow without bound: stop forwarding, fail the push
    res = console.push_mission(["n0"], items)
    assert res.results[0].status == "ok", res.results
    assert _stored(autopilot) == _sent(items)
    requests = relay.counts[TO_CONSOLE]["MISSION_REQUEST_INT"]  # the node's requests, doubled by the link
    assert requests <= 2 * len(items) + 4, requests


# -- the node's side, as PX4's mavlink_mission.cpp ------------------------------------------------------
@pytest.fixture
def node():
    """One stub node and a pymavlink client on its console port: (client, autopilot, other client)."""
    endpoints, autopilots, offset = free_stub_endpoints(1)
    port = node_ports(0, offset).console_local
    c, other = Client(port, target=1), Client(port, target=1, sysid=254, compid=190)
    try:
        c.send(mav.MAVLink_heartbeat_message(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3))
        yield c, autopilots[0], other
    finally:
        c.close()
        other.close()
        endpoints.close()


def _item(seq: int, lat_e7: int = 470000000):
    return mav.MAVLink_mission_item_int_message(1, 1, seq, 3, 16, 0, 1, 0, 0, 0, 0, lat_e7 + seq, 80000000, 30.0, 0)


@pytest.fixture
def no_timer(monkeypatch):
    """The node asks again only when a message makes it (its retry timer out of the way)."""
    monkeypatch.setattr(node_missions, "RETRY_S", 60.0)


def _until_marker(c: Client) -> list:
    """What the node sent before it answered a parameter read sent now (it handles a link's messages
    in order: everything the client sent before has been handled)."""
    c.send(mav.MAVLink_param_request_read_message(1, 1, b"NAV_ACC_RAD", -1))
    deadline = time.monotonic() + 5
    while time.monotonic() < deadline:
        for k, m in enumerate(c.inbox):
            if m.get_type() == "PARAM_VALUE":
                before, c.inbox = c.inbox[:k], c.inbox[k + 1 :]
                return before
        c._pull()
    raise AssertionError("the parameter read was never answered")


def test_a_repeated_count_asks_for_item_0_again_and_mid_transfer_is_refused_without_a_restart(node, no_timer):
    c, autopilot, other = node
    c.send(mav.MAVLink_mission_count_message(1, 1, 3, 0))
    assert c.wait("MISSION_REQUEST_INT").seq == 0
    c.send(mav.MAVLink_mission_count_message(1, 1, 3, 0))  # our request got lost, says the client: ask again
    assert c.wait(("MISSION_REQUEST_INT", "MISSION_ACK")).seq == 0
    c.send(_item(0))
    assert c.wait("MISSION_REQUEST_INT", cond=lambda m: m.seq == 1) is not None
    c.send(mav.MAVLink_mission_count_message(1, 1, 3, 0))  # mid-transfer: PX4 answers ERROR and goes on
    assert c.wait("MISSION_ACK").type == mav.MAV_MISSION_ERROR
    other.send(mav.MAVLink_mission_count_message(1, 1, 2, 0))  # another client meanwhile: ERROR (to the link's client)
    assert c.wait("MISSION_ACK").type == mav.MAV_MISSION_ERROR
    c.send(_item(1))
    c.send(_item(2))
    assert c.wait("MISSION_ACK", cond=lambda m: m.type == mav.MAV_MISSION_ACCEPTED) is not None
    assert [it.seq for it in autopilot.mission] == [0, 1, 2]


def test_duplicate_and_early_items_are_ignored_and_a_repeated_last_item_acked_again(node, no_timer):
    c, autopilot, _ = node
    c.send(mav.MAVLink_mission_count_message(1, 1, 3, 0))
    assert c.wait("MISSION_REQUEST_INT").seq == 0
    c.send(_item(0))
    assert c.wait("MISSION_REQUEST_INT").seq == 1
    c.send(_item(0))  # a duplicate: ignored, not answered (PX4) …
    c.send(_item(2))  # … one ahead too: no INVALID_SEQUENCE
    assert not [m for m in _until_marker(c) if m.get_type() in ("MISSION_REQUEST_INT", "MISSION_ACK")]
    c.send(_item(1))
    got = c.wait(("MISSION_REQUEST_INT", "MISSION_ACK"))
    assert got.get_type() == "MISSION_REQUEST_INT" and got.seq == 2
    c.send(_item(2))
    assert c.wait("MISSION_ACK").type == mav.MAV_MISSION_ACCEPTED
    c.send(_item(2))  # the client missed our ACK and sends its last item again: ACKed again (PX4)
    assert c.wait("MISSION_ACK").type == mav.MAV_MISSION_ACCEPTED
    c.send(_item(1))  # any other item outside a transfer: ERROR (PX4's "No transfer")
    assert c.wait("MISSION_ACK").type == mav.MAV_MISSION_ERROR
    assert [it.seq for it in autopilot.mission] == [0, 1, 2]


def test_an_item_is_asked_for_again_until_the_client_is_silent_for_the_protocol_timeout(node, monkeypatch):
    monkeypatch.setattr(node_missions, "TRANSFER_TIMEOUT_S", 1.2)
    c, autopilot, _ = node
    c.send(mav.MAVLink_mission_count_message(1, 1, 2, 0))
    assert c.wait("MISSION_REQUEST_INT").seq == 0
    t0 = time.monotonic()
    c.send(_item(0))
    asked = []
    ack = None
    deadline = time.monotonic() + 5
    while ack is None and time.monotonic() < deadline:
        m = c.wait(("MISSION_REQUEST_INT", "MISSION_ACK"), timeout=0.5)
        if m is not None and m.get_type() == "MISSION_ACK":
            ack = m
        elif m is not None:
            asked.append((m.seq, time.monotonic() - t0))
    assert ack is not None and ack.type == mav.MAV_MISSION_OPERATION_CANCELLED
    assert [s for s, _ in asked] == [1] * len(asked) and len(asked) >= 2  # asked at once, then every RETRY_S
    assert autopilot.mission == []  # a partial upload never replaces the mission
