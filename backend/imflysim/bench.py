"""``imflysim bench``: the simulation's throughput against bare JSBSim stepping.

For N vehicles of one model it builds (a) the full simulation (scenario → nodes →
shards → autopilots → snapshots) and (b) the same N vehicles as bare ``FGFDMExec``
instances, initialised identically, stepped by a plain loop in the order the shards step
their own nodes (``sim/frame_loop.py``: node by node, each node's frames of a snapshot period in
a row; a sweep of every node once per frame costs the same models about twice as much at a
worker's 150 quadrotors, since every frame brings each model back from memory: docs/benchmarks.md
§13). Both fly the same simulated seconds in the same process, in short alternating
rounds; the report gives the median of the per-round ratios bare/core (1.0 = no
overhead) with its quartiles.

With ``telemetry`` a third variant runs the core while every node's MAVLink endpoint
streams PX4's default ("normal") telemetry set to a listening GCS socket — a separate
process that reads and counts, so its cost is not ours (the autopilot issue's figure).
The report gives the CPU of the MAVLink I/O thread (in the simulation's process, under
its GIL) and of the telemetry streamer process (on another core) per wall second, and
the datagrams sent per second (counted by the streamer, over the timing and the
report interval after it).

With ``signing`` as well, a fourth variant streams the same telemetry signed (every node with a
key, MAVLink 2 signing: ``mavlink/signing.py``), in the same rounds as the unsigned one, so the
two compare timings moments apart; the report gives both variants' figures.
"""

from __future__ import annotations

import gc
import multiprocessing as mp
import socket
import statistics
import time
from pathlib import Path

from imflysim.autopilot.commands import Hold
from imflysim.physics.fdm import JSBSimFDM
from imflysim.physics.models import DEFAULT_AIRCRAFT_DIR, resolve_model
from imflysim.ports import node_ports
from imflysim.schema.scenario import Scenario
from imflysim.sim.simulation import Simulation, build_node_specs

TELEMETRY_PORT_OFFSET = 2000
"""Bench endpoints live 2000 ports above PX4 SITL's, clear of a running server."""


SENSORS_OFF = {name: {"enabled": False} for name in ("gps", "imu", "baro", "mag", "airspeed", "rangefinder")}
CONVERGE_WITHIN_S = 30.0


def bench_scenario(
    vehicles: int,
    model: str,
    rate_hz: float = 120.0,
    aircraft_dir: Path = DEFAULT_AIRCRAFT_DIR,
    autopilot: bool = True,
    sensors: bool = False,
) -> Scenario:
    """The benchmark's swarm: ``vehicles`` of ``model`` on a grid, in the air. Without ``sensors`` the
    autopilots fly on truth with no sensor models (the simulation's cost without them); with ``sensors``
    every node runs its default sensors and the EKF."""
    spec = resolve_model(model, aircraft_dir)
    altitude = 300.0 if spec.type == "fixed_wing" else 60.0
    sensing = {} if sensors else {"sensors": SENSORS_OFF, "estimator": "truth"}
    return Scenario.model_validate(
        {
            "name": f"bench-{model}-{vehicles}",
            "seed": 1,
            "origin": {"lat_deg": 32.5, "lon_deg": 116.8, "alt_m": 25.0},
            "physics": {"rate_hz": rate_hz, "snapshot_hz": 30.0 if rate_hz % 30 == 0 else rate_hz},
            "camps": [{"name": "blue", "color": "#3366ff"}],
            "groups": [
                {
                    "name": "v",
                    "count": vehicles,
                    "model": model,
                    "camp": "blue",
                    "altitude_m": altitude,
                    "layout": {"type": "grid", "spacing_m": 60.0},
                    "autopilot": autopilot,
                    **sensing,
                }
            ],
        }
    )


def engage_hold(sim: Simulation) -> float:
    """Fly until every estimate has converged, then switch every autopilot to Hold: the vehicles fly under
    their controllers (position hold, a fixed wing's orbit) instead of trimmed Manual. Returns the sim time."""
    while sim.latest.estimates is not None and not sim.latest.estimates.valid.all():
        if sim.time_s > CONVERGE_WITHIN_S:
            raise RuntimeError(f"estimates not converged after {CONVERGE_WITHIN_S} s")
        sim.step()
    table = sim.latest.autopilot
    results: list[tuple[str, list]] = []
    for index, node in enumerate(sim.nodes):
        if table is not None and table.has_autopilot(index):
            answer: list = []
            sim.submit(index, Hold(), answer.append)
            results.append((node.node_id, answer))
    sim.apply_pending()
    for node_id, (result,) in results:
        if not result.ok:
            raise RuntimeError(f"{node_id}: Hold refused: {result.reason}")
    sim.step()
    return sim.time_s


def _time_core(sim: Simulation, steps: int) -> float:
    t0 = time.perf_counter()
    for _ in range(steps):
        sim.step()
    return time.perf_counter() - t0


def _time_bare(runs: list, periods: int, frames_per_period: int) -> float:
    """Wall seconds of ``periods`` snapshot periods of the bare models, node by node as a shard flies them."""
    period = range(frames_per_period)
    t0 = time.perf_counter()
    for _ in range(periods):
        for run in runs:
            for _ in period:
                run()
    return time.perf_counter() - t0


def gcs_listener(ports: list[int], ready, stop, out) -> None:
    """A GCS that only listens (QGroundControl on 14550): reads and counts datagrams."""
    socks = []
    for port in ports:
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
        s.bind(("127.0.0.1", port))
        s.settimeout(0.05)
        socks.append(s)
    ready.set()
    datagrams = 0
    while not stop.is_set():
        for s in socks:
            if stop.is_set():  # an idle socket waits up to 50 ms: a pass over 300 would outlast stop()'s 10 s
                break
            try:
                while True:
                    s.recv(65535)
                    datagrams += 1
            except (TimeoutError, BlockingIOError):
                pass
    out.put(datagrams)


class GcsListener:
    """:func:`gcs_listener` in a process of its own, on the GCS ports of ``vehicles`` nodes at ``port_offset``;
    started (and bound) when made. :meth:`stop` ends it and returns how many datagrams it read."""

    def __init__(self, vehicles: int, port_offset: int):
        ports = sorted({node_ports(i, port_offset).gcs_remote for i in range(vehicles)})
        self._ready, self._stop = mp.Event(), mp.Event()
        self._out: mp.Queue = mp.Queue()
        self._process = mp.Process(target=gcs_listener, args=(ports, self._ready, self._stop, self._out), daemon=True)
        self._process.start()
        self._ready.wait(10)

    def stop(self) -> int:
        self._stop.set()
        try:
            return self._out.get(timeout=10)
        finally:
            self._process.join(5)
            if self._process.is_alive():
                self._process.kill()


def _paired(bare: list[float], other: list[float]) -> dict:
    """Per-round ratios bare/other (rounds are adjacent in time, so they see the same machine)."""
    ratios = [b / o for b, o in zip(bare, other)]
    q = statistics.quantiles(ratios, n=4) if len(ratios) >= 2 else [ratios[0]] * 3
    return {"median": statistics.median(ratios), "q1": q[0], "q3": q[2], "of_totals": sum(bare) / sum(other)}


def run_bench(
    vehicles: int,
    model: str,
    seconds: float,
    rounds: int = 12,
    rate_hz: float = 120.0,
    aircraft_dir: Path = DEFAULT_AIRCRAFT_DIR,
    telemetry: bool = False,
    port_offset: int = TELEMETRY_PORT_OFFSET,
    autopilot: bool = True,
    signing: bool = False,
    sensors: bool = False,
) -> dict:
    """Measure and return the report (a JSON-able dict).

    Every variant flies ``seconds`` simulated seconds in total, split over ``rounds``
    rounds; within a round the variants run back to back (the order rotates), so each
    round's ratio compares timings taken moments apart. The reported ratios are the
    median of those per-round ratios (with the quartiles, and the ratio of the totals):
    on a shared, noisy machine a long timing of one variant and a long timing of the
    other see different machines, adjacent short ones the same.

    ``autopilot=False`` measures the simulation core alone (nodes, shards, snapshots, crash
    checks); the default includes the autopilots' outer loops, every vehicle in Hold under its
    controllers. ``sensors`` adds every node's sensor models and the EKF it flies on."""
    if telemetry and not autopilot:
        raise ValueError("telemetry needs the autopilot (the MAVLink endpoints serve autopilots)")
    if signing and not telemetry:
        raise ValueError("signing compares telemetry signed and unsigned: it needs telemetry")
    if sensors and not autopilot:
        raise ValueError("sensors need the autopilot (its estimator fuses them)")
    scenario = bench_scenario(vehicles, model, rate_hz, aircraft_dir, autopilot, sensors)
    t_build = time.perf_counter()
    sim = Simulation(scenario, aircraft_dir)
    build_s = time.perf_counter() - t_build
    if autopilot:
        engage_hold(sim)
    bare = []
    for spec in build_node_specs(scenario, aircraft_dir):
        fdm = JSBSimFDM(resolve_model(spec.info.model, aircraft_dir), sim.dt_s)
        fdm.initialize(spec.initial, spec.environment, spec.seed, trim=spec.trim)
        bare.append(fdm)
    bare_runs = [f.run for f in bare]
    steps = max(1, int(round(seconds / sim.snapshot_period_s / rounds)))
    frames = steps * sim.frames_per_snapshot
    sim_s = frames * sim.dt_s * rounds

    def side(times: list[float]) -> dict:
        total = sum(times)
        return {
            "wall_seconds": total,
            "round_wall_seconds_median": statistics.median(times),
            "real_time_factor": sim_s / total,
            "us_per_vehicle_step": total / (frames * rounds * vehicles) * 1e6,
        }

    listener = None
    if telemetry:
        from imflysim.mavlink import MavlinkService

        listener = GcsListener(vehicles, port_offset)

    def time_telemetry(io: dict, keys: list | None) -> float:
        service = MavlinkService(sim, port_offset=port_offset, signing_keys=keys).start()
        try:
            time.sleep(0.3)  # every stream settles into its phase
            totals0 = service.totals()
            cpu0, scpu0 = service.cpu_s, service.streamer_cpu_s
            sent0, msgs0 = totals0.get("tx_datagrams", 0), totals0.get("tx_messages", 0)
            w0 = time.perf_counter()
            t = _time_core(sim, steps)
            wall = time.perf_counter() - w0
            io["cpu"] += service.cpu_s - cpu0
            time.sleep(0.6)  # the streamer reports its counters every 0.5 s
            io["wall"] += wall
            io["streamer_cpu"] += service.streamer_cpu_s - scpu0
            totals = service.totals()
            io["sent"] += totals.get("tx_datagrams", 0) - sent0
            io["messages"] += totals.get("tx_messages", 0) - msgs0
            io["window"] += time.perf_counter() - w0
            io["streamer_cpu_per_s"].append((service.streamer_cpu_s - scpu0) / (time.perf_counter() - w0))
            return t
        finally:
            service.close()

    def new_io() -> dict:
        return {
            "wall": 0.0,
            "window": 0.0,
            "cpu": 0.0,
            "streamer_cpu": 0.0,
            "sent": 0,
            "messages": 0,
            "streamer_cpu_per_s": [],
        }

    variants = {
        "bare_jsbsim": lambda: _time_bare(bare_runs, steps, sim.frames_per_snapshot),
        "core": lambda: _time_core(sim, steps),
    }
    io, signed_io = new_io(), new_io()
    if telemetry:
        variants["core_with_telemetry"] = lambda: time_telemetry(io, None)
    if signing:
        from imflysim.mavlink.signing import key_from_text

        keys = [key_from_text(f"bench node {i}") for i in range(vehicles)]
        variants["core_with_signed_telemetry"] = lambda: time_telemetry(signed_io, keys)
    times: dict[str, list[float]] = {name: [] for name in variants}
    names = list(variants)
    gc.collect()
    try:
        for r in range(rounds):
            order = names[r % len(names) :] + names[: r % len(names)]
            for name in order:
                times[name].append(variants[name]())
    finally:
        received = 0
        if listener is not None:
            received = listener.stop()
    core_ratio = _paired(times["bare_jsbsim"], times["core"])
    report = {
        "vehicles": vehicles,
        "model": model,
        "autopilot": autopilot,
        "sensors": sensors,
        "physics_rate_hz": rate_hz,
        "sim_seconds": sim_s,
        "rounds": rounds,
        "build_seconds": build_s,
        "core": side(times["core"]),
        "bare_jsbsim": side(times["bare_jsbsim"]),
        "ratio_core_to_bare": core_ratio["median"],
        "ratio_core_to_bare_detail": core_ratio,
        "crashed_vehicles": int((sim.latest.status != 0).sum()),
    }

    def telemetry_report(io: dict) -> dict:
        window = io["window"] or 1.0
        return {
            "mavlink_io_cpu_s_per_s": io["cpu"] / io["wall"] if io["wall"] else 0.0,
            "streamer_cpu_s_per_s": io["streamer_cpu"] / window,
            "streamer_cpu_s_per_s_round_median": statistics.median(io["streamer_cpu_per_s"]),
            "datagrams_sent_per_s": io["sent"] / window,
            "messages_sent_per_s": io["messages"] / window,
            "streamer_cpu_us_per_message": 1e6 * io["streamer_cpu"] / io["messages"] if io["messages"] else None,
        }

    if telemetry:
        paired = _paired(times["bare_jsbsim"], times["core_with_telemetry"])
        report["core_with_telemetry"] = side(times["core_with_telemetry"])
        report["ratio_core_with_telemetry_to_bare"] = paired["median"]
        report["ratio_core_with_telemetry_to_bare_detail"] = paired
        report["telemetry"] = {**telemetry_report(io), "gcs_datagrams_received": received}
    if signing:
        paired = _paired(times["bare_jsbsim"], times["core_with_signed_telemetry"])
        report["core_with_signed_telemetry"] = side(times["core_with_signed_telemetry"])
        report["ratio_core_with_signed_telemetry_to_bare"] = paired["median"]
        report["ratio_core_with_signed_telemetry_to_bare_detail"] = paired
        unsigned_vs_signed = _paired(times["core_with_telemetry"], times["core_with_signed_telemetry"])
        report["rtf_signed_over_unsigned"] = unsigned_vs_signed["median"]  # per round: unsigned time / signed time
        report["rtf_signed_over_unsigned_detail"] = unsigned_vs_signed
        report["signed_telemetry"] = telemetry_report(signed_io)
        streamer = [s / u for s, u in zip(signed_io["streamer_cpu_per_s"], io["streamer_cpu_per_s"]) if u > 0]
        report["signed_telemetry"]["streamer_cpu_signed_over_unsigned_round_median"] = (
            statistics.median(streamer) if streamer else None
        )
    return report
