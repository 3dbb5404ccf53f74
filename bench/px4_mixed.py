"""What a PX4 group costs the built-in nodes of a mixed swarm: their real-time factor with and without it.

Two simulations in one process, stepped in alternating rounds of ``--seconds`` simulated seconds
each: ``alone``, ``--builtin`` built-in quadrotors (hovering at 30 m on their autopilots, GPS and
IMU models on); ``mixed``, the same nodes plus ``--px4`` PX4 quadrotors in the same shard, flown by
the protocol peer (``imflysim.px4sim.peer``, hover policy, one process per node as PX4 would be)
or, with ``--px4-build``, by real PX4 SITL (airframe 10016, started by the project's launcher as
``imflysim serve`` does; on the ground, disarmed, answering every step in lockstep: TCP 4560 + i,
so nothing else may run PX4 SITL meanwhile). The mixed rounds start once every PX4 answers in
lockstep. Printed: per simulation the median real-time factor over the rounds and the process's
CPU seconds per simulated second, their ratio mixed / alone, and the load average before and
after. Run it with ``PYTHONPATH=<another checkout>/backend`` to measure that code the same way
(the lockstep's frame order before and after issue 20's change: docs/benchmarks.md §11c).
Usage: .venv/bin/python bench/px4_mixed.py [--builtin 20] [--px4 1] [--seconds 2] [--rounds 5] [--px4-build DIR]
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
from px4_helpers import builtin_group, free_tcp_base, px4_group, px4_scenario  # noqa: E402


def _builtin(count: int) -> dict:
    return dict(builtin_group(count), sensors={"gps": {"enabled": True}, "imu": {"enabled": True}})


def _round(sim: Simulation, steps: int) -> tuple[float, float]:
    """Wall and CPU seconds (this process) for ``steps`` snapshots."""
    w0, c0 = time.perf_counter(), time.process_time()
    for _ in range(steps):
        sim.step()
    return time.perf_counter() - w0, time.process_time() - c0


def measure(builtin: int, px4: int, seconds: float, rounds: int, px4_build: str | None) -> dict:
    load0 = round(os.getloadavg()[0], 1)
    peers: list[subprocess.Popen] = []
    launcher = None
    if px4_build is None:
        base = free_tcp_base(px4)
        group = px4_group(base, count=px4, lost_timeout_s=30.0, stall_report_s=10.0)
    else:
        from imflysim.px4sim.launcher import PX4_DEFAULT_TCP_PORT, Px4Launcher

        base = PX4_DEFAULT_TCP_PORT
        group = px4_group(
            base, count=px4, altitude_m=0.0, trim=False, lost_timeout_s=60.0, stall_report_s=0.5, build_dir=px4_build
        )
    alone = Simulation(px4_scenario(_builtin(builtin)))
    mixed_scenario = px4_scenario(group, _builtin(builtin))
    mixed = Simulation(mixed_scenario)
    try:
        if px4_build is None:
            peers = [
                subprocess.Popen(
                    [sys.executable, "-m", "imflysim.px4sim.peer", "--port", str(base + i), "--policy", "hover"],
                    env=dict(os.environ),
                )
                for i in range(px4)
            ]
        else:
            launcher = Px4Launcher()
            launcher.launch(mixed_scenario)
        nodes = mixed.shards[0].px4.nodes
        deadline = time.monotonic() + 180.0
        while any(n.link.phase is not LinkPhase.LOCKSTEP for n in nodes):
            if time.monotonic() > deadline:
                raise RuntimeError("the PX4 nodes did not all reach lockstep")
            mixed.step()
        steps = max(1, int(round(seconds / mixed.snapshot_period_s)))
        sim_s = steps * mixed.snapshot_period_s
        out: dict[str, list[tuple[float, float]]] = {"alone": [], "mixed": []}
        for _ in range(rounds):
            out["alone"].append(_round(alone, steps))
            out["mixed"].append(_round(mixed, steps))
        lost = int((mixed.latest.status != 0).sum())
        rtf = {k: statistics.median(sim_s / w for w, _ in v) for k, v in out.items()}
        cpu = {k: statistics.median(c / sim_s for _, c in v) for k, v in out.items()}
        return {
            "builtin": builtin,
            "px4": px4,
            "autopilot": "px4" if px4_build else "peer",
            "rtf_alone": round(rtf["alone"], 3),
            "rtf_mixed": round(rtf["mixed"], 3),
            "rtf_mixed_over_alone": round(rtf["mixed"] / rtf["alone"], 3),
            "cpu_s_per_sim_s_alone": round(cpu["alone"], 3),
            "cpu_s_per_sim_s_mixed": round(cpu["mixed"], 3),
            "rounds_rtf_mixed": [round(sim_s / w, 3) for w, _ in out["mixed"]],
            "rounds_rtf_alone": [round(sim_s / w, 3) for w, _ in out["alone"]],
            "not_active_mixed": lost,
            "load_start": load0,
            "load_end": round(os.getloadavg()[0], 1),
        }
    finally:
        for p in peers:
            p.terminate()
        for p in peers:
            p.wait(10)
        mixed.close()
        alone.close()
        if launcher is not None:
            launcher.close()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--builtin", type=int, default=20)
    ap.add_argument("--px4", type=int, default=1)
    ap.add_argument("--seconds", type=float, default=2.0)
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--px4-build", help="a PX4 SITL build folder: real PX4 instead of the peer")
    args = ap.parse_args()
    build = str(Path(args.px4_build).expanduser()) if args.px4_build else None
    print(json.dumps(measure(args.builtin, args.px4, args.seconds, args.rounds, build)))


if __name__ == "__main__":
    main()
