"""Benchmark: server-side cost of one referee frame, and the bytes it sends.

For 14, 100 and 1,000 vehicles (half fixed wings, half quadrotors, two camps) this
builds a real simulation — ``--models stock``: c172x and F450, no autopilot, so no
MAVLink endpoints; ``--models imfly``: imfly_fw (flying a patrol mission) and imfly_quad
with their autopilots and a MAVLink endpoint each, so the node table, HUD, labels,
mission and home layers have autopilot and link state to show — records snapshots by stepping it, then feeds
them to a :class:`RefereeService` at 20 Hz — the referee's own rate — while a
browser-like websocket client (a separate process, so its CPU is not counted)
is connected and counts the bytes viser sends. Reported per frame:

* ``update_ms``: wall time of ``RefereeService.frame(snapshot)`` (scene + layers +
  panel), median and mean over the run; ``update_cpu_ms``: its thread CPU time;
* ``process_cpu_ms``: the whole server process's CPU per frame (adds viser's
  serialisation and websocket send on its event-loop thread);
* ``bytes``: websocket bytes received by the client per frame;
* ``labels_shown``: labels the declutter kept for the client's camera (the client reports the
  referee's overview camera, as a browser does, so labels and the automatic size boost run);
* ``mavlink_cpu_ms_per_frame`` (imfly): CPU of the MAVLink I/O thread in the same
  window (it streams telemetry for every node; included in ``process_cpu_ms``).

The snapshot's derived columns (ENU positions, quaternions) are computed inside the
frame — the referee pays for them when it is the first reader.

``rtf_at_max_speed``: the simulation's achieved real-time factor at speed "max",
without and with the referee (and a connected client) running — the referee's
thread shares the GIL with the simulation thread.

Run: ``.venv/bin/python bench/referee_frame.py [--frames 200] [--sizes 14 100 1000]``;
prints JSON. ``--baseline OLD/backend [--rounds 2]`` measures this tree and another commit's code (a
``git archive`` of it) in fresh processes, alternating, and reports both (frame wall and CPU, median and p95).
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import statistics
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import viser

from imflysim.referee import RefereeService
from imflysim.runtime import Runtime
from imflysim.settings import Settings
from imflysim.sim.scenarios import validate_scenario

RATE_HZ = 20.0

CLIENT = textwrap.dedent(
    """
    import asyncio, json, sys, msgspec, websockets
    async def main(url, protocol, camera):
        total = 0
        async with websockets.connect(url, subprotocols=[protocol], max_size=None, compression=None) as ws:
            # Report a camera as a browser does, so labels and the automatic vehicle size work.
            await ws.send(msgspec.msgpack.encode(dict(type="ViewerCameraMessage", **json.loads(camera))))
            async def count():
                nonlocal total
                async for m in ws:
                    total += len(m)
            task = asyncio.create_task(count())
            loop = asyncio.get_running_loop()
            print("connected", flush=True)
            while True:
                line = await loop.run_in_executor(None, sys.stdin.readline)
                if not line or line.strip() == "quit":
                    break
                await asyncio.sleep(0.3)  # let in-flight frames arrive
                print(total, flush=True)
            task.cancel()
    asyncio.run(main(sys.argv[1], sys.argv[2], sys.argv[3]))
    """
)


def _wxyz(rotation) -> list[float]:
    """Quaternion (w, x, y, z) of a rotation matrix."""
    import numpy as np

    m = np.asarray(rotation, float)
    w = np.sqrt(max(0.0, 1.0 + m[0, 0] + m[1, 1] + m[2, 2])) / 2
    x = np.copysign(np.sqrt(max(0.0, 1.0 + m[0, 0] - m[1, 1] - m[2, 2])) / 2, m[2, 1] - m[1, 2])
    y = np.copysign(np.sqrt(max(0.0, 1.0 - m[0, 0] + m[1, 1] - m[2, 2])) / 2, m[0, 2] - m[2, 0])
    z = np.copysign(np.sqrt(max(0.0, 1.0 - m[0, 0] - m[1, 1] + m[2, 2])) / 2, m[1, 0] - m[0, 1])
    return [float(w), float(x), float(y), float(z)]


def camera_message(referee) -> str:
    """The referee's overview camera as a browser would report it (JSON for the client)."""
    from imflysim.referee import camera as cam

    initial = referee.server.initial_camera
    view = cam.CameraView.looking(initial.position, initial.look_at, float(initial.fov))
    return json.dumps(
        dict(
            wxyz=_wxyz(view.rotation),
            position=[float(v) for v in view.position],
            fov=view.fov_y_rad,
            near=float(initial.near),
            far=float(initial.far),
            image_height=view.height_px,
            image_width=view.width_px,
            look_at=[float(v) for v in initial.look_at],
            up_direction=[0.0, 0.0, 1.0],
        )
    )


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


MODELS = {"stock": ("c172x", "F450"), "imfly": ("imfly_fw", "imfly_quad")}
PATROL = {
    "items": [
        {"command": "waypoint", "north_m": 0, "east_m": 0, "alt_m": 300},  # the grid's centre:
        {"command": "waypoint", "north_m": 1500, "east_m": 0, "alt_m": 300},  # within MIS_DIST_1WP
        {"command": "waypoint", "north_m": 1500, "east_m": 1500, "alt_m": 300},  # (900 m) of
        {"command": "waypoint", "north_m": 0, "east_m": 1500, "alt_m": 300},  # every wing
        {"command": "jump", "to": 0, "repeat": -1},
    ]
}


def scenario(n: int, models: str = "stock") -> dict:
    half = n // 2
    wing_model, quad_model = MODELS[models]
    wing = {
        "name": "wing",
        "count": half,
        "model": wing_model,
        "camp": "red",
        "altitude_m": 300,
        "layout": {"type": "grid", "spacing_m": 50},
    }
    if models == "imfly":
        wing["mission"] = PATROL
    return {
        "name": f"bench-{n}",
        "origin": {"lat_deg": 47.0, "lon_deg": 8.0, "alt_m": 400.0},
        "physics": {"rate_hz": 120, "snapshot_hz": 20},
        "camps": [{"name": "red", "color": "#e03c31"}, {"name": "blue", "color": "#2f6fdf"}],
        "groups": [
            wing,
            {
                "name": "quad",
                "count": n - half,
                "model": quad_model,
                "camp": "blue",
                "altitude_m": 60,
                "layout": {"type": "grid", "spacing_m": 10, "center": {"north_m": -3000}},
            },
        ],
    }


def _runtime(n: int, models: str, mavlink_offset: int) -> Runtime:
    """The bench's runtime; with autopilots, retried on other port blocks until MAVLink
    is up (parallel test runs bind blocks of their own)."""
    for k in range(6):
        settings = Settings(referee_port=0, mavlink_port_offset=mavlink_offset + 250 * k)
        runtime = Runtime(settings, validate_scenario(scenario(n, models)), speed=None)
        if models == "stock" or runtime.mavlink is not None:
            return runtime
        runtime.close()
    raise RuntimeError(f"no free MAVLink port block from offset {mavlink_offset}")


def bench_size(n: int, frames: int, models: str = "stock", mavlink_offset: int = 2500) -> dict:
    t0 = time.perf_counter()
    runtime = _runtime(n, models, mavlink_offset)
    build_s = time.perf_counter() - t0
    sim = runtime.runner.simulation
    snapshots = [sim.step() for _ in range(frames + 20)]
    # Fresh copies, so each frame pays for its own derived columns as in the live server.
    import dataclasses

    snapshots = [dataclasses.replace(s) for s in snapshots]
    port = free_port()
    referee = RefereeService(runtime, port=port, start_thread=False)
    client = subprocess.Popen(
        [
            sys.executable,
            "-c",
            CLIENT,
            f"ws://127.0.0.1:{port}",
            f"viser-v{viser.__version__}",
            camera_message(referee),
        ],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert client.stdout.readline().strip() == "connected"
        period = 1.0 / RATE_HZ
        for snap in snapshots[:20]:  # warm-up: initial scene, caches
            referee.frame(snap)
            time.sleep(period)
        client.stdin.write("?\n")
        client.stdin.flush()
        bytes0 = int(client.stdout.readline())
        wall, cpu = [], []
        m0 = runtime.mavlink.cpu_s if runtime.mavlink is not None else 0.0
        p0 = time.process_time()
        next_t = time.perf_counter()
        for snap in snapshots[20:]:
            w0, c0 = time.perf_counter(), time.thread_time()
            referee.frame(snap)
            wall.append((time.perf_counter() - w0) * 1e3)
            cpu.append((time.thread_time() - c0) * 1e3)
            next_t += period
            time.sleep(max(0.0, next_t - time.perf_counter()))
        client.stdin.write("?\n")
        client.stdin.flush()
        bytes1 = int(client.stdout.readline())
        process_cpu_ms = (time.process_time() - p0) * 1e3 / frames
        mavlink_cpu_ms = ((runtime.mavlink.cpu_s - m0) * 1e3 / frames) if runtime.mavlink is not None else None
        endpoints = sum(ep is not None for ep in runtime.mavlink.endpoints) if runtime.mavlink is not None else 0
        client.stdin.write("quit\n")
        client.stdin.flush()
    finally:
        client.wait(timeout=10)
        referee.close()
        runtime.close()
    wall_sorted = sorted(wall)
    return {
        "vehicles": n,
        "models": models,
        "mavlink_endpoints": endpoints,
        "frames": frames,
        "build_s": round(build_s, 2),
        "labels_shown": sum(h.visible for h in referee.layers["labels"].handles),
        "camera_reported": bool(referee.layers["labels"].view is not None),
        "update_ms_median": round(statistics.median(wall), 3),
        "update_ms_mean": round(statistics.fmean(wall), 3),
        "update_ms_p95": round(wall_sorted[int(0.95 * (len(wall) - 1))], 3),
        "update_cpu_ms_median": round(statistics.median(cpu), 3),
        "update_cpu_ms_p95": round(sorted(cpu)[int(0.95 * (len(cpu) - 1))], 3),
        "update_cpu_ms_max": round(max(cpu), 3),
        "process_cpu_ms_per_frame": round(process_cpu_ms, 3),
        "mavlink_cpu_ms_per_frame": None if mavlink_cpu_ms is None else round(mavlink_cpu_ms, 3),
        "bytes_per_frame": round((bytes1 - bytes0) / frames),
    }


def rtf_impact(
    n: int, seconds: float = 4.0, repeats: int = 3, speed: float | None = None, models: str = "imfly"
) -> dict:
    """Achieved real-time factor without and with a referee + connected client.

    One runtime; the phases alternate (without, with, without, …) ``repeats`` times and
    medians are reported, so the machine's drift hits both sides alike.
    """
    runtime = Runtime(Settings(referee_port=0, mavlink=False), validate_scenario(scenario(n, models)), speed=speed)
    without, with_ = [], []

    def measure() -> float:
        time.sleep(0.5)
        s0, w0 = runtime.runner.latest.time_s, time.perf_counter()
        time.sleep(seconds)
        s1, w1 = runtime.runner.latest.time_s, time.perf_counter()
        return (s1 - s0) / (w1 - w0)

    try:
        runtime.start()
        for _ in range(repeats):
            without.append(measure())
            port = free_port()
            referee = RefereeService(runtime, port=port)
            client = subprocess.Popen(
                [
                    sys.executable,
                    "-c",
                    CLIENT,
                    f"ws://127.0.0.1:{port}",
                    f"viser-v{viser.__version__}",
                    camera_message(referee),
                ],
                stdin=subprocess.PIPE,
                stdout=subprocess.PIPE,
                text=True,
            )
            try:
                assert client.stdout.readline().strip() == "connected"
                with_.append(measure())
            finally:
                client.stdin.write("quit\n")
                client.stdin.flush()
                client.wait(timeout=10)
                referee.close()
    finally:
        runtime.close()
    a, b = statistics.median(without), statistics.median(with_)
    return {
        "vehicles": n,
        "models": models,
        "speed": "max" if speed is None else speed,
        "rtf_without_median": round(a, 2),
        "rtf_with_referee_median": round(b, 2),
        "ratio_with_to_without": round(b / a, 3),
        "rtf_without": [round(x, 2) for x in without],
        "rtf_with_referee": [round(x, 2) for x in with_],
    }


def compare(baseline: Path, sizes: list[int], frames: int, models: list[str], rounds: int) -> dict:
    """This tree against ``baseline`` (another commit's ``backend/``), each measurement in a fresh process with
    the tree on PYTHONPATH, alternating (the order flips every round); the load average beside each."""
    here = Path(__file__).resolve().parents[1] / "backend"
    rows: dict[str, list[dict]] = {}
    for r in range(rounds):
        for m in models:
            for n in sizes:
                order = [("this", here), ("baseline", baseline)]
                for which, tree in order if r % 2 == 0 else order[::-1]:
                    cmd = [sys.executable, __file__, "--sizes", str(n), "--frames", str(frames), "--models", m]
                    env = {**os.environ, "PYTHONPATH": str(tree)}
                    got = subprocess.run(cmd + ["--rtf-sizes"], env=env, capture_output=True, text=True, check=True)
                    report = got.stdout[got.stdout.index('{\n  "rate_hz"') :]  # viser and JSBSim print too
                    (result,) = json.loads(report)["results"]
                    result["load_1min"] = round(os.getloadavg()[0], 2)
                    print(which, json.dumps(result), file=sys.stderr, flush=True)  # as it comes: a long run
                    rows.setdefault(f"{m} {n} {which}", []).append(result)
    keys = ("update_ms_median", "update_ms_p95", "update_cpu_ms_median", "update_cpu_ms_p95", "update_cpu_ms_max")
    return {
        "baseline": str(baseline),
        "rounds": rounds,
        "medians_over_rounds": {
            name: {k: statistics.median(row[k] for row in got if row.get(k) is not None) for k in keys}
            | {"load_1min": [row["load_1min"] for row in got]}
            for name, got in rows.items()
        },
        "runs": rows,
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--frames", type=int, default=200)
    p.add_argument("--sizes", type=int, nargs="+", default=[14, 100, 1000])
    p.add_argument(
        "--models",
        choices=sorted(MODELS),
        nargs="+",
        default=["stock"],
        help="stock: c172x/F450 (no autopilot); imfly: autopilots, missions and MAVLink endpoints",
    )
    p.add_argument(
        "--mavlink-offset",
        type=int,
        default=2500,
        help="MAVLink port offset for --models imfly (keeps clear of a running server's ports)",
    )
    p.add_argument(
        "--rtf-sizes",
        type=int,
        nargs="*",
        default=[100],
        help="also measure the sim's achieved speed at 'max' with and without a referee",
    )
    p.add_argument(
        "--baseline",
        type=Path,
        help="compare with another commit's backend/ folder (git archive): each size in fresh processes, "
        "this tree and the baseline alternating for --rounds rounds",
    )
    p.add_argument("--rounds", type=int, default=2, help="--baseline: rounds")
    args = p.parse_args()
    if args.baseline is not None:
        print(json.dumps(compare(args.baseline, args.sizes, args.frames, args.models, args.rounds), indent=2))
        return
    results = [bench_size(n, args.frames, m, args.mavlink_offset) for m in args.models for n in args.sizes]
    rtf = [rtf_impact(n, speed=speed) for n in args.rtf_sizes for speed in (None, 1.0)]
    print(json.dumps({"rate_hz": RATE_HZ, "results": results, "rtf_at_max_speed": rtf}, indent=2))


if __name__ == "__main__":
    main()
