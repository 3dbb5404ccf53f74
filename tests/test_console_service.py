"""The console service's fan-out over real MAVLink endpoints (stub autopilots behind them, tests/console_stub.py).

Per-node results: a node that refuses a value or does not answer gets its own error
while the rest succeed; missions are verified by reading them back; commands report
the node's refusal and reason; formation offsets move each node's copy.
"""

from __future__ import annotations

import time

import pytest

from console_stub import free_stub_endpoints
from imflysim import frames
from imflysim.autopilot.interface import FlightMode, MissionItem
from imflysim.console import ConsoleService, NodeSpec
from imflysim.console.commands import CommandArgsError
from imflysim.errors import IMFlySimError
from imflysim.schema.console import Formation, NedOffset

N = 6


@pytest.fixture(scope="module")
def swarm():
    endpoints, autopilots, offset = free_stub_endpoints(N)
    console = ConsoleService(port_offset=offset)
    console.sync_nodes([NodeSpec(f"n{i}", i, "red" if i < 3 else "blue") for i in range(N)])
    console.add_external("ghost", "127.0.0.1", 9, camp="red", system_id=77)  # nobody answers on the discard port
    yield console, autopilots
    console.close()
    endpoints.close()


IDS = [f"n{i}" for i in range(N)]


def test_param_push_reaches_every_node_and_reads_back(swarm):
    console, autopilots = swarm
    res = console.push_params(IDS, {"MPC_XY_CRUISE": 7.25, "COM_ARM_WO_GPS": 1, "NAV_ACC_RAD": 4.0})
    assert [r.status for r in res.results] == ["ok"] * N and res.ok_count == N
    for ap in autopilots:
        assert ap.params["MPC_XY_CRUISE"] == 7.25 and ap.params["COM_ARM_WO_GPS"] == 1 and ap.params["NAV_ACC_RAD"] == 4
    p = {o.name: o for o in res.results[0].params}
    assert p["MPC_XY_CRUISE"].previous == 5.0 and p["MPC_XY_CRUISE"].value == 7.25


def test_refused_value_unknown_name_and_silent_node_get_their_own_results(swarm):
    console, autopilots = swarm
    autopilots[2].params.set("MPC_XY_VEL_MAX", 12.0)
    t0 = time.monotonic()
    res = console.push_params(
        IDS[:3] + ["ghost"],
        {"MPC_XY_VEL_MAX": 500.0, "MPC_Z_VEL_MAX_UP": 2.5, "NO_SUCH_PARAM": 1},
        timeout_s=0.2,
        retries=1,
    )
    assert time.monotonic() - t0 < 3.0
    by = {r.node_id: r for r in res.results}
    assert by["ghost"].status == "no_answer" and "127.0.0.1:9" in by["ghost"].message
    for n in IDS[:3]:
        outcomes = {o.name: o for o in by[n].params}
        assert by[n].status == "partial"
        assert outcomes["MPC_Z_VEL_MAX_UP"].status == "ok"
        refused = outcomes["MPC_XY_VEL_MAX"]
        assert refused.status == "refused" and refused.value == 12.0 and "500 is above" in refused.message
        assert outcomes["NO_SUCH_PARAM"].status == "unknown"
    assert autopilots[0].params["MPC_Z_VEL_MAX_UP"] == 2.5


def test_read_params_all_and_by_name(swarm):
    console, autopilots = swarm
    res = console.read_params(["n0", "ghost"], timeout_s=0.2, retries=1)
    n0, ghost = res.results
    assert n0.status == "ok" and len(n0.values) == len(autopilots[0].params.list())
    assert n0.values["COM_ARM_WO_GPS"].type == "int32"
    assert ghost.status == "no_answer"
    one = console.read_params(["n1"], ["MPC_XY_CRUISE", "NO_SUCH_PARAM"]).results[0]
    assert one.status == "partial" and set(one.values) == {"MPC_XY_CRUISE"}


def _mission(n=12):
    items = [MissionItem(seq=0, command=22, lat_deg=47.0, lon_deg=8.0, alt_m=20.0)]
    items += [
        MissionItem(seq=k, command=16, lat_deg=47.0 + 0.001 * k, lon_deg=8.0 + 0.0005 * (k % 3), alt_m=30.0 + k)
        for k in range(1, n - 1)
    ]
    items.append(MissionItem(seq=n - 1, command=20, frame=2))
    return items


def test_mission_push_is_verified_and_a_silent_node_fails_alone(swarm):
    console, autopilots = swarm
    items = _mission()
    res = console.push_mission(IDS + ["ghost"], items, timeout_s=0.2, retries=1)
    by = {r.node_id: r for r in res.results}
    assert by["ghost"].status == "no_answer"
    assert all(by[n].status == "ok" for n in IDS), [by[n] for n in IDS]
    for ap in autopilots:
        assert [(i.command, round(i.lat_deg * 1e7)) for i in ap.mission] == [
            (i.command, round(i.lat_deg * 1e7)) for i in items
        ]
    assert [(i.command, i.alt_m) for i in console.download_mission("n4")] == [(i.command, i.alt_m) for i in items]


def test_a_node_that_forgets_the_upload_midway_is_offered_the_mission_again(swarm, monkeypatch):
    """A vehicle that reboots mid-upload (or a simulation reset) forgets the transfer and answers
    the items that follow MISSION_ACK ERROR ("no transfer", as PX4); the console starts over, once."""
    from imflysim.mavlink import endpoint

    console, autopilots = swarm
    on_item = endpoint.HANDLERS["MISSION_ITEM_INT"]
    forgot = []

    def forgetful(ep, link, msg):
        on_item(ep, link, msg)
        if ep.index == 2 and not forgot and link.upload is not None and len(link.upload.items) == 5:
            link.upload = None  # "rebooted": item 5 finds no transfer
            forgot.append(msg.seq)

    monkeypatch.setitem(endpoint.HANDLERS, "MISSION_ITEM_INT", forgetful)
    items = _mission(20)
    res = console.push_mission(["n1", "n2"], items, timeout_s=0.2, retries=1)
    assert forgot == [4]
    assert [r.status for r in res.results] == ["ok", "ok"], res.results
    assert [(i.command, round(i.lat_deg * 1e7)) for i in autopilots[2].mission] == [
        (i.command, round(i.lat_deg * 1e7)) for i in items
    ]


def test_refused_mission_reports_the_ack(swarm):
    console, _ = swarm
    bad = [MissionItem(seq=0, command=16, lat_deg=47.0, lon_deg=8.0, alt_m=30), MissionItem(seq=1, command=31999)]
    res = console.push_mission(["n0"], bad)
    assert res.results[0].status == "refused" and "MISSION_ACK" in res.results[0].message


def test_formation_offsets_and_altitude_separation(swarm):
    console, autopilots = swarm
    items = _mission(5)
    form = Formation(type="ned", offsets={"n1": NedOffset(north_m=50.0, east_m=-20.0)})
    res = console.push_mission(["n0", "n1", "n2"], items, formation_=form, altitude_separation_m=10.0)
    assert res.ok_count == 3
    lead, wing, third = (autopilots[i].mission for i in range(3))
    n, e, _ = frames.geodetic_to_ned(wing[1].lat_deg, wing[1].lon_deg, 0, lead[1].lat_deg, lead[1].lon_deg, 0)
    assert n == pytest.approx(50.0, abs=0.05) and e == pytest.approx(-20.0, abs=0.05)
    assert wing[1].alt_m == lead[1].alt_m + 10 and third[1].alt_m == lead[1].alt_m + 20
    assert third[1].lat_deg == lead[1].lat_deg  # no offset for n2, only its altitude
    assert wing[-1].alt_m == lead[-1].alt_m  # RTL keeps its (unused) altitude


def test_pattern_slots_turn_with_the_path():
    from imflysim.console.formation import per_node

    east = [
        MissionItem(seq=0, command=16, lat_deg=47.0, lon_deg=8.0, alt_m=30),
        MissionItem(seq=1, command=16, lat_deg=47.0, lon_deg=8.01, alt_m=30),
    ]
    out = per_node(east, ["a", "b", "c"], Formation(type="pattern", pattern="line", spacing_m=40.0))
    for k, side in (("b", 1), ("c", -1)):  # b right of the path, c left; flying east, right is south
        n, e, _ = frames.geodetic_to_ned(out[k][1].lat_deg, out[k][1].lon_deg, 0, 47.0, 8.01, 0)
        assert n == pytest.approx(-40.0 * side, abs=0.1) and abs(e) < 0.1
    out = per_node(east, ["a", "b"], Formation(type="pattern", pattern="column", spacing_m=25.0))
    n, e, _ = frames.geodetic_to_ned(out["b"][0].lat_deg, out["b"][0].lon_deg, 0, 47.0, 8.0, 0)
    assert e == pytest.approx(-25.0, abs=0.1) and abs(n) < 0.1
    assert out["a"] == east


def test_commands_fan_out_with_per_node_results(swarm):
    console, autopilots = swarm
    autopilots[1].deny_arm = "no GPS lock"
    try:
        res = console.command(IDS[:3] + ["ghost"], "arm", timeout_s=0.2, retries=1)
    finally:
        autopilots[1].deny_arm = ""
    by = {r.node_id: r for r in res.results}
    assert by["n0"].ok and by["n2"].ok and autopilots[0].armed
    assert by["n1"].status == "denied" and by["n1"].message == "no GPS lock"
    assert by["ghost"].status == "no_answer"
    assert console.command(["n3"], "set_mode", {"mode": "mission"}).ok_count == 1
    assert autopilots[3].mode is FlightMode.MISSION
    console.command(["n3"], "hold")
    assert autopilots[3].mode is FlightMode.HOLD
    console.command(["n4"], "goto", {"lat_deg": 47.01, "lon_deg": 8.02, "alt_amsl_m": 450.0})
    _, lat, lon, alt, _ = autopilots[4].commands[-1]
    assert (round(lat, 6), round(lon, 6), alt) == (47.01, 8.02, 450.0)
    console.command(["n5"], "takeoff", {"alt_amsl_m": 430.0})
    assert autopilots[5].commands[-1][0] == "takeoff" and autopilots[5].commands[-1][1] == pytest.approx(30.0)
    for name in ("mission_start", "continue", "rtl", "land", "disarm"):
        assert console.command(["n5"], name).ok_count == 1, name


def test_a_refusal_longer_than_one_statustext_reaches_the_console_whole(swarm):
    """The node sends a long reason as STATUSTEXT chunks; the console joins them (UTF-8 split between
    two chunks included) and reports the whole text once."""
    console, autopilots = swarm
    reason = "Arming denied: " + "é" * 20 + " — calibrate the magnetometer, then check the GPS antenna (no 3D fix)"
    assert len(reason.encode()) > 100 and reason.encode()[50] & 0xC0 == 0x80  # an é across bytes 49 | 50
    autopilots[1].deny_arm = reason
    try:
        res = console.command(["n1"], "arm", timeout_s=0.3, retries=1)
    finally:
        autopilots[1].deny_arm = ""
    assert res.results[0].status == "denied" and res.results[0].message == reason
    assert reason in console.nodes(["n1"])[0].telemetry.messages


@pytest.mark.parametrize(
    "command, args",
    [
        ("goto", {"lat_deg": 47.0}),
        ("set_mode", {"mode": "acro"}),
        ("arm", {"force": "yes"}),
        ("land", {"now": True}),
        ("takeoff", {"alt_rel_m": -5}),
    ],
)
def test_bad_command_arguments_are_refused_before_sending(swarm, command, args):
    console, _ = swarm
    with pytest.raises(CommandArgsError):
        console.command(["n0"], command, args)


def test_fan_out_is_parallel(swarm):
    """Four silent nodes are asked side by side: each gets its first COMMAND_LONG before
    any gets the retry (one after the other, the first would get both before the second
    heard anything)."""
    import selectors
    import socket
    import threading

    from imflysim.mavlink.decode import decode_datagram

    console, _ = swarm
    sinks = []
    for _ in range(4):  # listen, never answer
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", 0))
        sinks.append(s)
    ghosts = [f"g{k}" for k in range(4)]
    for g, s in zip(ghosts, sinks):
        console.add_external(g, "127.0.0.1", s.getsockname()[1], system_id=90)
    heard: list[tuple[str, int]] = []  # (ghost, confirmation) in the order they arrived
    done = threading.Event()

    def listen():
        sel = selectors.DefaultSelector()
        for g, s in zip(ghosts, sinks):
            sel.register(s, selectors.EVENT_READ, g)
        while not done.is_set():
            for key, _ in sel.select(0.02):
                for m in decode_datagram(key.fileobj.recv(65535)).messages:
                    if m.get_type() == "COMMAND_LONG":
                        heard.append((key.data, m.confirmation))
        sel.close()

    listener = threading.Thread(target=listen)
    listener.start()
    try:
        res = console.command(ghosts, "hold", timeout_s=0.2, retries=1)
        assert all(r.status == "no_answer" for r in res.results)
    finally:
        done.set()
        listener.join()
        for g in ghosts:
            console.remove(g)
        for s in sinks:
            s.close()
    firsts = [k for k, (_, c) in enumerate(heard) if c == 0]
    retries = [k for k, (_, c) in enumerate(heard) if c == 1]
    assert sorted(g for g, c in heard if c == 0) == ghosts and len(retries) == 4, heard
    assert max(firsts) < min(retries), heard


def test_one_address_one_link(swarm):
    console, _ = swarm
    console.add_external("twin-a", "127.0.0.1", 7, system_id=90)
    try:
        with pytest.raises(IMFlySimError, match="address of 'twin-a'"):
            console.add_external("twin-b", "localhost", 7)  # the same address, by name
        assert "twin-b" not in console.node_ids()
    finally:
        console.remove("twin-a")


def test_close_frees_the_thread():
    console = ConsoleService()
    console.close()
    assert not console._thread.is_alive()


def test_nodes_host_given_by_name_is_answered():
    """Datagrams come back from a numeric address: a host name for the nodes is resolved first."""
    endpoints, _, offset = free_stub_endpoints(1)
    console = ConsoleService(port_offset=offset, node_host="localhost")
    try:
        console.sync_nodes([NodeSpec("n0", 0, "red")])
        res = console.push_params(["n0"], {"NAV_ACC_RAD": 4.0}, timeout_s=0.3, retries=2)
        assert res.results[0].status == "ok", res.results
    finally:
        console.close()
        endpoints.close()
    with pytest.raises(IMFlySimError, match="cannot resolve the nodes' host 'no-such-host.invalid'"):
        ConsoleService(node_host="no-such-host.invalid")


def test_links_share_sockets_and_every_node_is_heard():
    """LINKS_PER_SOCKET + 6 nodes at their own addresses: two console sockets, and each node's heartbeat,
    sent back to whichever socket heard from it, reaches that node's link."""
    import socket

    from pymavlink.dialects.v20 import common as mav

    from imflysim.console.service import LINKS_PER_SOCKET
    from imflysim.mavlink.link import encode

    nodes = []
    for _ in range(LINKS_PER_SOCKET + 6):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", 0))
        s.settimeout(5)
        nodes.append(s)
    console = ConsoleService()
    try:
        for k, s in enumerate(nodes):
            console.add_external(f"v{k}", "127.0.0.1", s.getsockname()[1], system_id=k + 1)
        consoles = set()
        for k, s in enumerate(nodes):
            _, console_addr = s.recvfrom(65535)  # the console's first heartbeat
            consoles.add(console_addr)
            tx = mav.MAVLink(None, srcSystem=k + 1, srcComponent=1)
            s.sendto(encode(mav.MAVLink_heartbeat_message(2, mav.MAV_AUTOPILOT_PX4, 0, 0, 3, 3), tx), console_addr)
        assert len(consoles) == 2  # LINKS_PER_SOCKET links on one socket, 6 on the next
        assert console.wait_connected(timeout_s=10) == []
    finally:
        console.close()
        for s in nodes:
            s.close()


def test_texts_without_a_short_last_chunk_are_given_out_after_a_second():
    """A text of exactly 100 bytes (two full chunks, as PX4 sends it) or one whose last chunk was lost
    is given out with what came once it is a second old; an id-0 text at once."""
    from imflysim.mavlink.statustext import StatustextAssembler, statustext

    asm = StatustextAssembler(max_age_s=1.0)
    hundred = statustext("a" * 100)
    lost = statustext("b" * 70)[:1]
    assert [asm.add(m, 10.0) for m in hundred + lost] == [[], [], []]
    assert asm.expire(10.5) == []
    [short] = asm.add(statustext("now")[0], 10.9)
    assert short.text == "now"
    assert sorted(m.text for m in asm.expire(11.0)) == ["a" * 100, "b" * 50]
    assert asm.pending == {}


def test_the_console_link_streams_what_the_console_reads():
    """A node's console link streams the GCS set less what the console never reads: the two lists agree."""
    from imflysim.console.telemetry import READS
    from imflysim.mavlink import px4

    assert set(px4.CONSOLE_RATES_HZ) == READS - {"STATUSTEXT"}  # STATUSTEXT is an event, never streamed
    assert all(px4.CONSOLE_RATES_HZ[name] == px4.NORMAL_RATES_HZ[name] for name in px4.CONSOLE_RATES_HZ)
