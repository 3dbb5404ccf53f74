"""Headless runs: every shipped scenario flies 30 s; ``imflysim run`` records a run folder; bench JSON."""

import json
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from imflysim.autopilot.commands import ParamGet
from imflysim.autopilot.interface import FlightMode
from imflysim.cli import main
from imflysim.sim.scenarios import load_scenario
from imflysim.sim.simulation import Simulation
from imflysim.swarm.engagement import NodeOut
from imflysim.swarm.examples.formation_follower import FollowerConfig

SCENARIOS = sorted((Path(__file__).parents[1] / "scenarios").glob("*.yaml"))


@pytest.mark.slow
@pytest.mark.parametrize("path", SCENARIOS, ids=lambda p: p.name)
def test_every_shipped_scenario_flies_30_s(path):
    scenario = load_scenario(path)
    sim = Simulation(scenario)
    assert all(n.trimmed for shard in sim.shards for n in shard.nodes), "every airborne node starts trimmed"
    start = {i: sim.latest.node_state(i) for i in range(len(sim.nodes))}
    out: set[str] = set()  # taken out by an engagement (red-vs-blue): they land
    while sim.time_s < 30.0:
        snap = sim.step()
        out |= {e.node for e in snap.swarm_events if isinstance(e, NodeOut)}
    assert (snap.status == 0).all(), snap.crash_reasons
    limits = FollowerConfig()
    for i, info in enumerate(snap.nodes):
        st = snap.node_state(i)
        if info.node_id in out:
            continue
        # trimmed flight holds its altitude within a few metres over 30 s (no autopilot yet)
        assert st["alt_agl_m"] == pytest.approx(start[i]["alt_agl_m"], abs=15.0), info.node_id
        if info.vehicle_type == "fixed_wing":
            status = snap.autopilot_status(i)
            if status is not None and status.mode is FlightMode.OFFBOARD:  # a formation follower: its own speed
                assert limits.min_airspeed_mps - 3.0 <= st["airspeed_mps"] <= limits.max_airspeed_mps + 3.0
                continue
            flying_mission = status is not None and status.mode is FlightMode.MISSION
            # trimmed flight keeps its start airspeed; a mission is flown at FW_AIRSPD_TRIM (on the pitot)
            expected = sim.command(i, ParamGet("FW_AIRSPD_TRIM")).value if flying_mission else start[i]["airspeed_mps"]
            assert st["airspeed_mps"] == pytest.approx(expected, abs=3.0)


def test_run_records_a_run_folder(tmp_path, capsys):
    root = tmp_path / "recordings"
    scenario = Path(__file__).parents[1] / "scenarios" / "single-quadrotor.yaml"
    assert main(["run", str(scenario), "--duration", "5", "--record", str(root), "--quiet"]) == 0
    text = capsys.readouterr().out
    assert "real-time factor" in text and "quad" in text and "active" in text
    (run_dir,) = root.iterdir()
    assert f"recorded {run_dir}/" in text
    manifest = json.loads((run_dir / "run.json").read_text())
    assert manifest["state"] == "complete" and manifest["scenario"] == "single-quadrotor"
    assert [n["node_id"] for n in manifest["nodes"]] == ["quad"] and manifest["nodes"][0]["model"] == "imfly_quad"
    truth = pq.read_table(run_dir / "truth.parquet")
    assert truth.num_rows == 5 * 30 + 1
    for c in ("frame", "time_s", "node", "lat_deg", "lon_deg", "alt_amsl_m", "vel_d_mps", "roll_rad", "status"):
        assert c in truth.column_names
    t = truth.column("time_s").to_pylist()
    assert t[0] == 0.0 and t[-1] == pytest.approx(5.0)
    events = pq.read_table(run_dir / "events.parquet").to_pylist()
    assert [(e["kind"], e["name"], e["source"]) for e in events] == [("run", "start", "cli")]


def test_run_without_recording_writes_nothing(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    scenario = Path(__file__).parents[1] / "scenarios" / "single-quadrotor.yaml"
    assert main(["run", str(scenario), "--duration", "0.5", "--no-record", "--quiet"]) == 0
    assert "recorded" not in capsys.readouterr().out and list(tmp_path.iterdir()) == []


def test_run_at_a_paced_speed(tmp_path, capsys):
    scenario = Path(__file__).parents[1] / "scenarios" / "single-fixedwing.yaml"
    assert main(["run", str(scenario), "--duration", "0.5", "--speed", "10", "--quiet", "--no-record"]) == 0
    assert "sim time 0.50 s" in capsys.readouterr().out


def test_bench_prints_the_report(capsys):
    assert main(["bench", "--vehicles", "3", "--model", "imfly_quad", "--seconds", "0.5", "--repeats", "1"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["vehicles"] == 3 and report["physics_rate_hz"] == 120.0
    assert report["sim_seconds"] == pytest.approx(0.5)
    assert report["ratio_core_to_bare"] > 0 and report["crashed_vehicles"] == 0
    for side in ("core", "bare_jsbsim"):
        assert report[side]["real_time_factor"] > 0


def test_bench_rejects_bad_arguments(capsys):
    assert main(["bench", "--vehicles", "0"]) == 2


def test_bench_with_telemetry_streams_to_a_listening_gcs(capsys):
    from mavlink_client import free_offset

    args = [
        "bench",
        "--vehicles",
        "2",
        "--model",
        "imfly_quad",
        "--seconds",
        "2",
        "--repeats",
        "1",
        "--telemetry",
        "--port-offset",
        str(free_offset()),
    ]
    assert main(args) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["ratio_core_with_telemetry_to_bare"] > 0
    assert report["core_with_telemetry"]["real_time_factor"] > 0
    assert report["telemetry"]["gcs_datagrams_received"] > 0  # the GCS really received the streams
