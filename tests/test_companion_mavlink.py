"""Inter-UAV messages over the nodes' MAVLink endpoints (issue 16, ``mavlink/tunnel.py``): real pymavlink clients
on real UDP, one per node's offboard port as a companion computer, send TUNNELs that go on the nodes' radios through
the data link (the radio model: range, camp channels) and come back as TUNNELs on the receivers' endpoints; a node
out of range hears nothing; bad input is refused with a STATUSTEXT and sends nothing. The simulation is real JSBSim
quadrotors with the built-in autopilot, stepped by the test; the endpoints are the MAVLink service's.
"""

from __future__ import annotations

import json
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as mav

from imflysim.mavlink import MavlinkService, tunnel
from imflysim.ports import node_ports
from imflysim.sim.simulation import Simulation
from mavlink_client import Client, free_offset
from scenario_factory import make_scenario

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "companion_tunnel.py"
WAIT_S = 10.0
"""How long a client waits for a TUNNEL that is due at once (a generous bound on a loaded machine, not a measure)."""


def _quads(name: str, count: int, north_m: float, camp: str = "red") -> dict:
    return {
        "name": name,
        "count": count,
        "model": "imfly_quad",
        "camp": camp,
        "altitude_m": 30,
        "estimator": "truth",
        "layout": {"type": "line", "spacing_m": 10, "center": {"north_m": north_m, "east_m": 0}},
    }


# a-1 and a-2 fly 10 m apart; far is 20 km north, beyond the Wi-Fi mesh's 5 km hard range
SCENARIO = dict(
    groups=[_quads("a", 2, 0.0), _quads("far", 1, 20_000.0)],
    datalink={"inter_uav": {"radio": {"preset": "wifi_mesh_2g4"}}},
)
A1, A2, FAR = 0, 1, 2


@pytest.fixture
def companions() -> Iterator[tuple[Simulation, MavlinkService, list[Client]]]:
    sim = Simulation(make_scenario(**SCENARIO))
    off = free_offset()
    svc = MavlinkService(sim, port_offset=off).start()
    clients = []
    try:
        for i in (A1, A2, FAR):
            p = node_ports(i, off)
            # each node's companion computer: its vehicle's system id, the onboard computer's component
            clients.append(Client(p.offboard_local, target=p.system_id, sysid=p.system_id, compid=191))
        yield sim, svc, clients
    finally:
        for c in clients:
            c.sock.close()
        svc.close()
        sim.close()


def tunnel_msg(payload: bytes, target_system: int = 0, payload_type: int = tunnel.TO_TARGET, length=None):
    return mav.MAVLink_tunnel_message(
        target_system, 0, payload_type, len(payload) if length is None else length, payload.ljust(128, b"\0")
    )


def subscribe(svc: MavlinkService, clients: list[Client]) -> None:
    """Every companion sends an empty TUNNEL: it subscribes its link (and latches it: the link streams to it)."""
    for i, c in enumerate(clients):
        c.send(tunnel_msg(b""))
        assert c.wait("HEARTBEAT", WAIT_S) is not None  # streamed to this client: the service has handled it
        assert svc.endpoints[i].companion is not None, f"node {i} did not take the subscription"


def fly_until_heard(sim: Simulation, client: Client, expected: int, cond=lambda m: True) -> list:
    """Step the simulation (the data link routes at every boundary) until ``client`` got ``expected`` TUNNELs."""
    got = []
    for _ in range(200):
        sim.step()
        while (m := client.wait("TUNNEL", 0.02, cond)) is not None:
            got.append(m)
        if len(got) >= expected:
            break
    while len(got) < expected and (m := client.wait("TUNNEL", WAIT_S, cond)) is not None:
        got.append(m)
    return got


def test_a_companion_tunnel_goes_through_the_data_link_to_the_other_companions_in_range(companions):
    sim, svc, (c1, c2, c_far) = companions
    subscribe(svc, [c1, c2, c_far])
    c1.send(tunnel_msg(b"hello from a-1"))  # broadcast
    c1.send(tunnel_msg(b"to far", target_system=node_ports(FAR).system_id))  # unicast, out of range
    c1.send(tunnel_msg(b"to my group", payload_type=tunnel.TO_GROUP))
    heard = sorted(fly_until_heard(sim, c2, 2), key=lambda m: bytes(m.payload))  # either may go on the air first
    assert len(heard) == 2
    for m, text in zip(heard, (b"hello from a-1", b"to my group")):
        # from a-1's companion, to a-2's, the payload as sent
        assert (m.get_srcSystem(), m.get_srcComponent()) == (1, tunnel.COMPANION_COMPONENT)
        assert (m.target_system, m.target_component, m.payload_type) == (2, 191, tunnel.TO_TARGET)
        assert bytes(m.payload[: m.payload_length]) == text
    assert svc.endpoints[A1].counters["tunnel_sent"] == 3
    # through the radio: a-1 sent three messages, a-2 received two with a level; far was out of range
    rows = sim.datalink.read(lambda link: link.link_stats(node_id="a-1"))
    by_pair = {(r["src"], r["dst"]): r for r in rows}
    assert by_pair[("a-1", "a-2")]["delivered"] == 2 and by_pair[("a-1", "a-2")]["rssi_dbm"] is not None
    assert by_pair[("a-1", "far")]["delivered"] == 0 and by_pair[("a-1", "far")]["dropped"] == {"range": 1}
    # the far companion's TUNNELs would have gone out in the same pass as a-2's: it got none
    assert c_far.wait("TUNNEL", 0.5) is None
    assert svc.endpoints[FAR].counters["tunnel_delivered"] == 0
    # and back: a-2 answers a-1 alone
    c2.send(tunnel_msg(b"ack", target_system=1))
    [back] = fly_until_heard(sim, c1, 1)
    assert back.get_srcSystem() == 2 and back.target_system == 1 and bytes(back.payload[:3]) == b"ack"


def test_a_bad_tunnel_is_refused_with_a_statustext_and_sends_nothing(companions):
    sim, svc, (c1, c2, _) = companions
    subscribe(svc, [c1, c2])
    for bad, words in (
        (tunnel_msg(b"x", target_system=9), "target_system 9 is no node"),
        (tunnel_msg(b"x", target_system=1), "is the node itself"),
        (tunnel_msg(b"x", length=200), "payload_length 200 > 128"),
        (tunnel_msg(b"x", target_system=2, payload_type=tunnel.TO_CAMP), "group/camp goes to system 0, not 2"),
    ):
        c1.send(bad)
        text = c1.wait("STATUSTEXT", WAIT_S, lambda m: "TUNNEL refused" in m.text)
        assert text is not None and words in text.text, words
        assert text.severity == mav.MAV_SEVERITY_WARNING
    c1.send(tunnel_msg(b"x", payload_type=12345))  # another vendor's tunnel: not ours, ignored
    c1.send(tunnel_msg(b"fine"))
    [m] = fly_until_heard(sim, c2, 1)
    assert bytes(m.payload[:4]) == b"fine"
    counters = svc.endpoints[A1].counters
    assert counters["tunnel_rejected"] == 4 and counters["tunnel_sent"] == 1 and counters["rx_ignored"] >= 1
    assert sim.datalink.read(lambda link: int(link.messages_sent[A1])) == 1  # only the good one went on the air


@pytest.mark.slow
def test_the_shipped_tunnel_example_hears_and_is_heard_through_the_data_link(companions):
    sim, svc, (c1, _, _) = companions
    subscribe(svc, [c1])
    a2 = node_ports(A2, svc.port_offset)
    example = subprocess.Popen(
        [sys.executable, str(EXAMPLE), "--port", str(a2.offboard_local), "--sysid", str(a2.system_id),
         "--seconds", "8", "--text", "hi"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    from_example = []
    steps = 0
    while example.poll() is None:  # fly while it runs: a-1's companion sends every 10 boundaries
        sim.step()
        steps += 1
        if steps % 10 == 0:
            c1.send(tunnel_msg(b"from a-1"))
        while (m := c1.wait("TUNNEL", 0.01)) is not None:
            from_example.append(m)
    out, err = example.communicate()
    assert example.returncode == 0, err
    summary = json.loads(out.strip().splitlines()[-1])
    assert summary["sent"] >= 2 and summary["refused"] == [], summary
    assert summary["heard_from"] == [1] and summary["heard"] >= 2, summary
    texts = [bytes(m.payload[: m.payload_length]) for m in from_example]
    assert all(m.get_srcSystem() == 2 for m in from_example) and b"hi #0 from system 2" in texts, texts
