"""Bare JSBSim's cost per vehicle-step of one model from two aircraft directories, alternated in one process.

The bench quadrotors (``bench.bench_scenario``: trimmed, as ``imflysim bench`` builds its bare baseline), once
from each ``--aircraft`` directory, all in this process; rounds of ``--frames`` physics frames alternate
between the sets (each swept backwards and forwards in turn, as a shard sweeps), so a ratio compares timings
moments apart on a shared machine. Per set: the CPU time (``time.thread_time``) per vehicle-step (one vehicle,
one frame), min and median over the rounds; and the per-round ratio of each set to the first (median, range).
Used for a model change that must keep every result (docs/benchmarks.md §13, the workers14 session: the
imfly_quad rotor functions with their constants folded in, against the model before):

    git worktree add --detach /tmp/old-workers14 <commit before>
    .venv/bin/python bench/aircraft_cost.py --vehicles 150 --aircraft /tmp/old-workers14/aircraft aircraft

``--period N`` flies the rounds as a shard flies a snapshot period of N frames instead, in either order or both
(``--order``): ``sweep`` (every node once per frame, backwards and forwards in turn: the shard before issue 14's
coord14 session) and ``node`` (each node's N frames in a row: ``sim/frame_loop.py``); each (directory, order) is
a set of its own, alternated with the others:

    .venv/bin/python bench/aircraft_cost.py --vehicles 150 --period 4 --order sweep node --aircraft aircraft

One JSON line on stdout.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time
from pathlib import Path

from imflysim.bench import bench_scenario
from imflysim.physics.fdm import JSBSimFDM
from imflysim.physics.models import resolve_model
from imflysim.sim.frame_loop import fly_node_major
from imflysim.sim.simulation import build_node_specs


def build(vehicles: int, model: str, aircraft_dir: Path, dt_s: float) -> list:
    runs = []
    for spec in build_node_specs(bench_scenario(vehicles, model)):
        fdm = JSBSimFDM(resolve_model(spec.info.model, aircraft_dir), dt_s)
        fdm.initialize(spec.initial, spec.environment, spec.seed, trim=spec.trim)
        runs.append(fdm.run)
    return runs


def sweep_period(forward: list, backward: list, frames: int) -> None:
    """One snapshot period of ``frames`` frames, every node once per frame, backwards and forwards in turn."""
    for j in range(frames - 1, 0, -1):
        for run in backward if j & 1 else forward:
            run()
    for run in forward:
        run()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--aircraft", type=Path, nargs="+", required=True, help="aircraft directories (the first: base)")
    ap.add_argument("--vehicles", type=int, default=150)
    ap.add_argument("--model", default="imfly_quad")
    ap.add_argument("--frames", type=int, default=120, help="physics frames per round")
    ap.add_argument("--rounds", type=int, default=12)
    ap.add_argument("--rate-hz", type=float, default=120.0)
    ap.add_argument("--period", type=int, default=0, help="frames per snapshot period (0: plain sweeps)")
    ap.add_argument("--order", nargs="+", choices=("sweep", "node"), default=["sweep"], help="with --period")
    args = ap.parse_args()
    if args.period < 0 or (args.period and args.frames % args.period):
        raise SystemExit(f"--period {args.period}: must divide --frames {args.frames}")
    for d in args.aircraft:
        if not (d / args.model).is_dir():
            raise SystemExit(f"--aircraft {d}: no {args.model}/ in it")
    args.aircraft = [d.resolve() for d in args.aircraft]  # (JSBSim loads from absolute paths)
    orders = args.order if args.period else ["sweep"]
    built = [build(args.vehicles, args.model, d, 1.0 / args.rate_hz) for d in args.aircraft]
    sets = [(d, order, runs) for d, runs in zip(args.aircraft, built, strict=True) for order in orders]
    sweeps = [(runs, runs[::-1]) for _, _, runs in sets]
    no_reads: list[tuple] = [()] * args.vehicles
    per_round: list[list[float]] = [[] for _ in sets]
    for r in range(args.rounds):
        order = list(range(len(sets)))
        order = order[r % len(order) :] + order[: r % len(order)]  # who goes first turns round by round
        for k in order:
            forward, backward = sweeps[k]
            t0 = time.thread_time()
            if not args.period:
                for j in range(args.frames):
                    for run in backward if j & 1 else forward:
                        run()
            elif sets[k][1] == "node":  # the shard's own loop, nothing read
                for _ in range(args.frames // args.period):
                    fly_node_major(forward, no_reads, args.period)
            else:
                for _ in range(args.frames // args.period):
                    sweep_period(forward, backward, args.period)
            per_round[k].append((time.thread_time() - t0) / (args.frames * args.vehicles) * 1e6)
    report: dict = {
        "vehicles": args.vehicles,
        "model": args.model,
        "frames_per_round": args.frames,
        "rounds": args.rounds,
        "frames_per_period": args.period or None,
        "load_average": [round(x, 2) for x in os.getloadavg()],
        "sets": [],
    }
    for (d, order, _), times in zip(sets, per_round, strict=True):
        ratios = [t / b for t, b in zip(times, per_round[0], strict=True)]
        report["sets"].append(
            {
                "aircraft": str(d),
                "order": order if args.period else "sweep (frame by frame)",
                "us_per_vehicle_step_min": round(min(times), 2),
                "us_per_vehicle_step_median": round(statistics.median(times), 2),
                "over_first_round_median": round(statistics.median(ratios), 3),
                "over_first_round_range": [round(min(ratios), 3), round(max(ratios), 3)],
            }
        )
    print(json.dumps(report))


if __name__ == "__main__":
    main()
