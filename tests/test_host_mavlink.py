"""MAVLink endpoints bound where the shard runs (sim/host_mavlink.py): in a worker process and in a Ray actor.

A pymavlink client on real UDP hears a node's HEARTBEAT from the host's process (not the server's), arms it
there, and the coordinator logs the host's command at its frame, so a replay of the log in one process flies the
same run bit for bit. On a local Ray instance ``GET /api/nodes`` names the actor's address and the node's ports,
and a client sent there arms the node; the console reads a parameter from a node in each actor."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mav

from imflysim.sim.host_mavlink import HostMavlink
from imflysim.sim.simulation import Simulation
from mavlink_client import Client, free_offset
from scenario_factory import make_scenario, scenario_dict

ARM = mav.MAV_CMD_COMPONENT_ARM_DISARM


def _ground_quads():
    """Two quadrotors on the ground (node 0 in one shard, node 1 in the other with ``workers=2``)."""
    groups = scenario_dict()["groups"][1:]
    groups[0]["altitude_m"] = 0
    return make_scenario(groups=groups)


class Stepper:
    """Steps a simulation in a thread (as the runner would), as fast as it goes, until stopped."""

    def __init__(self, sim: Simulation):
        self.sim = sim
        self._stop = threading.Event()
        self.error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        try:
            while not self._stop.is_set():
                self.sim.step()
                time.sleep(0.002)  # (a breath for the endpoints' threads: no result depends on it)
        except BaseException as exc:  # pragma: no cover - reported by stop()
            self.error = exc

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=300)  # (the step in flight ends first; a stuck one fails the test here)
        assert not self._thread.is_alive(), "the simulation's step never ended"
        assert self.error is None, self.error


def _hello(client: Client, deadline_s: float = 120.0):
    """Send HEARTBEATs (the link latches onto its first client) until the node's HEARTBEAT comes back."""
    end = time.monotonic() + deadline_s
    while time.monotonic() < end:
        client.send(mav.MAVLink_heartbeat_message(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3))
        beat = client.wait("HEARTBEAT", 1.0, lambda m: m.get_srcComponent() == 1)
        if beat is not None:
            return beat
    return None


def _set_param(client: Client, name: str, value: float, deadline_s: float = 120.0):
    """PARAM_SET until the node's PARAM_VALUE echoes ``value`` (the echo, or None)."""
    end = time.monotonic() + deadline_s
    while time.monotonic() < end:
        client.send(mav.MAVLink_param_set_message(client.target, 1, name.encode(), value, mav.MAV_PARAM_TYPE_REAL32))
        echo = client.wait("PARAM_VALUE", 1.0, lambda m: m.param_id.rstrip("\x00") == name)
        if echo is not None and echo.param_value == value:
            return echo
    return None


def _arm(client: Client, deadline_s: float = 180.0):
    """ARM until accepted (pre-arm checks wait for the estimator, aligned in simulated seconds that a loaded
    machine stretches: a generous deadline, no timing); the accepting COMMAND_ACK."""
    end = time.monotonic() + deadline_s
    while time.monotonic() < end:
        ack = client.command(ARM, 1.0, timeout=3.0)
        if ack is not None and ack.result == mav.MAV_RESULT_ACCEPTED:
            return ack
        time.sleep(0.2)
    return None


@pytest.mark.slow  # two worker processes, the estimator's alignment before ARM, and the replay: ~30 s loaded
def test_a_node_in_a_worker_process_answers_from_the_worker_and_its_command_replays_in_process():
    from imflysim.mavlink import MavlinkService

    offset = free_offset()
    scenario = _ground_quads()
    sim = Simulation(scenario, workers=2, host_kind="worker", host_mavlink=HostMavlink((), port_offset=offset))
    sim.commands.log = []
    server = MavlinkService(sim, port_offset=offset).start()  # the server's service leaves both nodes to the hosts
    client = Client(server.ports(1).offboard_local, target=2)
    stepper = None
    try:
        assert sim.endpoints_elsewhere == {0, 1}
        assert not server.has_endpoint(0) and not server.has_endpoint(1)
        infos = sim.host_infos()
        assert all(i.mavlink_host for i in infos) and all(i.pid != 0 for i in infos)
        stepper = Stepper(sim)
        beat = _hello(client)
        assert beat is not None and beat.get_srcSystem() == 2, "node 1 (system 2) answers from its worker"
        # armed on the ground a quadrotor disarms itself after COM_DISARM_LAND (2 s): at the many-times-real-time
        # speed a quiet machine steps it, that ended between two 1 Hz HEARTBEATs (the test failed there and passed
        # where a loaded machine stepped slower); -1 keeps it armed, set as a ground station would
        assert _set_param(client, "COM_DISARM_LAND", -1.0) is not None, "the node never took COM_DISARM_LAND"
        ack = _arm(client)
        assert ack is not None, "the node in the worker never accepted ARM"
        armed = client.wait("HEARTBEAT", 120.0, lambda m: m.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED)
        assert armed is not None
        stepper.stop()
        stepper = None
        assert bool(sim.latest.autopilot.armed[1]) and not bool(sim.latest.autopilot.armed[0])
        steps = sim.frame // sim.frames_per_snapshot
        log = list(sim.commands.log)
        final = sim.latest.states.copy()
    finally:
        if stepper is not None:
            stepper.stop()
        client.close()
        server.close()
        sim.close()
    # the worker's endpoint applied the commands; the coordinator logged them at their frames
    armed_at = [(frame, node) for frame, node, command in log if type(command).__name__ == "Arm"]
    assert armed_at and all(node == 1 for _, node in armed_at)
    replay = Simulation(scenario)
    by_frame: dict[int, list] = {}
    for frame, node, command in log:
        by_frame.setdefault(frame, []).append((node, command))
    try:
        for _ in range(steps):
            for node, command in by_frame.pop(replay.frame, []):
                replay.submit(node, command)
            replay.step()
        assert not by_frame, f"commands logged at frames never reached: {sorted(by_frame)}"
        assert bool(replay.latest.autopilot.armed[1])
        np.testing.assert_array_equal(replay.latest.states, final)
    finally:
        replay.close()


@pytest.fixture(scope="module")
def ray_local():
    ray = pytest.importorskip("ray", reason="the Ray host needs the [ray] extra")
    ray.init(address="local", num_cpus=2, include_dashboard=False, log_to_driver=False, configure_logging=False)
    try:
        yield ray
    finally:
        ray.shutdown()


@pytest.mark.slow  # a local Ray instance and two actors take ~10-20 s to start on the loaded machine
def test_on_ray_the_endpoints_bind_in_the_actors_and_api_nodes_names_their_address(ray_local, tmp_path):
    import yaml
    from fastapi.testclient import TestClient

    from api_helpers import wait_for
    from imflysim.api import create_app
    from imflysim.ports import node_ports
    from imflysim.runtime import Runtime
    from imflysim.settings import Settings

    data = scenario_dict(groups=scenario_dict()["groups"][1:])
    data["groups"][0]["altitude_m"] = 0
    path = tmp_path / "s.yaml"
    path.write_text(yaml.safe_dump(data))
    offset = free_offset()
    settings = Settings(scenario=path, referee_port=0, mavlink_port_offset=offset, workers=2, host_kind="ray")
    runtime = Runtime(settings, speed=1.0)
    client = None
    try:
        with TestClient(create_app(settings, runtime)) as api:
            sim = runtime.runner.simulation
            places = {int(i): h.place for h in sim.hosts for i in h.indices}
            assert len({p.pid for p in places.values()}) == 2, "each quadrotor in an actor of its own"
            assert runtime.mavlink is not None and not any(runtime.mavlink.has_endpoint(i) for i in places)
            listed = {n["node_id"]: n for n in api.get("/api/nodes").json()}
            for node in listed.values():
                i = node["index"]
                ports = node_ports(i, offset)
                assert node["host"] == places[i].ip == places[i].endpoints_at.address
                assert node["mavlink"]["system_id"] == ports.system_id
                assert node["mavlink"]["offboard_local_port"] == ports.offboard_local
            console_view = {n["node_id"]: n for n in api.get("/api/console/nodes").json()}
            assert console_view["quad-2"]["host"] == places[1].ip
            assert api.post("/api/sim/start").status_code == 200
            node = listed["quad-2"]
            client = Client(node["mavlink"]["offboard_local_port"], target=node["mavlink"]["system_id"])
            client.dest = (node["host"], node["mavlink"]["offboard_local_port"])
            beat = _hello(client)
            assert beat is not None and beat.get_srcSystem() == 2, "quad-2 answers from its actor"
            assert _arm(client) is not None, "the node in the actor never accepted ARM"

            def armed():
                nodes = {n["node_id"]: n for n in api.get("/api/nodes").json()}
                return nodes if nodes["quad-2"]["armed"] else None

            nodes = wait_for(armed, what="quad-2 armed on /api/nodes", timeout_s=120)
            assert nodes["quad-1"]["armed"] is False
            # the console's links go to each node's actor too: a parameter read answered by both actors
            read = api.post(
                "/api/console/params/read",
                json={"nodes": ["quad-1", "quad-2"], "names": ["MPC_XY_CRUISE"], "timeout_s": 3, "retries": 5},
            )
            assert read.status_code == 200, read.text
            values = {r["node_id"]: r["values"].get("MPC_XY_CRUISE") for r in read.json()["results"]}
            assert set(values) == {"quad-1", "quad-2"} and all(v is not None for v in values.values()), values
    finally:
        if client is not None:
            client.close()
        runtime.close()
