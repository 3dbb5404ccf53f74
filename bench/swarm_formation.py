"""100 nodes in formation with onboard algorithms at 10 Hz and the data link: the real-time factor (issue 16).

Builds ``--groups`` quadrotor groups of ``--nodes / --groups`` nodes, each a diamond whose leader flies a
box mission and whose followers run the formation follower (``onboard.rate_hz`` ``--rate``, beacons at
10 Hz) on the beacons the data link delivers (the radio model with per-camp channels; ``--ideal``: no
model), on the EKF (``--estimator``), and flies it headless for ``--seconds`` after ``--warmup`` seconds.
It reports the real-time factor (simulated over wall time of the measured span), the CPU time of this
process (the coordinator; with in-process shards it includes them), the shards' step CPU (wherever they
run), the total CPU per simulated second (what the figure needs of the cores: load-proof), the onboard
runners' CPU, the messages routed, the formation RMS slot error over the measured span, and the load
average (the machine is shared: figures under load are marked with it).

``--workers N`` hosts the shards in N worker processes (``Simulation(workers=N)``; the onboard runners run
in the workers' shards, the data link and the swarm coordinator stay in this process). ``--baseline`` runs
the same nodes and missions without formations or onboard algorithms in the same invocation, right after,
and reports both and their RTF ratio (a same-run baseline on a loaded machine).

``--parts`` (in-process shards only, ``--workers 1``) also times two parts of the step on the stepping thread's CPU
clock: the shards' swarm layer (``Shard._step_onboard``: the inboxes handed to the runners, the observations,
the algorithms, their commands applied) and the coordinator's routing (``SimulationLink.route``), per simulated
second; the same methods exist in the older trees, so ``--compare`` can time both.

``--compare OLD_BACKEND`` measures another tree against this one in the same minutes: ``--rounds`` rounds, each
one process on ``OLD_BACKEND`` (a ``backend/`` directory of another commit, through ``PYTHONPATH``: ``git worktree
add /tmp/old main``) and one on this tree, alternating, with the other arguments as given; it prints each run's
figures and the medians per tree (same-run ratios on a loaded machine).

Usage: .venv/bin/python bench/swarm_formation.py [--nodes 100] [--groups 4] [--seconds 20] [--warmup 5]
       [--rate 10] [--ideal] [--estimator ekf|truth] [--no-swarm] [--workers N] [--baseline] [--json FILE]
       [--compare OLD_BACKEND [--rounds 3]]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from imflysim.sim.scenarios import validate_scenario  # noqa: E402
from imflysim.sim.simulation import Simulation  # noqa: E402


def scenario(nodes: int, groups: int, rate_hz: float, ideal: bool, estimator: str, swarm: bool = True) -> dict:
    per = nodes // groups
    out = []
    for g in range(groups):
        east = g * 400.0
        out.append(
            {
                "name": f"g{g}",
                "count": per + (nodes - per * groups if g == groups - 1 else 0),
                "model": "imfly_quad",
                "camp": "red",
                "altitude_m": 30 + 10 * g,
                "heading_deg": 0,
                "estimator": estimator,
                "sensors": {"gps": {"horizontal_sigma_m": 0.02, "vertical_sigma_m": 0.03}},
                "layout": {"type": "diamond", "spacing_m": 10, "center": {"north_m": 0, "east_m": east}},
                "formation": {"shape": "diamond", "spacing_m": 10},
                "onboard": {
                    "class": "imflysim.swarm.examples.formation_follower:FormationFollower",
                    "rate_hz": rate_hz,
                },
                "mission": {
                    "formation": False,
                    "items": [
                        {"command": "waypoint", "north_m": 300, "east_m": east, "alt_m": 30 + 10 * g},
                        {"command": "waypoint", "north_m": 300, "east_m": east + 200, "alt_m": 30 + 10 * g},
                        {"command": "waypoint", "north_m": 0, "east_m": east + 200, "alt_m": 30 + 10 * g},
                        {"command": "waypoint", "north_m": 0, "east_m": east, "alt_m": 30 + 10 * g},
                        {"command": "jump", "to": 0, "repeat": -1},
                    ],
                },
            }
        )
    data = {
        "name": "bench-swarm-formation",
        "seed": 16,
        "origin": {"lat_deg": 32.568, "lon_deg": 116.785, "alt_m": 25.0},
        "physics": {"rate_hz": 120, "snapshot_hz": 30},
        "camps": [{"name": "red", "color": "#e03c31"}],
        "groups": out,
    }
    if not swarm:  # the baseline: the same nodes and missions, no formation, no onboard algorithms
        for g in out:
            del g["formation"], g["onboard"]
    if not ideal:
        data["datalink"] = {}
    return data


def _steps(sim) -> int:
    """Onboard steps so far, from the runners' statistics in the shards' samples (wherever the shards run)."""
    return sum(int(st.steps) for st in sim.swarm.onboard_state.values())


class PartTimer:
    """Thread CPU time spent in a method (wrapped on its class for the measured span: ``--parts``)."""

    def __init__(self, cls, name: str):
        self.cls, self.name, self.original = cls, name, getattr(cls, name)
        self.cpu_s = 0.0
        timer = self

        def timed(*a, **kw):
            c0 = time.thread_time()
            try:
                return timer.original(*a, **kw)
            finally:
                timer.cpu_s += time.thread_time() - c0

        setattr(cls, name, timed)

    def restore(self) -> None:
        setattr(self.cls, self.name, self.original)


def measure(args, swarm: bool) -> dict:
    """Build, warm up and fly the scenario for ``args.seconds``; the report of the measured span."""
    s = validate_scenario(scenario(args.nodes, args.groups, args.rate, args.ideal, args.estimator, swarm), "<bench>")
    parts: list[PartTimer] = []
    t_build = time.perf_counter()
    sim = Simulation(s, workers=args.workers)
    build_s = time.perf_counter() - t_build
    try:
        while sim.time_s < args.warmup - 1e-9:
            sim.step()
        load_before = os.getloadavg()
        w0, c0 = time.perf_counter(), time.process_time()
        t0 = sim.time_s
        cpu0 = sum(st.total_cpu_s for st in sim.swarm.onboard_state.values())
        sent0 = _steps(sim)
        shard_cpu0 = sim.timing.shard_cpu_s
        if args.parts:
            if sim.host_kind != "in-process":
                raise SystemExit("--parts times the shards in this process: use --workers 1")
            from imflysim.sim.datalink import SimulationLink
            from imflysim.sim.shard import Shard

            parts = [PartTimer(Shard, "_step_onboard"), PartTimer(SimulationLink, "route")]
        while sim.time_s < t0 + args.seconds - 1e-9:
            sim.step()
        for part in parts:
            part.restore()
        wall = time.perf_counter() - w0
        cpu = time.process_time() - c0
        sim_s = sim.time_s - t0
        onboard_cpu = sum(st.total_cpu_s for st in sim.swarm.onboard_state.values()) - cpu0
        steps = _steps(sim) - sent0
        shard_cpu = sim.timing.shard_cpu_s - shard_cpu0
        rms = {g: sim.swarm.formations[g].metrics.summary(t0).rms_m for g in sim.swarm.formations}
        link = sim.datalink.router if sim.datalink is not None else None
        nodes = len(sim.nodes)
        hosts = sim.host_kind
    finally:
        sim.close()
    return {
        "nodes": nodes,
        "groups": args.groups,
        "workers": args.workers,
        "hosts": hosts,
        "onboard_rate_hz": args.rate,
        "swarm": swarm,
        "datalink": "ideal" if args.ideal else "radio model",
        "estimator": args.estimator,
        "build_s": round(build_s, 2),
        "sim_s": round(sim_s, 2),
        "wall_s": round(wall, 2),
        "real_time_factor": round(sim_s / wall, 3),
        "coordinator_cpu_per_sim_s": round(cpu / sim_s, 3),
        "shards_cpu_per_sim_s": round(shard_cpu / sim_s, 3),
        "total_cpu_per_sim_s": round((cpu + (shard_cpu if hosts != "in-process" else 0.0)) / sim_s, 3),
        "onboard_cpu_per_sim_s": round(onboard_cpu / sim_s, 4),
        "onboard_steps": steps,
        "swarm_layer_cpu_per_sim_s": round(parts[0].cpu_s / sim_s, 4) if parts else None,
        "route_cpu_per_sim_s": round(parts[1].cpu_s / sim_s, 4) if parts else None,
        "messages_sent": None if link is None else int(np.sum(link.messages_sent)),
        "messages_received": None if link is None else int(np.sum(link.messages_received)),
        "formation_rms_m": {g: round(float(v), 3) for g, v in rms.items()},
        "load_average_before": [round(x, 2) for x in load_before],
        "load_average_after": [round(x, 2) for x in os.getloadavg()],
    }


FIGURES = (
    "real_time_factor",
    "coordinator_cpu_per_sim_s",
    "shards_cpu_per_sim_s",
    "total_cpu_per_sim_s",
    "onboard_cpu_per_sim_s",
)

PART_FIGURES = ("swarm_layer_cpu_per_sim_s", "route_cpu_per_sim_s")


def _runs(report: dict) -> dict[str, dict]:
    return {k: report[k] for k in ("formation", "baseline")} if "formation" in report else {"formation": report}


def compare(args, argv: list[str]) -> dict:
    """``--rounds`` rounds of one process on ``args.compare`` and one on this tree, alternating (module docstring)."""
    this_backend = str(Path(__file__).resolve().parents[1] / "backend")
    passed, skip = [], False
    for a in argv:  # the arguments without --compare/--rounds/--json and their values
        if skip:
            skip = False
        elif a in ("--compare", "--rounds", "--json"):
            skip = True
        elif not a.startswith(("--compare=", "--rounds=", "--json=")):
            passed.append(a)
    rows: list[dict] = []
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(args.rounds):
            for tree, backend in (("old", str(Path(args.compare).resolve())), ("this", this_backend)):
                out = Path(tmp) / f"{tree}-{r}.json"
                env = dict(os.environ, PYTHONPATH=backend)
                subprocess.run(
                    [sys.executable, __file__, *passed, "--json", str(out)],
                    env=env,
                    check=True,
                    stdout=subprocess.DEVNULL,
                )
                report = json.loads(out.read_text())
                for setup, run in _runs(report).items():
                    row = {"round": r, "tree": tree, "setup": setup, **{k: run[k] for k in FIGURES}}
                    for k in PART_FIGURES:
                        if run.get(k) is not None:
                            row[k] = run[k]
                    row["formation_rms_m"] = run["formation_rms_m"]
                    row["load_average"] = [run["load_average_before"][0], run["load_average_after"][0]]
                    rows.append(row)
                    print(json.dumps(row), flush=True)
    medians = {}
    for setup in sorted({row["setup"] for row in rows}):
        for tree in ("old", "this"):
            mine = [row for row in rows if row["setup"] == setup and row["tree"] == tree]
            figures = [k for k in (*FIGURES, *PART_FIGURES) if all(k in row for row in mine)]
            medians[f"{setup}/{tree}"] = {
                k: {"median": round(statistics.median(row[k] for row in mine), 4), "min": min(row[k] for row in mine)}
                for k in figures
            }
    return {"runs": rows, "medians": medians}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--nodes", type=int, default=100)
    ap.add_argument("--groups", type=int, default=4)
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--warmup", type=float, default=5.0)
    ap.add_argument("--rate", type=float, default=10.0)
    ap.add_argument("--ideal", action="store_true", help="no data-link model (ideal delivery)")
    ap.add_argument("--estimator", choices=["ekf", "truth"], default="ekf")
    ap.add_argument("--no-swarm", action="store_true", help="the baseline: no formations, no onboard algorithms")
    ap.add_argument("--workers", type=int, default=1, help="shards in this many worker processes (1: in-process)")
    ap.add_argument("--baseline", action="store_true", help="then the same without the swarm layer, same run")
    ap.add_argument("--json", type=Path)
    ap.add_argument("--parts", action="store_true", help="time the swarm layer and the routing (--workers 1)")
    ap.add_argument("--compare", type=Path, help="another tree's backend/ directory, measured alternately with this")
    ap.add_argument("--rounds", type=int, default=3, help="with --compare: rounds of one run per tree")
    args = ap.parse_args()
    if args.compare is not None:
        result = compare(args, sys.argv[1:])
        print(json.dumps(result["medians"], indent=2))
        if args.json:
            args.json.write_text(json.dumps(result, indent=2) + "\n")
        return
    report: dict = measure(args, not args.no_swarm)
    if args.baseline:
        base = measure(args, False)
        report = {
            "formation": report,
            "baseline": base,
            "rtf_ratio_formation_to_baseline": round(report["real_time_factor"] / base["real_time_factor"], 3),
        }
    text = json.dumps(report, indent=2)
    print(text)
    if args.json:
        args.json.write_text(text + "\n")


if __name__ == "__main__":
    main()
