"""Cost of a GeoTIFF terrain: reading the DEM and resampling it about the origin (docs/benchmarks.md).

The Mongón ASTER DEM of the tests (UTM 17S, LZW, 117 × 117 pixels of 30.85 m) resampled into the
largest square about its centre at each resolution; best of ``--rounds`` (wall seconds), and the
post count. A scenario pays it when it is validated, when its simulation is built and once in the
referee (three loads of the same file).

Usage: .venv/bin/python bench/geotiff_terrain.py [--resolutions 10 5 2] [--rounds 3]
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

from imflysim.physics.geotiff import heightmap_from_geotiff
from imflysim.physics.terrain import MAX_POSTS

DEM = Path(__file__).parents[1] / "tests" / "data" / "terrain" / "mongon_aster_gdem_utm17s.tif"
CENTRE = (-9.636740524549548, -78.29937136949181, 100.0)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--resolutions", type=float, nargs="+", default=[10.0, 5.0, 2.0])
    parser.add_argument("--rounds", type=int, default=3)
    args = parser.parse_args()
    heightmap_from_geotiff(DEM, CENTRE, 30.0, None, 1.0, 100.0, MAX_POSTS, "bench", "bench")  # imports, PROJ's db
    out = {"load_average": os.getloadavg()[0], "runs": []}
    for res in args.resolutions:
        best, posts = float("inf"), 0
        for _ in range(args.rounds):
            t0 = time.perf_counter()
            hm = heightmap_from_geotiff(DEM, CENTRE, res, None, 1.0, 100.0, MAX_POSTS, "bench", "bench")
            best = min(best, time.perf_counter() - t0)
            posts = hm.heights_m.size
        out["runs"].append({"resolution_m": res, "posts": posts, "best_s": round(best, 3)})
    out["load_average_end"] = os.getloadavg()[0]
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
