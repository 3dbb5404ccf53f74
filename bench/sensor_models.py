"""Per-node cost of each sensor model at 100 vehicles (docs/sensors.md, "Cost").

Each model steps a group of ``--vehicles`` vehicles with ground truth that changes every
step (attitude, position) at its default rate; the IMU at the physics rate (120 Hz). The
cost per sample and per simulated second is divided by the vehicle count. For scale, the
same run times bare JSBSim (``FGFDMExec.run`` of one ``imfly_quad`` at 120 Hz) per vehicle
and simulated second. CPU time of this process; the median of ``--rounds`` rounds.
Usage: .venv/bin/python bench/sensor_models.py [--vehicles 100] [--seconds 20] [--rounds 5]
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import time
from datetime import UTC, datetime

import numpy as np

from imflysim.frames import STANDARD_GRAVITY_MPS2, euler_to_quat
from imflysim.physics.environment import Environment
from imflysim.physics.fdm import InitialState, JSBSimFDM
from imflysim.physics.models import resolve_model
from imflysim.schema.sensors import RangefinderSpec, SensorsSpec
from imflysim.sensors.airspeed import AirspeedModel
from imflysim.sensors.baro import BaroModel
from imflysim.sensors.gps import GpsModel
from imflysim.sensors.imu import ImuModel
from imflysim.sensors.magnetometer import MagModel
from imflysim.sensors.rangefinder import RangefinderModel
from imflysim.sensors.truth import GroundTruth

ORIGIN = (32.568, 116.785, 25.0)
PHYSICS_HZ = 120.0


def truths(n: int, frames: int) -> list[GroundTruth]:
    rng = np.random.default_rng(0)
    lat = ORIGIN[0] + rng.uniform(-0.01, 0.01, n)
    lon = ORIGIN[1] + rng.uniform(-0.01, 0.01, n)
    out = []
    base = None
    for k in range(frames):
        t = k / PHYSICS_HZ
        yaw = 0.3 * t + np.arange(n)
        q = np.stack(euler_to_quat(0.1 * np.sin(t), 0.05 * np.cos(t), yaw), axis=1)
        if base is None:
            base = GroundTruth(
                time_s=t,
                lat_deg=lat,
                lon_deg=lon,
                alt_amsl_m=np.full(n, 125.0),
                alt_agl_m=np.full(n, 20.0),
                vel_ned_mps=np.tile([10.0, 2.0, 0.0], (n, 1)),
                quat_wxyz=q,
                rates_body_radps=np.full((n, 3), 0.1),
                specific_force_body_mps2=np.tile([0.0, 0.0, -STANDARD_GRAVITY_MPS2], (n, 1)),
                true_airspeed_mps=np.full(n, 17.0),
                static_pressure_pa=np.full(n, 99_800.0),
                temperature_k=np.full(n, 288.0),
                air_density_kgpm3=np.full(n, 1.2),
            )
        out.append(dataclasses.replace(base, time_s=t, quat_wxyz=q, lat_deg=lat + 1e-6 * k))
    return out


def models(n: int) -> dict:
    spec = SensorsSpec()
    seeds = list(range(n))
    date = datetime(2025, 6, 1, tzinfo=UTC)
    return {
        "gps": lambda: GpsModel(spec.gps, seeds),
        "imu": lambda: ImuModel(spec.imu, seeds, PHYSICS_HZ),
        "baro": lambda: BaroModel(spec.baro, seeds),
        "mag": lambda: MagModel(spec.mag, seeds, date, ORIGIN[:2]),
        "airspeed": lambda: AirspeedModel(spec.airspeed, seeds),
        "rangefinder": lambda: RangefinderModel(RangefinderSpec(enabled=True), seeds),
    }


def bare_jsbsim_us_per_node_second(seconds: float) -> float:
    fdm = JSBSimFDM(resolve_model("imfly_quad"), 1 / PHYSICS_HZ)
    fdm.initialize(InitialState(ORIGIN[0], ORIGIN[1], 20.0), Environment(terrain_elevation_m=ORIGIN[2]), 1)
    run = fdm.run
    steps = int(seconds * PHYSICS_HZ)
    t0 = time.process_time()
    for _ in range(steps):
        run()
    return (time.process_time() - t0) / seconds * 1e6


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--vehicles", type=int, default=100)
    p.add_argument("--seconds", type=float, default=20.0)
    p.add_argument("--rounds", type=int, default=5)
    args = p.parse_args()
    n = args.vehicles
    frames = truths(n, int(args.seconds * PHYSICS_HZ))
    makers = models(n)
    print(f"| model | rate Hz | µs per sample (group of {n}) | µs per node per sample | µs per node per sim s |")
    print("|---|---:|---:|---:|---:|")
    total = 0.0
    for name, make in makers.items():
        per_second, per_sample, rate = [], [], 0.0
        for _ in range(args.rounds):
            model = make()
            step = model.step
            t0 = time.process_time()
            for truth in frames:
                step(truth)
            cpu = time.process_time() - t0
            per_second.append(cpu / args.seconds / n * 1e6)
            per_sample.append(cpu / model.samples_taken * 1e6)
            rate = model.samples_taken / args.seconds
        s_med, ps_med = statistics.median(per_sample), statistics.median(per_second)
        total += ps_med
        print(f"| {name} | {rate:.0f} | {s_med:.1f} | {s_med / n:.2f} | {ps_med:.1f} |")
    bare = statistics.median(bare_jsbsim_us_per_node_second(args.seconds / 4) for _ in range(args.rounds))
    print(f"| all six | | | | {total:.1f} |")
    print(
        f"\nbare JSBSim imfly_quad at {PHYSICS_HZ:.0f} Hz: {bare:.0f} µs per node per sim s "
        f"(the six models: {total / bare:.1%} of it)"
    )


if __name__ == "__main__":
    main()
