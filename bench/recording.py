"""What recording costs, and how fast a long run exports (docs/benchmarks.md §10).

``cost``: N vehicles (default 100 fixed wings with their autopilots, snapshots at 30 Hz)
fly as fast as possible, in short rounds that alternate the bare simulation and the
simulation handing every snapshot to a :class:`~imflysim.recording.recorder.Recorder`
(the writer thread writing Parquet segments meanwhile). A recording round's time runs
until everything it produced is on disk (``Recorder.sync``, which also waits for a
compaction under way), so writing that spills past the stepping is counted against
recording; the stepping alone is reported beside it. Reported: the median of the
per-round throughput ratios (with quartiles), the writer thread's CPU and the bytes written.

``tlog``: N vehicles' MAVLink endpoints stream their GCS telemetry to a listening
socket (another process) while the simulation flies; rounds alternate tlogs on and
off. Reported per round kind: the streamer process's CPU per wall second (it writes the
tlogs), the I/O thread's CPU per wall second (it forwards what it receives), the
simulation's throughput, and the tlog bytes per second.

``export``: records a run of ``--minutes`` simulated minutes of N vehicles (``imflysim run``'s
path: a Recorder on a headless simulation), then times ``imflysim export`` in each format
(``--repeats`` times, alternating formats; medians), and the recorder's final merge.
With ``--from-run DIR`` the run is not flown: the recorded flight in DIR (read back with
``RecordedRun``) is laid end to end until it lasts ``--minutes``, frames and times shifted,
through a Recorder as the simulation would hand it over (for a loaded machine, where
flying ten minutes of 100 vehicles takes most of an hour; the export's work is the same
per row, and Parquet's pages, compressed one by one, are far shorter than one copy). ``--fly-seconds S``
flies S simulated seconds of this tree's bench swarm first and lays that (this code's tables, no old folder).

``export-compare``: the same run folder exported by this tree and by another commit's code (``--baseline``: its
``backend/`` folder), each export in a fresh process, alternating; the CPU ratio per repeat says what a change
bought on a loaded machine.

Every figure is printed with the machine's load average (a shared machine: compare
within a run, not across runs). Usage:
  .venv/bin/python bench/recording.py cost [--vehicles 100] [--rounds 10] [--seconds 60]
  .venv/bin/python bench/recording.py tlog [--vehicles 100] [--rounds 6] [--seconds 8]
  .venv/bin/python bench/recording.py export [--vehicles 100] [--minutes 10] [--repeats 3] [--keep DIR] [--from-run DIR]
      [--fly-seconds S]
  .venv/bin/python bench/recording.py export-compare RUN_DIR --baseline OLD/backend [--formats csv hdf5] [--repeats 3]
"""

from __future__ import annotations

import argparse
import dataclasses
import gc
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from imflysim.bench import GcsListener, bench_scenario
from imflysim.ports import port_block_free
from imflysim.recording.export import export_run
from imflysim.recording.recorder import Recorder
from imflysim.recording.replay import RecordedRun
from imflysim.recording.run import folder_size, read_manifest
from imflysim.sim.simulation import Simulation

PORT_OFFSET_CANDIDATES = tuple(2500 + 400 * k for k in range(40))
"""Port offsets tried in turn (a shared machine: other servers and tests hold some ports)."""


def free_port_offset(vehicles: int) -> int:
    """The first candidate offset whose every port for ``vehicles`` nodes can be bound now."""
    for offset in PORT_OFFSET_CANDIDATES:
        if port_block_free(vehicles, offset):
            return offset
    raise RuntimeError(f"no free MAVLink port block for {vehicles} nodes among offsets {PORT_OFFSET_CANDIDATES}")


def load() -> list[float]:
    return [round(x, 2) for x in os.getloadavg()]


def quartiles(values: list[float]) -> dict | None:
    if not values:  # e.g. export --repeats 0: the run is only recorded (and kept)
        return None
    q = statistics.quantiles(values, n=4) if len(values) >= 2 else [values[0]] * 3
    return {"median": statistics.median(values), "q1": q[0], "q3": q[2]}


def cost(vehicles: int, rounds: int, seconds: float, model: str) -> dict:
    scenario = bench_scenario(vehicles, model)
    sim = Simulation(scenario)
    root = Path(tempfile.mkdtemp(prefix="imflysim-bench-rec-"))
    recorder = Recorder(root)
    recorder.offer(sim.latest, scenario)
    steps = max(1, int(round(seconds / sim.snapshot_period_s / rounds)))
    plain, recorded, recorded_stepping = [], [], []
    load0 = load()
    gc.collect()
    try:
        for r in range(rounds):
            for kind in ("plain", "recorded") if r % 2 == 0 else ("recorded", "plain"):
                t0 = time.perf_counter()
                if kind == "plain":
                    for _ in range(steps):
                        sim.step()
                    plain.append(time.perf_counter() - t0)
                else:
                    for _ in range(steps):
                        recorder.offer(sim.step(), scenario)
                    recorded_stepping.append(time.perf_counter() - t0)
                    assert recorder.sync(120)
                    recorded.append(time.perf_counter() - t0)
        t_close = time.perf_counter()
        (path,) = recorder.close()
        close_s = time.perf_counter() - t_close
        size = folder_size(path)
    finally:
        shutil.rmtree(root, ignore_errors=True)
    ratios = [p / q for p, q in zip(plain, recorded)]  # throughput with recording / without, per round pair
    stepping_ratios = [p / q for p, q in zip(plain, recorded_stepping)]  # the same, the sync's wait left out
    snapshots = steps * rounds
    return {
        "what": "cost",
        "vehicles": vehicles,
        "model": model,
        "snapshot_hz": scenario.physics.snapshot_hz,
        "rounds": rounds,
        "sim_seconds_per_round": steps * sim.snapshot_period_s,
        "plain_rtf_median": statistics.median(steps * sim.snapshot_period_s / t for t in plain),
        "recorded_rtf_median": statistics.median(steps * sim.snapshot_period_s / t for t in recorded),
        "throughput_ratio_recorded_to_plain": quartiles(ratios),
        "cost_percent_median": 100.0 * (1.0 - statistics.median(ratios)),
        "stepping_ratio_recorded_to_plain": quartiles(stepping_ratios),
        "sync_wait_s": quartiles([r - s for r, s in zip(recorded, recorded_stepping)]),
        "writer_cpu_s": recorder.writer_cpu_s,
        "writer_cpu_s_per_recorded_wall_s": recorder.writer_cpu_s / sum(recorded),
        "flush_s": quartiles(list(recorder.flush_s_recent)),
        "flush_s_max": max(recorder.flush_s_recent),
        "snapshots_recorded": snapshots,
        "bytes_on_disk": size,
        "bytes_per_snapshot": size / (snapshots + 1),
        "final_merge_s": close_s,
        "load_before": load0,
        "load_after": load(),
    }


def tlog_cost(vehicles: int, rounds: int, seconds: float, model: str) -> dict:
    from imflysim.mavlink import MavlinkService

    scenario = bench_scenario(vehicles, model)
    sim = Simulation(scenario)
    port_offset = free_port_offset(vehicles)
    listener = GcsListener(vehicles, port_offset)
    root = Path(tempfile.mkdtemp(prefix="imflysim-bench-tlog-"))
    service = MavlinkService(sim, port_offset=port_offset).start()
    rows: dict[str, list[dict]] = {"off": [], "on": []}
    steps = max(1, int(round(seconds / sim.snapshot_period_s)))
    load0 = load()
    try:
        time.sleep(1.0)
        for r in range(rounds):
            for kind in ("off", "on") if r % 2 == 0 else ("on", "off"):
                folder = root / f"r{r}-{kind}"
                if kind == "on":
                    service.start_tlogs(folder, {i: n.node_id for i, n in enumerate(sim.nodes)})
                time.sleep(0.6)  # the switch reaches the streamer; its next report starts clean
                cpu0, scpu0 = service.cpu_s, service.streamer_cpu_s
                w0 = time.perf_counter()
                for _ in range(steps):
                    sim.step()
                wall = time.perf_counter() - w0
                time.sleep(0.6)  # the streamer reports its CPU every 0.5 s
                window = time.perf_counter() - w0
                if kind == "on":
                    service.stop_tlogs()
                    time.sleep(0.3)
                rows[kind].append(
                    {
                        "rtf": steps * sim.snapshot_period_s / wall,
                        "streamer_cpu_s_per_s": (service.streamer_cpu_s - scpu0) / window,
                        "io_cpu_s_per_s": (service.cpu_s - cpu0) / wall,
                        "tlog_bytes_per_s": (folder_size(folder) / window) if folder.exists() else 0.0,
                    }
                )
    finally:
        service.close()
        received = listener.stop()
        shutil.rmtree(root, ignore_errors=True)
    summary = {k: {m: statistics.median(row[m] for row in v) for m in v[0]} for k, v in rows.items()}
    return {
        "what": "tlog",
        "vehicles": vehicles,
        "model": model,
        "rounds": rounds,
        "sim_seconds_per_round": steps * sim.snapshot_period_s,
        "medians": summary,
        "rtf_ratio_on_to_off": quartiles([a["rtf"] / b["rtf"] for a, b in zip(rows["on"], rows["off"])]),
        "gcs_datagrams_received": received,
        "load_before": load0,
        "load_after": load(),
    }


def lay_end_to_end(source: Path, root: Path, minutes: float) -> tuple[Path, dict]:
    """Record ``source``'s flight again and again, frames and times shifted, until it lasts ``minutes``."""
    recorded = RecordedRun(source)
    frames_per_copy = int(recorded.frames[-1] - recorded.frames[0]) + int(recorded.frames[1] - recorded.frames[0])
    seconds_per_copy = float(recorded.times_s[-1] - recorded.times_s[0]) + recorded.snapshot_period_s
    copies = max(1, int(-(-minutes * 60.0 // seconds_per_copy)))
    recorder = Recorder(root)
    t0 = time.perf_counter()
    offered = 0
    for copy in range(copies):
        for snapshot in recorded:
            time_s = snapshot.time_s + copy * seconds_per_copy
            if time_s > minutes * 60.0 + 1e-9:
                break
            recorder.offer(
                dataclasses.replace(snapshot, frame=snapshot.frame + copy * frames_per_copy, time_s=time_s),
                recorded.scenario,
            )
            offered += 1
            while recorder.queued > 2000:  # as fast as the writer takes them, never past its queue's bound
                time.sleep(0.02)
    offer_s = time.perf_counter() - t0
    t1 = time.perf_counter()
    (path,) = recorder.close()
    return path, {
        "laid_from": str(source),
        "source_snapshots": len(recorded),
        "copies": copies,
        "snapshots_offered": offered,
        "record_s": offer_s,
        "close_and_merge_s": time.perf_counter() - t1,
        "writer_cpu_s": recorder.writer_cpu_s,
        "dropped_snapshots": recorder.dropped_snapshots,
    }


def export_bench(
    vehicles: int,
    minutes: float,
    repeats: int,
    model: str,
    keep: Path | None,
    from_run: Path | None = None,
    fly_seconds: float | None = None,
) -> dict:
    scenario = bench_scenario(vehicles, model)
    root = keep or Path(tempfile.mkdtemp(prefix="imflysim-bench-export-"))
    existing = sorted(p for p in root.glob("*") if (p / "run.json").is_file()) if keep else []
    load0 = load()
    record = {}
    if existing:
        path = existing[-1]
    elif fly_seconds is not None:  # fly a short flight, then lay it end to end
        flown_root = Path(tempfile.mkdtemp(prefix="imflysim-bench-export-flown-"))
        try:
            sim = Simulation(scenario)
            recorder = Recorder(flown_root)
            recorder.offer(sim.latest, scenario)
            t0 = time.perf_counter()
            while sim.time_s < fly_seconds - 1e-9:
                recorder.offer(sim.step(), scenario)
            (flown,) = recorder.close()
            fly_s = time.perf_counter() - t0
            path, record = lay_end_to_end(flown, root, minutes)
            record["fly_and_record_s"] = fly_s
        finally:
            shutil.rmtree(flown_root, ignore_errors=True)
    elif from_run is not None:
        path, record = lay_end_to_end(from_run, root, minutes)
    else:
        sim = Simulation(scenario)
        recorder = Recorder(root)
        recorder.offer(sim.latest, scenario)
        t0 = time.perf_counter()
        while sim.time_s < minutes * 60.0 - 1e-9:
            recorder.offer(sim.step(), scenario)
        fly_s = time.perf_counter() - t0
        t1 = time.perf_counter()
        (path,) = recorder.close()
        record = {
            "fly_and_record_s": fly_s,
            "close_and_merge_s": time.perf_counter() - t1,
            "writer_cpu_s": recorder.writer_cpu_s,
        }
    out = Path(tempfile.mkdtemp(prefix="imflysim-bench-export-out-"))
    times: dict[str, list[float]] = {"parquet": [], "csv": [], "hdf5": [], "ulog": []}
    cpu_times: dict[str, list[float]] = {k: [] for k in times}
    """Process CPU seconds of each export (on a loaded machine, what a core of its own would take in wall time)."""
    sizes = {}
    try:
        for r in range(repeats):
            names = list(times)
            for fmt in names[r % len(names) :] + names[: r % len(names)]:
                target = out / fmt
                t0, c0 = time.perf_counter(), time.process_time()
                export_run(path, target, fmt, overwrite=True)
                times[fmt].append(time.perf_counter() - t0)
                cpu_times[fmt].append(time.process_time() - c0)
                sizes[fmt] = folder_size(target)
        t0 = time.perf_counter()
        export_run(
            path, out / "subset", "parquet", nodes=["v-1*"], fields=["lat_deg", "lon_deg", "alt_amsl_m"], overwrite=True
        )
        subset_s = time.perf_counter() - t0
        snapshots, run_bytes = read_manifest(path).snapshots, folder_size(path)  # before a temporary run goes
    finally:
        shutil.rmtree(out, ignore_errors=True)
        if keep is None:
            shutil.rmtree(root, ignore_errors=True)
    return {
        "what": "export",
        "vehicles": vehicles,
        "model": model,
        "simulated_minutes": minutes,
        "snapshots": snapshots,
        **record,
        "run_bytes": run_bytes,
        "export_s": {k: quartiles(v) for k, v in times.items()},
        "export_cpu_s": {k: quartiles(v) for k, v in cpu_times.items()},
        "export_bytes": sizes,
        "subset_parquet_s": subset_s,
        "load_before": load0,
        "load_after": load(),
    }


def export_once(run_dir: Path, fmt: str, out: Path) -> dict:
    """One export of ``run_dir`` in ``fmt`` to ``out`` (replaced), timed: wall and process CPU seconds."""
    shutil.rmtree(out, ignore_errors=True)
    t0, c0 = time.perf_counter(), time.process_time()
    export_run(run_dir, out, fmt, overwrite=True)
    return {"wall_s": time.perf_counter() - t0, "cpu_s": time.process_time() - c0, "bytes": folder_size(out)}


def compare_export(run_dir: Path, baseline: Path, formats: list[str], repeats: int) -> dict:
    """Each format exported by this tree's code and by ``baseline`` (another commit's ``backend/`` folder, e.g.
    from ``git archive``), each in a fresh process, alternating within every repeat (the order rotating);
    reported: per format the medians and the median of the per-repeat CPU ratios baseline / this."""
    here = Path(__file__).resolve().parents[1] / "backend"
    out_root = Path(tempfile.mkdtemp(prefix="imflysim-bench-export-cmp-"))
    runs: dict[str, dict[str, list[dict]]] = {f: {"this": [], "baseline": []} for f in formats}
    load0 = load()
    try:
        for r in range(repeats):
            for fmt in formats:
                order = [("this", here), ("baseline", baseline)]
                for which, tree in order if r % 2 == 0 else order[::-1]:
                    env = {**os.environ, "PYTHONPATH": str(tree)}
                    cmd = [sys.executable, __file__, "export-once", str(run_dir), "--format", fmt]
                    cmd += ["--out", str(out_root / f"{fmt}-{which}")]
                    got = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True)
                    runs[fmt][which].append(json.loads(got.stdout))
    finally:
        shutil.rmtree(out_root, ignore_errors=True)
    report: dict = {"what": "export-compare", "run": str(run_dir), "baseline": str(baseline), "repeats": repeats}
    for fmt, by in runs.items():
        report[fmt] = {
            which: {m: quartiles([row[m] for row in rows]) for m in ("wall_s", "cpu_s")} | {"bytes": rows[-1]["bytes"]}
            for which, rows in by.items()
        }
        ratios = [b["cpu_s"] / t["cpu_s"] for b, t in zip(by["baseline"], by["this"])]
        report[fmt]["cpu_ratio_baseline_to_this"] = quartiles(ratios)
    report["snapshots"] = read_manifest(run_dir).snapshots
    report["load_before"], report["load_after"] = load0, load()
    return report


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("what", choices=["cost", "tlog", "export", "export-compare", "export-once"])
    p.add_argument("run_dir", nargs="?", type=Path, help="export-compare, export-once: the run folder")
    p.add_argument("--baseline", type=Path, help="export-compare: another commit's backend/ folder")
    p.add_argument("--formats", nargs="+", default=["csv", "hdf5"], help="export-compare: the formats")
    p.add_argument("--format", default="csv", help="export-once: the format")
    p.add_argument("--out", type=Path, help="export-once: the output folder")
    p.add_argument("--vehicles", type=int, default=100)
    p.add_argument("--model", default="imfly_fw")
    p.add_argument("--rounds", type=int, default=None)
    p.add_argument("--seconds", type=float, default=None, help="simulated seconds (cost: in all; tlog: per round)")
    p.add_argument("--minutes", type=float, default=10.0)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--keep", type=Path, help="export: record the run here (and reuse one found there)")
    p.add_argument("--from-run", type=Path, help="export: lay this recorded flight end to end instead of flying")
    p.add_argument(
        "--fly-seconds", type=float, help="export: fly this many simulated seconds, then lay that flight end to end"
    )
    args = p.parse_args()
    if args.what == "export-once":
        json.dump(export_once(args.run_dir, args.format, args.out), sys.stdout)
        return
    if args.what == "export-compare":
        if args.run_dir is None or args.baseline is None:
            p.error("export-compare needs RUN_DIR and --baseline BACKEND_DIR")
        report = compare_export(args.run_dir, args.baseline, args.formats, args.repeats)
    elif args.what == "cost":
        report = cost(args.vehicles, args.rounds or 10, args.seconds or 60.0, args.model)
    elif args.what == "tlog":
        report = tlog_cost(args.vehicles, args.rounds or 6, args.seconds or 8.0, args.model)
    else:
        report = export_bench(
            args.vehicles, args.minutes, args.repeats, args.model, args.keep, args.from_run, args.fly_seconds
        )
    json.dump(report, sys.stdout, indent=2)
    print()


if __name__ == "__main__":
    main()
