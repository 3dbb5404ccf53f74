"""The server with its shards in two worker processes: ``GET /api/sim/workers``, each node's host and ports
in ``GET /api/nodes``, a worker killed with SIGKILL shown lost on REST and the stream at once (paused: no
step needed to see it), the rest flying on, and ``POST /api/sim/workers/{id}/restart`` bringing it back."""

from __future__ import annotations

import os
import signal
import textwrap

import pytest
from fastapi.testclient import TestClient

from api_helpers import wait_for
from imflysim.api import create_app
from imflysim.api.stream import decode_frame
from imflysim.runtime import Runtime
from imflysim.settings import Settings
from imflysim.sim.node import NodeStatus
from mavlink_client import free_offset

YAML = textwrap.dedent("""\
    name: workers
    origin: {lat_deg: 47.0, lon_deg: 8.0, alt_m: 400}
    camps: [{name: blue}, {name: red}]
    groups:
      - {name: a, count: 2, model: imfly_quad, camp: blue, altitude_m: 30, estimator: truth}
      - {name: b, count: 1, model: imfly_quad, camp: red, altitude_m: 30, estimator: truth,
         layout: {center: {north_m: 100}}}
    """)


@pytest.fixture
def served(tmp_path):
    scenario = tmp_path / "workers.yaml"
    scenario.write_text(YAML)
    offset = free_offset()
    settings = Settings(scenario=scenario, referee_port=0, mavlink_port_offset=offset, workers=2)
    runtime = Runtime(settings, speed=2.0)
    try:
        with TestClient(create_app(settings, runtime)) as client:
            yield client, runtime, offset
    finally:
        runtime.close()


def test_nodes_list_their_shard_host_and_mavlink_ports(served):
    client, runtime, offset = served
    workers = client.get("/api/sim/workers").json()
    assert workers["host_kind"] == "worker" and workers["faults"] == []
    by_id = {w["id"]: w for w in workers["workers"]}
    assert sorted(by_id) == [0, 1]
    assert sorted(map(sorted, (w["nodes"] for w in by_id.values()))) == [["a-1", "a-2"], ["b"]]
    assert all(w["alive"] and w["state"] == "alive" and w["pid"] not in (0, os.getpid()) for w in by_id.values())
    shard_of = {node: w["id"] for w in by_id.values() for node in w["nodes"]}
    nodes = client.get("/api/nodes").json()
    for n in nodes:
        assert n["shard"] == shard_of[n["node_id"]]
        assert n["shard_host"] == by_id[n["shard"]]["host"]
        assert n["host"] == "127.0.0.1"
        i = n["index"]
        assert n["mavlink"] == {
            "system_id": i + 1,
            "gcs_local_port": 18570 + i + offset,
            "gcs_remote_port": 14550 + offset,
            "offboard_local_port": 14580 + i + offset,
            "offboard_remote_port": 14540 + i + offset,
        }


def test_a_killed_worker_is_lost_on_every_surface_and_restart_brings_it_back(served):
    client, runtime, _ = served
    workers = client.get("/api/sim/workers").json()["workers"]
    victim = next(w for w in workers if w["nodes"] == ["b"])
    with client.websocket_connect("/api/stream") as ws:
        assert ws.receive()["text"]  # the node table
        os.kill(victim["pid"], signal.SIGKILL)  # the simulation is ready (not stepping): only the watcher can see it

        def lost():
            nodes = {n["node_id"]: n["status"] for n in client.get("/api/nodes").json()}
            return nodes if nodes["b"] == "lost" else None

        nodes = wait_for(lost, what="the killed worker's node to be lost")
        assert nodes["a-1"] == nodes["a-2"] == "active"
        b1 = next(n["index"] for n in client.get("/api/nodes").json() if n["node_id"] == "b")
        while True:  # the stream (the referee and the console read the same snapshot) shows it lost
            frame = decode_frame(ws.receive()["bytes"])
            if frame.status[b1] == NodeStatus.LOST:
                break
        assert frame.state == "ready" and frame.frame == 0, "seen without a step"
        assert sorted(frame.status.tolist()) == [NodeStatus.ACTIVE, NodeStatus.ACTIVE, NodeStatus.LOST]
    listed = client.get("/api/sim/workers").json()
    dead = next(w for w in listed["workers"] if w["id"] == victim["id"])
    assert dead["alive"] is False and dead["state"] == "lost" and "died" in dead["lost_reason"]
    assert [f["kind"] for f in listed["faults"]] == ["died"] and listed["faults"][0]["worker"] == victim["id"]
    detail = client.get("/api/nodes/b").json()
    assert detail["status"] == "lost" and "died" in detail["state"]["crash_reason"]

    client.post("/api/sim/start")
    t0 = client.get("/api/sim").json()["time_s"]
    wait_for(lambda: client.get("/api/sim").json()["time_s"] > t0 + 0.5, what="the rest to fly on")
    assert client.get("/api/nodes/a-1").json()["status"] == "active"

    assert client.post("/api/sim/workers/7/restart").status_code == 404
    restarted = client.post(f"/api/sim/workers/{victim['id']}/restart")
    assert restarted.status_code == 200, restarted.text
    back = next(w for w in restarted.json()["workers"] if w["id"] == victim["id"])
    assert back["alive"] and back["pid"] != victim["pid"]
    assert [f["kind"] for f in restarted.json()["faults"]] == ["died", "restarted"]
    wait_for(lambda: client.get("/api/nodes/b").json()["status"] == "active", what="the node back")
    t1 = client.get("/api/sim").json()["time_s"]
    wait_for(lambda: client.get("/api/sim").json()["time_s"] > t1 + 0.5, what="the swarm to fly on")
    assert {n["status"] for n in client.get("/api/nodes").json()} == {"active"}

    client.post("/api/sim/reset")  # a reset builds every worker again
    assert all(w["alive"] for w in client.get("/api/sim/workers").json()["workers"])
