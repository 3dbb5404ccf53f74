"""Acceptance: the console against the real nodes of the default scenario (14 nodes, JSBSim + autopilots).

Every push is verified independently of the console: plain pymavlink, on each node's
offboard/API port, reads the parameters and the mission back. A node that does not
answer, and a value a node refuses, get their own errors while the rest succeed.
"""

from __future__ import annotations

import time

import pytest
from pymavlink import mavutil

from console_stub import real_swarm
from imflysim.console import ConsoleService, NodeSpec, mission_files
from imflysim.mavlink import px4
from imflysim.mavlink.service import node_ports
from imflysim.settings import PROJECT_ROOT
from imflysim.sim.scenarios import load_scenario

PARAMS = {
    "BAT1_CAPACITY": 4200.0,
    "BAT1_N_CELLS": 4,
    "BAT1_R_INTERNAL": 0.01,
    "BAT1_V_CHARGED": 4.1,
    "BAT1_V_EMPTY": 3.5,
    "BAT_CRIT_THR": 0.08,
    "BAT_EMERGEN_THR": 0.06,
    "BAT_LOW_THR": 0.2,
    "COM_ARM_WO_GPS": 1,
    "COM_DISARM_LAND": 3.0,
    "COM_LOW_BAT_ACT": 2,
    "COM_OF_LOSS_T": 2.0,
    "MIS_TAKEOFF_ALT": 12.0,
    "NAV_ACC_RAD": 6.0,
    "RTL_DESCEND_ALT": 25.0,
    "RTL_LAND_DELAY": 1.0,
    "RTL_RETURN_ALT": 70.0,
    "RTL_TYPE": 1,
}


@pytest.fixture(scope="module")
def swarm():
    yield from _swarm()


@pytest.fixture
def fresh_swarm():
    """The default scenario's nodes and a console, for one test (no client has talked to them yet)."""
    yield from _swarm()


@pytest.fixture
def swarm_in_two_workers():
    """The default scenario's nodes in two worker processes, and a console."""
    yield from _swarm(workers=2)


def _swarm(workers: int = 1):
    scenario = load_scenario(PROJECT_ROOT / "scenarios" / "default.yaml")
    runner, endpoints, offset = real_swarm(scenario, workers=workers)
    console = ConsoleService(port_offset=offset)
    nodes = runner.latest.nodes
    console.sync_nodes([NodeSpec(n.node_id, n.index, n.camp, n.group) for n in nodes])
    try:
        assert console.wait_connected(timeout_s=10) == []
        if workers == 1:
            yield console, [n.node_id for n in nodes], offset
        else:
            yield console, [n.node_id for n in nodes], offset, runner
    finally:
        console.close()
        endpoints.close()
        runner.close()


def test_qgc_and_mavsdk_ports_stay_theirs_while_the_console_talks_to_every_node(fresh_swarm):
    """The console has a link of its own per node: a ground station on the GCS port (QGroundControl's
    14550, here + offset) sees all 14 vehicles, each on one link with no sequence gap, and answering
    them as QGC does takes nothing from the console; a client on node 0's offboard port (MAVSDK's
    14540) gets the full onboard stream, gap-free, at the same time.

    A swarm of its own: a link latches onto the first client that talks to it, for good (PX4), and
    the other tests here verify pushes from sockets of their own on every offboard port. First in the
    module, so that its swarm is gone before the module's is made."""
    import socket
    import threading

    from pymavlink.dialects.v20 import common as mav

    console, ids, offset = fresh_swarm
    p0 = node_ports(0, offset)
    gcs, api = (socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(2))
    gcs.bind(("127.0.0.1", p0.gcs_remote))
    api.bind(("127.0.0.1", p0.offboard_remote))
    received: dict[str, list] = {"gcs": [], "api": []}
    stop = threading.Event()

    def listen(name: str, sock: socket.socket, sysid: int) -> None:
        """udpin, as QGC and MAVSDK: read everything; once a second, a heartbeat to every sender."""
        tx = mav.MAVLink(None, srcSystem=sysid, srcComponent=190)
        hb = mav.MAVLink_heartbeat_message(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 4, 3)
        sock.settimeout(0.05)
        senders: set = set()
        next_hb = 0.0
        while not stop.is_set():
            try:
                data, addr = sock.recvfrom(65535)
                received[name].append((data, addr))
                senders.add(addr)
            except TimeoutError:
                pass
            if time.monotonic() >= next_hb:
                next_hb = time.monotonic() + 1.0
                for addr in senders:
                    sock.sendto(hb.pack(tx), addr)
                    tx.seq = (tx.seq + 1) % 256

    threads = [
        threading.Thread(target=listen, args=("gcs", gcs, 255)),
        threading.Thread(target=listen, args=("api", api, 245)),
    ]
    for t in threads:
        t.start()
    try:
        before = {n.node_id: n.link.rx_messages for n in console.nodes()}
        end = time.monotonic() + 4.0
        reads = 0
        while time.monotonic() < end:  # the console keeps working meanwhile
            res = console.read_params(ids, ["NAV_ACC_RAD", "RTL_RETURN_ALT"])
            assert [r.status for r in res.results] == ["ok"] * 14
            reads += 1
        after = console.nodes()
    finally:
        stop.set()
        for t in threads:
            t.join(5)
        gcs.close()
        api.close()

    def streams(datagrams) -> dict:
        out: dict = {}
        for data, addr in datagrams:
            for m in mav.MAVLink(None).parse_buffer(data) or []:
                out.setdefault(m.get_srcSystem(), {}).setdefault(addr, []).append(m)
        return out

    def gaps(msgs) -> list:
        seqs = [m.get_seq() for m in msgs]
        return [(a, b) for a, b in zip(seqs, seqs[1:]) if (b - a) % 256 != 1]

    seen = streams(received["gcs"])
    assert sorted(seen) == list(range(1, 15))  # every vehicle ...
    for sysid, by_addr in seen.items():
        assert list(by_addr) == [("127.0.0.1", node_ports(sysid - 1, offset).gcs_local)], sysid  # ... on its GCS link
        msgs = by_addr[("127.0.0.1", node_ports(sysid - 1, offset).gcs_local)]
        assert {"HEARTBEAT", "GLOBAL_POSITION_INT", "ATTITUDE"} <= {m.get_type() for m in msgs}, sysid
        assert not gaps(msgs), (sysid, gaps(msgs)[:5])
    api_seen = streams(received["api"])
    assert list(api_seen) == [1] and list(api_seen[1]) == [("127.0.0.1", p0.offboard_local)]
    onboard = api_seen[1][("127.0.0.1", p0.offboard_local)]
    assert sum(m.get_type() == "ATTITUDE_QUATERNION" for m in onboard) > 20  # the onboard set, once it spoke
    assert not gaps(onboard), gaps(onboard)[:5]
    assert reads >= 2 and all(n.link.state == "connected" for n in after)
    assert all(n.link.rx_messages > before[n.node_id] + 40 for n in after)  # the console's streams went on


def _independent(index: int, offset: int):
    """A plain pymavlink connection to a node's offboard/API port (not the console's)."""
    port = node_ports(index, offset).offboard_local
    conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=200, source_component=191)
    conn.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    return conn, index + 1


def _read_param(conn, sysid: int, name: str) -> float:
    for _ in range(5):
        conn.mav.param_request_read_send(sysid, 1, name.encode(), -1)
        deadline = time.monotonic() + 0.5
        while time.monotonic() < deadline:
            m = conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.1)
            if m is not None and m.get_srcSystem() == sysid and m.param_id == name:
                return px4.decode_param(m.param_value, m.param_type)
    raise AssertionError(f"no PARAM_VALUE {name} from system {sysid}")


def _read_mission(conn, sysid: int) -> list:
    for _ in range(5):
        conn.mav.mission_request_list_send(sysid, 1, 0)
        m = conn.recv_match(type="MISSION_COUNT", blocking=True, timeout=0.5)
        if m is not None and m.get_srcSystem() == sysid:
            break
    else:
        raise AssertionError(f"no MISSION_COUNT from system {sysid}")
    items = []
    for seq in range(m.count):
        for _ in range(5):
            conn.mav.mission_request_int_send(sysid, 1, seq, 0)
            it = conn.recv_match(type="MISSION_ITEM_INT", blocking=True, timeout=0.5)
            if it is not None and it.seq == seq:
                items.append(it)
                break
        else:
            raise AssertionError(f"item {seq} never came from system {sysid}")
    conn.mav.mission_ack_send(sysid, 1, 0, 0)
    return items


def test_push_to_14_nodes_verified_independently(swarm):
    console, ids, offset = swarm
    assert len(ids) == 14
    res = console.push_params(ids, PARAMS)
    assert [r.status for r in res.results] == ["ok"] * 14, [r for r in res.results if r.status != "ok"]
    text = (PROJECT_ROOT / "tests" / "data" / "console" / "square.waypoints").read_text()
    items, _ = mission_files.parse("wpl", text)
    mres = console.push_mission(ids, items)
    assert [r.status for r in mres.results] == ["ok"] * 14, [r for r in mres.results if r.status != "ok"]
    for index in range(14):
        conn, sysid = _independent(index, offset)
        try:
            for name in ("BAT1_N_CELLS", "NAV_ACC_RAD", "RTL_RETURN_ALT", "COM_LOW_BAT_ACT"):
                assert _read_param(conn, sysid, name) == pytest.approx(PARAMS[name], rel=1e-6), (ids[index], name)
            got = _read_mission(conn, sysid)
            assert [(m.command, m.x, m.y, round(m.z, 2)) for m in got] == [
                (it.command, round(it.lat_deg * 1e7), round(it.lon_deg * 1e7), round(it.alt_m, 2)) for it in items
            ]
        finally:
            conn.close()


@pytest.mark.slow
def test_push_to_nodes_across_two_worker_processes(swarm_in_two_workers):
    """One push to every node, their shards in two worker processes: each node answers for itself and reads
    back what was pushed (checked on its own port, not through the console)."""
    console, ids, offset, runner = swarm_in_two_workers
    hosts = runner.simulation.host_infos()
    assert [h.kind for h in hosts] == ["worker", "worker"] and all(h.nodes for h in hosts)
    res = console.push_params(ids, PARAMS)
    assert [r.status for r in res.results] == ["ok"] * len(ids), [r for r in res.results if r.status != "ok"]
    text = (PROJECT_ROOT / "tests" / "data" / "console" / "square.waypoints").read_text()
    items, _ = mission_files.parse("wpl", text)
    mres = console.push_mission(ids, items)
    assert [r.status for r in mres.results] == ["ok"] * len(ids), [r for r in mres.results if r.status != "ok"]
    for index in (hosts[0].nodes[0], hosts[1].nodes[-1]):  # one node in each worker
        conn, sysid = _independent(index, offset)
        try:
            assert _read_param(conn, sysid, "NAV_ACC_RAD") == pytest.approx(PARAMS["NAV_ACC_RAD"], rel=1e-6)
            assert len(_read_mission(conn, sysid)) == len(items)
        finally:
            conn.close()


def test_silent_and_refusing_nodes_get_their_own_errors(swarm):
    console, ids, _ = swarm
    console.add_external("ghost", "127.0.0.1", 9, system_id=99)
    try:
        res = console.push_params(
            ids[:4] + ["ghost"], {"NAV_ACC_RAD": 7.0, "RTL_RETURN_ALT": 9999.0}, timeout_s=0.2, retries=1
        )
    finally:
        console.remove("ghost")
    by = {r.node_id: r for r in res.results}
    assert by["ghost"].status == "no_answer"
    for n in ids[:4]:
        outcome = {o.name: o for o in by[n].params}
        assert outcome["NAV_ACC_RAD"].status == "ok"
        assert outcome["RTL_RETURN_ALT"].status == "refused" and outcome["RTL_RETURN_ALT"].value == 70.0


def test_telemetry_and_commands_over_mavlink(swarm):
    console, ids, _ = swarm
    node = console.nodes([ids[0]])[0]
    assert node.link.state == "connected" and node.link.system_id == 1
    assert node.telemetry.mode is not None and node.telemetry.lat_deg == pytest.approx(32.56, abs=0.05)
    res = console.command(ids[:3], "hold")
    assert all(r.status in ("accepted", "denied", "temporarily_rejected") for r in res.results)
    assert res.ok_count >= 1
