"""The order in which a shard flies its nodes' physics frames within a snapshot period: node by node.

A shard's nodes are independent between two snapshot boundaries: each node's JSBSim model runs its own frames
on its own setpoints (written at the boundary), and what is read of it after a frame (its IMU truth when the
shard senses; its state row, IMU truth and air data after the last) is its own. So the order of the runs across
nodes changes no result; it changes what the CPU caches hold. A JSBSim model's memory (its property tree, its
models' state) is far larger than a core's share of the caches at a worker's 150 models, and sweeping every
node once per frame brings each model back from memory at every frame. :func:`fly_node_major` runs each node's
frames one after the other instead, so the node's model stays in the caches for all its frames but the first:
bare JSBSim at 150 and 300 bench quadrotors, 4 frames a period, costs less than half as much per vehicle-step
(docs/benchmarks.md §13, "Node by node").

What it returns is laid out as before: ``imu`` one list per frame but the last (every node's IMU truth, nodes in
order), ``raw`` the last frame's reads (every node's ``node_getters`` in order).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from itertools import chain

from imflysim.physics.fdm import IMU_WIDTH

if IMU_WIDTH != 6:  # pragma: no cover - a table change that fly_node_major's unpacking must follow
    raise ImportError(f"fly_node_major unpacks six IMU getters a node; physics.fdm has {IMU_WIDTH}")

Getter = Callable[[], float]


def fly_node_major(
    runs: Sequence[Callable[[], object]],
    node_getters: Sequence[Sequence[Getter]],
    frames: int,
    node_imu_getters: Sequence[Sequence[Getter]] | None = None,
) -> tuple[list[list[float]] | None, list[float]]:
    """Run ``frames`` (≥ 1) frames of each node (``runs[k]`` one frame of node ``k``), node after node.

    After each frame but the last, a node's ``node_imu_getters[k]`` (its six IMU truth getters,
    ``physics.fdm.IMU_WIDTH``; another count raises ``ValueError``) are read (``None``: nothing read; ``imu`` is
    then ``None``); after its last, its ``node_getters[k]``. Returns ``(imu, raw)``: ``imu[j]`` the IMU reads of
    frame ``j + 1`` of every node in order (``frames - 1`` lists), ``raw`` the last frame's reads of every node
    in order."""
    if frames < 1:
        raise ValueError(f"fly_node_major: frames must be ≥ 1, got {frames}")
    raw: list[float] = []
    extend = raw.extend
    early = range(frames - 1)
    if node_imu_getters is None:
        for run, getters in zip(runs, node_getters, strict=True):
            for _ in early:
                run()
            run()
            extend([g() for g in getters])
        return None, raw
    per_node: list[list[Sequence[float]]] = []
    keep = per_node.append
    # a node's six IMU getters called in one tuple display: a list comprehension is a function frame of its own
    # (Python 3.11), ≈ 0.25 µs a node and frame more (docs/benchmarks.md §9, "The shard's reads")
    for run, (g0, g1, g2, g3, g4, g5), getters in zip(runs, node_imu_getters, node_getters, strict=True):
        node: list[Sequence[float]] = []
        add = node.append
        for _ in early:
            run()
            add((g0(), g1(), g2(), g3(), g4(), g5()))
        run()
        extend([g() for g in getters])
        keep(node)
    imu = [list(chain.from_iterable(node[j] for node in per_node)) for j in early]
    return imu, raw
