"""Lockstep rate with 1, 4 and 14 PX4 nodes — against the protocol peer, or real PX4 SITL (docs/benchmarks.md).

Each node's peer (``imflysim.px4sim.peer``, hover policy) runs in a process of its own,
as a PX4 instance would; the simulation steps ``imfly_quad`` nodes at 250 Hz (PX4's IMU
rate), waiting every frame for every peer's HIL_ACTUATOR_CONTROLS. Reported per node
count: lockstep frames per second (every node one physics step and one HIL_SENSOR ↔
HIL_ACTUATOR_CONTROLS round trip per frame) and the real-time factor, the median of
``--rounds`` rounds of ``--seconds`` simulated seconds each. Real PX4 adds its own compute
per step (about 13 % of a core per instance here, by the issue); the peer's is tiny.

With ``--px4-build <PX4-Autopilot>/build/px4_sitl_default`` the nodes are flown by real PX4
SITL instead (airframe 10016, started by the project's launcher as ``imflysim serve`` does:
``bin/px4 -i i`` in ``instance_i``, TCP 4560 + i, so nothing else may run PX4 SITL meanwhile);
PX4 boots on the simulator's data until every instance answers in lockstep, then the rounds
run as above, and each PX4 process's CPU time per simulated second is reported too.
Usage: .venv/bin/python bench/px4_lockstep.py [--nodes 1 4 14] [--seconds 2] [--rounds 5] [--px4-build DIR]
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


def _cpu_s(pid: int) -> float:
    """User + system CPU seconds of process ``pid`` (its threads included)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def measure(nodes: int, seconds: float, rounds: int, px4_build: str | None = None) -> dict:
    if px4_build is None:
        return _measure(nodes, seconds, rounds)
    from imflysim.px4sim.launcher import PX4_DEFAULT_TCP_PORT, Px4Launcher

    # on the ground, untrimmed: a disarmed PX4 holds its motors at 0, so a quadrotor spawned in the air falls
    group = px4_group(
        PX4_DEFAULT_TCP_PORT,
        count=nodes,
        altitude_m=0.0,
        trim=False,
        lost_timeout_s=60.0,
        stall_report_s=0.5,
        build_dir=px4_build,
    )
    scenario = px4_scenario(group)
    launcher = Px4Launcher()
    sim = Simulation(scenario)
    try:
        try:
            launcher.launch(scenario)
        except BaseException:
            sim.close()
            raise
        pids = [inst.process.pid for inst in launcher.instances]
        return _measure(nodes, seconds, rounds, sim=sim, px4_pids=pids, boot_timeout_s=120.0)  # closes sim
    finally:
        launcher.close()


def _measure(
    nodes: int,
    seconds: float,
    rounds: int,
    sim: Simulation | None = None,
    px4_pids: list[int] | None = None,
    boot_timeout_s: float = 60.0,
) -> dict:
    peers = []
    if sim is None:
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
        t_boot = time.monotonic()
        deadline = t_boot + boot_timeout_s
        while any(n.link.phase is not LinkPhase.LOCKSTEP for n in px4.nodes):
            if time.monotonic() > deadline:
                raise RuntimeError("the PX4 nodes did not all reach lockstep")
            sim.step()
        boot_wall_s, boot_sim_s = time.monotonic() - t_boot, sim.time_s
        steps = max(1, int(round(seconds / sim.snapshot_period_s)))
        frames_per_round = steps * sim.frames_per_snapshot
        rates = []
        cpu0 = [_cpu_s(p) for p in px4_pids or []]
        t_sim0 = sim.time_s
        for _ in range(rounds):
            t0 = time.perf_counter()
            for _ in range(steps):
                sim.step()
            rates.append(frames_per_round / (time.perf_counter() - t0))
        physics_hz = 1.0 / sim.dt_s
        frames_s = statistics.median(rates)
        result = {
            "nodes": nodes,
            "autopilot": "px4" if px4_pids else "peer",
            "lockstep_frames_per_s_median": frames_s,
            "real_time_factor_median": frames_s / physics_hz,
            "rounds": [round(r, 1) for r in rates],
            "physics_hz": physics_hz,
            "not_active": int((sim.latest.status != 0).sum()),  # crashed or lost: their frames are not measured
            "to_lockstep_wall_s": round(boot_wall_s, 2),
            "to_lockstep_sim_s": round(boot_sim_s, 2),
        }
        if px4_pids:
            sim_s = sim.time_s - t_sim0
            per_instance = [(_cpu_s(p) - c) / sim_s for p, c in zip(px4_pids, cpu0)]
            result["px4_cpu_s_per_sim_s_median"] = round(statistics.median(per_instance), 3)
        return result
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
    ap.add_argument("--px4-build", help="a PX4 SITL build folder: real PX4 instead of the peer")
    args = ap.parse_args()
    build = str(Path(args.px4_build).expanduser()) if args.px4_build else None
    print(json.dumps([measure(n, args.seconds, args.rounds, build) for n in args.nodes], indent=2))


if __name__ == "__main__":
    main()
