"""CPU time of one ``Simulation.step()`` (a snapshot period) for the bench quadrotors.

With ``--sensors`` every node has its default sensors and the EKF and flies in Hold
(``imflysim.bench.engage_hold``), as ``imflysim bench --sensors`` does. The stepping
thread's CPU time (``time.thread_time``, less sensitive to a loaded machine than wall
time) over ``--rounds`` rounds of ``--steps`` steps after a warm-up; prints the
per-round figures (µs per step, sorted) as JSON. Run it alternately on two checkouts
(``PYTHONPATH=<copy>/backend``) to compare them (docs/benchmarks.md §8).
"""

from __future__ import annotations

import argparse
import json
import time

from imflysim.bench import bench_scenario, engage_hold
from imflysim.sim.simulation import Simulation


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--vehicles", type=int, default=14)
    parser.add_argument("--steps", type=int, default=150)
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--model", default="imfly_quad")
    parser.add_argument("--sensors", action="store_true", help="default sensors and the EKF, vehicles in Hold")
    args = parser.parse_args()
    sim = Simulation(bench_scenario(args.vehicles, args.model, sensors=args.sensors))
    if args.sensors:
        engage_hold(sim)
    for _ in range(30):
        sim.step()
    us_per_step = []
    for _ in range(args.rounds):
        cpu0_s = time.thread_time()
        for _ in range(args.steps):
            sim.step()
        us_per_step.append((time.thread_time() - cpu0_s) / args.steps * 1e6)
    print(json.dumps({"vehicles": args.vehicles, "sensors": args.sensors, "us_per_step_cpu": sorted(us_per_step)}))


if __name__ == "__main__":
    main()
