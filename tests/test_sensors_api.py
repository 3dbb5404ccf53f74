"""Sensor samples and estimates outside the shard: ``GET /api/nodes/{id}/sensors`` and the recording."""

from __future__ import annotations

import math
import textwrap
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from api_helpers import time_advances, wait_for
from imflysim.cli import main

SENSOR_YAML = textwrap.dedent(
    """\
    name: sensing
    origin: {lat_deg: 47.0, lon_deg: 8.0, alt_m: 400}
    camps: [{name: blue}]
    groups:
      - {name: quad, model: imfly_quad, camp: blue, altitude_m: 30, sensors: {rangefinder: {enabled: true}}}
      - {name: wing, model: imfly_fw, camp: blue, altitude_m: 120, layout: {center: {east_m: 300}}}
      - {name: cub, model: c172x, camp: blue, altitude_m: 400, layout: {center: {east_m: 900}}, estimator: truth,
         sensors: {gps: {enabled: false}}}
    """
)


@pytest.fixture
def sensing_client(api_settings):
    from fastapi.testclient import TestClient

    from imflysim.api import create_app
    from imflysim.runtime import Runtime

    path = api_settings.scenarios_dir / "sensing.yaml"
    path.write_text(SENSOR_YAML)
    settings = api_settings.model_copy(update={"scenario": path})
    runtime = Runtime(settings, speed=None)
    try:
        with TestClient(create_app(settings, runtime)) as client:
            yield client
    finally:
        runtime.close()


def test_node_sensors_route_gives_each_sample_with_its_time_and_the_estimate(sensing_client):
    client = sensing_client
    assert client.post("/api/sim/start").status_code in (200, 202)
    time_advances(client)
    body = wait_for(
        lambda: (r := client.get("/api/nodes/quad/sensors").json())["estimate"]["converged"] and r,
        what="the quad's estimate to converge",
    )
    gps = body["gps"]
    assert set(gps) >= {
        "time_s",
        "lat_deg",
        "lon_deg",
        "alt_amsl_m",
        "vel_ned_mps",
        "fix_type",
        "satellites",
        "eph_m",
        "epv_m",
    }
    assert gps["fix_type"] == 3 and gps["satellites"] > 4 and gps["time_s"] <= body["time_s"] + 1e-9
    assert len(body["imu"]["accel_body_mps2"]) == 3 and len(body["imu"]["gyro_body_radps"]) == 3
    assert body["imu"]["accel_body_mps2"][2] == pytest.approx(-9.8, abs=1.5)  # hovering: −g along body z
    assert set(body["baro"]) >= {"pressure_pa", "temperature_c", "alt_m", "time_s"}
    assert body["baro"]["alt_m"] == pytest.approx(430, abs=15)
    mag = body["mag"]
    field = math.sqrt(sum(v * v for v in mag["field_ned_gauss"]))
    assert 0.3 < field < 0.6 and len(mag["field_body_gauss"]) == 3
    assert body["airspeed"] is None and body["rangefinder"]["valid"]
    est = body["estimate"]
    assert est["source"] == "ekf" and set(est) >= {"lat_deg", "lon_deg", "alt_amsl_m", "vel_ned_mps", "euler_deg"}
    truth = client.get("/api/nodes/quad").json()["state"]
    assert est["lat_deg"] == pytest.approx(truth["lat_deg"], abs=2e-4)  # metres, not truth itself
    wing = client.get("/api/nodes/wing/sensors").json()
    assert wing["airspeed"]["indicated_airspeed_mps"] == pytest.approx(17, abs=4)
    cub = client.get("/api/nodes/cub/sensors").json()  # no autopilot, no GPS fitted
    assert cub["gps"] is None and cub["imu"] is not None and cub["estimate"] is None
    assert client.get("/api/nodes/nobody/sensors").status_code == 404


def test_headless_recording_has_estimate_and_sensors_beside_truth(tmp_path, capsys):
    scenario = Path(__file__).parents[1] / "scenarios" / "single-quadrotor.yaml"
    assert main(["run", str(scenario), "--duration", "6", "--record", str(tmp_path), "--quiet"]) == 0
    (run_dir,) = [p for p in tmp_path.iterdir() if (p / "run.json").is_file()]
    truth = pq.read_table(run_dir / "truth.parquet").to_pydict()
    estimates = pq.read_table(run_dir / "estimates.parquet").to_pydict()  # the snapshot's tables, recorded as is
    sensors = pq.read_table(run_dir / "sensors.0.parquet").to_pydict()
    for c in ("lat_deg", "alt_amsl_m", "euler_rad.2", "valid"):
        assert c in estimates
    for c in ("gps.lat_deg", "gps.fix_type", "imu.accel_body_mps2.2", "baro.pressure_pa", "mag.field_body_gauss.0"):
        assert c in sensors
    last = -1
    assert estimates["frame"] == truth["frame"] == sensors["frame"]
    assert estimates["kind"][last] == 1 and estimates["valid"][last]  # the EKF, converged
    assert estimates["lat_deg"][last] == pytest.approx(truth["lat_deg"][last], abs=1e-4)
    assert sensors["gps.lat_deg"][last] == pytest.approx(truth["lat_deg"][last], abs=1e-4)
    assert estimates["lat_deg"][last] != truth["lat_deg"][last]
    assert not any(c.startswith("airspeed.") for c in sensors)  # a quadrotor has no pitot
