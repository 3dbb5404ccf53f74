"""Lockstep rate with 1, 4 and 14 PX4 nodes — against the protocol peer, not against PX4 (docs/benchmarks.md).

Each node's peer (``imflysim.px4sim.peer``, hover policy) runs in a process of its own,
as a PX4 instance would; the simulation steps ``imfly_quad`` nodes at 250 Hz (PX4's IMU
rate), waiting every frame for every peer's HIL_ACTUATOR_CONTROLS. Reported per node
count: lockstep frames per second (every node one physics step and one HIL_SENSOR ↔
HIL_ACTUATOR_CONTROLS round trip per frame) and the real-time factor, the median of
``--rounds`` rounds of ``--seconds`` simulated seconds each. Real PX4 adds its own compute
per step (about 13 % of a core per instance here, by the issue); the peer's is tiny.
Usage: .venv/bin/python bench/px4_lockstep.py [--nodes 1 4 14] [--seconds 2] [--rounds 5]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from imflysim.px4sim.link import LinkPhase  # noqa: E402
from imflysim.sim.simulation import Simulation  # noqa: E402
from px4_helpers import free_tcp_base, px4_group, px4_scenario  # noqa: E402


def measure(nodes: int, seconds: float, rounds: int) -> dict:
    base = free_tcp_base(nodes)
    sim = Simulation(px4_scenario(px4_group(base, count=nodes, lost_timeout_s=30.0, stall_report_s=10.0)))
    peers = [
        subprocess.Popen(
            [
                sys.executable,
                "-m",
                "imflysim.px4sim.peer",
                "--port",
                str(base + i),
                "--policy",
                "hover",
                "--target-alt",
                "0",
            ],
            env=dict(os.environ),
        )
        for i in range(nodes)
    ]
    try:
        px4 = sim.shards[0].px4
        deadline = time.monotonic() + 60
        while any(n.link.phase is not LinkPhase.LOCKSTEP for n in px4.nodes):
            if time.monotonic() > deadline:
                raise RuntimeError("the peers did not all reach lockstep")
            sim.step()
        steps = max(1, int(round(seconds / sim.snapshot_period_s)))
        frames_per_round = steps * sim.frames_per_snapshot
        rates = []
        for _ in range(rounds):
            t0 = time.perf_counter()
            for _ in range(steps):
                sim.step()
            rates.append(frames_per_round / (time.perf_counter() - t0))
        physics_hz = 1.0 / sim.dt_s
        frames_s = statistics.median(rates)
        return {
            "nodes": nodes,
            "lockstep_frames_per_s_median": frames_s,
            "real_time_factor_median": frames_s / physics_hz,
            "rounds": [round(r, 1) for r in rates],
            "physics_hz": physics_hz,
            "lost": int((sim.latest.status != 0).sum()),
        }
    finally:
        for p in peers:
            p.terminate()
        for p in peers:
            p.wait(10)
        sim.close()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--nodes", type=int, nargs="+", default=[1, 4, 14])
    ap.add_argument("--seconds", type=float, default=2.0)
    ap.add_argument("--rounds", type=int, default=5)
    args = ap.parse_args()
    print(json.dumps([measure(n, args.seconds, args.rounds) for n in args.nodes], indent=2))


if __name__ == "__main__":
    main()
