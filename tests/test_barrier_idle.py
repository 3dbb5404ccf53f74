"""The worker processes' idle time at the barrier (``Simulation.timing``'s ``worker_idle_ms``): each worker
measures how long it waited for a step's call after sending the step before, and the coordinator sums it."""

import time

from imflysim.bench import bench_scenario
from imflysim.sim.simulation import Simulation, StepTiming

PAUSE_S = 0.05


def test_the_workers_report_their_wait_for_the_coordinator():
    sim = Simulation(bench_scenario(4, "imfly_quad"), workers=2)
    try:
        sim.step()  # the first step has no step before it: no idle time
        assert sim.timing.idle_hosts == 0
        sim.timing = StepTiming()
        steps = 4
        for _ in range(steps):
            time.sleep(PAUSE_S)  # the coordinator busy elsewhere: both workers wait at least this long
            sim.step()
        assert sim.timing.idle_hosts == 2 * steps
        per_worker_s = sim.timing.idle_s / sim.timing.idle_hosts
        assert per_worker_s >= PAUSE_S  # a lower bound: a loaded machine only makes the wait longer
        assert sim.timing.per_step_ms()["worker_idle_ms"] == 1e3 * per_worker_s
    finally:
        sim.close()


def test_no_worker_processes_no_idle_time():
    sim = Simulation(bench_scenario(2, "imfly_quad"))
    try:
        for _ in range(3):
            sim.step()
        assert sim.timing.idle_hosts == 0 and sim.timing.per_step_ms()["worker_idle_ms"] == 0.0
    finally:
        sim.close()
