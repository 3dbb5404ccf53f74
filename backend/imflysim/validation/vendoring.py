"""Copying the validation flights into the project, trimmed to the columns the replays read.

``python -m imflysim.validation.vendoring SRC DST`` reads the original CSV files under
``SRC`` (``alfa-carbonz/`` and ``nanobench/`` as the dataset README describes them) and
writes to ``DST`` the same files with only the columns :mod:`~imflysim.validation.alfa`
and :mod:`~imflysim.validation.nanobench` read, every kept field byte for byte as it was
(no reformatting of numbers), rows and their order unchanged.
"""

from __future__ import annotations

import csv
import sys
from pathlib import Path

from imflysim.validation import alfa, nanobench

ALFA_DIR = "alfa-carbonz"
NANOBENCH_DIR = "nanobench"
NANOBENCH_EXTRA = ("roll", "pitch")
"""Kept besides the replay's columns: the Vicon Euler columns whose unit (radians) a test checks."""


def trim(src: Path, dst: Path, columns: tuple[str, ...]) -> int:
    """Write ``src`` to ``dst`` with ``columns`` only; returns the number of data rows."""
    with open(src, newline="") as f:
        rows = list(csv.reader(f))
    header = rows[0]
    index = [header.index(c) for c in columns]
    dst.parent.mkdir(parents=True, exist_ok=True)
    with open(dst, "w", newline="") as f:
        w = csv.writer(f, lineterminator="\n")
        for row in rows:
            if row:
                w.writerow([row[i] for i in index])
    return len(rows) - 1


def vendor(src: Path, dst: Path) -> list[Path]:
    out = []
    for key, name in alfa.FILES.items():
        trim(src / ALFA_DIR / name, dst / ALFA_DIR / name, alfa.COLUMNS[key])
        out.append(dst / ALFA_DIR / name)
    for run in (nanobench.TUNING_RUN, nanobench.REPORTED_RUN):
        path = dst / NANOBENCH_DIR / f"{run}.csv"
        trim(src / NANOBENCH_DIR / f"{run}.csv", path, nanobench.COLUMNS + NANOBENCH_EXTRA)
        out.append(path)
        meta = src / NANOBENCH_DIR / f"{run}_metadata.yaml"
        (dst / NANOBENCH_DIR / meta.name).write_bytes(meta.read_bytes())
        out.append(dst / NANOBENCH_DIR / meta.name)
    return out


if __name__ == "__main__":
    if len(sys.argv) != 3:
        sys.exit("usage: python -m imflysim.validation.vendoring SRC DST")
    for p in vendor(Path(sys.argv[1]), Path(sys.argv[2])):
        print(p)
