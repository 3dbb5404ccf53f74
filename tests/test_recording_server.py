"""The data server in a running server: kill -9 of a real ``imflysim serve --record``, tlogs against what the
endpoint sent (captured independently), events from REST, the console and MAVLink, the REST listing and zip,
and a replay server that serves the recording as if live (REST, stream), read-only.
"""

from __future__ import annotations

import io
import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
import zipfile
from collections.abc import Iterator
from pathlib import Path

import httpx
import numpy as np
import pyarrow.parquet as pq
import pytest
from fastapi.testclient import TestClient
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mav

from imflysim.api import create_app
from imflysim.api.stream import decode_frame, encode_frame
from imflysim.mavlink import MavlinkService, node_ports
from imflysim.mavlink.signing import IFLAG_SIGNED, key_from_text
from imflysim.recording import run, segments, tlog
from imflysim.recording.recorder import Recorder
from imflysim.recording.replay import RecordedRun
from imflysim.runtime import Runtime
from imflysim.settings import Settings
from imflysim.sim.scenarios import parse_scenario
from imflysim.sim.simulation import Simulation
from live_server import free_port
from mavlink_client import free_offset
from recording_helpers import FLEET_YAML, fly

VENV_BIN = Path(sys.executable).parent


def free_mavlink_offset() -> int:
    """A free MAVLink port block that Settings accepts (``mavlink_port_offset`` ≤ its maximum)."""
    limit = next(m.le for m in Settings.model_fields["mavlink_port_offset"].metadata if hasattr(m, "le"))
    for _ in range(800):
        off = free_offset()
        if off <= limit:
            return off
    raise RuntimeError("no free MAVLink port block")


def wait_for(condition, what: str, timeout_s: float = 60.0):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        got = condition()
        if got:
            return got
        time.sleep(0.05)
    raise AssertionError(f"timed out waiting for {what}")


# -- kill -9 ------------------------------------------------------------------------------------------
@pytest.mark.slow
def test_kill_minus_9_leaves_every_file_readable_to_within_a_second(tmp_path):
    scenario = tmp_path / "fleet.yaml"
    scenario.write_text(FLEET_YAML)
    root = tmp_path / "recordings"
    port = free_port()
    env = {**os.environ, "IMFLYSIM_MAVLINK_PORT_OFFSET": str(free_mavlink_offset())}
    server_log = tmp_path / "server.log"
    with open(server_log, "wb") as log_file:
        server = subprocess.Popen(
            [
                str(VENV_BIN / "imflysim"),
                "serve",
                str(scenario),
                "--port",
                str(port),
                "--referee-port",
                "0",
                "--record",
                str(root),
                "--start",
                "--log-level",
                "warning",
            ],
            env=env,
            stdout=subprocess.DEVNULL,
            stderr=log_file,
            start_new_session=True,
        )
    base = f"http://127.0.0.1:{port}"
    try:

        def recorded_3_s():
            try:
                runs = httpx.get(f"{base}/api/recordings", timeout=5).json()["runs"]
            except httpx.HTTPError:
                assert server.poll() is None, server_log.read_text()
                return None
            return runs if runs and runs[0]["duration_s"] >= 3.0 else None

        (listed,) = wait_for(recorded_3_s, "3 s of recording")
        assert listed["state"] == "recording" and listed["tlog"] and listed["node_count"] == 3
        time.sleep(1.7)  # kill at some moment between two flushes, not right after the one just seen
        sim_time_s = httpx.get(f"{base}/api/sim", timeout=5).json()["time_s"]  # the simulation is at least here
        wall_s = time.time()
        os.kill(server.pid, signal.SIGKILL)
        server.wait(10)
    finally:
        try:
            os.killpg(server.pid, signal.SIGKILL)  # the server's own children (fork server, streamer, console)
        except ProcessLookupError:
            pass
        server.wait(10)
    (path,) = root.iterdir()
    assert run.read_manifest(path).state is run.RecordingState.RECORDING  # nobody closed it
    assert run.summarize(path).state is run.RecordingState.INTERRUPTED
    parquet = sorted(path.rglob("*.parquet"))
    assert len(parquet) >= 4
    for file in parquet:
        pq.read_table(file)  # every file is whole (a torn one would raise)
    for table in ("snapshots", "truth", "autopilot"):
        times = segments.read_table(path, table, columns=["time_s"]).column("time_s").to_numpy()
        assert times.max() >= sim_time_s - 1.0, f"{table}: lost more than a second"
    replayed = RecordedRun(path)  # and the run replays
    assert replayed.span_s()[1] >= sim_time_s - 1.0
    tlogs = sorted((path / "tlog").glob("*.tlog"))
    assert [t.stem for t in tlogs] == ["quad-1", "quad-2", "wing"]
    for file in tlogs:
        log = mavutil.mavlink_connection(str(file))
        count, last = 0, 0.0
        while (msg := log.recv_match()) is not None:
            assert msg.get_type() != "BAD_DATA", file
            count, last = count + 1, msg._timestamp
        log.close()
        assert count > 50 and last >= wall_s - 1.0, file


# -- tlogs ---------------------------------------------------------------------------------------------
def _apply_commands_in_background(sim: Simulation):
    """A paused simulation's runner in small: the commands the endpoints queue are applied at the current frame
    (the shard boundary answers at a snapshot) every 10 ms; returns the function that stops it."""
    done = threading.Event()

    def apply() -> None:
        while not done.wait(0.01):
            sim.apply_pending()

    thread = threading.Thread(target=apply, daemon=True)
    thread.start()

    def stop() -> None:
        done.set()
        thread.join(5)

    return stop


class _GcsCapture:
    """QGroundControl's port, bound by the test: every datagram the nodes send there, captured on a thread
    (the independent record a tlog is checked against); :meth:`send` speaks to node 0's GCS link."""

    def __init__(self, ports):
        self.local = ("127.0.0.1", ports.gcs_local)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
        self.sock.bind(("127.0.0.1", ports.gcs_remote))
        self.sock.settimeout(0.05)
        self.captured: list[bytes] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._capture, daemon=True)
        self._thread.start()

    def _capture(self) -> None:
        while not self._stop.is_set():
            try:
                self.captured.append(self.sock.recv(65535))
            except TimeoutError:
                pass

    def send(self, data: bytes) -> None:
        self.sock.sendto(data, self.local)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(5)
        self.sock.close()


def test_the_tlog_holds_exactly_what_the_endpoint_sent_and_received(tmp_path):
    sim = Simulation(parse_scenario(FLEET_YAML))
    offset = free_offset()
    ports = node_ports(0, offset)
    gcs = _GcsCapture(ports)
    captured = gcs.captured

    client = mav.MAVLink(None, srcSystem=255, srcComponent=190)
    sent_by_client: list[bytes] = []

    def send(msg) -> None:
        data = msg.pack(client)
        client.seq = (client.seq + 1) % 256
        sent_by_client.append(data)
        gcs.send(data)

    service = MavlinkService(sim, port_offset=offset).start()
    stop_applying = _apply_commands_in_background(sim)
    try:
        wait_for(lambda: len(captured) >= 3, "the GCS stream")
        service.start_tlogs(tmp_path, {i: n.node_id for i, n in enumerate(sim.nodes)})
        wait_for(lambda: (tmp_path / "quad-1.tlog").exists(), "the tlog")
        send(mav.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3))
        send(mav.MAVLink_command_long_message(1, 1, mav.MAV_CMD_REQUEST_MESSAGE, 0, 148, 0, 0, 0, 0, 0, 0))
        send(mav.MAVLink_param_request_read_message(1, 1, b"MPC_XY_VEL_MAX", -1))
        wait_for(lambda: sum(b"MPC_XY_VEL_MAX" in d for d in captured) >= 1, "the PARAM_VALUE answer")
        time.sleep(1.0)  # a second of telemetry
        service.stop_tlogs()
        wait_for(lambda: tlog.read_entries(tmp_path / "quad-1.tlog") and service.streamer_cpu_s > 0, "the tlog")
        time.sleep(0.5)
    finally:
        stop_applying()
        service.close()
        gcs.close()
    entries = tlog.read_entries(tmp_path / "quad-1.tlog")
    gcs_link = [packet for usec, packet in entries if usec & 3 == tlog.LINK_BITS["gcs"]]
    ours = [p for p in gcs_link if p[5] == 1]  # source system 1: sent by node 0
    theirs = [p for p in gcs_link if p[5] == 255]
    assert theirs == sent_by_client, "every datagram the GCS sent, byte for byte, in order"
    wire = [p for datagram in captured for p in tlog.packets(datagram) if p[5] == 1]  # every node sends to 14550
    start = wire.index(ours[0])
    assert len(ours) > 20 and ours == wire[start : start + len(ours)], "the tlog's GCS packets are what the GCS got"
    # pymavlink reads it as QGroundControl's and MAVProxy's tlogs: link number in the low bits, wall-clock stamps
    log = mavutil.mavlink_connection(str(tmp_path / "quad-1.tlog"))
    parsed = []
    while (msg := log.recv_match()) is not None:
        parsed.append(msg)
    log.close()
    assert [bytes(m.get_msgbuf()) for m in parsed] == [p for _, p in entries]
    types = {(m.get_srcSystem(), m.get_type(), m._link) for m in parsed}
    assert {
        (1, "HEARTBEAT", 0),
        (1, "ATTITUDE", 0),
        (1, "COMMAND_ACK", 0),
        (1, "AUTOPILOT_VERSION", 0),
        (1, "PARAM_VALUE", 0),
        (255, "COMMAND_LONG", 0),
        (1, "HEARTBEAT", 1),
    } <= types
    assert abs(parsed[-1]._timestamp - time.time()) < 3600
    assert {t.stem for t in tmp_path.glob("*.tlog")} == {"quad-1", "quad-2", "wing"}


def test_a_signing_nodes_tlog_holds_its_signed_frames_and_the_unsigned_commands_it_refused(tmp_path):
    key = key_from_text("correct horse battery staple")
    sim = Simulation(parse_scenario(FLEET_YAML))
    offset = free_offset()
    ports = node_ports(0, offset)
    gcs = _GcsCapture(ports)
    captured = gcs.captured

    client = mav.MAVLink(None, srcSystem=255, srcComponent=190)  # unsigned: node 0 refuses its commands
    refused = mav.MAVLink_command_long_message(1, 1, mav.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
    sent_by_client = [refused.pack(client)]
    service = MavlinkService(sim, port_offset=offset, signing_keys=[key, None, None]).start()
    try:
        wait_for(lambda: len(captured) >= 3, "the GCS stream")
        service.start_tlogs(tmp_path, {i: n.node_id for i, n in enumerate(sim.nodes)})
        wait_for(lambda: (tmp_path / "quad-1.tlog").exists(), "the tlog")
        gcs.send(sent_by_client[0])
        wait_for(lambda: service.stats()[0]["gcs"]["rx_unsigned"] >= 1, "the unsigned command refused")
        time.sleep(1.0)  # a second of signed telemetry
        service.stop_tlogs()
        wait_for(lambda: tlog.read_entries(tmp_path / "quad-1.tlog"), "the tlog")
        time.sleep(0.5)
    finally:
        service.close()
        gcs.close()
    entries = tlog.read_entries(tmp_path / "quad-1.tlog")
    gcs_link = [packet for usec, packet in entries if usec & 3 == tlog.LINK_BITS["gcs"]]
    ours = [p for p in gcs_link if p[5] == 1]
    assert [p for p in gcs_link if p[5] == 255] == sent_by_client, "what the node received, refused or not"
    assert len(ours) > 20 and all(p[0] == 0xFD and p[2] & IFLAG_SIGNED for p in ours), "signed, as they were sent"
    wire = [p for datagram in captured for p in tlog.packets(datagram) if p[5] == 1]
    start = wire.index(ours[0])
    assert ours == wire[start : start + len(ours)], "the signed frames, byte for byte (signature included)"
    log = mavutil.mavlink_connection(str(tmp_path / "quad-1.tlog"))
    log.mav.signing.secret_key = key  # pymavlink verifies the node's signatures as it reads the log
    log.mav.signing.allow_unsigned_callback = lambda _mav, _msgid: True
    parsed = []
    while (msg := log.recv_match()) is not None:
        parsed.append(msg)
    log.close()
    assert len(parsed) == len(entries) and log.mav.signing.badsig_count == 0
    assert all(m._signed for m in parsed if m.get_srcSystem() == 1)


# -- events from REST, the console and MAVLink; the listing and the zip ----------------------------------
@pytest.fixture
def recording_server(tmp_path) -> Iterator[tuple[TestClient, Runtime, Path]]:
    scenarios = tmp_path / "scenarios"
    scenarios.mkdir()
    (scenarios / "fleet.yaml").write_text(FLEET_YAML)
    root = tmp_path / "recordings"
    settings = Settings(
        scenario=scenarios / "fleet.yaml",
        scenarios_dir=scenarios,
        referee_port=0,
        record_dir=root,
        mavlink_port_offset=free_mavlink_offset(),
    )
    runtime = Runtime(settings, speed=4.0)
    try:
        with TestClient(create_app(settings, runtime)) as client:
            yield client, runtime, root
    finally:
        runtime.close()


def test_console_actions_and_mavlink_commands_are_events_of_the_run(recording_server):
    client, runtime, root = recording_server
    assert client.post("/api/sim/start").status_code == 200
    path = wait_for(lambda: runtime.recorder.active_run, "the run folder")
    wait_for(lambda: (path / "tlog" / "quad-1.tlog").is_file(), "the tlogs")
    wait_for(
        lambda: all(
            client.get(f"/api/console/nodes/{n}").json()["link"]["state"] == "connected" for n in ("quad-1", "quad-2")
        ),
        "the console's links",
    )
    wait_for(
        lambda: all(
            client.get(f"/api/nodes/{n}/sensors").json()["estimate"]["converged"] for n in ("quad-1", "quad-2")
        ),
        "the EKF (arming waits for it, as in PX4)",
    )
    body = client.post("/api/console/command", json={"nodes": ["quad-1", "quad-2"], "command": "arm"}).json()
    assert [r["status"] for r in body["results"]] == ["accepted", "accepted"]
    assert client.put("/api/sim/speed", json={"speed": 2}).status_code == 200
    assert client.post("/api/sim/pause").status_code == 200
    assert runtime.recorder.sync()
    events = segments.read_table(path, run.EVENTS).to_pylist()
    by_kind = {}
    for e in events:
        by_kind.setdefault(e["kind"], []).append(e)
    assert [(e["name"], e["source"]) for e in by_kind["run"]] == [
        ("start", "api:admin"),
        ("speed", "api:admin"),
        ("pause", "api:admin"),
    ]
    (console,) = by_kind["console"]
    detail = json.loads(console["detail"])
    assert (console["name"], console["source"]) == ("command", "api:admin")
    assert detail["nodes"] == ["quad-1", "quad-2"] and detail["request"]["command"] == "arm"
    assert [(r["node_id"], r["status"]) for r in detail["results"]] == [("quad-1", "accepted"), ("quad-2", "accepted")]
    arms = [
        e
        for e in by_kind["mavlink_command"]
        if e["name"] == "COMMAND_LONG" and json.loads(e["detail"])["command"] == mav.MAV_CMD_COMPONENT_ARM_DISARM
    ]
    assert sorted(e["node_id"] for e in arms) == ["quad-1", "quad-2"]
    assert all(e["source"].startswith("mavlink:console 127.0.0.1:") for e in arms)
    assert json.loads(arms[0]["detail"])["param1"] == 1.0

    def tlog_has_the_exchange():  # the streamer flushes its tlogs every tlog.FLUSH_S
        log = mavutil.mavlink_connection(str(path / "tlog" / "quad-1.tlog"))
        seen = set()
        while (msg := log.recv_match()) is not None:
            seen.add((msg.get_type(), msg._link))
        log.close()
        return {("COMMAND_LONG", 2), ("COMMAND_ACK", 2), ("HEARTBEAT", 0)} <= seen  # the console's link is link 2

    wait_for(tlog_has_the_exchange, "the console's command and its answer in the tlog")


def test_recordings_are_listed_and_downloaded_as_a_zip(recording_server):
    client, runtime, root = recording_server
    listing = client.get("/api/recordings").json()
    assert listing == {"recording": True, "runs": []}  # a reset that never ran leaves nothing
    client.post("/api/sim/start")
    wait_for(lambda: runtime.status()["time_s"] > 1.0, "a second of flight")
    first = wait_for(lambda: runtime.recorder.active_run, "the first run")
    client.post("/api/sim/reset")
    client.post("/api/sim/start")
    second = wait_for(
        lambda: runtime.recorder.active_run not in (None, first) and runtime.recorder.active_run, "the second run"
    )
    wait_for(lambda: runtime.status()["time_s"] > 0.5, "the second run to fly")
    client.post("/api/sim/pause")
    assert runtime.recorder.sync()
    runs = client.get("/api/recordings").json()["runs"]
    assert [r["state"] for r in runs] == ["recording", "complete"] and runs[0]["name"] == second.name
    assert runs[1]["duration_s"] > 1.0 and runs[1]["node_count"] == 3 and runs[1]["scenario"] == "fleet"
    assert client.get("/api/sim").json()["recording"] == second.name
    for entry in runs:
        r = client.get(f"/api/recordings/{entry['name']}/zip")
        assert r.status_code == 200 and r.headers["content-type"] == "application/zip"
        names = zipfile.ZipFile(io.BytesIO(r.content)).namelist()
        assert f"{entry['name']}/run.json" in names and f"{entry['name']}/scenario.yaml" in names
        assert all(n.startswith(entry["name"] + "/") for n in names)
        with zipfile.ZipFile(io.BytesIO(r.content)) as archive:
            if entry["state"] == "complete":
                assert {f"{entry['name']}/truth.parquet", f"{entry['name']}/tlog/wing.tlog"} <= set(names)
                truth = pq.read_table(io.BytesIO(archive.read(f"{entry['name']}/truth.parquet")))
                assert truth.num_rows == 3 * run.read_manifest(root / entry["name"]).snapshots
            else:  # still recording: its segments so far
                assert any(n.startswith(f"{entry['name']}/truth/seg-") for n in names)
    for bad in ("nope", "..", "%2e%2e%2fscenarios"):
        assert client.get(f"/api/recordings/{bad}/zip").status_code in (404, 422), bad


def test_recordings_follow_the_access_policy(tmp_path):
    from pydantic import SecretStr

    root = tmp_path / "recordings"
    recorder = Recorder(root)
    fly(parse_scenario(FLEET_YAML), 1.0, recorder)
    (path,) = recorder.close()
    scenarios = tmp_path / "scenarios"
    scenarios.mkdir()
    (scenarios / "fleet.yaml").write_text(FLEET_YAML)
    settings = Settings(
        scenario=scenarios / "fleet.yaml",
        scenarios_dir=scenarios,
        referee_port=0,
        record_dir=root,
        mavlink=False,
        admin_token=SecretStr("adm-1"),
        observer_tokens={"red": SecretStr("obs-r")},
        operator_tokens={"blue": SecretStr("op-b")},
    )
    runtime = Runtime(settings, speed=None)
    try:
        with TestClient(create_app(settings, runtime)) as client:

            def get(url, token):
                return client.get(url, headers={"Authorization": f"Bearer {token}"} if token else {})

            zip_url = f"/api/recordings/{path.name}/zip"
            assert get("/api/recordings", None).status_code == 401 and get(zip_url, None).status_code == 401
            for token in ("obs-r", "op-b", "adm-1"):
                assert [r["name"] for r in get("/api/recordings", token).json()["runs"]] == [path.name]
            for token in ("obs-r", "op-b"):  # a recording holds every camp's truth
                assert get(zip_url, token).status_code == 403
            assert get(zip_url, "adm-1").status_code == 200
    finally:
        runtime.close()


# -- replay -------------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def recorded_run(tmp_path_factory):
    root = tmp_path_factory.mktemp("recordings")
    recorder = Recorder(root)
    live = fly(parse_scenario(FLEET_YAML), 6.0, recorder)
    (path,) = recorder.close()
    return path, live


def test_a_replay_server_serves_the_recording_as_if_live_and_changes_nothing(recorded_run, tmp_path):
    path, live = recorded_run
    (tmp_path / "fleet.yaml").write_text(FLEET_YAML)
    settings = Settings(scenarios_dir=tmp_path, referee_port=0, mavlink=False)
    runtime = Runtime(settings, speed=None, replay=RecordedRun(path))
    try:
        with TestClient(create_app(settings, runtime)) as client:
            status = client.get("/api/sim").json()
            assert (status["mode"], status["state"], status["scenario"], status["node_count"]) == (
                "replay",
                "ready",
                "fleet",
                3,
            )
            assert status["replay"] == {"run": path.name, "first_time_s": 0.0, "last_time_s": pytest.approx(6.0)}
            with client.websocket_connect("/api/stream?hz=60") as ws:
                assert ws.receive()["text"]  # the node table
                first = decode_frame(ws.receive()["bytes"])
                assert first.frame == 0
                client.post("/api/sim/start")
                frames = []
                while not frames or frames[-1].frame < live[-1].frame:
                    frames.append(decode_frame(ws.receive()["bytes"]))
            by_frame = {s.frame: s for s in live}
            for got in [first, *frames]:
                want = decode_frame(encode_frame(by_frame[got.frame], got.state))
                assert np.array_equal(got.f64, want.f64) and np.array_equal(got.f32, want.f32, equal_nan=True)
                assert np.array_equal(got.status, want.status)
            wait_for(lambda: client.get("/api/sim").json()["state"] == "paused", "the end of the recording")
            r = client.post("/api/sim/seek", json={"time_s": 2.0})
            assert r.status_code == 200 and r.json()["frame"] == 240
            node = client.get("/api/nodes/quad-2").json()
            want = live[60].node_state(1)
            assert node["state"]["lat_deg"] == want["lat_deg"] and node["state"]["alt_amsl_m"] == want["alt_amsl_m"]
            assert client.post("/api/sim/seek", json={"time_s": 60.0}).status_code == 400
            refused = [
                client.put("/api/scenario?file=fleet.yaml"),
                client.post("/api/console/command", json={"nodes": ["quad-1"], "command": "arm"}),
            ]
            assert [r.status_code for r in refused] == [409, 409]
            assert "replays a recorded run" in refused[0].json()["detail"]
            assert "read-only" in refused[1].json()["detail"]
            assert client.get("/api/recordings").json()["runs"][0]["name"] == path.name
            client.post("/api/sim/reset")
            assert client.get("/api/sim").json()["frame"] == 0
    finally:
        runtime.close()


def test_seek_on_a_live_server_is_a_clear_409(recording_server):
    client, _, _ = recording_server
    r = client.post("/api/sim/seek", json={"time_s": 1.0})
    assert r.status_code == 409 and "imflysim replay" in r.json()["detail"]


def test_replay_cli_refuses_what_is_not_a_run(tmp_path, capsys):
    from imflysim.cli import main

    assert main(["replay", str(tmp_path)]) == 2
    assert "run.json" in capsys.readouterr().err
    (tmp_path / "run.json").write_text('{"format": "imflysim-run", "version": 1')
    assert main(["replay", str(tmp_path)]) == 2
    assert "run.json: line 1" in capsys.readouterr().err


def test_the_referee_draws_the_replayed_moment(recorded_run, tmp_path):
    from imflysim.referee import RefereeService
    from imflysim.referee.scene import enu_positions

    path, live = recorded_run
    settings = Settings(scenarios_dir=tmp_path, referee_port=0, mavlink=False)
    runtime = Runtime(settings, speed=None, replay=RecordedRun(path))
    referee = RefereeService(runtime, port=free_port(), start_thread=False)
    try:
        for time_s, k in ((3.0, 90), (0.5, 15), (6.0, 180)):
            runtime.seek(time_s)
            referee.frame()
            batches = referee.vehicles
            drawn = {}
            for key, members in batches.members.items():
                for j, index in enumerate(members):
                    drawn[int(index)] = batches.handles[key].batched_positions[j]
            want = enu_positions(live[k])
            assert sorted(drawn) == [0, 1, 2]
            for index, position in drawn.items():
                assert np.allclose(position, want[index], atol=1e-3), (time_s, index)
    finally:
        referee.close()
        runtime.close()


def test_the_referee_timeline_of_a_replay_spans_the_recording_and_drives_the_runner(recorded_run, tmp_path):
    """Scrub, play, hold and speed on the referee's timeline are the runtime's seek/start/pause/speed:
    the replay runner (what REST and the stream read) moves, and the view shows its moment."""
    from imflysim.referee import RefereeService
    from imflysim.referee.timeline import Playback

    path, live = recorded_run
    settings = Settings(scenarios_dir=tmp_path, referee_port=0, mavlink=False)
    runtime = Runtime(settings, speed=1.0, replay=RecordedRun(path))
    referee = RefereeService(runtime, port=free_port(), start_thread=False)
    panel, timeline = referee.panel, referee.timeline
    try:
        referee.frame()
        assert (panel.time_slider.min, panel.time_slider.max) == (0.0, pytest.approx(6.0))  # the whole recording
        assert timeline.source.span_s() == runtime.replay.span_s() and not panel.live_button.visible
        with TestClient(create_app(settings, runtime)) as client:
            panel._scrub(4.0)  # what the slider's callback does
            referee.frame()
            assert client.get("/api/sim").json()["frame"] == live[120].frame == referee._shown.frame
            assert referee._context().past.recorded is runtime.replay  # the trails: the recording, read off the thread
            assert timeline.state is Playback.PAUSED and client.get("/api/sim").json()["state"] == "ready"
            timeline.set_speed(8.0)
            assert client.get("/api/sim").json()["speed"] == 8.0
            panel._refresh_timeline()
            assert panel.timeline_speed.value == "8×"
            timeline.play()
            assert client.get("/api/sim").json()["state"] == "running"
            wait_for(lambda: client.get("/api/sim").json()["time_s"] > 4.5, "the replay playing on from 4 s")
            panel._scrub(1.0)  # a scrub while playing holds the replay there
            status = client.get("/api/sim").json()
            assert (status["state"], status["frame"]) == ("paused", live[30].frame)
            timeline.play()
            wait_for(lambda: client.get("/api/sim").json()["state"] == "paused", "the end of the recording")
            assert client.get("/api/sim").json()["frame"] == live[-1].frame
            timeline.play()  # at the end: plays again from the first snapshot
            assert client.get("/api/sim").json()["state"] == "running"
            timeline.pause()
            assert client.get("/api/sim").json()["state"] == "paused"
            client.post("/api/sim/seek", json={"time_s": 2.0})  # REST moves the referee's timeline too
            referee.frame()
            panel._refresh_timeline(force=True)
            assert referee._shown.frame == live[60].frame and panel.time_slider.value == 2.0
            panel._scrub(float("nan"))
            assert "must be finite" in panel.message.content and referee._shown.frame == live[60].frame
    finally:
        referee.close()
        runtime.close()
