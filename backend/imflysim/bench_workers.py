"""``imflysim bench --workers W``: real-time factor and per-part cost of a swarm whose shards run in W workers.

For each worker count asked for, one :class:`~imflysim.sim.simulation.Simulation` of the
bench swarm (``bench.bench_scenario``: N vehicles in Hold under their autopilots) is built
(``--workers 1``: in this process; W > 1: W worker processes) and flown in short rounds,
the worker counts alternating round by round, so a ratio between them compares timings
taken moments apart on a shared machine. With ``telemetry`` every node's MAVLink endpoint
(in this process: ``docs/architecture.md``, "Shard hosting") streams PX4's default
telemetry to a listening GCS process during the timed rounds, as in ``imflysim bench
--telemetry``.

The report gives per worker count the real-time factor and where a step's time went
(``Simulation.timing``): stepping (the slowest shard's own step), barrier imbalance
(slowest − fastest shard), transfer (the rest of the barrier: messages, pickling,
wake-ups), assembly (the snapshot) and a worker's idle time at the barrier (its wait for
the next call after sending its step: ``worker_idle_ms``), in ms per snapshot period; and the throughput
ratio of each count to the first (per round, median).
"""

from __future__ import annotations

import gc
import os
import statistics
import time
from dataclasses import dataclass
from pathlib import Path

from imflysim.bench import TELEMETRY_PORT_OFFSET, GcsListener, bench_scenario, engage_hold
from imflysim.physics.models import DEFAULT_AIRCRAFT_DIR
from imflysim.ports import port_block_free
from imflysim.sim.simulation import Simulation, StepTiming

BASELINE_TAG = "@baseline"
"""The suffix of a setup flown on the baseline aircraft directory (:func:`run_workers_bench`)."""


def resolve_workers(text: str | int) -> int:
    """``--workers``: a count ≥ 1, or ``auto`` (one per core). A clear ``ValueError`` otherwise."""
    if text == "auto":
        return max(1, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1)
    try:
        count = int(text)
    except (TypeError, ValueError):
        raise ValueError(f"--workers takes a count or 'auto', not {text!r}") from None
    if count < 1:
        raise ValueError(f"--workers must be 1 or more, not {count}")
    return count


def free_port_offset(vehicles: int, start: int = TELEMETRY_PORT_OFFSET) -> int:
    """The first port offset from ``start`` (steps of 1,000) whose MAVLink ports for ``vehicles`` nodes and
    their GCS are all free now (other benchmarks may hold the default block)."""
    import random

    offsets = [start] + random.Random().sample(range(start + 1000, 40_000, 1000), 20)
    for offset in offsets:
        if port_block_free(vehicles, offset):
            return offset
    raise RuntimeError(f"no free MAVLink port block for {vehicles} nodes")


def variant(label: str | int) -> tuple[int, int]:
    """A compared setup: ``W`` (W shards, in W worker processes; 1: in this process) or ``W:K`` (W shards,
    the first K of them in this process, the coordinator's)."""
    text = str(label)
    workers, _, local = text.partition(":")
    w, k = resolve_workers(workers), int(local or 0)
    if not 0 <= k <= w or (w == 1 and k not in (0, 1)):
        raise ValueError(f"variant {text!r}: K shards in this process must be within 0..{w}")
    return w, k


def run_workers_bench(
    vehicles: int,
    workers: list,
    seconds: float = 10.0,
    rounds: int = 6,
    model: str = "imfly_quad",
    rate_hz: float = 120.0,
    telemetry: bool = True,
    sensors: bool = False,
    port_offset: int | None = None,
    aircraft_dir: Path = DEFAULT_AIRCRAFT_DIR,
    host_kind: str | None = None,
    baseline_aircraft_dir: Path | None = None,
) -> dict:
    """Measure and return the report (a JSON-able dict); ``workers``: the setups to compare, alternating
    round by round (:func:`variant`: ``1``, ``2``, ``2:1`` …). With ``baseline_aircraft_dir`` every setup is
    flown a second time as ``W@baseline``, its models loaded from there (a model change against the models
    before it, in the same rounds), and each setup reports its throughput over its baseline twin."""
    labels = list(dict.fromkeys(str(w) for w in workers))
    if baseline_aircraft_dir is not None:
        if not (Path(baseline_aircraft_dir) / model).is_dir():
            raise ValueError(f"baseline aircraft directory {baseline_aircraft_dir}: no {model}/ in it")
        labels += [f"{label}{BASELINE_TAG}" for label in labels]
    sims: dict[str, Simulation] = {}
    build_s: dict[str, float] = {}
    listener = None
    try:
        for label in labels:
            count, local = variant(label.removesuffix(BASELINE_TAG))
            directory = aircraft_dir
            if label.endswith(BASELINE_TAG) and baseline_aircraft_dir is not None:
                directory = Path(baseline_aircraft_dir).resolve()
            t0 = time.perf_counter()
            sims[label] = Simulation(
                bench_scenario(vehicles, model, rate_hz, directory, True, sensors),
                directory,
                workers=count,
                host_kind=host_kind if count > 1 else None,
                in_process_shards=local if count > 1 else 0,
            )
            build_s[label] = time.perf_counter() - t0
            engage_hold(sims[label])
        any_sim = next(iter(sims.values()))
        steps = max(1, int(round(seconds / any_sim.snapshot_period_s / rounds)))
        sim_s_round = steps * any_sim.snapshot_period_s
        if telemetry:
            port_offset = free_port_offset(vehicles) if port_offset is None else port_offset
            listener = GcsListener(vehicles, port_offset)
        times: dict[str, list[float]] = {w: [] for w in sims}
        timings: dict[str, StepTiming] = {w: StepTiming() for w in sims}
        cpus: dict[str, ProcessCpu] = {w: ProcessCpu() for w in sims}
        order = list(sims)
        gc.collect()
        for r in range(rounds):
            for w in order[r % len(order) :] + order[: r % len(order)]:
                times[w].append(_timed_round(sims[w], steps, timings[w], telemetry, port_offset or 0, cpus[w]))
        load = os.getloadavg()
        report: dict = {
            "vehicles": vehicles,
            "model": model,
            "physics_rate_hz": rate_hz,
            "telemetry": telemetry,
            "sensors": sensors,
            "rounds": rounds,
            "sim_seconds_per_round": sim_s_round,
            "port_offset": port_offset,
            "load_average": [round(x, 2) for x in load],
            "cores": os.cpu_count(),
            "by_workers": {},
        }
        first = order[0]
        for w in order:
            total = sum(times[w])
            entry = {
                "build_seconds": build_s[w],
                "real_time_factor": sim_s_round * rounds / total,
                "real_time_factor_round_median": statistics.median(sim_s_round / t for t in times[w]),
                "per_period": timings[w].per_step_ms(),
                "cores_needed_at_1x": cpus[w].cores_at_1x(),
                "crashed_or_lost": int((sims[w].latest.status != 0).sum()),
                "hosts": [{"id": h.id, "kind": h.kind, "nodes": len(h.nodes)} for h in sims[w].host_infos()],
            }
            if w != first:
                ratios = [a / b for a, b in zip(times[first], times[w])]
                entry[f"throughput_over_{first}_round_median"] = statistics.median(ratios)
            twin = f"{w}{BASELINE_TAG}"
            if twin in times:
                ratios = [a / b for a, b in zip(times[twin], times[w])]
                entry["throughput_over_baseline_round_median"] = statistics.median(ratios)
                entry["throughput_over_baseline_rounds"] = sorted(round(r, 3) for r in ratios)
            report["by_workers"][w] = entry
        return report
    finally:
        if listener is not None:
            listener.stop()
        for sim in sims.values():
            sim.close()


def process_cpu_s(pid: int) -> float:
    """CPU seconds (user + system) process ``pid`` has used so far, from ``/proc`` (0 where it cannot be read)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
    except (OSError, IndexError):
        return 0.0
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


@dataclass
class ProcessCpu:
    """CPU seconds per process over the timed rounds, for the CPU arithmetic of real time: the shards' and the
    stepping thread's work grows with simulated time, the telemetry's with wall time (its rates are wall-clock
    Hz), so at 1x the cores needed are (stepping CPU) / sim s + (telemetry CPU) / wall s."""

    coordinator_s: float = 0.0
    """This process: the stepping thread (with any in-process shard), the MAVLink I/O thread, the rest."""
    mavlink_io_s: float = 0.0
    """Of :attr:`coordinator_s`, the MAVLink service's I/O thread."""
    workers_s: float = 0.0
    """The worker processes (their shards' steps and their side of the pipe)."""
    streamer_s: float = 0.0
    """The telemetry streamer process (encoding and sending every node's streams)."""
    sim_s: float = 0.0
    wall_s: float = 0.0

    def cores_at_1x(self) -> dict[str, float]:
        sim, wall = max(self.sim_s, 1e-9), max(self.wall_s, 1e-9)
        parts = {
            "coordinator_stepping": (self.coordinator_s - self.mavlink_io_s) / sim,
            "coordinator_mavlink_io": self.mavlink_io_s / wall,
            "workers": self.workers_s / sim,
            "telemetry_streamer": self.streamer_s / wall,
        }
        parts["total"] = sum(parts.values())
        return parts


def _timed_round(
    sim: Simulation, steps: int, into: StepTiming, telemetry: bool, port_offset: int, cpu: ProcessCpu | None = None
) -> float:
    service = None
    if telemetry:
        from imflysim.mavlink import MavlinkService

        service = MavlinkService(sim, port_offset=port_offset).start()
        time.sleep(0.3)  # every stream settles into its phase
    try:
        before = StepTiming(**vars(sim.timing))
        worker_pids = [h.pid for h in sim.host_infos() if h.kind != "in-process"]
        streamer_pid = service.streamer_pid if service is not None else 0
        c0, io0 = time.process_time(), service.cpu_s if service is not None else 0.0
        w0 = sum(process_cpu_s(p) for p in worker_pids)
        s0 = process_cpu_s(streamer_pid) if streamer_pid else 0.0
        t0 = time.perf_counter()
        sim.step()
        # the round's first step: its workers waited through the gap since the last round (the other setups):
        # no barrier idle time of a period
        idle_from = sim.timing.idle_s, sim.timing.idle_hosts
        for _ in range(steps - 1):
            sim.step()
        wall = time.perf_counter() - t0
        if cpu is not None:
            cpu.coordinator_s += time.process_time() - c0
            cpu.mavlink_io_s += (service.cpu_s if service is not None else 0.0) - io0
            cpu.workers_s += sum(process_cpu_s(p) for p in worker_pids) - w0
            cpu.streamer_s += (process_cpu_s(streamer_pid) - s0) if streamer_pid else 0.0
            cpu.sim_s += steps * sim.snapshot_period_s
            cpu.wall_s += wall
        after = sim.timing
        into.steps += after.steps - before.steps
        into.wall_s += after.wall_s - before.wall_s
        into.shard_max_s += after.shard_max_s - before.shard_max_s
        into.shard_min_s += after.shard_min_s - before.shard_min_s
        into.assembly_s += after.assembly_s - before.assembly_s
        into.shard_cpu_s += after.shard_cpu_s - before.shard_cpu_s
        into.messages_cpu_s += after.messages_cpu_s - before.messages_cpu_s
        into.idle_s += after.idle_s - idle_from[0]
        into.idle_hosts += after.idle_hosts - idle_from[1]
        return wall
    finally:
        if service is not None:
            service.close()
