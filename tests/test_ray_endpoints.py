"""A Ray-hosted node's MAVLink endpoint between steps, its tlog, and TUNNEL (sim/host_mavlink.py, sim/ray_host.py).

On a local Ray instance, each node's endpoint bound in its shard's actor, real pymavlink clients on real UDP:

- while the simulation is **paused** the node answers as a paused PX4 SITL does: HEARTBEAT, a PARAM_VALUE for
  PARAM_REQUEST_READ and a MISSION_COUNT for MISSION_REQUEST_LIST (the actor asks the coordinator for a boundary
  of no frames, which logs the commands at the paused frame; the clock does not move);
- a recording run gets the node's ``<node id>.tlog``, written by the actor's streamer, with the HEARTBEATs the node
  sent and the client's it received;
- a companion's TUNNEL from a node in one actor reaches the companion of a node in the other actor through the data
  link, and the answer comes back, as on the server's endpoints (tests/test_companion_mavlink.py).
"""

from __future__ import annotations

import time

import pytest
from pymavlink.dialects.v20 import common as mav

pytest.importorskip("ray", reason="the Ray host needs the [ray] extra")

from imflysim.autopilot.commands import MissionItems, ParamGet  # noqa: E402
from imflysim.mavlink import tunnel  # noqa: E402
from imflysim.ports import node_ports  # noqa: E402
from imflysim.sim.host_mavlink import HostMavlink  # noqa: E402
from imflysim.sim.runner import RunState, SimRunner  # noqa: E402
from imflysim.sim.simulation import Simulation  # noqa: E402
from mavlink_client import Client, free_offset  # noqa: E402
from scenario_factory import make_scenario, scenario_dict  # noqa: E402

pytestmark = pytest.mark.slow  # a local Ray instance and its actors take ~10-20 s to start on the loaded machine

ANSWER_S = 60.0
"""How long a client keeps asking for an answer that is due at once (a bound for a loaded machine, not a measure)."""


@pytest.fixture(scope="module")
def ray_local():
    import ray

    ray.init(address="local", num_cpus=2, include_dashboard=False, log_to_driver=False, configure_logging=False)
    try:
        yield ray
    finally:
        ray.shutdown()


def _ground_quads():
    """Two quadrotors on the ground."""
    groups = scenario_dict()["groups"][1:]
    groups[0]["altitude_m"] = 0
    return make_scenario(groups=groups)


def _asked(client: Client, request, answer: str, cond=lambda m: True, deadline_s: float = ANSWER_S):
    """Send ``request`` (again each second, as a ground station retries) until an ``answer`` comes back."""
    end = time.monotonic() + deadline_s
    while time.monotonic() < end:
        client.send(request)
        got = client.wait(answer, 1.0, cond)
        if got is not None:
            return got
    return None


def _gcs_heartbeat():
    return mav.MAVLink_heartbeat_message(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3)


def _node_client(sim: Simulation, index: int, offset: int, **kw) -> Client:
    """A client on node ``index``'s offboard port, at the address its actor bound it on."""
    ports = node_ports(index, offset)
    host = next(h for h in sim.hosts if index in h.indices)
    client = Client(ports.offboard_local, target=ports.system_id, **kw)
    client.dest = (host.endpoints_at.address, ports.offboard_local)
    return client


def test_a_paused_ray_node_answers_heartbeat_param_and_mission_requests(ray_local):
    offset = free_offset()
    runner = SimRunner(
        _ground_quads(),
        factory=lambda s: Simulation(s, host_kind="ray", host_mavlink=HostMavlink((), port_offset=offset)),
        speed=None,
    )
    client = None
    try:
        sim = runner.simulation
        assert [h.kind for h in sim.hosts] == ["ray"] and sim.endpoints_elsewhere == {0, 1}
        sim.commands.log = []
        runner.start()
        while runner.latest.frame < 3 * sim.frames_per_snapshot:
            time.sleep(0.05)
        runner.pause()
        paused_at = runner.latest.frame
        client = _node_client(sim, 1, offset)
        beat = _asked(client, _gcs_heartbeat(), "HEARTBEAT", lambda m: m.get_srcComponent() == 1)
        assert beat is not None and beat.get_srcSystem() == 2, "no HEARTBEAT from the paused node"

        value = _asked(
            client,
            mav.MAVLink_param_request_read_message(2, 1, b"MPC_XY_CRUISE", -1),
            "PARAM_VALUE",
            lambda m: m.param_id.rstrip("\x00") == "MPC_XY_CRUISE",
        )
        assert value is not None, "no PARAM_VALUE from the paused node"
        count = _asked(
            client,
            mav.MAVLink_mission_request_list_message(2, 1, mav.MAV_MISSION_TYPE_MISSION),
            "MISSION_COUNT",
        )
        assert count is not None and count.count == 0, "no MISSION_COUNT from the paused node"
        # the same value as the coordinator's own read of it (also applied while paused)
        assert value.param_value == pytest.approx(runner.command(1, ParamGet("MPC_XY_CRUISE")).value, rel=1e-6)

        assert runner.state is RunState.PAUSED and sim.frame == paused_at == runner.latest.frame, "the clock moved"
        logged = [(frame, node, type(c)) for frame, node, c in sim.commands.log]
        # the actor's commands were applied at a boundary the coordinator logged, at the paused frame
        assert (paused_at, 1, ParamGet) in logged and (paused_at, 1, MissionItems) in logged, logged
    finally:
        if client is not None:
            client.close()
        runner.close()


def test_a_recording_run_gets_the_ray_nodes_tlog(ray_local, tmp_path):
    import yaml

    from imflysim.recording import tlog
    from imflysim.runtime import Runtime
    from imflysim.settings import Settings

    data = scenario_dict(groups=scenario_dict()["groups"][1:])
    data["groups"][0]["altitude_m"] = 0
    path = tmp_path / "s.yaml"
    path.write_text(yaml.safe_dump(data))
    offset = free_offset()
    settings = Settings(
        scenario=path, referee_port=0, mavlink_port_offset=offset, host_kind="ray", record_dir=tmp_path / "runs"
    )
    runtime = Runtime(settings, speed=1.0)
    client = None
    try:
        sim = runtime.runner.simulation
        assert sim.endpoints_elsewhere == {0, 1}
        runtime.runner.start()
        client = _node_client(sim, 1, offset)
        assert _asked(client, _gcs_heartbeat(), "HEARTBEAT", lambda m: m.get_srcComponent() == 1) is not None
        recorder = runtime.recorder
        assert recorder is not None
        end = time.monotonic() + ANSWER_S
        while recorder.active_run is None and time.monotonic() < end:
            time.sleep(0.1)
        run_dir = recorder.active_run
        assert run_dir is not None, "the recorder opened no run"
        log_path = run_dir / "tlog" / "quad-2.tlog"

        def heard() -> tuple[int, int]:
            """(HEARTBEATs quad-2 sent, HEARTBEATs it received from the client) in its tlog so far."""
            sent = received = 0
            if not log_path.exists():
                return 0, 0
            for _, packet in tlog.read_entries(log_path):
                if len(packet) > 9 and packet[0] == 0xFD and int.from_bytes(packet[7:10], "little") == 0:
                    sent += packet[5] == 2
                    received += packet[5] == 255
            return sent, received

        while min(heard()) < 2 and time.monotonic() < end:
            client.send(_gcs_heartbeat())
            client.wait("HEARTBEAT", 1.0)
        sent, received = heard()
        assert sent >= 2, f"{log_path}: {sent} HEARTBEATs of the node's own (the actor's streamer logs what it sends)"
        assert received >= 2, f"{log_path}: {received} HEARTBEATs of the client's (what the node received)"
        assert (run_dir / "tlog" / "quad-1.tlog").exists(), "the other node's tlog"
    finally:
        if client is not None:
            client.close()
        runtime.close()


def _tunnel(payload: bytes, target_system: int = 0):
    return mav.MAVLink_tunnel_message(target_system, 0, tunnel.TO_TARGET, len(payload), payload.ljust(128, b"\0"))


def _fly_until_heard(sim: Simulation, client: Client, cond):
    """Step the simulation (the data link routes at every boundary) until ``client`` gets a TUNNEL that ``cond``
    accepts (or 300 periods flew)."""
    for _ in range(300):
        sim.step()
        got = client.wait("TUNNEL", 0.02, cond)
        if got is not None:
            return got
    return client.wait("TUNNEL", 5.0, cond)


def test_a_tunnel_goes_from_a_node_in_one_actor_to_a_node_in_the_other_and_back(ray_local):
    quads = {
        "name": "a",
        "count": 2,
        "model": "imfly_quad",
        "camp": "red",
        "altitude_m": 30,
        "estimator": "truth",
        "layout": {"type": "line", "spacing_m": 10, "center": {"north_m": 0.0, "east_m": 0}},
    }
    scenario = make_scenario(groups=[quads], datalink={"inter_uav": {"radio": {"preset": "wifi_mesh_2g4"}}})
    offset = free_offset()
    sim = Simulation(scenario, workers=2, host_kind="ray", host_mavlink=HostMavlink((), port_offset=offset))
    clients: list[Client] = []
    try:
        assert len({h.place.pid for h in sim.hosts}) == 2, "each node in an actor of its own"
        for i in (0, 1):
            # each node's companion computer: its vehicle's system id, the onboard computer's component
            client = _node_client(sim, i, offset, sysid=i + 1, compid=191)
            clients.append(client)
            client.send(_tunnel(b""))  # subscribes the link to the node's deliveries
            # answered after the subscription (one socket, handled in order): it has been taken
            asked = mav.MAVLink_param_request_read_message(i + 1, 1, b"MPC_XY_CRUISE", -1)
            for _ in range(300):
                client.send(asked)
                sim.step()
                if client.wait("PARAM_VALUE", 0.05) is not None:
                    break
            else:
                pytest.fail(f"node {i} never answered")
        c1, c2 = clients
        c1.send(_tunnel(b"hello from a-1"))
        got = _fly_until_heard(sim, c2, lambda m: bytes(m.payload[: m.payload_length]) == b"hello from a-1")
        assert got is not None, "a-2's companion never got a-1's TUNNEL"
        assert (got.get_srcSystem(), got.get_srcComponent()) == (1, tunnel.COMPANION_COMPONENT)
        assert (got.target_system, got.target_component, got.payload_type) == (2, 191, tunnel.TO_TARGET)
        c2.send(_tunnel(b"ack", target_system=1))
        back = _fly_until_heard(sim, c1, lambda m: bytes(m.payload[: m.payload_length]) == b"ack")
        assert back is not None and back.get_srcSystem() == 2 and back.target_system == 1
    finally:
        for c in clients:
            c.close()
        sim.close()


def test_a_step_crosses_to_and_from_the_actor_as_one_pickle_each_way(ray_local):
    """The actor's step takes its arguments and gives its answer as the worker host's pickles (protocol 5): Ray moves
    one buffer each way, not a sample's arrays one by one, and the states are those of the same shard stepped here."""
    import pickle

    from imflysim.sim.ray_host import ActorStep, ShardActor

    sim = Simulation(_ground_quads(), host_kind="ray")
    setup = sim.hosts[0].setup  # the shard's setup as the Ray host sends it
    sim.close()
    actor = ShardActor.options(num_cpus=0).remote(setup)  # type: ignore[attr-defined]
    here = setup.build()
    try:
        for _ in range(3):
            answer = ray_local.get(actor.step_call.remote(pickle.dumps((4, (), {}), protocol=5)), timeout=120)
            assert type(answer) is bytes, type(answer)
            step = pickle.loads(answer)
            assert isinstance(step, ActorStep) and step.cost_s > 0.0
            expected = here.step(4)
            assert step.sample.states.tobytes() == expected.states.tobytes(), "the actor's shard flew another flight"
    finally:
        here.close()
        ray_local.kill(actor)
