"""Reading recorded flight logs: numeric CSV columns, checked row by row.

Both validation data sets are CSV with a header row (ALFA's ROS topic exports, NanoBench's
flat files). :func:`read_columns` reads the named columns of one file as float arrays and
refuses anything it cannot trust with a :class:`~imflysim.errors.FlightLogError` that
names the file, the row (1-based; the header is row 1) and the column: a missing file or
column, a row with fewer fields than the header (a truncated file), a value that is not a
finite number, a time column that goes backwards, or no data at all. Nothing is read
partially: an error leaves the caller with no data.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from imflysim.errors import FlightLogError


def read_columns(
    path: Path, columns: Sequence[str], time_column: str | None = None, min_rows: int = 2
) -> dict[str, np.ndarray]:
    """The named columns of a CSV file as float arrays (one entry per data row).

    ``time_column`` (one of ``columns``) must not decrease from row to row. Raises
    :class:`FlightLogError` naming the file, row and column of the first problem.
    """
    source = str(path)
    try:
        with open(path, newline="") as f:
            rows = list(csv.reader(f))
    except OSError as exc:
        raise FlightLogError(source, [("", f"cannot read the log: {exc.strerror or exc}")]) from None
    except (UnicodeDecodeError, csv.Error) as exc:
        raise FlightLogError(source, [("", f"not a CSV text file: {exc}")]) from None
    if not rows:
        raise FlightLogError(source, [("row 1", "empty file (no header)")])
    header = [h.strip() for h in rows[0]]
    missing = [c for c in columns if c not in header]
    if missing:
        raise FlightLogError(source, [("row 1", f"missing column {c!r}") for c in missing])
    width = len(header)
    index = [header.index(c) for c in columns]
    data = [[0.0] * (len(rows) - 1) for _ in columns]
    n = 0
    for r, fields in enumerate(rows[1:], start=2):
        if not fields:  # a blank line (e.g. a final newline twice) carries nothing
            continue
        if len(fields) < width:
            raise FlightLogError(
                source, [(f"row {r}", f"{len(fields)} fields, the header has {width} (truncated row)")]
            )
        for j, (name, i) in enumerate(zip(columns, index)):
            text = fields[i]
            try:
                value = float(text)
            except ValueError:
                raise FlightLogError(source, [(f"row {r}, column {name}", f"not a number: {text!r}")]) from None
            if not math.isfinite(value):
                raise FlightLogError(source, [(f"row {r}, column {name}", f"not a finite number: {text!r}")])
            data[j][n] = value
        n += 1
    if n < min_rows:
        raise FlightLogError(source, [(f"row {len(rows)}", f"{n} data rows, at least {min_rows} needed")])
    out = {name: np.array(col[:n]) for name, col in zip(columns, data)}
    if time_column is not None:
        t = out[time_column]
        back = np.nonzero(np.diff(t) < 0)[0]
        if back.size:
            k = int(back[0])
            raise FlightLogError(
                source,
                [
                    (
                        f"row {_row_of(rows, k + 1)}, column {time_column}",
                        f"time goes backwards ({t[k + 1]!r} after {t[k]!r})",
                    )
                ],
            )
    return out


def _row_of(rows: list[list[str]], data_index: int) -> int:
    """The 1-based file row of the ``data_index``-th non-blank data row."""
    n = -1
    for r, fields in enumerate(rows[1:], start=2):
        if fields:
            n += 1
            if n == data_index:
                return r
    return len(rows)
