"""Real-PX4 mission flights on JSBSim physics: wall time, simulated time, real-time factor, load (docs/benchmarks.md).

The flights of tests/test_px4_real.py (tests/px4_flights.py), one per call: ``quads`` flies
``--nodes`` PX4 quadrotors (airframe 10016) through one console mission (takeoff, a 20 m square,
RTL, land), ``mixed`` the same mission with ``--nodes`` PX4 and ``--builtin`` built-in quadrotors in
one swarm, all through the server's console (the built-in nodes' endpoints at ``--port-offset``,
default a free block), ``plane`` one PX4 fixed wing (airframe 1030 on imfly_fw) through its runway
takeoff, three waypoints and its landing (``--origin-alt`` and ``--ground-wait``: from a high origin,
docs/px4.md). PX4 runs in lockstep, so the real-time factor is what the
machine gives (``--speed`` is only the upper limit). Each row: nodes, whether every node landed
and disarmed, simulated and wall seconds from the runtime's start to the end, their ratio, the
load average before and after, and what the tests check, measured (closest approach to the
waypoints, heights, where the nodes came to rest). PX4 SITL's ports are fixed (TCP 4560 + i, UDP 14540 + i,
18570 + i): nothing else may run PX4 SITL meanwhile.
Usage: PX4_SITL_BUILD=<PX4-Autopilot>/build/px4_sitl_default .venv/bin/python bench/px4_flights.py
       [--flight quads|mixed|plane] [--nodes 4] [--builtin 2] [--port-offset N] [--origin-alt 0]
       [--ground-wait S] [--speed 4] [--limit 400]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from px4_flights import ORIGIN, fly_mixed, fly_plane, fly_quads, plane_measures, quad_measures, tecs_ground_wait_s  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--flight", choices=("quads", "mixed", "plane"), default="quads")
    p.add_argument("--nodes", type=int, default=4, help="quads, mixed: how many PX4 quadrotors")
    p.add_argument("--builtin", type=int, default=2, help="mixed: how many built-in quadrotors")
    p.add_argument("--port-offset", type=int, default=None, help="mixed: the built-in nodes' MAVLink port offset")
    p.add_argument("--origin-alt", type=float, default=0.0, help="plane: the origin's altitude AMSL, m")
    p.add_argument(
        "--ground-wait", type=float, default=None, help="plane: s on the ground before arming (default: for the origin)"
    )
    p.add_argument("--speed", type=float, default=4.0, help="the runner's speed limit (lockstep sets the real one)")
    p.add_argument("--limit", type=float, default=400.0, help="simulated seconds after the start before giving up")
    p.add_argument("--build", default=os.environ.get("PX4_SITL_BUILD"), help="PX4 SITL build folder")
    args = p.parse_args(argv)
    if not args.build:
        p.error("name the PX4 SITL build with --build or PX4_SITL_BUILD")
    if args.flight == "plane":
        origin = dict(ORIGIN, alt_m=args.origin_alt)
        wait = tecs_ground_wait_s(args.origin_alt) if args.ground_wait is None else args.ground_wait
        flight = fly_plane(args.build, args.speed, args.limit, origin=origin, ground_wait_s=wait)
    elif args.flight == "mixed":
        flight = fly_mixed(args.build, args.nodes, args.builtin, args.speed, args.limit, args.port_offset)
    else:
        flight = fly_quads(args.build, args.nodes, speed=args.speed, limit_s=args.limit)
    row = {"flight": args.flight, **flight.figures()}
    if flight.flown_by:
        row["flown_by"] = flight.flown_by
    if flight.final_status is not None:
        row["crashed"] = int((flight.final_status != 0).sum())
        row["measured"] = plane_measures(flight) if args.flight == "plane" else quad_measures(flight)
    print(json.dumps(row))
    return 0 if flight.done else 1


if __name__ == "__main__":
    raise SystemExit(main())
