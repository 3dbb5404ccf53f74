"""Per-vehicle cost of each part of the simulation core, in CPU time (docs/benchmarks.md §9, "Per-vehicle cost").

``--vehicles`` vehicles of one model in Hold (``imflysim.bench.engage_hold``), every node with its default
sensors and the EKF, as ``imflysim bench --sensors`` flies them. Each part's method is wrapped in place and
timed with ``time.thread_time`` (the stepping thread's CPU time: a loaded machine inflates it less than wall
time) over ``--steps`` snapshot periods; the property reads and the JSBSim steps are timed apart afterwards
(the same getters and models, called back to back: what the step's share of them costs when nothing else
runs between them). Figures are µs per vehicle-step (one vehicle, one physics frame) and µs per snapshot
period; parts nest (the indentation), the first row is the whole ``Simulation.step``. The last two rows are
derived: the shard's sweeps (its step less its sample: the JSBSim runs and the reads between them) and what
they cost beyond the same runs and reads timed back to back (positive: the runs are slower inside the step).
Those back-to-back timings come after the whole measurement, minutes later on a loaded machine; the
``(alternated …)`` rows time the same comparison moments apart: ``--alternate`` rounds of one step, then the
same frames' runs and reads again back to back (the shard's order and reads, without the sample), then the
same frames' runs once more without the reads and once more with them (both warm: the reads' share, and what the
first pass after the sample pays to bring the models back), and give the medians of the per-round figures (those
rounds fly 16 frames per outer-loop update instead of 4: they time, they do not fly a mission).
With ``--bare`` each round also steps ``imflysim bench``'s bare JSBSim models (the same vehicles built apart and
initialised identically, stepped node by node as the shard steps its own) for the same frames: whether the
simulation's own models run slower than the bench's baseline when both are timed moments apart.
Run it alternately on two checkouts (``PYTHONPATH=<copy>/backend``) to compare them; ``--json`` prints one JSON line.

Usage: .venv/bin/python bench/core_costs.py [--vehicles 100] [--model imfly_quad] [--steps 240] [--alternate 60]
       [--bare] [--json]
"""

from __future__ import annotations

import argparse
import collections
import dataclasses
import json
import pickle
import statistics
import time

import numpy as np

from imflysim.bench import bench_scenario, engage_hold
from imflysim.physics.fdm import JSBSimFDM
from imflysim.physics.models import resolve_model
from imflysim.sim.frame_loop import fly_node_major
from imflysim.sim.simulation import Simulation, build_node_specs


def _timed(obj, name: str, totals: dict, key: str) -> None:
    inner = getattr(obj, name)

    def wrapper(*args, **kwargs):
        t0 = time.thread_time()
        try:
            return inner(*args, **kwargs)
        finally:
            totals[key] += time.thread_time() - t0

    setattr(obj, name, wrapper)


def _apart(shard) -> None:
    """One snapshot period's JSBSim runs and property reads of ``shard`` back to back, in :meth:`Shard.step`'s
    order (``sim/frame_loop.py``: node by node, each node's reads right after its frame), no sample."""
    fly_node_major(shard._runs, shard._node_getters, 4, shard._node_imu_getters or None)


def _runs_only(shard) -> None:
    """One snapshot period's JSBSim runs of ``shard`` back to back in :meth:`Shard.step`'s order, no reads: set
    beside :func:`_apart` and the bench's bare models, whether the simulation's own models run slower than the bare
    ones (the vehicles in Hold, the core's working set) or only its reads cost more."""
    for run in shard._runs:
        run()
        run()
        run()
        run()


def _bare_runs(scenario, dt_s: float) -> list:
    """``imflysim bench``'s baseline: the scenario's vehicles as bare JSBSim models, initialised identically."""
    runs = []
    for spec in build_node_specs(scenario):
        fdm = JSBSimFDM(resolve_model(spec.info.model), dt_s)
        fdm.initialize(spec.initial, spec.environment, spec.seed, trim=spec.trim)
        runs.append(fdm.run)
    return runs


def _alternate(sim: Simulation, totals: dict, rounds: int, bare: list) -> dict[str, float]:
    """``rounds`` of: one ``Simulation.step`` (CPU s, its shards' samples apart), then the same frames' runs and
    reads back to back, then (``bare``) the bench's bare models for as many frames. Medians of the per-round
    figures, CPU seconds per snapshot period."""
    if sim.frames_per_snapshot != 4:
        raise SystemExit("--alternate replays Shard.step's 4-frame sweeps: run it at the bench's 120 Hz / 30 Hz")
    saved = dict(totals)  # the parts' totals stay the main measurement's
    steps, samples, sweeps, apart, runs_s, warm_s, bare_s = [], [], [], [], [], [], []
    for _ in range(rounds):
        before = totals["shard step (sweeps + sample)"], totals["shard sample (all below)"]
        t0 = time.thread_time()
        sim.step()
        t1 = time.thread_time()
        for shard in sim.shards:
            _apart(shard)
        t2 = time.thread_time()
        for shard in sim.shards:
            _runs_only(shard)
        t_warm = time.thread_time()
        for shard in sim.shards:
            _apart(shard)
        t3 = time.thread_time()
        frames = range(sim.frames_per_snapshot if bare else 0)
        for run in bare:
            for _ in frames:
                run()
        bare_s.append(time.thread_time() - t3)
        runs_s.append(t_warm - t2)
        warm_s.append(t3 - t_warm)
        shard_step = totals["shard step (sweeps + sample)"] - before[0]
        sample = totals["shard sample (all below)"] - before[1]
        steps.append(t1 - t0)
        samples.append(sample)
        sweeps.append(shard_step - sample)
        apart.append(t2 - t1)
    totals.clear()
    totals.update(saved)
    med = statistics.median
    with_bare = (
        {
            "(alternated) the bench's bare models, plain loop": med(bare_s),
            "(alternated) in-step sweeps / bare models (per round)": med(s / b for s, b in zip(sweeps, bare_s)),
            "(alternated) the same runs, no reads / bare models": med(r / b for r, b in zip(runs_s, bare_s)),
            "(alternated) bare models / Simulation.step (the ratio)": med(b / s for s, b in zip(steps, bare_s)),
        }
        if bare
        else {}
    )
    return {
        "(alternated) Simulation.step": med(steps),
        "(alternated) shard sample": med(samples),
        "(alternated) in-step sweeps (runs + reads)": med(sweeps),
        "(alternated) the same runs + reads back to back": med(apart),
        "(alternated) the same runs back to back, no reads": med(runs_s),
        "(alternated) the same runs + reads once more, warm": med(warm_s),
        "(alternated) the reads, warm (runs + reads - runs)": med(w - r for w, r in zip(warm_s, runs_s)),
        "(alternated) the refill: back to back after the sample - warm": med(a - w for a, w in zip(apart, warm_s)),
        "(alternated) in-step sweeps - back to back": med(s - a for s, a in zip(sweeps, apart)),
        "(alternated) step - back to back (all overhead)": med(s - a for s, a in zip(steps, apart)),
        **with_bare,
    }


def _sensors_replay(sim: Simulation, steps: int, rounds: int) -> dict[str, float]:
    """The shard sensors' :meth:`~imflysim.sim.sensing.ShardSensors.sample` alone: ``steps`` snapshots' inputs
    recorded from the flight, replayed ``rounds`` times into copies of the sensors as they were before them (the
    same calls, the same outputs: checked); CPU µs per snapshot, the median and the minimum of the rounds."""
    shard = sim.shards[0]
    sensors = shard.sensors
    if sensors is None:
        raise SystemExit("--sensors-replay: the shard has no sensors")
    start = pickle.dumps(sensors)
    calls, outputs = [], []
    inner = sensors.sample

    def recording(*args):
        out = inner(*args)
        calls.append(
            tuple(a.copy() if isinstance(a, np.ndarray) else list(a) if isinstance(a, list) else a for a in args)
        )
        outputs.append(out)
        return out

    sensors.sample = recording
    for _ in range(steps):
        sim.step()
    sensors.sample = inner
    per_round = []
    for _ in range(rounds):
        copy = pickle.loads(start)
        t0 = time.thread_time()
        replayed = [copy.sample(*args) for args in calls]
        per_round.append((time.thread_time() - t0) / steps)
    for a, b in zip(outputs[-3:], replayed[-3:]):  # the replay computes what the flight did
        assert all(np.array_equal(x, y, equal_nan=True) for x, y in zip(_arrays(a.inputs), _arrays(b.inputs)))
    return {"sensors.sample, replayed (median)": statistics.median(per_round), "(minimum)": min(per_round)}


def _arrays(inputs) -> list:
    return [getattr(inputs, f.name) for f in dataclasses.fields(inputs)]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--vehicles", type=int, default=100)
    ap.add_argument("--model", default="imfly_quad")
    ap.add_argument("--steps", type=int, default=240)
    ap.add_argument("--alternate", type=int, default=60, help="rounds of one step, then its frames back to back")
    ap.add_argument("--bare", action="store_true", help="alternate the bench's bare JSBSim models in the rounds too")
    ap.add_argument("--json", action="store_true")
    ap.add_argument(
        "--sensors-replay",
        type=int,
        default=0,
        metavar="ROUNDS",
        help="only time the sensors' sample: --steps snapshots recorded, replayed ROUNDS times (no JSBSim between)",
    )
    args = ap.parse_args()
    scenario = bench_scenario(args.vehicles, args.model, sensors=True)
    sim = Simulation(scenario)
    engage_hold(sim)
    if args.sensors_replay:
        replay = _sensors_replay(sim, args.steps, args.sensors_replay)
        out = {"vehicles": args.vehicles, "steps": args.steps, "rounds": args.sensors_replay}
        out |= {k: v * 1e6 for k, v in replay.items()}
        out |= {f"{k} per vehicle-step": v * 1e6 / (sim.frames_per_snapshot * args.vehicles) for k, v in replay.items()}
        print(json.dumps(out) if args.json else "\n".join(f"{k:<48} {v:>10.2f}" for k, v in out.items()))
        return
    bare = _bare_runs(scenario, sim.dt_s) if args.bare else []
    totals: dict[str, float] = collections.defaultdict(float)
    for shard in sim.shards:
        _timed(shard, "step", totals, "shard step (sweeps + sample)")
        _timed(shard, "sample", totals, "shard sample (all below)")
        if shard.sensors is not None:
            _timed(shard.sensors, "sample", totals, " sensors")
            for _, suite in shard.sensors.groups:
                for name in ("gps", "baro", "mag", "airspeed", "rangefinder"):
                    model = getattr(suite, name)
                    if model is not None:
                        _timed(model, "step", totals, f"  {name}")
                if suite.imu is not None:
                    _timed(suite.imu, "step_frames", totals, "  imu")
        if shard.fleet is not None:
            _timed(shard.fleet, "update", totals, " autopilots (all below)")
            _timed(shard.fleet, "table", totals, " status table")
            _timed(shard.fleet, "estimate_table", totals, " estimate table")
            for group in shard.fleet.groups:
                _timed(group.estimator, "estimate", totals, "  estimator (EKF + estimate)")
                ekf = getattr(group.estimator, "ekf", None)
                if ekf is not None:
                    _timed(ekf, "step_sensors", totals, "   EKF step")
                _timed(group, "control", totals, "  controllers")
                _timed(group.battery, "update", totals, "  battery")
                _timed(group, "detect_landed", totals, "  land detector")
                _timed(group, "_watches", totals, "  mode watches")
    for _ in range(10):
        sim.step()
    totals.clear()  # the parts' times of the measured steps only, as the whole step's (they included the warm-up)
    t0 = time.thread_time()
    for _ in range(args.steps):
        sim.step()
    whole_s = time.thread_time() - t0
    # the reads, timed apart: the same getters as the shard's, as often as it calls them
    for shard in sim.shards:
        state, imu = shard._getters, shard._imu_getters
        t1 = time.thread_time()
        for _ in range(args.steps):
            [g() for g in state]
        totals["(state reads, timed apart)"] += time.thread_time() - t1
        t1 = time.thread_time()
        for _ in range(args.steps * sim.frames_per_snapshot):
            [g() for g in imu]
        totals["(IMU truth reads, timed apart)"] += time.thread_time() - t1
    # JSBSim alone: the same models stepped back to back, after the measurement (it flies them on unsteered)
    for shard in sim.shards:
        runs = shard._runs
        t1 = time.thread_time()
        for _ in range(args.steps * sim.frames_per_snapshot):
            for run in runs:
                run()
        totals["(JSBSim run(), timed apart)"] += time.thread_time() - t1
    vehicle_steps = args.steps * sim.frames_per_snapshot * args.vehicles
    alternated = _alternate(sim, totals, args.alternate, bare) if args.alternate else {}
    # the sweeps inside the step (JSBSim runs and the reads between them) against the same runs and reads back to
    # back: what the runs cost more inside the simulation (docs/benchmarks.md §9, "What the figures say is left")
    sweeps = totals["shard step (sweeps + sample)"] - totals["shard sample (all below)"]
    apart = (
        totals["(JSBSim run(), timed apart)"]
        + totals["(state reads, timed apart)"]
        + totals["(IMU truth reads, timed apart)"]
    )
    totals["(in-step sweeps: shard step - sample)"] = sweeps
    totals["(in-step sweeps - runs and reads apart)"] = sweeps - apart
    rows = {"Simulation.step": whole_s, **totals}
    per_vehicle_step = 1e6 / (sim.frames_per_snapshot * args.vehicles)
    alternated_rows = {k: v if "/" in k else v * per_vehicle_step for k, v in alternated.items()}
    report = {
        "vehicles": args.vehicles,
        "model": args.model,
        "steps": args.steps,
        "us_per_vehicle_step": {k.strip(): v / vehicle_steps * 1e6 for k, v in rows.items()},
        "us_per_step": {k.strip(): v / args.steps * 1e6 for k, v in rows.items()},
        "alternated_us_per_vehicle_step": alternated_rows,
        "alternate_rounds": args.alternate,
    }
    if args.json:
        print(json.dumps(report))
        return
    print(f"{args.vehicles} × {args.model}, {args.steps} snapshot periods; CPU µs (thread_time)")
    print(f"{'part':<36} {'per vehicle-step':>17} {'per step':>10}")
    for key, value in rows.items():
        print(f"{key:<36} {value / vehicle_steps * 1e6:>17.2f} {value / args.steps * 1e6:>10.0f}")
    for key, value in alternated_rows.items():
        print(f"{key:<52} {value:>8.2f}")


if __name__ == "__main__":
    main()
