"""What keeps the per-vehicle cost down (docs/benchmarks.md §9, "Per-vehicle cost"), checked on real flights:
each node's property reads follow its own JSBSim step, the EKF estimator projects no true position when no row
flies on truth, and a whole group's one-pass estimate table equals the row-by-row assembly.
"""

from __future__ import annotations

import sys

import numpy as np

from imflysim.bench import bench_scenario
from imflysim.sim.simulation import Simulation
from scenario_factory import make_scenario


def _record_calls(sim: Simulation, log: list) -> None:
    """Wrap every node's run() and property getters (the real ones, still called) to log (what, node) in order."""
    for shard in sim.shards:
        for k, node in enumerate(shard.nodes):
            fdm = node.fdm
            run = fdm.run

            def logged_run(_run=run, _k=k):
                log.append(("run", _k))
                return _run()

            def logged(getters, what, _k=k):
                def wrap(g):
                    def read():
                        log.append((what, _k))
                        return g()

                    return read

                return tuple(wrap(g) for g in getters)

            fdm.run = logged_run
            fdm.state_getters = logged(fdm.state_getters, "state")
            fdm.imu_getters = logged(fdm.imu_getters, "imu")
            fdm.air_getters = logged(fdm.air_getters, "air")
        shard._refresh_active()


def test_each_nodes_reads_follow_its_own_step_while_it_is_in_cache():
    sim = Simulation(bench_scenario(3, "imfly_quad", sensors=True))
    sim.step()
    log: list[tuple[str, int]] = []
    _record_calls(sim, log)
    sim.step()  # one snapshot period: 4 frames
    assert [k for what, k in log if what == "run"] == [0, 0, 0, 0, 1, 1, 1, 1, 2, 2, 2, 2]  # node by node
    stepped = None
    for what, k in log:
        if what == "run":
            stepped = k
        else:  # every read is of the node stepped last: none waits for the other nodes (or for the sample)
            assert k == stepped, log
    reads = [(what, k) for what, k in log if what != "run"]
    assert reads.count(("imu", 0)) == 4 * 6  # every frame's IMU truth
    assert reads.count(("air", 0)) == 4 and reads.count(("state", 0)) == 21


def test_the_imu_sweeps_make_no_comprehension_a_node():
    # a list comprehension is a function frame of its own (Python 3.11): one a node and frame cost ≈ 0.25 µs a node
    # more than calling the six getters in one tuple display (docs/benchmarks.md §9, "The shard's reads")
    vehicles = 6
    sim = Simulation(bench_scenario(vehicles, "imfly_quad", sensors=True))
    sim.step()
    shard = sim.shards[0]
    comprehensions: list[str] = []

    def watch(frame, event, arg):
        code = frame.f_code
        in_loop = code.co_filename.endswith(("sim/shard.py", "sim/frame_loop.py"))
        if event == "call" and code.co_name == "<listcomp>" and in_loop:
            comprehensions.append(f"{code.co_name}:{code.co_firstlineno}")

    previous = sys.getprofile()
    sys.setprofile(watch)
    try:
        shard.step(4)
    finally:
        sys.setprofile(previous)
    # each node's last frame reads its state row, IMU truth and air data in one comprehension: one a node for the
    # snapshot period, not one a node and frame (4 × 6 = 24 here)
    assert vehicles <= len(comprehensions) < 2 * vehicles, comprehensions


def test_the_ekf_estimator_projects_no_true_position_when_no_row_flies_on_truth():
    sim = Simulation(bench_scenario(3, "imfly_quad", sensors=True))
    estimator = sim.shards[0].fleet.groups[0].estimator
    calls = []
    inner = estimator.truth.estimate
    estimator.truth.estimate = lambda *args, **kwargs: calls.append(1) or inner(*args, **kwargs)
    while not sim.latest.estimates.valid.all() and sim.time_s < 20.0:
        sim.step()
    assert sim.latest.estimates.valid.all()  # converged on the sensors alone: nothing needed the truth
    assert not estimator.use_truth.any() and calls == []


def test_a_whole_groups_estimate_table_equals_the_row_by_row_assembly():
    # one group of EKF nodes and truth nodes mixed (two groups of one type share one autopilot group)
    sim = Simulation(
        make_scenario(
            groups=[
                {"name": "a", "count": 2, "model": "imfly_quad", "camp": "blue", "altitude_m": 30},
                {
                    "name": "b",
                    "count": 2,
                    "model": "imfly_quad",
                    "camp": "blue",
                    "altitude_m": 30,
                    "estimator": "truth",
                    "layout": {"type": "line", "spacing_m": 20, "center": {"north_m": 200}},
                },
            ]
        )
    )
    for _ in range(60):
        sim.step()
    fleet = sim.shards[0].fleet
    assert fleet._whole
    fast = fleet.estimate_table()
    fleet._whole = False
    assembled = fleet.estimate_table()
    assert set(fast.kind.tolist()) == {1, 2}
    for name, column in assembled.__dict__.items():
        got = getattr(fast, name)
        assert got.dtype == column.dtype and got.shape == column.shape, name
        assert np.array_equal(got, column, equal_nan=True), name
        assert not got.flags.writeable, name
