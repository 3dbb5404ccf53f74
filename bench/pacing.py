"""What a gap between steps does to the cost of the next ``Simulation.step()`` (issue 14, real-time pacing).

A server paced to real time steps once per snapshot period and waits in between; docs/benchmarks.md §2
measured each step then costing 2–3× what it costs back to back. This bench times the same step (its
thread's CPU time and its wall time) after each kind of gap, the variants alternating round by round in one
process, so the machine's state is shared:

- ``back_to_back``: no gap (headless stepping);
- ``sleep``: ``time.sleep(gap)`` (what the runner does, through ``Event.wait``);
- ``spin``: the gap spent in a tight loop on ``time.perf_counter`` (the core stays busy, little memory);
- ``thrash``: the gap spent writing a buffer larger than the L2 cache (the core busy, the caches evicted);
- ``sleep_rewarm``: a sleep, then one untimed step before the timed one (the caches refilled by the
  simulation's own work).

If ``sleep`` costs what ``thrash`` costs and ``spin``/``sleep_rewarm`` cost what ``back_to_back`` costs, the
extra cost is the caches being refilled after others ran in the gap. Prints JSON: per variant the median
and quartiles of µs per step (CPU and wall) and the ratio of each median to ``back_to_back``'s.

``--runner S`` instead compares the real thing: a :class:`~imflysim.sim.runner.SimRunner` paced at 1× for S
wall seconds (its thread's CPU time per simulated second) against the same scenario stepped headless (CPU
per simulated second), alternating round by round — the figure of issue 14 ("paced stepping costs what
headless stepping costs, within 20 %").
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time

import numpy as np

from imflysim.bench import bench_scenario
from imflysim.sim.runner import SimRunner
from imflysim.sim.simulation import Simulation

VARIANTS = ("back_to_back", "sleep", "spin", "thrash", "sleep_rewarm")
THRASH_BYTES = 8 * 1024 * 1024
"""Written in a thrash gap: 8× the 1 MiB L2 of this machine's cores, a quarter of its L3."""


def _gap(kind: str, gap_s: float, sim: Simulation, buffer: np.ndarray) -> None:
    if kind == "sleep" or kind == "sleep_rewarm":
        time.sleep(gap_s)
        if kind == "sleep_rewarm":
            sim.step()
    elif kind == "spin":
        end = time.perf_counter() + gap_s
        while time.perf_counter() < end:
            pass
    elif kind == "thrash":
        end = time.perf_counter() + gap_s
        while time.perf_counter() < end:
            buffer += 1


def _quartiles(values: list[float]) -> dict:
    q1, q2, q3 = statistics.quantiles(values, n=4)
    return {"median": q2, "q1": q1, "q3": q3}


def _thread_cpu_s(thread) -> float:
    return time.clock_gettime(time.pthread_getcpuclockid(thread.ident))


def compare_runner(vehicles: int, sensors: bool, rounds: int, seconds: float) -> dict:
    """CPU s per simulated s: a SimRunner at 1× against headless stepping, alternating."""
    scenario = bench_scenario(vehicles, "imfly_quad", sensors=sensors)
    headless = Simulation(scenario)
    runner = SimRunner(scenario, speed=1.0)
    paced: list[float] = []
    back_to_back: list[float] = []
    rtf: list[float] = []
    try:
        for _ in range(30):
            headless.step()
        runner.start()
        time.sleep(2.0)  # the runner's own warm-up
        runner.pause()
        for r in range(rounds):
            for kind in ("paced", "headless") if r % 2 == 0 else ("headless", "paced"):
                if kind == "paced":
                    t0, c0 = runner.latest.time_s, _thread_cpu_s(runner._thread)
                    w0 = time.perf_counter()
                    runner.resume()
                    time.sleep(seconds)
                    runner.pause()
                    sim_s = runner.latest.time_s - t0
                    paced.append((_thread_cpu_s(runner._thread) - c0) / sim_s)
                    rtf.append(sim_s / (time.perf_counter() - w0))
                else:
                    t0, c0 = headless.time_s, time.thread_time()
                    while headless.time_s - t0 < seconds - 1e-9:
                        headless.step()
                    back_to_back.append((time.thread_time() - c0) / (headless.time_s - t0))
    finally:
        runner.close()
        headless.close()
    ratios = [p / h for p, h in zip(paced, back_to_back)]
    return {
        "vehicles": vehicles,
        "sensors": sensors,
        "rounds": rounds,
        "seconds_per_round": seconds,
        "loadavg": [round(x, 2) for x in os.getloadavg()],
        "paced_cpu_s_per_sim_s": round(statistics.median(paced), 4),
        "headless_cpu_s_per_sim_s": round(statistics.median(back_to_back), 4),
        "paced_over_headless": {k: round(v, 3) for k, v in _quartiles(ratios).items()} if len(ratios) > 1 else None,
        "paced_rtf_median": round(statistics.median(rtf), 3),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--vehicles", type=int, default=100)
    parser.add_argument("--rounds", type=int, default=12)
    parser.add_argument("--steps", type=int, default=8, help="timed steps per variant per round")
    parser.add_argument("--gap-ms", type=float, default=33.0)
    parser.add_argument("--sensors", action="store_true", help="sensors and the EKF on every node")
    parser.add_argument("--runner", type=float, metavar="S", help="compare a SimRunner at 1x, S s a round")
    args = parser.parse_args()
    if args.runner:
        print(json.dumps(compare_runner(args.vehicles, args.sensors, args.rounds, args.runner), indent=2))
        return
    sim = Simulation(bench_scenario(args.vehicles, "imfly_quad", sensors=args.sensors))
    for _ in range(60):
        sim.step()
    buffer = np.zeros(THRASH_BYTES // 8)
    cpu: dict[str, list[float]] = {v: [] for v in VARIANTS}
    wall: dict[str, list[float]] = {v: [] for v in VARIANTS}
    for r in range(args.rounds):
        order = VARIANTS if r % 2 == 0 else VARIANTS[::-1]
        for kind in order:
            for _ in range(args.steps):
                if kind != "back_to_back":
                    _gap(kind, args.gap_ms / 1000.0, sim, buffer)
                c0, w0 = time.thread_time(), time.perf_counter()
                sim.step()
                cpu[kind].append((time.thread_time() - c0) * 1e6)
                wall[kind].append((time.perf_counter() - w0) * 1e6)
    base_cpu, base_wall = statistics.median(cpu["back_to_back"]), statistics.median(wall["back_to_back"])
    out = {
        "vehicles": args.vehicles,
        "sensors": args.sensors,
        "gap_ms": args.gap_ms,
        "steps_per_variant": args.rounds * args.steps,
        "loadavg": [round(x, 2) for x in os.getloadavg()],
        "variants": {
            v: {
                "cpu_us": _quartiles(cpu[v]),
                "wall_us": _quartiles(wall[v]),
                "cpu_ratio_to_back_to_back": round(statistics.median(cpu[v]) / base_cpu, 2),
                "wall_ratio_to_back_to_back": round(statistics.median(wall[v]) / base_wall, 2),
            }
            for v in VARIANTS
        },
    }
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
