"""The onboard runner's own cost per step: an empty algorithm stepped through ``OnboardRunner`` (docs/swarm.md).

CPU time of the stepping thread (``time.thread_time``) per step, for the ``budget`` and ``trace`` watchdogs,
the best of ``--repeats`` rounds of ``--steps`` steps (the best: a loaded machine only adds). Run it on two
checkouts for a ratio in the same minutes (``PYTHONPATH=<checkout>/backend``).

    .venv/bin/python bench/onboard_runner.py [--steps 20000] [--repeats 5] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

from imflysim.autopilot.interface import FlightMode
from imflysim.schema.swarm import Watchdog
from imflysim.swarm import OnboardAlgorithm, OnboardContext, OwnState, VehicleKind
from imflysim.swarm.runner import OnboardRunner

OWN = OwnState(0.0, (0.0, 0.0, -30.0), (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0), mode=FlightMode.OFFBOARD)


class Empty(OnboardAlgorithm):
    def step(self, obs):
        return None


def per_step_us(watchdog: Watchdog, steps: int) -> float:
    ctx = OnboardContext("n-1", "g", "red", VehicleKind.MULTIROTOR, ("n-1",), 10.0, 7, None)
    r = OnboardRunner(Empty, ctx, watchdog=watchdog)
    c0 = time.thread_time()
    for k in range(steps):
        r.step(k * 0.1, OWN)
    return (time.thread_time() - c0) / steps * 1e6


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=20_000)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()
    out = {
        w.value: round(min(per_step_us(w, args.steps) for _ in range(args.repeats)), 2)
        for w in (Watchdog.BUDGET, Watchdog.TRACE)
    }
    result = {"cpu_us_per_step": out, "steps": args.steps, "load_avg_1min": round(os.getloadavg()[0], 1)}
    print(json.dumps(result))
    if args.json:
        args.json.write_text(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
