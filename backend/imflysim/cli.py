"""The ``imflysim`` command line: ``serve``, ``run`` (headless), ``replay``, ``export``, ``bench`` and ``validate``.

Exit codes: 0 success, 2 bad input (scenario, arguments, a corrupted flight log), 1
anything else (``validate``: a replay diverged). A bad scenario prints
``file: field.path: problem`` lines on stderr.
"""

from __future__ import annotations

import argparse
import json
import logging
import signal
import sys
import time
from pathlib import Path

from imflysim import __version__
from imflysim.errors import IMFlySimError, ScenarioError

EXIT_BAD_INPUT = 2
DEFAULT_RECORD_DIR = Path("recordings")


def _speed(text: str) -> float | None:
    if text in ("max", "inf", "fast"):
        return None
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"speed must be a number or 'max', not {text!r}") from None
    if not 0.01 <= value <= 1000:
        raise argparse.ArgumentTypeError("speed must be within 0.01..1000 or 'max'")
    return value


def _positive_mb(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"a size in MB must be a number, not {text!r}") from None
    if not (value > 0 and value < 1e7):
        raise argparse.ArgumentTypeError(f"a size in MB must be positive, got {text!r}")
    return value


def _workers(text: str) -> int:
    from imflysim.bench_workers import resolve_workers

    try:
        return resolve_workers(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _add_hosting(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--workers",
        type=_workers,
        default=None,
        metavar="N|auto",
        help="run the shards in N worker processes (auto: one per core; default 1: in this process)",
    )
    parser.add_argument(
        "--in-process-shards",
        type=int,
        default=None,
        metavar="K",
        help="with --workers N: K of the N shards stay in this process, which steps them while the workers fly",
    )
    parser.add_argument(
        "--ray",
        metavar="ADDRESS|auto",
        default=None,
        help="run the shards as Ray actors on the cluster at ADDRESS (auto: a local Ray instance); needs ray",
    )


def _hosting(args) -> dict:
    """The Simulation keywords of ``--workers`` / ``--ray`` (``host_kind`` ``ray`` when ``--ray`` is given)."""
    out: dict = {}
    workers = getattr(args, "workers", None)
    if workers is not None:
        out["workers"] = workers
    if getattr(args, "in_process_shards", None) is not None:
        out["in_process_shards"] = args.in_process_shards
    if getattr(args, "ray", None):
        import os

        os.environ["IMFLYSIM_RAY_ADDRESS"] = args.ray  # the ray host kind reads it (docs/architecture.md)
        out["host_kind"] = "ray"
        out.setdefault("workers", 2)
    return out


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="imflysim", description="IMFlySim: a simulation platform for UAV swarms.")
    p.add_argument("--version", action="version", version=f"imflysim {__version__}")
    sub = p.add_subparsers(dest="command", required=True)

    s = sub.add_parser("serve", help="start the server (REST API, stream, referee, console)")
    s.add_argument("scenario", nargs="?", type=Path, help="scenario YAML (default: scenarios/default.yaml)")
    s.add_argument("--host", help="bind address (default 127.0.0.1)")
    s.add_argument("--port", type=int, help="HTTP port (default 8000)")
    s.add_argument("--referee-port", type=int, help="viser's own port (default 8080; 0 disables the referee)")
    s.add_argument("--start", action="store_true", help="start the simulation at once")
    s.add_argument(
        "--record",
        nargs="?",
        type=Path,
        const=DEFAULT_RECORD_DIR,
        metavar="DIR",
        help=f"record every run into a run folder under DIR (default {DEFAULT_RECORD_DIR}/; docs/recording.md)",
    )
    s.add_argument("--log-level", default="info")
    _add_hosting(s)

    r = sub.add_parser("run", help="fly a scenario headless, recorded into a run folder")
    r.add_argument("scenario", type=Path)
    r.add_argument("--duration", type=float, required=True, help="simulated seconds")
    r.add_argument("--speed", type=_speed, default=None, help="real-time multiplier or 'max' (default max)")
    r.add_argument(
        "--record",
        type=Path,
        default=DEFAULT_RECORD_DIR,
        metavar="DIR",
        help=f"where the run folder goes (default {DEFAULT_RECORD_DIR}/)",
    )
    r.add_argument("--no-record", action="store_true", help="record nothing")
    r.add_argument("--quiet", action="store_true", help="no progress bar")
    _add_hosting(r)

    p_replay = sub.add_parser("replay", help="serve a recorded run to the referee, REST and the stream as if live")
    p_replay.add_argument("run_dir", type=Path, metavar="RUN_DIR")
    p_replay.add_argument("--host", help="bind address (default 127.0.0.1)")
    p_replay.add_argument("--port", type=int, help="HTTP port (default 8000)")
    p_replay.add_argument("--referee-port", type=int, help="viser's own port (default 8080; 0 disables the referee)")
    p_replay.add_argument("--speed", type=_speed, default=1.0, help="playback speed: a multiplier or 'max' (default 1)")
    p_replay.add_argument("--start", action="store_true", help="start playing at once")
    p_replay.add_argument(
        "--cache-mb",
        type=_positive_mb,
        default=None,
        help="memory the recording's blocks read into memory may hold (default 512; at least two blocks are kept)",
    )
    p_replay.add_argument("--log-level", default="info")

    e = sub.add_parser(
        "export",
        help="write a recorded run as a dataset (Parquet, CSV, HDF5), PX4 ULogs, or camera frames with labels "
        "(COCO, YOLO)",
    )
    e.add_argument("run_dir", type=Path, metavar="RUN_DIR")
    e.add_argument("--format", choices=["parquet", "csv", "hdf5", "ulog", "coco", "yolo"], default="parquet")
    e.add_argument("--kind", choices=["eo", "ir"], default="eo", help="coco/yolo: which camera (default eo)")
    e.add_argument(
        "--every-s", type=float, default=1.0, help="coco/yolo: a frame every this many simulated seconds (default 1)"
    )
    e.add_argument("--radiometric", action="store_true", help="coco/yolo, ir: the 16-bit temperatures beside each")
    e.add_argument("--nodes", nargs="+", metavar="NODE", help="node ids or shell patterns (default: every node)")
    e.add_argument("--fields", nargs="+", metavar="FIELD", help="columns to keep (default: all)")
    e.add_argument("--out", type=Path, help="output directory (default ./<run>-<format>/)")
    e.add_argument("--overwrite", action="store_true", help="replace files that exist")
    e.add_argument("--quiet", action="store_true", help="no progress bar")

    b = sub.add_parser(
        "bench",
        help="benchmark the core against bare JSBSim stepping, or (--api-load) the API server under load (JSON)",
    )
    b.add_argument("--vehicles", type=int, default=None, help="default 14 (100 with --api-load)")
    b.add_argument("--model", default="imfly_fw")
    b.add_argument(
        "--seconds",
        type=float,
        default=None,
        help="simulated seconds per variant, split over the rounds (default 10); with --api-load the "
        "load window in wall seconds (default 20)",
    )
    b.add_argument(
        "--rounds",
        "--repeats",
        dest="rounds",
        type=int,
        default=12,
        help="alternating rounds (the ratio is the median of the per-round ratios)",
    )
    b.add_argument("--rate", type=float, default=120.0, help="physics rate, Hz")
    b.add_argument(
        "--no-autopilot",
        action="store_true",
        help="the simulation core alone: nodes without autopilots (bare JSBSim + snapshots)",
    )
    b.add_argument(
        "--telemetry",
        action="store_true",
        help="also run with every node streaming MAVLink telemetry to a listening GCS",
    )
    b.add_argument(
        "--signing",
        action="store_true",
        help="with --telemetry: also stream it signed (MAVLink 2 signing), alternating with unsigned",
    )
    b.add_argument(
        "--sensors",
        action="store_true",
        help="every node runs its sensor models and flies on the EKF (default: truth, no sensors)",
    )
    b.add_argument(
        "--port-offset",
        type=int,
        default=None,
        help="with --telemetry: the MAVLink port offset of the nodes and the listening GCS (default 2000)",
    )
    b.add_argument(
        "--api-load",
        action="store_true",
        help="the API server under load, the simulation flying at 1x in the same run (docs/benchmarks.md)",
    )
    _add_hosting(b)
    b.add_argument("--ws-clients", type=int, default=100, help="--api-load: stream clients at the full rate")
    b.add_argument("--rest-rps", type=float, default=200.0, help="--api-load: GET /api/nodes a second, open loop")
    b.add_argument("--churn-clients", type=int, default=1000, help="--api-load: clients per connect/leave round")
    b.add_argument("--churn-rounds", type=int, default=3)
    b.add_argument(
        "--slow-seconds", type=float, default=30.0, help="--api-load: how long the reading-nothing client sits there"
    )
    b.add_argument("--open", action="store_true", help="--api-load: no tokens (default: admin and camp tokens)")

    v = sub.add_parser("validate", help="replay real flights and compare (docs/validation.md)")
    v.add_argument(
        "target",
        choices=["alfa", "nanobench"],
        help="alfa: fixed wing (Carbon Z T-28); nanobench: multirotor (Crazyflie 2.1)",
    )
    v.add_argument(
        "--segment",
        default="all",
        help="alfa: test (held out), tune, glide or all; nanobench: "
        "B3_figure8_fast_rep1 (reported), B2_circle_slow_rep1 (tuning) or all (default all)",
    )
    v.add_argument("--out", type=Path, help="report directory (default validation-report/TARGET)")
    v.add_argument("--data", type=Path, help="directory of the flight's CSV files (default: the vendored copies)")
    v.add_argument("--tune", action="store_true", help="run the tuning on the tuning data and print its result")
    v.add_argument("--quiet", action="store_true", help="no progress bar")
    return p


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        commands = {
            "serve": _serve,
            "run": _run,
            "replay": _replay,
            "export": _export,
            "bench": _bench,
            "validate": _validate,
        }
        return commands[args.command](args)
    except ScenarioError as exc:
        print(f"error: invalid scenario\n{exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except IMFlySimError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        return 130


def _exit_on_sigterm(signum, frame) -> None:
    raise SystemExit(0)


def _serve(args) -> int:
    from imflysim.api.auth import check_bind
    from imflysim.runtime import Runtime
    from imflysim.settings import Settings
    from imflysim.sim.scenarios import load_scenario

    overrides = {
        k: v
        for k, v in {
            "scenario": args.scenario,
            "host": args.host,
            "port": args.port,
            "referee_port": args.referee_port,
            "record_dir": args.record,
        }.items()
        if v is not None
    }
    if args.start:
        overrides["autostart"] = True
    overrides.update(_hosting(args))
    settings = Settings(**overrides)
    scenario = load_scenario(settings.scenario, settings.aircraft_dir)
    check_bind(settings, scenario)  # nothing open on a network address (docs/api.md)
    what = f"scenario {settings.scenario}" + (f", recording into {settings.record_dir}/" if settings.record_dir else "")
    return _serve_runtime(args, settings, lambda: Runtime(settings, scenario), what)


def _serve_runtime(args, settings, make_runtime, what: str) -> int:
    """Build the runtime (a bad scenario or a taken port is one clear error, exit 2), serve it until stopped,
    close it: the CLI owns it."""
    import uvicorn

    from imflysim.api.app import create_app, server_config

    if settings.referee_port:
        from imflysim.referee import RefereePortInUse, check_port_free

        try:  # fail with one clear line rather than a start-up traceback
            check_port_free(settings.referee_host, settings.referee_port)
        except RefereePortInUse as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 1
    logging.basicConfig(level=args.log_level.upper(), format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    runtime = make_runtime()
    # uvicorn shuts down on SIGTERM, then raises the signal again; with the default
    # handler that would end the process before the runtime is closed (docker stop).
    signal.signal(signal.SIGTERM, _exit_on_sigterm)
    try:
        app = create_app(settings, runtime)
        print(f"IMFlySim {__version__}: http://{settings.host}:{settings.port}/  ({what})", flush=True)
        uvicorn.Server(server_config(app, settings, log_level=args.log_level)).run()
    finally:
        runtime.close()
    return 0


def _replay(args) -> int:
    from imflysim.api.auth import check_bind
    from imflysim.recording.replay import RecordedRun
    from imflysim.runtime import Runtime
    from imflysim.settings import Settings

    budget = {} if args.cache_mb is None else {"cache_budget_bytes": int(args.cache_mb * 2**20)}
    recorded = RecordedRun(args.run_dir, **budget)  # a missing or damaged run folder: one clear error (exit 2)
    overrides = {
        k: v
        for k, v in {"host": args.host, "port": args.port, "referee_port": args.referee_port}.items()
        if v is not None
    }
    settings = Settings(**overrides, mavlink=False, autostart=False)
    check_bind(settings, recorded.scenario)

    def make_runtime():
        runtime = Runtime(settings, speed=args.speed, replay=recorded)
        if args.start:
            runtime.start(source="cli")
        return runtime

    first, last = recorded.span_s()
    return _serve_runtime(
        args,
        settings,
        make_runtime,
        f"replaying {args.run_dir}: {recorded.manifest.scenario}, {len(recorded.nodes)} nodes, "
        f"{first:.1f}–{last:.1f} s",
    )


def _export(args) -> int:
    from imflysim.recording.export import export_run

    if args.format in ("coco", "yolo"):
        return _export_frames(args)
    out = args.out or Path(f"{args.run_dir.resolve().name}-{args.format}")
    paths = export_run(
        args.run_dir,
        out,
        args.format,
        nodes=args.nodes,
        fields=args.fields,
        progress=not args.quiet,
        overwrite=args.overwrite,
    )
    print(f"wrote {len(paths)} file{'s' if len(paths) != 1 else ''} to {out}/")
    return 0


def _export_frames(args) -> int:
    from imflysim.camera.dataset import export_recorded_frames

    if args.fields:
        print("error: --fields chooses table columns; a coco/yolo export writes camera frames", file=sys.stderr)
        return EXIT_BAD_INPUT
    out = args.out or Path(f"{args.run_dir.resolve().name}-{args.format}-{args.kind}")
    summary = export_recorded_frames(
        args.run_dir,
        out,
        args.format,
        args.kind,
        nodes=args.nodes,
        every_s=args.every_s,
        radiometric=args.radiometric,
        overwrite=args.overwrite,
        progress=not args.quiet,
    )
    print(
        f"wrote {summary.images} {args.kind} frames of {len(summary.nodes)} node(s) with {summary.annotations} "
        f"labels ({args.format}) to {out}/"
    )
    return 0


def _run(args) -> int:
    from imflysim.sim.hosting import HostError
    from imflysim.sim.scenarios import load_scenario
    from imflysim.sim.simulation import Simulation

    if args.duration <= 0:
        print("error: --duration must be positive", file=sys.stderr)
        return EXIT_BAD_INPUT
    scenario = load_scenario(args.scenario)
    t_build = time.perf_counter()
    try:
        sim = Simulation(scenario, **_hosting(args))
    except HostError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    build_s = time.perf_counter() - t_build
    try:
        return _fly(args, scenario, sim, build_s)
    finally:
        sim.close()


def _fly(args, scenario, sim, build_s: float) -> int:
    from imflysim.recording.events import EventKind
    from imflysim.recording.recorder import Recorder
    from imflysim.sim.swarm import run_summary

    recorder = None if args.no_record else Recorder(args.record)
    if recorder is not None:
        recorder.offer(sim.latest, scenario)
        recorder.record(EventKind.RUN, "start", source="cli", detail={"duration_s": args.duration, "speed": args.speed})
    steps = int(round(args.duration / sim.snapshot_period_s))
    progress = None
    if not args.quiet:
        from tqdm import tqdm

        progress = tqdm(
            total=round(steps * sim.snapshot_period_s, 3),
            unit="sim s",
            file=sys.stderr,
            bar_format="{l_bar}{bar}| {n:.1f}/{total:.1f} sim s [{elapsed}<{remaining}]",
        )
    t0 = time.perf_counter()
    for _ in range(steps):
        snap = sim.step()
        if recorder is not None:
            recorder.offer(snap, scenario)
        if args.speed is not None:
            ahead = t0 + snap.time_s / args.speed - time.perf_counter()
            if ahead > 0:
                time.sleep(ahead)
        if progress:
            progress.update(sim.snapshot_period_s)
    wall = time.perf_counter() - t0
    if progress:
        progress.close()
    snap = sim.latest
    print(f"scenario {scenario.name}: {len(snap.nodes)} nodes, built in {build_s:.2f} s")
    print(
        f"sim time {snap.time_s:.2f} s, wall time {wall:.2f} s, "
        f"real-time factor {snap.time_s / wall if wall else float('inf'):.1f}"
    )
    print(f"{'node':<18}{'model':<12}{'camp':<8}{'status':<9}{'alt AGL m':>10}{'airspd m/s':>11}{'hdg deg':>9}")
    for info in snap.nodes:
        st = snap.node_state(info.index)
        print(
            f"{info.node_id:<18}{info.model:<12}{info.camp:<8}{st['status']:<9}{st['alt_agl_m']:>10.1f}"
            f"{st['airspeed_mps']:>11.1f}{round(st['heading_deg']) % 360:>9d}"
            + (f"  {st['crash_reason']}" if st["crash_reason"] else "")
        )
    for line in run_summary(sim.swarm, snap.time_s):
        print(line)
    if recorder is not None:
        runs = recorder.close()
        if recorder.error:
            print(f"error: recording failed: {recorder.error}", file=sys.stderr)
            return 1
        for path in runs:
            print(f"recorded {path}/ (imflysim replay {path}, imflysim export {path})")
    return 0


def _bench(args) -> int:
    if args.api_load:
        return _bench_api(args)
    from imflysim.bench import TELEMETRY_PORT_OFFSET, run_bench

    args.vehicles = 14 if args.vehicles is None else args.vehicles
    args.seconds = 10.0 if args.seconds is None else args.seconds
    if args.vehicles < 1 or args.seconds <= 0 or args.rounds < 1:
        print("error: --vehicles, --seconds and --rounds must be positive", file=sys.stderr)
        return EXIT_BAD_INPUT
    if (args.telemetry or args.sensors) and args.no_autopilot:
        print("error: --telemetry and --sensors need the autopilot (drop --no-autopilot)", file=sys.stderr)
        return EXIT_BAD_INPUT
    if args.signing and not args.telemetry:
        print("error: --signing compares signed and unsigned telemetry: add --telemetry", file=sys.stderr)
        return EXIT_BAD_INPUT
    hosting = _hosting(args)
    if hosting:
        if args.signing or args.no_autopilot:
            print("error: --workers/--ray bench the autopilots (drop --signing and --no-autopilot)", file=sys.stderr)
            return EXIT_BAD_INPUT
        from imflysim.bench_workers import run_workers_bench

        report = run_workers_bench(
            args.vehicles,
            [f"{hosting.get('workers', 1)}:{hosting.get('in_process_shards', 0)}"],
            args.seconds,
            args.rounds,
            args.model,
            args.rate,
            telemetry=args.telemetry,
            sensors=args.sensors,
            port_offset=args.port_offset,
            host_kind=hosting.get("host_kind"),
        )
        print(json.dumps(report, indent=2))
        return 0
    report = run_bench(
        args.vehicles,
        args.model,
        args.seconds,
        args.rounds,
        args.rate,
        telemetry=args.telemetry,
        autopilot=not args.no_autopilot,
        signing=args.signing,
        sensors=args.sensors,
        port_offset=TELEMETRY_PORT_OFFSET if args.port_offset is None else args.port_offset,
    )
    print(json.dumps(report, indent=2))
    return 0


def _bench_api(args) -> int:
    from imflysim.bench_load import run_load_bench, targets

    vehicles = 100 if args.vehicles is None else args.vehicles
    seconds = 20.0 if args.seconds is None else args.seconds
    if (
        min(vehicles, args.ws_clients, args.churn_clients, args.churn_rounds) < 1
        or args.rest_rps <= 0
        or seconds <= 0
        or args.slow_seconds <= 0
    ):
        print(
            "error: --vehicles, --ws-clients, --rest-rps, --churn-clients, --churn-rounds, --seconds and "
            "--slow-seconds must be positive",
            file=sys.stderr,
        )
        return EXIT_BAD_INPUT
    hosting = _hosting(args)
    if hosting.get("host_kind"):
        print("error: --api-load hosts its shards in worker processes (--workers N), not on Ray", file=sys.stderr)
        return EXIT_BAD_INPUT
    report = run_load_bench(
        vehicles,
        args.ws_clients,
        args.rest_rps,
        seconds=seconds,
        slow_seconds=args.slow_seconds,
        churn_clients=args.churn_clients,
        churn_rounds=args.churn_rounds,
        auth=not args.open,
        workers=hosting.get("workers", 1),  # as `imflysim serve --workers N` hosts them
        in_process_shards=hosting.get("in_process_shards", 0),
    )
    report["targets"] = {name: {"value": value, "met": met} for name, (value, met) in targets(report).items()}
    print(json.dumps(report, indent=2))
    return 0


def _validate(args) -> int:
    from imflysim.validation.tool import Target, segment_choices, tune, validate

    target = Target(args.target)
    if args.segment not in segment_choices(target):
        print(
            f"error: --segment for {target.value} must be one of {', '.join(segment_choices(target))}, "
            f"not {args.segment!r}",
            file=sys.stderr,
        )
        return EXIT_BAD_INPUT
    if args.tune:
        return tune(target, args.data)
    bars = []

    def progress_factory(total_s: float, label: str):
        if args.quiet:
            return None
        from tqdm import tqdm

        bar = tqdm(
            total=round(total_s, 1),
            unit="sim s",
            file=sys.stderr,
            desc=label,
            bar_format="{desc}: {l_bar}{bar}| {n:.1f}/{total:.1f} sim s [{elapsed}<{remaining}]",
        )
        bars.append(bar)
        return bar.update

    shown = sys.argv[2:] if len(sys.argv) > 2 else [target.value]
    command = "imflysim validate " + " ".join(shown)
    try:
        return validate(target, args.segment, args.out, args.data, progress_factory=progress_factory, command=command)
    finally:
        for bar in bars:
            bar.close()


if __name__ == "__main__":
    sys.exit(main())
