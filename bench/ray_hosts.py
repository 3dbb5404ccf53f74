"""Ray actors as shard hosts against worker processes, in the same run: per-period overhead and real-time factor.

Overhead mode (default): for each ``--vehicles`` count, one shard of the bench quadrotors (Hold, on truth,
no telemetry) in one worker process (``host_kind="worker"``) and the same shard in one Ray actor of a local
Ray instance (``host_kind="ray"``), stepped in alternating rounds; per snapshot period and shard the
coordinator's round trip minus the shard's own step time inside its host (the messages, pickling, wake-ups;
for Ray also its core worker's RPCs and object transfer): 10th percentile, median and 90th percentile over
every period, and the Ray host's extra over the worker host's (the medians' difference). Load-proof, in CPU
time: ``messages_cpu_ms`` (``StepTiming``: the coordinator's stepping thread outside the shards, plus the
host's side — a worker's pickling and unpickling, an actor process's CPU between its steps) and this
process's CPU per period (every thread, Ray's own included; the shards run elsewhere, so it is the
coordinator's whole cost).

``--kill K``: ``kill -9`` a shard actor's process K times, the time until the fault is reported, and the
restart's.

``--rtf``: the swarm in ``--workers`` shards, on worker processes and on Ray actors, alternating round by
round; the real-time factor and where a period's time went, for each.

``--payload N``: only the answer's crossing, at N vehicles: an actor that returns a step's answer (no shard work)
through a compiled graph, as an object (Ray's serialiser, then a copy out of the channel: the Ray host before the
pickled steps) and as the worker host's pickle (the Ray host now), in alternating rounds: round trip and this
thread's CPU per call.

``--baseline DIR --alternate K``: the overhead mode K times in processes of their own, each time once on the code
at ``DIR`` (a checkout's ``backend``, put first on ``PYTHONPATH``: ``git worktree add /tmp/old main``) and once on
this code, in alternating order, then a summary line per vehicle count: each setup's overhead median and its extra
over the worker host, per process, for both codes (the same load, moments apart).

    .venv/bin/python bench/ray_hosts.py --vehicles 1 14 100 300
    .venv/bin/python bench/ray_hosts.py --rtf --vehicles 14 100 300 --workers 2
    .venv/bin/python bench/ray_hosts.py --kill 10 --vehicles 14
    .venv/bin/python bench/ray_hosts.py --vehicles 1 14 150 --rounds 4 --baseline /tmp/old/backend --alternate 3
    .venv/bin/python bench/ray_hosts.py --payload 150

One JSON report per line on stdout. Needs the ``[ray]`` extra; Ray's local instance starts once (its start-up
time is reported) and stops at exit.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time

from imflysim.bench import bench_scenario, engage_hold
from imflysim.sim.simulation import Simulation, StepTiming

KINDS = ("worker", "ray", "ray-compiled", "ray-compiled-polled")
"""The setups compared: the worker-process host, the Ray host on plain actor calls (``IMFLYSIM_RAY_COMPILED=0``)
and the Ray host stepping each actor through a compiled graph (its default: ``sim/ray_host.py``);
``ray-compiled-polled`` is the same simulation as ``ray-compiled`` (the same actors: a local instance has a CPU
per core) with the host's sleep before each read off (``RayHost.read_sleep``), so its rounds poll the whole wait
as Ray's read does."""
SHARED = {"ray-compiled-polled": "ray-compiled"}
"""A setup flown on another setup's simulation (its hosts switched for its rounds)."""


def _build(scenario, workers: int, kind: str) -> Simulation:
    if kind == "worker":
        return Simulation(scenario, workers=workers, host_kind=kind)
    from imflysim.sim.ray_host import COMPILED_ENV

    os.environ[COMPILED_ENV] = "1" if kind == "ray-compiled" else "0"
    try:
        return Simulation(scenario, workers=workers, host_kind="ray")
    finally:
        del os.environ[COMPILED_ENV]


def ray_startup() -> dict:
    """Start the local Ray instance the Ray hosts will use, timed (import, ``ray.init``), and time an empty actor
    call (``ray.get(actor.echo.remote(None))``: Ray's own round trip, without a shard)."""
    t0 = time.perf_counter()
    import ray

    from imflysim.sim import ray_host

    t1 = time.perf_counter()
    ray_host.connect("auto")
    t2 = time.perf_counter()

    @ray.remote(num_cpus=0)
    class Echo:
        def echo(self, value):
            return value

    echo = Echo.remote()  # type: ignore[attr-defined]
    ray.get(echo.echo.remote(None))
    calls = []
    for _ in range(200):
        c0 = time.perf_counter()
        ray.get(echo.echo.remote(None))
        calls.append(time.perf_counter() - c0)
    ray.kill(echo)
    return {
        "ray_version": ray.__version__,
        "empty_actor_call_ms_median": round(1e3 * statistics.median(calls), 3),
        "import_s": round(t1 - t0, 3),
        "init_s": round(t2 - t1, 3),
        "load_average": [round(x, 2) for x in os.getloadavg()],
    }


def compare(vehicles: int, workers: int, steps: int, rounds: int) -> dict:
    """``vehicles`` quadrotors in ``workers`` shards, on each host kind, stepped in alternating rounds."""
    scenario = bench_scenario(vehicles, "imfly_quad")
    sims: dict[str, Simulation] = {}
    build_s: dict[str, float] = {}
    try:
        for kind in KINDS:
            if kind in SHARED:
                sims[kind], build_s[kind] = sims[SHARED[kind]], build_s[SHARED[kind]]
                continue
            t0 = time.perf_counter()
            sims[kind] = _build(scenario, workers, kind)
            build_s[kind] = time.perf_counter() - t0
            engage_hold(sims[kind])
        per_round: dict[str, list[dict[str, float]]] = {k: [] for k in KINDS}
        walls: dict[str, list[float]] = {k: [] for k in KINDS}
        driver_cpu: dict[str, float] = {k: 0.0 for k in KINDS}
        """This process's CPU time (every thread: Ray's own too) over the timed rounds."""
        per_shard_ms: dict[str, list[float]] = {k: [] for k in KINDS}
        """Each shard's overhead in each period: its round trip seen here minus its own step in its host."""
        for r in range(rounds):
            for kind in KINDS[r % len(KINDS) :] + KINDS[: r % len(KINDS)]:
                sim = sims[kind]
                for host in sim.hosts:
                    if hasattr(host, "read_sleep"):
                        host.read_sleep = kind != "ray-compiled-polled"
                sim.timing = StepTiming()
                overhead = per_shard_ms[kind]
                t0, p0 = time.perf_counter(), time.process_time()
                for _ in range(steps):
                    sim.step()
                    overhead.extend(1e3 * (h.round_trip_s - h.step_cost_s) for h in sim.hosts)
                walls[kind].append(time.perf_counter() - t0)
                driver_cpu[kind] += time.process_time() - p0
                per_round[kind].append(sim.timing.per_step_ms())
        period_s = sims[KINDS[0]].snapshot_period_s
        report: dict = {
            "vehicles": vehicles,
            "shards": workers,
            "steps_per_round": steps,
            "rounds": rounds,
            "snapshot_period_ms": round(period_s * 1e3, 3),
            "load_average": [round(x, 2) for x in os.getloadavg()],
            "cores": os.cpu_count(),
        }
        for kind in KINDS:
            rows = per_round[kind]
            report[kind] = {
                "build_seconds": round(build_s[kind], 2),
                "real_time_factor": steps * rounds * period_s / sum(walls[kind]),
                "overhead_ms_per_period_per_shard": _percentiles(per_shard_ms[kind]),
                "transfer_ms_per_period_median": statistics.median(r["transfer_ms"] for r in rows),
                # load-proof: CPU, not wall time
                "messages_cpu_ms_per_period_median": statistics.median(r["messages_cpu_ms"] for r in rows),
                "coordinator_process_cpu_ms_per_period": 1e3 * driver_cpu[kind] / (steps * rounds),
                "transfer_ms_per_period_rounds": sorted(round(r["transfer_ms"], 3) for r in rows),
                "stepping_ms_median": statistics.median(r["stepping_ms"] for r in rows),
                "assembly_ms_median": statistics.median(r["assembly_ms"] for r in rows),
                "lost": int((sims[kind].latest.status != 0).sum()),
                "machines": sorted({h.host for h in sims[kind].host_infos()}),
                "compiled_graphs": [bool(getattr(h, "compiled", False)) for h in sims[kind].hosts],
            }
        worker_median = statistics.median(per_shard_ms["worker"])
        for kind in ("ray", "ray-compiled", "ray-compiled-polled"):
            key = kind.replace("-", "_")
            report[f"{key}_extra_ms_per_period_per_shard_median"] = (
                statistics.median(per_shard_ms[kind]) - worker_median
            )
            report[f"{key}_over_worker_throughput_round_median"] = statistics.median(
                w / r for w, r in zip(walls["worker"], walls[kind], strict=True)
            )
        return report
    finally:
        for kind, sim in sims.items():
            if kind not in SHARED:
                sim.close()


def detection(vehicles: int, kills: int) -> dict:
    """``kill -9`` the process of a Ray shard actor of an idle simulation ``kills`` times: SIGKILL sent → the
    fault reported (the host's watcher thread, waiting on the actor's watch call), then a restart."""
    import signal
    import threading

    sim = Simulation(bench_scenario(vehicles, "imfly_quad"), workers=2, host_kind="ray")
    seen = threading.Event()
    at: list[float] = []
    sim.on_fault = lambda fault: (at.append(time.perf_counter()), seen.set())
    latencies_ms, restarts_s = [], []
    try:
        for _ in range(kills):
            seen.clear()
            at.clear()
            t0 = time.perf_counter()
            os.kill(sim.hosts[1].pid, signal.SIGKILL)
            if not seen.wait(30.0):
                raise RuntimeError("no fault reported within 30 s")
            latencies_ms.append((at[0] - t0) * 1e3)
            r0 = time.perf_counter()
            sim.restart_host(1)
            restarts_s.append(time.perf_counter() - r0)
    finally:
        sim.close()
    return {
        "vehicles": vehicles,
        "kills": kills,
        "detection_ms_median": statistics.median(latencies_ms),
        "detection_ms": sorted(round(x, 1) for x in latencies_ms),
        "restart_s_median": round(statistics.median(restarts_s), 2),
        "load_average": [round(x, 2) for x in os.getloadavg()],
    }


def payload(vehicles: int, calls: int, rounds: int) -> dict:
    """A step's answer at ``vehicles`` through a compiled graph, as the Ray host sent it before (the ``ActorStep``
    object, serialised by Ray array by array, then deep-copied out of the channel's buffer) and as it sends it now
    (the worker host's pickle, unpickled here), in alternating rounds of ``calls`` calls (an actor and a graph per
    round): the round trip (an actor method that only returns the answer: no shard work) and this thread's CPU per
    call."""
    import copy
    import pickle

    import ray
    from ray.dag import InputNode

    from imflysim.sim.ray_host import PICKLE_PROTOCOL, ActorStep

    sim = Simulation(bench_scenario(vehicles, "imfly_quad"), shard_size=vehicles)  # one shard, in this process
    try:
        engage_hold(sim)
        sample = sim.hosts[0].shard.step(sim.frames_per_snapshot)  # (an in-process host: its shard is here)
    finally:
        sim.close()
    answer = ActorStep(sample, 0.0, 0.0)
    pickled = pickle.dumps(answer, protocol=PICKLE_PROTOCOL)

    @ray.remote(num_cpus=0)
    class Answers:
        def __init__(self, step: ActorStep):
            self.step = step

        def as_object(self, _call) -> ActorStep:
            return self.step

        def as_pickle(self, _call) -> bytes:
            return pickle.dumps(self.step, protocol=PICKLE_PROTOCOL)

    round_trip: dict[str, list[float]] = {"object": [], "pickle": []}
    cpu: dict[str, list[float]] = {"object": [], "pickle": []}
    for r in range(rounds):
        for way in ("object", "pickle") if r % 2 == 0 else ("pickle", "object"):
            # an actor and its graph per round (an actor's compiled graph holds its loop: one graph at a time)
            actor = Answers.remote(answer)  # type: ignore[attr-defined]
            with InputNode() as call:
                node = (actor.as_object if way == "object" else actor.as_pickle).bind(call)
            graph = node.experimental_compile()
            try:
                graph.execute(0).get()  # (the first call sets the channels up)
                for _ in range(calls):
                    t0, c0 = time.perf_counter(), time.thread_time()
                    got = graph.execute(0).get()
                    got = copy.deepcopy(got) if way == "object" else pickle.loads(got)
                    round_trip[way].append(time.perf_counter() - t0)
                    cpu[way].append(time.thread_time() - c0)
            finally:
                graph.teardown()
                ray.kill(actor)
    return {
        "payload": True,
        "vehicles": vehicles,
        "pickle_bytes": len(pickled),
        "calls": calls * rounds,
        "load_average": [round(x, 2) for x in os.getloadavg()],
        **{
            way: {
                "round_trip_ms": _percentiles([1e3 * x for x in round_trip[way]]),
                "coordinator_thread_cpu_ms_median": round(1e3 * statistics.median(cpu[way]), 3),
            }
            for way in ("object", "pickle")
        },
    }


def _percentiles(values: list[float]) -> dict[str, float]:
    q = statistics.quantiles(values, n=10)
    return {"p10": round(q[0], 3), "median": round(statistics.median(values), 3), "p90": round(q[-1], 3)}


EXTRAS = {
    "ray": "ray_extra_ms_per_period_per_shard_median",
    "ray-compiled": "ray_compiled_extra_ms_per_period_per_shard_median",
}
"""The summary's figures: each Ray setup's overhead over the worker host's (the medians' difference)."""


def alternate(baseline: str, times: int, argv: list[str]) -> None:
    """Run this script's overhead mode (``argv``) ``times`` times on the code at ``baseline`` and on this code, in
    alternating order, each run a process of its own; every report is printed with its ``code`` and ``run``, then a
    summary line per vehicle count."""
    import subprocess
    import sys

    reports: dict[str, list[dict]] = {"baseline": [], "this": []}
    for k in range(times):
        for code in ("baseline", "this") if k % 2 == 0 else ("this", "baseline"):
            env = dict(os.environ)
            if code == "baseline":
                env["PYTHONPATH"] = os.pathsep.join(p for p in (baseline, env.get("PYTHONPATH")) if p)
            out = subprocess.run(
                [sys.executable, __file__, *argv], env=env, capture_output=True, text=True, check=True
            ).stdout
            for line in out.splitlines():
                report = {"code": code, "run": k, **json.loads(line)}
                print(json.dumps(report), flush=True)
                if "vehicles" in report:
                    reports[code].append(report)
    for n in sorted({r["vehicles"] for rows in reports.values() for r in rows}):
        summary: dict = {"summary": True, "vehicles": n, "load_average": [round(x, 2) for x in os.getloadavg()]}
        for code, rows in reports.items():
            mine = [r for r in rows if r["vehicles"] == n]
            summary[code] = {
                "worker_overhead_ms_median": [r["worker"]["overhead_ms_per_period_per_shard"]["median"] for r in mine],
                **{f"{kind}_extra_ms": [round(r[key], 3) for r in mine] for kind, key in EXTRAS.items()},
                **{
                    f"{kind}_extra_ms_p10": [
                        round(
                            r[kind]["overhead_ms_per_period_per_shard"]["p10"]
                            - r["worker"]["overhead_ms_per_period_per_shard"]["p10"],
                            3,
                        )
                        for r in mine
                    ]
                    for kind in EXTRAS
                },
                "ray-compiled_coordinator_cpu_ms": [
                    round(r["ray-compiled"]["coordinator_process_cpu_ms_per_period"], 2) for r in mine
                ],
                "ray-compiled_messages_cpu_ms": [
                    round(r["ray-compiled"]["messages_cpu_ms_per_period_median"], 2) for r in mine
                ],
                "load_average_1min": [r["load_average"][0] for r in mine],
            }
        print(json.dumps(summary), flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--vehicles", type=int, nargs="+", default=[1, 14, 100, 300])
    parser.add_argument("--rtf", action="store_true", help="the real-time factor of --workers shards on each kind")
    parser.add_argument("--workers", type=int, default=2, help="--rtf: shards (worker processes, Ray actors)")
    parser.add_argument("--steps", type=int, default=60, help="snapshot periods per round")
    parser.add_argument("--rounds", type=int, default=6)
    parser.add_argument("--kill", type=int, default=0, metavar="K", help="time K kill -9 detections instead")
    parser.add_argument("--payload", type=int, nargs="+", metavar="N", help="the answer's crossing alone, at N")
    parser.add_argument("--baseline", metavar="DIR", help="with --alternate: the other code's backend directory")
    parser.add_argument("--alternate", type=int, default=0, metavar="K", help="K runs on each code, alternated")
    args = parser.parse_args()
    if args.alternate:
        if not args.baseline or not os.path.isdir(args.baseline):
            parser.error(f"--alternate needs --baseline DIR, a backend directory (got {args.baseline!r})")
        argv = ["--vehicles", *map(str, args.vehicles), "--steps", str(args.steps), "--rounds", str(args.rounds)]
        alternate(os.path.abspath(args.baseline), args.alternate, argv)
        return
    print(json.dumps({"ray_startup": ray_startup()}), flush=True)
    if args.payload:
        for n in args.payload:
            print(json.dumps(payload(n, args.steps, args.rounds)), flush=True)
        return
    for n in args.vehicles:
        if args.kill:
            report = detection(n, args.kill)
        else:
            report = compare(n, args.workers if args.rtf else 1, args.steps, args.rounds)
        print(json.dumps(report), flush=True)


if __name__ == "__main__":
    main()
