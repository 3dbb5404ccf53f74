"""The estimate's geodetic output: ``frames.ecef_to_geodetic`` against pymap3d's ``ecef2geodetic`` (benchmarks §9).

Both convert the same ``--points`` ECEF points (a swarm's estimates about the bench origin, within 2 km and
300 m up), alternately, ``--rounds`` rounds of ``--calls`` calls each; prints the CPU µs per call of each
(``time.thread_time``, the minimum round: a loaded machine only adds) and their ratio per round.

Usage: .venv/bin/python bench/geodetic.py [--points 100] [--rounds 7] [--calls 400] [--json]
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import numpy as np
import pymap3d

from imflysim.frames import LocalFrame, ecef_to_geodetic


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--points", type=int, default=100)
    ap.add_argument("--rounds", type=int, default=7)
    ap.add_argument("--calls", type=int, default=400)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    ell = pymap3d.Ellipsoid.from_name("wgs84")
    rng = np.random.default_rng(3)
    frame = LocalFrame(32.5, 116.8, 25.0)
    n = args.points
    lat, lon, alt = frame.geodetic(rng.uniform(-2e3, 2e3, n), rng.uniform(-2e3, 2e3, n), -rng.uniform(0, 300, n))
    x, y, z = pymap3d.geodetic2ecef(lat, lon, alt, ell)
    variants = {"pymap3d": lambda: pymap3d.ecef2geodetic(x, y, z, ell), "frames": lambda: ecef_to_geodetic(x, y, z)}
    times: dict[str, list[float]] = {k: [] for k in variants}
    for _ in range(args.rounds):
        for name, call in variants.items():
            t0 = time.thread_time()
            for _ in range(args.calls):
                call()
            times[name].append((time.thread_time() - t0) / args.calls * 1e6)
    ratios = [f / p for f, p in zip(times["frames"], times["pymap3d"])]
    report = {
        "points": n,
        "us_per_call_min": {k: min(v) for k, v in times.items()},
        "ratio_frames_to_pymap3d_median": statistics.median(ratios),
        "ratios": ratios,
    }
    if args.json:
        print(json.dumps(report))
        return
    for name, best in report["us_per_call_min"].items():
        print(f"{name:8s} {best:8.1f} µs per call of {n} points (min of {args.rounds} rounds)")
    print(
        f"frames / pymap3d per round: median {report['ratio_frames_to_pymap3d_median']:.2f}, "
        f"{min(ratios):.2f}–{max(ratios):.2f}"
    )


if __name__ == "__main__":
    main()
