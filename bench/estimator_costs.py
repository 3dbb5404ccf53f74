"""Per-node cost of each sensor model and of the EKF inside a flying simulation (docs/benchmarks.md).

100 vehicles of one model in Hold (``imflysim.bench.engage_hold``), every node with its default
sensors and the EKF. Each sensor model's step, the IMU's per-frame truth reads, the snapshot's
sensor assembly and the estimator are timed in place (perf_counter around the calls) over the
same simulated seconds, next to the whole step; figures are µs per node per simulated second.

Usage: .venv/bin/python bench/estimator_costs.py [--vehicles 100] [--model imfly_quad] [--seconds 10]
"""

from __future__ import annotations

import argparse
import collections
import json
import time

from imflysim.bench import bench_scenario, engage_hold
from imflysim.sim.simulation import Simulation


def _timed(obj, name: str, totals: dict, key: str) -> None:
    inner = getattr(obj, name)

    def wrapper(*args, **kwargs):
        t0 = time.perf_counter()
        try:
            return inner(*args, **kwargs)
        finally:
            totals[key] += time.perf_counter() - t0

    setattr(obj, name, wrapper)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--vehicles", type=int, default=100)
    ap.add_argument("--model", default="imfly_quad")
    ap.add_argument("--seconds", type=float, default=10.0)
    args = ap.parse_args()
    sim = Simulation(bench_scenario(args.vehicles, args.model, sensors=True))
    engage_hold(sim)
    totals: dict[str, float] = collections.defaultdict(float)
    for shard in sim.shards:
        for _, suite in shard.sensors.groups:
            for name in ("gps", "baro", "mag", "airspeed", "rangefinder"):
                model = getattr(suite, name)
                if model is not None:
                    _timed(model, "step", totals, name)
            _timed(suite.imu, "step_frames", totals, "imu")
        _timed(shard.sensors, "sample", totals, "sensors_total (models + assembly)")
        for group in shard.fleet.groups:
            _timed(group.estimator, "estimate", totals, "estimator (EKF + estimate)")
            _timed(group.estimator.ekf, "step", totals, "ekf step")
    t0 = sim.time_s
    w0 = time.perf_counter()
    while sim.time_s - t0 < args.seconds:
        sim.step()
    wall = time.perf_counter() - w0
    sim_s = sim.time_s - t0
    # the IMU truth reads of the shard's loop: the same comprehension over every node's getters, timed alone
    shard = sim.shards[0]
    getters = shard._imu_getters
    frames = int(round(sim_s / sim.dt_s))
    r0 = time.perf_counter()
    for _ in range(frames):
        [g() for g in getters]  # noqa: B018
    totals["imu truth reads (per frame)"] = time.perf_counter() - r0
    per_node = {k: v / sim_s / args.vehicles * 1e6 for k, v in sorted(totals.items())}
    print(
        json.dumps(
            {
                "vehicles": args.vehicles,
                "model": args.model,
                "sim_seconds": sim_s,
                "whole_step_us_per_node_per_sim_s": wall / sim_s / args.vehicles * 1e6,
                "us_per_node_per_sim_s": per_node,
            },
            indent=2,
        )
    )


if __name__ == "__main__":
    main()
