"""Headless runs: every shipped scenario flies 30 s; ``imflysim run`` writes Parquet; bench JSON."""

import json
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from imflysim.cli import main
from imflysim.sim.scenarios import load_scenario
from imflysim.sim.simulation import Simulation

SCENARIOS = sorted((Path(__file__).parents[1] / "scenarios").glob("*.yaml"))


@pytest.mark.parametrize("path", SCENARIOS, ids=lambda p: p.name)
def test_every_shipped_scenario_flies_30_s(path):
    scenario = load_scenario(path)
    sim = Simulation(scenario)
    assert all(n.trimmed for shard in sim.shards for n in shard.nodes), "every airborne node starts trimmed"
    start = {i: sim.latest.node_state(i) for i in range(len(sim.nodes))}
    while sim.time_s < 30.0:
        snap = sim.step()
    assert (snap.status == 0).all(), snap.crash_reasons
    for i, info in enumerate(snap.nodes):
        st = snap.node_state(i)
        # trimmed flight holds its altitude within a few metres over 30 s (no autopilot yet)
        assert st["alt_agl_m"] == pytest.approx(start[i]["alt_agl_m"], abs=15.0), info.node_id
        if info.vehicle_type == "fixed_wing":
            h = sim.autopilot(i)
            flying_mission = h is not None and h.mode.value == "mission"
            # trimmed flight keeps its start airspeed; a mission is flown at FW_AIRSPD_TRIM (on the pitot)
            expected = h.params["FW_AIRSPD_TRIM"] if flying_mission else start[i]["airspeed_mps"]
            assert st["airspeed_mps"] == pytest.approx(expected, abs=3.0)


def test_run_writes_a_trajectory_per_node(tmp_path, capsys):
    out = tmp_path / "run"
    scenario = Path(__file__).parents[1] / "scenarios" / "single-quadrotor.yaml"
    assert main(["run", str(scenario), "--duration", "5", "--out", str(out), "--quiet"]) == 0
    text = capsys.readouterr().out
    assert "real-time factor" in text and "quad" in text and "active" in text
    files = sorted(out.glob("*.parquet"))
    assert [f.name for f in files] == ["quad.parquet"]
    table = pq.read_table(files[0])
    assert table.num_rows == 5 * 30 + 1
    cols = table.column_names
    for c in ("time_s", "lat_deg", "lon_deg", "alt_amsl_m", "vel_d_mps", "qw", "status"):
        assert c in cols
    t = table.column("time_s").to_pylist()
    assert t[0] == 0.0 and t[-1] == pytest.approx(5.0)
    meta = json.loads(table.schema.metadata[b"imflysim"])
    assert meta["node_id"] == "quad" and meta["model"] == "imfly_quad"


def test_run_at_a_paced_speed(tmp_path, capsys):
    scenario = Path(__file__).parents[1] / "scenarios" / "single-fixedwing.yaml"
    assert main(["run", str(scenario), "--duration", "0.5", "--speed", "10", "--quiet"]) == 0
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
    args = ["bench", "--vehicles", "2", "--model", "imfly_quad", "--seconds", "2", "--repeats", "1", "--telemetry"]
    assert main(args) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["ratio_core_with_telemetry_to_bare"] > 0
    assert report["core_with_telemetry"]["real_time_factor"] > 0
    assert report["telemetry"]["gcs_datagrams_received"] > 0  # the GCS really received the streams
