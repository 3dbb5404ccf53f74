"""Mission files for the console: QGC WPL 110, QGC ``.plan`` and CSV, read and written.

WPL and ``.plan`` are parsed by :mod:`imflysim.autopilot.mission_files` (the one
parser the scenarios use too); this module adds the CSV format, the writers, and
``ignored``: everything of a file that is not flown, said rather than dropped — the
parser's notes (a WPL seq-0 line that is not a waypoint, a survey flown as its saved
items), a ``.plan``'s geofence and rally points (the endpoints answer fence/rally
uploads "unsupported"), and the items the nodes accept but step over
(:data:`~imflysim.autopilot.mission.IGNORED`: camera, gimbal, servo, land-start …).

Writing WPL or ``.plan`` needs the real home (WPL's seq 0, ``plannedHomePosition``):
the node's or the file's. Without one the writer refuses rather than write 0, 0, 0.

CSV: one waypoint per line, ``lat,lon,alt[,speed]`` — degrees, metres above home,
m/s; an optional header names the columns (``lat``/``latitude``, ``lon``/``lng``/
``longitude``, ``alt``/``altitude``, ``speed``); ``#`` starts a comment. A speed
becomes a DO_CHANGE_SPEED item before the waypoint where the speed changes. Writing
CSV keeps waypoints and speeds; other items cannot be said in CSV and are listed in
a leading comment.

Every parser raises :class:`~imflysim.errors.FileFormatError` naming the line and
field; nothing is pushed from a file that does not parse whole.
"""

from __future__ import annotations

import csv
import io
import json
import math

from imflysim.autopilot import mission as M
from imflysim.autopilot import mission_files as ap_files
from imflysim.autopilot.interface import MissionItem
from imflysim.autopilot.mission_files import Home, MissionFileContent, command_name
from imflysim.errors import FileFormatError

WAYPOINT, CHANGE_SPEED, DO_JUMP = M.NAV_WAYPOINT, M.DO_CHANGE_SPEED, M.DO_JUMP
FRAME_RELATIVE = 3
EXTENSIONS = {"wpl": "waypoints", "plan": "plan", "csv": "csv"}
_COLUMNS = {
    "lat": "lat",
    "latitude": "lat",
    "lat_deg": "lat",
    "lon": "lon",
    "lng": "lon",
    "longitude": "lon",
    "lon_deg": "lon",
    "alt": "alt",
    "altitude": "alt",
    "alt_m": "alt",
    "speed": "speed",
    "speed_mps": "speed",
}


def read(fmt: str, content: str, source: str | None = None) -> MissionFileContent:
    """A mission file's items, home and ``notes`` (everything of it not flown). Raises FileFormatError."""
    source = source or f"<{fmt} file>"
    if fmt == "csv":
        items = parse_csv(content, source)
        return MissionFileContent(items, None, stepped_over(items))
    try:
        if fmt == "wpl":
            got = ap_files.read_wpl(content, source)
            return MissionFileContent(got.items, got.home, got.notes + stepped_over(got.items))
        if fmt == "plan":
            got = ap_files.read_plan(content, source)
            return MissionFileContent(got.items, got.home, got.notes + plan_ignored(content) + stepped_over(got.items))
    except ap_files.MissionFileError as exc:
        raise FileFormatError(source, [(exc.where, exc.message)]) from None
    raise FileFormatError(source, [("format", f"unknown mission format {fmt!r} (wpl, plan or csv)")])


def parse(fmt: str, content: str, source: str | None = None) -> tuple[list[MissionItem], list[str]]:
    """Items of a mission file and what of it is not flown (see :func:`read`)."""
    got = read(fmt, content, source)
    return got.items, got.notes


def stepped_over(items: list[MissionItem]) -> list[str]:
    """The items the nodes accept and step over, one line per command."""
    seqs: dict[int, list[int]] = {}
    for it in items:
        if it.command in M.IGNORED:
            seqs.setdefault(it.command, []).append(it.seq)
    return [
        f"{command_name(cmd)} at item{'s' if len(at) > 1 else ''} {', '.join(map(str, at))}: kept in the mission, "
        f"but the simulated vehicles step over it (no camera, gimbal, servo or landing sequence to act on)"
        for cmd, at in seqs.items()
    ]


def plan_ignored(content: str) -> list[str]:
    """What of a (valid) ``.plan`` is not pushed: geofence and rally points."""
    data = json.loads(content)
    out = []
    fence = data.get("geoFence") or {}
    polygons = len(fence.get("polygons") or []) + (1 if fence.get("polygon") else 0)  # version 1: one "polygon"
    circles = len(fence.get("circles") or [])
    if polygons or circles:
        out.append(f"geoFence ({polygons} polygons, {circles} circles) ignored: the nodes do not take fences")
    rally = len((data.get("rallyPoints") or {}).get("points") or [])
    if rally:
        out.append(f"rallyPoints ({rally} points) ignored: the nodes do not take rally points")
    return out


def _number(text: str, source: str, lineno: int, field: str, lo: float, hi: float) -> float:
    try:
        v = float(text)
    except ValueError:
        raise FileFormatError(
            source, [(f"line {lineno}, field {field}", f"{text.strip()!r} is not a number")]
        ) from None
    if not math.isfinite(v) or not lo <= v <= hi:
        raise FileFormatError(source, [(f"line {lineno}, field {field}", f"{v:g} outside {lo:g}..{hi:g}")])
    return v


def parse_csv(content: str, source: str = "<csv file>") -> list[MissionItem]:
    rows = [
        (n, r)
        for n, r in enumerate(csv.reader(io.StringIO(content)), start=1)
        if r and any(c.strip() for c in r) and not r[0].lstrip().startswith("#")
    ]
    if not rows:
        raise FileFormatError(source, [("", "no waypoints (expected lines of lat,lon,alt[,speed])")])
    columns = ["lat", "lon", "alt", "speed"]
    first = [c.strip().lower() for c in rows[0][1]]
    if any(c and not _is_number(c) for c in first):
        unknown = [c for c in first if c not in _COLUMNS]
        if unknown:
            raise FileFormatError(
                source, [(f"line {rows[0][0]}", f"unknown column {unknown[0]!r} (lat, lon, alt, speed)")]
            )
        columns = [_COLUMNS[c] for c in first]
        missing = {"lat", "lon", "alt"} - set(columns)
        if missing:
            raise FileFormatError(source, [(f"line {rows[0][0]}", f"missing column {sorted(missing)[0]}")])
        rows = rows[1:]
    items: list[MissionItem] = []
    speed = None
    limits = {"lat": (-90, 90), "lon": (-180, 180), "alt": (-1000, 20000), "speed": (0, 300)}
    for lineno, row in rows:
        cells = [c.strip() for c in row]
        if len(cells) < 3 or len(cells) > len(columns):
            raise FileFormatError(
                source,
                [
                    (
                        f"line {lineno}",
                        f"expected {', '.join(columns[:3])}"
                        f"{'[, speed]' if 'speed' in columns else ''}, found {len(cells)} fields",
                    )
                ],
            )
        v = {}
        for col, cell in zip(columns, cells):
            if col == "speed" and cell == "":
                continue
            v[col] = _number(cell, source, lineno, col, *limits[col])
        if "speed" in v and v["speed"] != speed:
            speed = v["speed"]
            items.append(
                MissionItem(seq=len(items), command=CHANGE_SPEED, frame=2, param1=1.0, param2=speed, param3=-1.0)
            )
        items.append(
            MissionItem(
                seq=len(items),
                command=WAYPOINT,
                frame=FRAME_RELATIVE,
                lat_deg=v["lat"],
                lon_deg=v["lon"],
                alt_m=v["alt"],
            )
        )
    return items


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


# -- writers -------------------------------------------------------------------------
NO_HOME = (
    "no home position to write (WPL's seq 0, a .plan's plannedHomePosition): load a file that has one, "
    "or take the mission from a node that has reported its home"
)


def write(fmt: str, items: list[MissionItem], home: Home | None = None) -> str:
    """The items as a file; WPL and ``.plan`` carry ``home`` and refuse to be written without one."""
    if fmt == "csv":
        return write_csv(items)
    if fmt not in ("wpl", "plan"):
        raise FileFormatError("<export>", [("format", f"unknown mission format {fmt!r} (wpl, plan or csv)")])
    if home is None:
        raise FileFormatError("<export>", [("home", NO_HOME)])
    if fmt == "wpl":
        return ap_files.format_wpl(_renumbered(items), home)
    return write_plan(items, home)


def _renumbered(items: list[MissionItem]) -> list[MissionItem]:
    return [MissionItem(**{**it.__dict__, "seq": k}) for k, it in enumerate(items)]


def _json_number(v: float):
    return None if math.isnan(v) else v


def write_plan(items: list[MissionItem], home: Home) -> str:
    """A QGroundControl ``.plan`` (mission items and home; empty geofence and rally points)."""
    out_items = []
    for k, it in enumerate(items):
        p1 = float(it.param1 + 1) if it.command == DO_JUMP else it.param1  # DO_JUMP names a doJumpId
        out_items.append(
            {
                "type": "SimpleItem",
                "autoContinue": bool(it.autocontinue),
                "command": int(it.command),
                "doJumpId": k + 1,
                "frame": int(it.frame),
                "params": [
                    _json_number(x) for x in (p1, it.param2, it.param3, it.param4, it.lat_deg, it.lon_deg, it.alt_m)
                ],
            }
        )
    lat, lon, alt = home
    plan = {
        "fileType": "Plan",
        "groundStation": "IMFlySim",
        "version": 1,
        "mission": {
            "version": 2,
            "firmwareType": 12,
            "vehicleType": 2,
            "cruiseSpeed": 15,
            "hoverSpeed": 5,
            "plannedHomePosition": [lat, lon, alt],
            "items": out_items,
        },
        "geoFence": {"version": 2, "polygons": [], "circles": []},
        "rallyPoints": {"version": 2, "points": []},
    }
    return json.dumps(plan, indent=2) + "\n"


def write_csv(items: list[MissionItem]) -> str:
    rows = ["lat,lon,alt,speed"]
    skipped = []
    speed = ""
    for k, it in enumerate(items):
        if it.command == CHANGE_SPEED:
            speed = "" if it.param2 < 0 else f"{it.param2:g}"
        elif it.command == WAYPOINT and not (it.lat_deg == 0 and it.lon_deg == 0):
            rows.append(f"{it.lat_deg:.8f},{it.lon_deg:.8f},{it.alt_m:.3f},{speed}")
        else:
            skipped.append(f"{k}:{it.command}")
    head = [f"# skipped (not waypoints): {' '.join(skipped)}"] if skipped else []
    return "\n".join(head + rows) + "\n"
