"""Swarms past 254 vehicles: one MAVLink network (port block) per 254 nodes, system ids from 1 in each.

A MAVLink system id is one byte, so node i is system ``i % 254 + 1`` of network ``i // 254``, whose
ports are ``NETWORK_PORT_STRIDE`` (1000) above the previous network's (``imflysim.ports``). These
tests check the layout for 1,000 nodes and reach 300 real nodes (JSBSim + autopilot) over UDP.
"""

from __future__ import annotations

import os
import socket
import time

import pytest
from pymavlink.dialects.v20 import common as mav

from imflysim.autopilot.commands import ParamSet
from imflysim.mavlink import MavlinkService
from imflysim.ports import MAX_SYSTEMS_PER_NETWORK, NETWORK_PORT_STRIDE, mavlink_ports, node_ports
from imflysim.sim.runner import SimRunner
from imflysim.sim.simulation import Simulation
from scenario_factory import make_scenario

BOUND = ("gcs_local", "offboard_local", "console_local")
REMOTE = ("gcs_remote", "offboard_remote")


def _ports(p) -> list[int]:
    return [getattr(p, f) for f in BOUND + REMOTE]


def test_a_thousand_nodes_have_distinct_ports_and_a_system_id_per_network():
    nodes = [node_ports(i) for i in range(1000)]
    bound = [getattr(p, f) for p in nodes for f in BOUND]
    assert len(set(bound)) == len(bound)  # no two links of any node share a bound port
    for kind in BOUND:
        pairs = {(getattr(p, kind), p.system_id) for p in nodes}
        assert len(pairs) == 1000
    assert {p.system_id for p in nodes} == set(range(1, 255))
    for i in (0, 253, 254, 507, 508, 999):
        net, k = divmod(i, MAX_SYSTEMS_PER_NETWORK)
        p = node_ports(i)
        assert p.system_id == k + 1 and p.gcs_remote == 14550 + net * NETWORK_PORT_STRIDE
        assert p.offboard_local == 14580 + k + net * NETWORK_PORT_STRIDE
    # nothing we bind is a port a ground station of any network listens on
    assert not set(bound) & {p.gcs_remote for p in nodes}
    assert max(bound) < 65536


def test_ports_beyond_the_udp_range_are_refused_with_the_node_named():
    with pytest.raises(ValueError, match=r"node 999.*port 6\d{4} .*beyond 65535"):
        node_ports(999, port_offset=44_000)
    with pytest.raises(ValueError, match="outside one MAVLink network"):
        mavlink_ports(254)


def _free_offset(count: int) -> int:
    """A port offset at which every port of ``count`` nodes is free now (distinct per process)."""
    for attempt in range(40):
        off = 20_000 + ((os.getpid() * 7 + attempt * 37) % 60) * 50
        ports = {port for i in range(count) for port in _ports(node_ports(i, off))}
        socks = []
        try:
            for port in sorted(ports):
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                socks.append(s)
                s.bind(("127.0.0.1", port))
            return off
        except OSError:
            continue
        finally:
            for s in socks:
                s.close()
    raise RuntimeError("no free port block for the swarm")


@pytest.mark.slow
def test_300_nodes_are_reachable_over_mavlink_each_at_its_port_and_system_id():
    count = 300
    scenario = make_scenario(
        groups=[
            {
                "name": "q",
                "count": count,
                "model": "imfly_quad",
                "camp": "blue",
                "altitude_m": 0,
                "layout": {"type": "grid", "spacing_m": 10},
            }
        ]
    )
    runner = SimRunner(scenario, factory=Simulation)  # not started: its thread answers the commands
    off = _free_offset(count)
    gcs_net1 = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # a QGroundControl on the second network
    gcs_net1.bind(("127.0.0.1", node_ports(MAX_SYSTEMS_PER_NETWORK, off).gcs_remote))
    gcs_net1.settimeout(0.2)
    svc = MavlinkService.for_runner(runner, port_offset=off)
    client = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    client.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 8 << 20)
    client.bind(("127.0.0.1", 0))
    client.settimeout(0.2)
    try:
        # every node gets its own value of a parameter, through the shard boundary
        done = []
        for i in range(count):
            runner.simulation.submit(i, ParamSet("MIS_TAKEOFF_ALT", 2.0 + i * 0.01), done.append)
        deadline = time.monotonic() + 60
        while len(done) < count and time.monotonic() < deadline:
            time.sleep(0.05)
        assert len(done) == count and all(r.accepted for r in done)
        # ...and a ground station reads it back from each node's offboard port, addressed to its system id
        tx = mav.MAVLink(None, srcSystem=255, srcComponent=190)
        rx = mav.MAVLink(None)
        rx.robust_parsing = True
        answers: dict[tuple[int, int], float] = {}
        for _attempt in range(5):
            for i in range(count):
                p = node_ports(i, off)
                if (p.offboard_local, p.system_id) in answers:
                    continue
                msg = tx.param_request_read_encode(p.system_id, 1, b"MIS_TAKEOFF_ALT", -1)
                client.sendto(msg.pack(tx), ("127.0.0.1", p.offboard_local))
            until = time.monotonic() + 3.0
            while len(answers) < count and time.monotonic() < until:
                try:
                    data, (_, port) = client.recvfrom(65535)
                except TimeoutError:
                    continue
                for m in rx.parse_buffer(data) or []:
                    if m.get_type() == "PARAM_VALUE" and m.param_id == "MIS_TAKEOFF_ALT":
                        answers[(port, m.get_srcSystem())] = m.param_value
            if len(answers) == count:
                break
        expected = {
            (node_ports(i, off).offboard_local, i % MAX_SYSTEMS_PER_NETWORK + 1): 2.0 + i * 0.01 for i in range(count)
        }
        assert set(answers) == set(expected)  # 300 distinct (port, system id), every one answered
        assert all(abs(answers[k] - v) < 1e-4 for k, v in expected.items())  # ...by its own node
        # the second network's GCS link streams to that network's ground-station port
        heard = set()
        until = time.monotonic() + 5.0
        while len(heard) < count - MAX_SYSTEMS_PER_NETWORK and time.monotonic() < until:
            try:
                data, (_, port) = gcs_net1.recvfrom(65535)
            except TimeoutError:
                continue
            for m in rx.parse_buffer(data) or []:
                if m.get_type() == "HEARTBEAT":
                    heard.add((port, m.get_srcSystem()))
        assert heard == {
            (node_ports(i, off).gcs_local, i - MAX_SYSTEMS_PER_NETWORK + 1)
            for i in range(MAX_SYSTEMS_PER_NETWORK, count)
        }
    finally:
        client.close()
        gcs_net1.close()
        svc.close()
        runner.close()
