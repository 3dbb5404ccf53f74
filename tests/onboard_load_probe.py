"""Onboard steps under a load spike, for tests/test_swarm_onboard.py: run as a script, prints one JSON line.

It pins itself to one CPU, starts four hogs (busy loops) on the same CPU at its own priority, builds its
runners, drops itself to nice 19 (the scheduler then gives it a sliver of the core beside the hogs — at most
15/(4·110 + 15) of it when the hogs run at nice 10, less at nice 0 or with other load: a load spike that every
step sees) and runs onboard steps: one that computes 4 ms, in both watchdogs,
and one that sleeps. Each case reports whether it faulted and how long its slowest step took (wall, CPU, and
the time the thread waited for the CPU), so the test can tell the spike happened.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time

from imflysim.autopilot.interface import FlightMode
from imflysim.schema.swarm import Watchdog
from imflysim.swarm import OnboardContext, OwnState, VehicleKind
from imflysim.swarm.algorithm import load_algorithm, validate_config
from imflysim.swarm.runner import OnboardFault, OnboardRunner
from imflysim.swarm.thread_clock import run_queue_wait_s

HOGS = 4
LIMIT_S = 0.01
"""The steps' CPU budget and blocked-time limit."""
OWN = OwnState(0.0, (0.0, 0.0, -30.0), (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0), mode=FlightMode.OFFBOARD)
HOG = (
    "import os, sys, time\n"
    "os.sched_setaffinity(0, {%d})\n"
    "print('ready', flush=True)\n"
    "end = time.monotonic() + 120.0\n"  # never outlives a test that died
    "while time.monotonic() < end:\n"
    "    pass\n"
)


def runner(name: str, config: dict, **kw) -> OnboardRunner:
    cls = load_algorithm(f"swarm_algorithms:{name}")
    ctx = OnboardContext("n-1", "g", "red", VehicleKind.MULTIROTOR, ("n-1",), 10.0, 7, validate_config(cls, config))
    return OnboardRunner(cls, ctx, **kw)


def fly(r: OnboardRunner, steps: int) -> dict:
    worst = {"wall_s": 0.0, "cpu_s": 0.0, "queue_wait_s": 0.0}
    fault = None
    for k in range(steps):
        q0, w0, c0 = run_queue_wait_s(), time.perf_counter(), time.thread_time()
        out = r.step(k * 0.1, OWN)
        wall, cpu, queue = time.perf_counter() - w0, time.thread_time() - c0, run_queue_wait_s() - q0
        if wall > worst["wall_s"]:
            worst = {"wall_s": wall, "cpu_s": cpu, "queue_wait_s": queue}
        for e in out.events:
            if isinstance(e, OnboardFault):
                fault = {"kind": e.kind.value, "message": e.message, "cpu_s": e.cpu_s, "wall_s": e.wall_s}
        if fault:
            break
    return {"fault": fault, "worst_step": worst}


def main(cpu: int) -> None:
    os.sched_setaffinity(0, {cpu})
    limits = dict(timeout_s=LIMIT_S, wall_timeout_s=LIMIT_S)
    runners = {  # built before the spike: only the steps run in it
        "computes_budget": runner("BurnsCpu", {"cpu_s": 0.004}, **limits),
        "computes_trace": runner("BurnsCpu", {"cpu_s": 0.004}, watchdog=Watchdog.TRACE, **limits),
        "sleeps": runner("Sleeps", {"sleep_s": 0.1}, **limits),
    }
    hogs = [subprocess.Popen([sys.executable, "-c", HOG % cpu], stdout=subprocess.PIPE, text=True) for _ in range(HOGS)]
    try:
        for hog in hogs:
            assert hog.stdout is not None and hog.stdout.readline().strip() == "ready"
        os.setpriority(os.PRIO_PROCESS, 0, 19)
        results = {name: fly(r, 3 if name.startswith("computes") else 1) for name, r in runners.items()}
    finally:
        for hog in hogs:
            hog.kill()
            hog.wait()
    print(json.dumps(results))


if __name__ == "__main__":
    main(int(sys.argv[1]))
