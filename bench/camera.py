"""Milliseconds per camera frame, EO and IR, 320×240 and 640×480, 14 and 100 vehicles in view (docs/benchmarks.md).

One quadrotor at 40 m carries the camera looking north; the other vehicles (fixed wings
and quadrotors, half each, real JSBSim snapshots) stand on a grid 20–100 m ahead inside
the field of view, so every one of them is in the picture (the run counts how many the
labels find: partly hidden ones still count). A frame is :func:`imflysim.camera.capture.capture`:
the scene from the snapshot, the GPU passes (Mesa llvmpipe), the read-back, for IR the
sensor model, and the labels; the PNG and the JPEG encodings (the stream's two) are timed
apart. Wall time; the median of ``--rounds`` frames after two warm-up frames; the load average is
printed with the figures.
Usage: .venv/bin/python bench/camera.py [--rounds 30] [--json]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import sys
import time
from pathlib import Path

from imflysim.camera.capture import ImageKind, capture
from imflysim.camera.renderer import Renderer
from imflysim.camera.scene import SceneSource
from imflysim.camera.service import CameraService
from imflysim.schema.camera import CameraKind, CameraSpec
from imflysim.sim.scenarios import validate_scenario
from imflysim.sim.simulation import Simulation

RESOLUTIONS = ((320, 240), (640, 480))


def scenario(vehicles: int):
    """The camera node and ``vehicles - 1`` others in its field of view."""
    others = vehicles - 1
    cols = max(1, math.ceil(math.sqrt(others)))
    rows = math.ceil(others / cols)
    positions = []
    for k in range(others):
        r, c = divmod(k, cols)
        north = 20.0 + 80.0 * r / max(rows - 1, 1)
        half_width = 0.7 * north * math.tan(math.radians(50.0 / 2))  # inside the narrower (IR) field of view
        east = -half_width + 2 * half_width * (c + 0.5) / cols
        positions.append({"north_m": north, "east_m": east})
    wings, quads = positions[::2], positions[1::2]
    groups = [{"name": "cam", "model": "imfly_quad", "camp": "blue", "altitude_m": 40, "autopilot": False}]
    if wings:
        groups.append(
            {
                "name": "wing",
                "count": len(wings),
                "model": "imfly_fw",
                "camp": "red",
                "altitude_m": 46,
                "positions": wings,
                "autopilot": False,
            }
        )
    if quads:
        groups.append(
            {
                "name": "quad",
                "count": len(quads),
                "model": "imfly_quad",
                "camp": "blue",
                "altitude_m": 36,
                "positions": quads,
                "autopilot": False,
            }
        )
    return validate_scenario(
        {
            "name": f"bench-camera-{vehicles}",
            "origin": {"lat_deg": 32.568, "lon_deg": 116.785, "alt_m": 25.0},
            "start_time": "2025-06-01T03:00:00Z",
            "camps": [{"name": "red", "color": "#e03c31"}, {"name": "blue", "color": "#2f6fdf"}],
            "groups": groups,
        },
        "<bench>",
    )


def run(rounds: int) -> dict:
    renderer = Renderer()
    results = []
    for vehicles in (14, 100):
        sc = scenario(vehicles)
        snap = Simulation(sc).step()
        source = SceneSource(sc, snap.nodes)
        for kind in ("eo", "ir"):
            for width, height in RESOLUTIONS:
                spec = CameraSpec(kind=kind, width_px=width, height_px=height)
                for _ in range(2):
                    frame = capture(renderer, source, snap, 0, spec)
                times, png_times, jpeg_times = [], [], []
                for _ in range(rounds):
                    t0 = time.perf_counter()
                    frame = capture(renderer, source, snap, 0, spec)
                    t1 = time.perf_counter()
                    frame.png(ImageKind.PREVIEW)
                    t2 = time.perf_counter()
                    frame.jpeg()
                    jpeg_times.append(time.perf_counter() - t2)
                    png_times.append(t2 - t1)
                    times.append(t1 - t0)
                results.append(
                    {
                        "vehicles": vehicles,
                        "labelled": len(frame.labels),
                        "kind": kind,
                        "resolution": f"{width}x{height}",
                        "ms_per_frame": 1e3 * statistics.median(times),
                        "png_ms": 1e3 * statistics.median(png_times),
                        "jpeg_ms": 1e3 * statistics.median(jpeg_times),
                    }
                )
                print(results[-1], file=sys.stderr)
    info = {
        "renderer": renderer.renderer_name,
        "load_average_1_5_15": os.getloadavg(),
        "cpus": os.cpu_count(),
        "rounds": rounds,
        "results": results,
        "service": service_costs(rounds),
    }
    renderer.close()
    return info


def service_costs(rounds: int) -> list[dict]:
    """Through :class:`CameraService` (the server's path): a new frame each call, rendered and encoded in the camera
    process; wall time, and the CPU time the calling thread (the simulation process) spent on it."""
    out = []
    for vehicles in (14, 100):
        sc = scenario(vehicles)
        sim = Simulation(sc)
        snaps = [sim.step() for _ in range(rounds + 2)]  # 30 Hz snapshots: each is a new 30 Hz camera frame
        for kind, (w, h) in (("eo", (640, 480)), ("ir", (640, 480))):
            groups = [
                g.model_copy(update={"cameras": [CameraSpec(kind=kind, width_px=w, height_px=h, frame_rate_hz=30.0)]})
                if g.name == "cam"
                else g
                for g in sc.groups
            ]
            scn = sc.model_copy(update={"groups": groups})
            service = CameraService()
            try:
                wall, cpu = [], []
                for k, snap in enumerate(snaps):
                    t0, c0 = time.perf_counter(), time.thread_time()
                    service.frame(scn, snap, "cam", CameraKind(kind), ImageKind.PREVIEW)
                    if k >= 2:
                        wall.append(time.perf_counter() - t0)
                        cpu.append(time.thread_time() - c0)
                out.append(
                    {
                        "vehicles": vehicles,
                        "kind": kind,
                        "resolution": f"{w}x{h}",
                        "wall_ms": 1e3 * statistics.median(wall),
                        "caller_cpu_ms": 1e3 * statistics.median(cpu),
                        "renders": service.renders,
                    }
                )
                print(out[-1], file=sys.stderr)
            finally:
                service.close()
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=30)
    parser.add_argument("--json", type=Path, help="also write the figures to this file")
    args = parser.parse_args()
    info = run(args.rounds)
    print(f"renderer {info['renderer']}; load average {info['load_average_1_5_15']} on {info['cpus']} CPUs")
    print("| vehicles (labelled) | kind | resolution | ms per frame | PNG ms | JPEG ms |")
    print("|---|---|---|---|---|---|")
    for r in info["results"]:
        print(
            f"| {r['vehicles']} ({r['labelled']}) | {r['kind']} | {r['resolution']} | {r['ms_per_frame']:.1f} | "
            f"{r['png_ms']:.1f} | {r['jpeg_ms']:.1f} |"
        )
    print("\nthrough the camera process (CameraService, PNG included):")
    print("| vehicles | kind | resolution | wall ms per frame | caller CPU ms per frame |")
    print("|---|---|---|---|---|")
    for r in info["service"]:
        print(f"| {r['vehicles']} | {r['kind']} | {r['resolution']} | {r['wall_ms']:.1f} | {r['caller_cpu_ms']:.2f} |")
    if args.json:
        args.json.write_text(json.dumps(info, indent=1))


if __name__ == "__main__":
    main()
