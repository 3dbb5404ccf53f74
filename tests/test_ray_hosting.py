"""Shards as Ray actors (sim/ray_host.py) on a local Ray cluster the tests start: a head with no CPUs and two
worker nodes with one CPU each (ray.cluster_utils: every process on free ports, all of them gone afterwards).

The same scenario and seed, with the same commands at the same frames, give the same states, sensor samples and
estimates bit for bit in this process and in two actors on the two worker nodes; an actor killed with SIGKILL is
reported like a dead worker process (its nodes LOST, the rest fly on) and a restart brings its nodes back."""

from __future__ import annotations

import os
import signal

import numpy as np
import pytest

ray = pytest.importorskip("ray", reason="the Ray host needs the [ray] extra")

from imflysim.autopilot.commands import ArmWhenReady, ChangeSpeed, ParamGet, Takeoff  # noqa: E402
from imflysim.autopilot.interface import CommandResult, ParamInfo, Result  # noqa: E402
from imflysim.sim.hosting import FaultKind, HostError, HostState  # noqa: E402
from imflysim.sim.node import NodeStatus  # noqa: E402
from imflysim.sim.simulation import Simulation  # noqa: E402
from scenario_factory import make_scenario, scenario_dict  # noqa: E402

pytestmark = pytest.mark.slow  # a Ray cluster takes ~10 s to start on the loaded 2-core machine


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return True


@pytest.fixture(scope="module")
def cluster():
    from ray.cluster_utils import Cluster

    c = Cluster(initialize_head=True, head_node_args={"num_cpus": 0, "include_dashboard": False})
    nodes = [c.add_node(num_cpus=1) for _ in range(2)]
    ray.init(address=c.address, log_to_driver=False, configure_logging=False)
    c.wait_for_nodes()
    pids = [p.process.pid for n in [c.head_node, *nodes] for procs in n.all_processes.values() for p in procs]
    actor_pids: list[int] = []
    try:
        yield c, nodes, actor_pids
    finally:
        ray.shutdown()
        c.shutdown()
    # nothing of the cluster is left running: its raylets, GCS, and the actors' worker processes
    for pid in pids + actor_pids:
        try:
            os.waitpid(pid, os.WNOHANG)  # reap what this process started
        except ChildProcessError:
            pass
    left = [pid for pid in pids + actor_pids if _alive(pid)]
    assert not left, f"Ray processes left behind: {left}"


def _scenario():
    """Two fixed wings in the air and two quadrotors on the ground, sensors and the EKF on (they draw noise)."""
    groups = scenario_dict()["groups"]
    groups[1]["altitude_m"] = 0
    return make_scenario(groups=groups)


def _flight(sim: Simulation, steps: int) -> tuple[list, list]:
    """Fly ``steps`` snapshot periods with commands to both groups on the way (take-offs once the EKF has
    converged, a speed change, a parameter read); every snapshot's numbers, and the commands' results."""
    seen, replies = [], []
    wing, quad = 0, 2
    for k in range(steps):
        if k == 0:
            for i in (quad, quad + 1):
                sim.submit(i, Takeoff(8.0), replies.append)
                sim.submit(i, ArmWhenReady(), replies.append)
        if k == 10:
            sim.submit(wing, ChangeSpeed(17.0), replies.append)
        if k == 20:
            sim.submit(quad + 1, ParamGet("MPC_XY_CRUISE"), replies.append)
        snap = sim.step()
        seen.append(
            (
                snap.frame,
                snap.states.copy(),
                snap.status.copy(),
                snap.estimates.lat_deg.copy(),
                snap.estimates.euler_rad.copy(),
                [snap.node_sensors(i) for i in range(len(snap.nodes))],
            )
        )
    return seen, replies


def test_a_run_on_two_ray_nodes_is_bit_identical_to_the_run_in_process(cluster):
    c, nodes, actor_pids = cluster
    scenario = _scenario()
    steps = 150
    local = Simulation(scenario)
    expected, expected_replies = _flight(local, steps)
    local.close()

    sim = Simulation(scenario, workers=2, host_kind="ray")
    try:
        places = [h.place for h in sim.hosts]
        actor_pids.extend(p.pid for p in places)
        # one shard per group, each in its own actor, on the two worker nodes (the head has no CPU)
        assert sorted({sim.nodes[int(i)].group for i in h.indices}.pop() for h in sim.hosts) == ["quad", "wing"]
        assert {p.ray_node_id for p in places} == {n.node_id for n in nodes}
        assert all(p.pid != os.getpid() for p in places)
        got, got_replies = _flight(sim, steps)
    finally:
        sim.close()
    assert len(got_replies) == 6 and got_replies == expected_replies
    assert len(got) == len(expected)
    for (frame, states, status, lat, euler, sensors), (frame_e, states_e, status_e, lat_e, euler_e, sensors_e) in zip(
        got, expected
    ):
        assert frame == frame_e
        assert np.array_equal(states, states_e), f"frame {frame}: states differ"
        assert np.array_equal(status, status_e)
        assert np.array_equal(lat, lat_e) and np.array_equal(euler, euler_e), f"frame {frame}: estimates differ"
        assert sensors == sensors_e, f"frame {frame}: sensor samples differ"
    # the quadrotors took off (the comparison is not of a swarm sitting still)
    assert got[-1][1][2, 2] - got[0][1][2, 2] > 1.0, "quadrotor 2 did not climb"


def test_a_killed_actor_loses_its_nodes_the_rest_fly_on_and_a_restart_brings_them_back(cluster, monkeypatch):
    """On plain actor calls (``IMFLYSIM_RAY_COMPILED=0``; the other tests fly the default, a compiled graph)."""
    from imflysim.sim.ray_host import COMPILED_ENV

    c, nodes, actor_pids = cluster
    monkeypatch.setenv(COMPILED_ENV, "0")
    sim = Simulation(_scenario(), workers=2, host_kind="ray")
    assert [h.compiled for h in sim.hosts] == [False, False]
    faults = []
    sim.on_fault = faults.append
    try:
        for _ in range(5):
            sim.step()
        victim = next(h for h in sim.hosts if sim.nodes[int(h.indices[0])].group == "quad")
        other = next(h for h in sim.hosts if h is not victim)
        actor_pids.extend(h.place.pid for h in sim.hosts)
        lost = [int(i) for i in victim.indices]
        flying = [int(i) for i in other.indices]
        os.kill(victim.place.pid, signal.SIGKILL)
        # the watcher sees the death without a step (paused)
        assert sim.fault_seen.wait(60), "the actor's death was not reported"
        assert victim.state is HostState.LOST and faults[0].kind is FaultKind.DIED and faults[0].host_id == victim.id
        snap = sim.refresh()
        assert all(snap.status[i] == NodeStatus.LOST for i in lost)
        assert all(snap.status[i] == NodeStatus.ACTIVE for i in flying)
        before = snap.states.copy()
        answers: dict[str, object] = {}
        sim.submit(lost[0], ParamGet("MPC_XY_CRUISE"), lambda r: answers.setdefault("lost", r))
        sim.submit(flying[0], ParamGet("FW_AIRSPD_TRIM"), lambda r: answers.setdefault("flying", r))
        for _ in range(5):
            snap = sim.step()
        assert isinstance(answers["lost"], CommandResult) and answers["lost"].result is Result.FAILED
        assert isinstance(answers["flying"], ParamInfo) and answers["flying"].name == "FW_AIRSPD_TRIM"
        assert np.array_equal(snap.states[lost], before[lost]), "lost nodes stay frozen at their last state"
        assert not np.array_equal(snap.states[flying], before[flying]), "the other shard flies on"
        assert all(snap.status[i] == NodeStatus.LOST for i in lost)

        snap = sim.restart_host(victim.id)
        actor_pids.append(victim.place.pid)
        assert victim.alive and all(snap.status[i] == NodeStatus.ACTIVE for i in lost)
        assert faults[-1].kind is FaultKind.RESTARTED
        frame = sim.frame
        for _ in range(3):
            snap = sim.step()
        assert snap.frame == frame + 3 * sim.frames_per_snapshot
        assert all(snap.status[i] == NodeStatus.ACTIVE for i in lost + flying)
        assert not np.array_equal(snap.states[lost], before[lost]), "the restarted nodes fly again"
    finally:
        sim.close()


def test_the_compiled_graph_path_flies_the_same_run_and_sees_a_killed_actor(cluster, monkeypatch):
    """Each actor stepped through a Ray compiled graph (the default; channels instead of task calls):
    the states of the in-process run bit for bit, a killed actor lost at once, and a restart (a new actor and a
    new graph) resumes its nodes where they were."""
    from imflysim.sim.ray_host import COMPILED_ENV

    c, nodes, actor_pids = cluster
    scenario = _scenario()
    local = Simulation(scenario)
    expected, _ = _flight(local, 40)
    local.close()
    monkeypatch.setenv(COMPILED_ENV, "1")
    sim = Simulation(scenario, workers=2, host_kind="ray")
    try:
        actor_pids.extend(h.place.pid for h in sim.hosts)
        assert [h.compiled for h in sim.hosts] == [True, True]
        got, _ = _flight(sim, 40)
        for (frame, states, *_), (frame_e, states_e, *_) in zip(got, expected, strict=True):
            assert frame == frame_e and np.array_equal(states, states_e), f"frame {frame}: states differ"
        victim = next(h for h in sim.hosts if sim.nodes[int(h.indices[0])].group == "wing")
        lost = [int(i) for i in victim.indices]
        before = sim.latest.states[lost].copy()
        os.kill(victim.place.pid, signal.SIGKILL)
        assert sim.fault_seen.wait(60), "the actor's death was not reported"
        snap = sim.step()
        assert all(snap.status[i] == NodeStatus.LOST for i in lost)
        snap = sim.restart_host(victim.id)
        actor_pids.append(victim.place.pid)
        assert victim.compiled and all(snap.status[i] == NodeStatus.ACTIVE for i in lost)
        assert np.abs(snap.states[lost, 2] - before[:, 2]).max() < 0.5, "the wings resume at their altitude"
        for _ in range(3):
            snap = sim.step()
        assert all(snap.status[i] == NodeStatus.ACTIVE for i in lost)
        assert (snap.states[lost, 3] > 50).all(), "in the air"
    finally:
        sim.close()


def test_more_shards_than_the_cluster_has_cpus_is_a_clear_error_and_leaves_no_actor(cluster):
    from imflysim.sim import ray_host

    # four nodes in four shards: the third actor finds no CPU (Ray would keep it pending for ever)
    with pytest.raises(HostError, match=r"shard 2: the Ray cluster has 2 CPUs and 3 shards need 3 \(1 each\)"):
        Simulation(make_scenario(), workers=4, host_kind="ray")
    # the two actors built before it were closed: their CPUs are free again
    assert ray_host.PLACEMENT.reserved_cpus == 0.0
    sim = Simulation(make_scenario(), workers=2, host_kind="ray")
    try:
        assert all(h.alive for h in sim.hosts) and sim.step().frame == sim.frames_per_snapshot
    finally:
        sim.close()


def test_imflysim_run_with_ray_joins_the_cluster_at_its_address(cluster, tmp_path):
    import subprocess
    import sys

    import yaml

    c, nodes, actor_pids = cluster
    scenario = tmp_path / "s.yaml"
    scenario.write_text(yaml.safe_dump(scenario_dict()))
    out = subprocess.run(
        [sys.executable, "-m", "imflysim.cli", "run", str(scenario), "--duration", "2", "--ray", c.address]
        + ["--no-record", "--quiet"],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert out.returncode == 0, out.stderr
    assert "4 nodes" in out.stdout and "real-time factor" in out.stdout
    table = [line.split() for line in out.stdout.splitlines() if line.startswith(("wing-", "quad-"))]
    assert len(table) == 4 and all(row[3] == "active" for row in table), out.stdout


def test_the_server_on_ray_shows_a_killed_actor_lost_on_rest_and_the_stream_and_restarts_it(cluster, tmp_path):
    import yaml
    from fastapi.testclient import TestClient

    from api_helpers import wait_for
    from imflysim.api import create_app
    from imflysim.api.stream import decode_frame
    from imflysim.runtime import Runtime
    from imflysim.settings import Settings
    from mavlink_client import free_offset

    c, nodes, actor_pids = cluster
    scenario = tmp_path / "s.yaml"
    scenario.write_text(yaml.safe_dump(scenario_dict()))
    offset = free_offset()
    settings = Settings(scenario=scenario, referee_port=0, mavlink_port_offset=offset, workers=2, host_kind="ray")
    runtime = Runtime(settings, speed=2.0)
    try:
        with TestClient(create_app(settings, runtime)) as client:
            listed = client.get("/api/sim/workers").json()
            assert listed["host_kind"] == "ray" and all(w["kind"] == "ray" for w in listed["workers"])
            actor_pids.extend(w["pid"] for w in listed["workers"])
            victim = next(w for w in listed["workers"] if w["nodes"] == ["quad-1", "quad-2"])
            by_node = {n["node_id"]: n for n in client.get("/api/nodes").json()}
            assert by_node["quad-1"]["shard"] == victim["id"] and by_node["quad-1"]["shard_host"] == victim["host"]
            place = next(h.place for h in runtime.runner.simulation.hosts if h.id == victim["id"])
            assert by_node["quad-1"]["host"] == place.ip, "the actor binds its nodes' endpoints, on its machine"
            with client.websocket_connect("/api/stream") as ws:
                assert ws.receive()["text"]  # the node table
                os.kill(victim["pid"], signal.SIGKILL)  # ready, not stepping: only the watcher can see it

                def lost():
                    status = {n["node_id"]: n["status"] for n in client.get("/api/nodes").json()}
                    return status if status["quad-1"] == "lost" else None

                status = wait_for(lost, what="the killed actor's nodes to be lost", timeout_s=60)
                assert status == {"wing-1": "active", "wing-2": "active", "quad-1": "lost", "quad-2": "lost"}
                quad = by_node["quad-1"]["index"]
                while True:  # the stream (the referee and the console read the same snapshot) shows them lost
                    frame = decode_frame(ws.receive()["bytes"])
                    if frame.status[quad] == NodeStatus.LOST:
                        break
                assert frame.frame == 0, "seen without a step"
            dead = next(w for w in client.get("/api/sim/workers").json()["workers"] if w["id"] == victim["id"])
            assert dead["alive"] is False and "died" in dead["lost_reason"]
            restarted = client.post(f"/api/sim/workers/{victim['id']}/restart")
            assert restarted.status_code == 200, restarted.text
            back = next(w for w in restarted.json()["workers"] if w["id"] == victim["id"])
            actor_pids.append(back["pid"])
            assert back["alive"] and back["pid"] != victim["pid"]
            assert [f["kind"] for f in restarted.json()["faults"]] == ["died", "restarted"]
            assert {n["status"] for n in client.get("/api/nodes").json()} == {"active"}
    finally:
        runtime.close()
