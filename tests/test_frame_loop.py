"""A shard flies each node's frames of a snapshot period in a row (``sim/frame_loop.py``), and that order gives
the bits the frame-by-frame sweep gave: the reads laid out as before, every JSBSim model's flight the same
(turbulence on: each model's random numbers are its own)."""

import struct
from itertools import chain

import pytest

from imflysim.bench import bench_scenario
from imflysim.physics.environment import Environment
from imflysim.physics.fdm import IMU_WIDTH, InitialState, JSBSimFDM
from imflysim.physics.models import resolve_model
from imflysim.sim.frame_loop import fly_node_major
from imflysim.sim.shard import Shard
from imflysim.sim.simulation import build_node_specs


def _sweep(runs, node_getters, frames, node_imu_getters=None):
    """The order before: every node once per frame, backwards and forwards in turn, ending forwards; the IMU
    reads of each frame laid out nodes in order."""
    imu = None if node_imu_getters is None else []
    for j in range(frames - 1, 0, -1):
        order = range(len(runs) - 1, -1, -1) if j & 1 else range(len(runs))
        reads = {}
        for k in order:
            runs[k]()
            if node_imu_getters is not None:
                reads[k] = [g() for g in node_imu_getters[k]]
        if imu is not None:
            imu.append(list(chain.from_iterable(reads[k] for k in range(len(runs)))))
    raw = []
    for run, getters in zip(runs, node_getters):
        run()
        raw.extend(g() for g in getters)
    return imu, raw


class _Counter:
    """A stand-in model whose state after each frame tells which node and which frame it was."""

    def __init__(self, k: int):
        self.k, self.frames = k, 0

    def run(self) -> None:
        self.frames += 1

    def getters(self, what: int, count: int = 3):
        return [lambda i=i: 1000.0 * self.k + 10.0 * self.frames + what + 0.1 * i for i in range(count)]


@pytest.mark.parametrize("nodes", [0, 1, 5])
@pytest.mark.parametrize("frames", [1, 2, 4, 5])
@pytest.mark.parametrize("imu", [True, False], ids=["imu", "no-imu"])
def test_the_reads_are_laid_out_as_the_sweep_laid_them_out(nodes, frames, imu):
    got = [_Counter(k) for k in range(nodes)]
    want = [_Counter(k) for k in range(nodes)]
    result = fly_node_major(
        [c.run for c in got],
        [c.getters(0) for c in got],
        frames,
        [c.getters(5, IMU_WIDTH) for c in got] if imu else None,
    )
    expected = _sweep(
        [c.run for c in want],
        [c.getters(0) for c in want],
        frames,
        [c.getters(5, IMU_WIDTH) for c in want] if imu else None,
    )
    assert result == expected
    assert [c.frames for c in got] == [frames] * nodes
    if imu:
        assert len(result[0]) == frames - 1


def test_frames_below_one_are_refused():
    with pytest.raises(ValueError, match="frames must be ≥ 1, got 0"):
        fly_node_major([], [], 0)


def _models(count: int) -> list[JSBSimFDM]:
    """Quadrotors in turbulent wind, each with its own seed and motor commands."""
    fdms = []
    for k in range(count):
        fdm = JSBSimFDM(resolve_model("imfly_quad"), 1 / 120)
        env = Environment(wind_speed_mps=6.0, turbulence="milspec", turbulence_severity="moderate")
        fdm.initialize(InitialState(47.397, 8.545 + 1e-3 * k, 20.0), env, 11 + k)
        fdm.set_actuators([0.55 + 0.02 * k, 0.5, 0.52, 0.49 - 0.01 * k])
        fdms.append(fdm)
    return fdms


def test_jsbsim_models_fly_the_same_bits_node_by_node_as_in_sweeps():
    node_major, sweeps = _models(4), _models(4)
    for period in range(40):
        if period % 10 == 0:  # new commands at a boundary
            for fdms in (node_major, sweeps):
                for k, fdm in enumerate(fdms):
                    fdm.set_actuators([0.45 + 0.03 * ((period + k) % 4), 0.5, 0.53, 0.5])
        reads = []
        for fdms, fly in ((node_major, fly_node_major), (sweeps, _sweep)):
            getters = [fdm.state_getters + fdm.air_getters for fdm in fdms]
            imu, raw = fly([f.run for f in fdms], getters, 4, [f.imu_getters for f in fdms])
            reads.append(struct.pack(f"{len(raw) + sum(map(len, imu))}d", *raw, *chain.from_iterable(imu)))
        assert reads[0] == reads[1], f"period {period}: node by node differs from the sweeps"
    turbulence = [fdm["atmosphere/total-wind-north-fps"] for fdm in node_major]
    assert len(set(turbulence)) == len(turbulence), "each model's turbulence is its own"


def test_a_shard_flies_each_node_s_frames_in_a_row():
    shard = Shard(build_node_specs(bench_scenario(3, "imfly_quad")), 1 / 120)
    order: list[int] = []
    for k, node in enumerate(shard.nodes):
        run = node.fdm.run
        node.fdm.run = lambda run=run, k=k: (order.append(k), run())
    shard._refresh_active()  # the shard's list of runs, from the wrapped ones
    try:
        shard.step(4)
        assert order == [0, 0, 0, 0, 1, 1, 1, 1, 2, 2, 2, 2]
    finally:
        shard.close()
