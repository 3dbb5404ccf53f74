"""A mixed swarm (built-in and PX4 nodes in one scenario) as the server shows and reaches it, without PX4.

The server's console links to each node where it answers: a built-in node at its own console
link (15060 + i + the port offset), a PX4 SITL node at PX4's own GCS port (18570 + i, system id
i + 1: PX4 binds it whatever our port offset, and has no console port). ``GET /api/nodes`` says
what flies each node (``flown_by``, with ``link`` the referee's SIL/HIL column). The same swarm
against real PX4 flies one console mission in ``tests/test_px4_real.py``.
"""

from __future__ import annotations

import numpy as np
from fastapi.testclient import TestClient

from imflysim.api import create_app
from imflysim.ports import node_ports
from imflysim.px4sim.link import LinkPhase
from imflysim.px4sim.peer import Px4Peer
from imflysim.referee import status as referee_status
from imflysim.runtime import Runtime
from imflysim.settings import Settings
from imflysim.sim.simulation import Simulation
from mavlink_client import free_offset
from px4_helpers import builtin_group, free_tcp_base, px4_group, px4_scenario, stock_wing_group


def _mixed_runtime(tmp_path, offset: int) -> Runtime:
    scenario = px4_scenario(px4_group(free_tcp_base(2), count=2), builtin_group(1), stock_wing_group())
    settings = Settings(
        mavlink=True, mavlink_port_offset=offset, referee_port=0, autostart=False, scenarios_dir=tmp_path
    )
    return Runtime(settings, scenario, speed=None)


def test_the_server_console_links_px4_nodes_at_px4s_own_ports_and_builtin_nodes_at_their_console_ports(tmp_path):
    offset = free_offset()
    runtime = _mixed_runtime(tmp_path, offset)
    try:
        with TestClient(create_app(runtime.settings, runtime)) as client:
            links = {n.node_id: n.link for n in client.app.state.console.nodes()}
            listed = {n["node_id"]: n for n in client.get("/api/console/nodes").json()}
    finally:
        runtime.close()
    builtin = node_ports(2, offset)
    assert {n: (link.address, link.system_id) for n, link in links.items() if n != "wing"} == {
        "px-1": ("127.0.0.1:18570", 1),  # PX4 SITL instance 0's GCS link, not shifted by the offset
        "px-2": ("127.0.0.1:18571", 2),
        "quad": (f"127.0.0.1:{builtin.console_local}", builtin.system_id),
    }
    assert listed["px-2"]["link"]["address"] == "127.0.0.1:18571"  # what the console page shows


def test_get_api_nodes_says_what_flies_each_node_as_the_referee_column_does(tmp_path):
    runtime = _mixed_runtime(tmp_path, free_offset())
    try:
        with TestClient(create_app(runtime.settings, runtime)) as client:
            listed = client.get("/api/nodes").json()
            details = {n["node_id"]: client.get(f"/api/nodes/{n['node_id']}").json() for n in listed}
        snap = runtime.runner.latest
    finally:
        runtime.close()
    assert {n["node_id"]: (n["flown_by"], n["link"]) for n in listed} == {
        "px-1": ("px4", "sil"),
        "px-2": ("px4", "sil"),
        "quad": ("builtin", "sil"),
        "wing": ("none", "sil"),  # a stock model: the built-in autopilot has no inner loops to fly it with
    }
    assert {k: d["flown_by"] for k, d in details.items()} == {n["node_id"]: n["flown_by"] for n in listed}
    table = referee_status.StatusTable()
    column = [c.key for c in table.columns].index("link")
    assert [row[column] for row in table.rows(snap)] == ["PX4 SITL", "PX4 SITL", "built-in", "none"]


def test_builtin_nodes_fly_bit_for_bit_the_same_with_or_without_a_px4_group_in_their_shard():
    """In a mixed shard the built-in nodes step while PX4 computes its answer (docs/px4.md, "Lockstep"): they do
    not depend on the PX4 nodes within a frame, so they fly exactly as in a swarm without PX4, and the PX4 node is
    in lockstep meanwhile (one peer answer per step)."""
    base = free_tcp_base(1)
    builtin = dict(builtin_group(2), sensors={"gps": {"enabled": True}, "imu": {"enabled": True}})
    mixed = Simulation(px4_scenario(px4_group(base), builtin))
    alone = Simulation(px4_scenario(builtin))
    peer = Px4Peer(base, policy="hover", target_alt_agl_m=20.0).start()
    try:
        mixed.step()
        alone.step()
        first = alone.latest.states.copy()
        for _ in range(150):  # 3 s at 50 snapshots a second
            mixed.step()
            alone.step()
        node = mixed.shards[0].px4.by_row[0]
        assert node.link.phase is LinkPhase.LOCKSTEP and node.frames > 500 and peer.record.answers == node.frames
        assert mixed.time_s == alone.time_s
        assert [i.node_id for i in mixed.nodes[1:]] == [i.node_id for i in alone.nodes] == ["quad-1", "quad-2"]
        assert not np.array_equal(alone.latest.states, first)  # they fly (real JSBSim, their autopilots)
        assert np.array_equal(mixed.latest.states[1:], alone.latest.states)
        assert np.array_equal(mixed.latest.autopilot.mode[1:], alone.latest.autopilot.mode)
    finally:
        peer.stop()
        mixed.close()
        alone.close()
