"""Mission files: QGC WPL 110 text (``.waypoints``) and QGroundControl ``.plan`` JSON.

Both read into a :class:`MissionFileContent`: the items to fly (numbered from 0), the
file's planned home position, and notes on what of the file is not flown, so nothing
is dropped without a word. Errors are :class:`MissionFileError`, naming the line (WPL)
or the item and field (.plan). The rules follow what QGroundControl does when it loads
the same file (``MissionItem::load``, ``MissionController::_loadTextMissionFile``):

- WPL: a header ``QGC WPL 110``, then one item per line, tab (or space) separated:
  ``seq current frame command p1 p2 p3 p4 lat lon alt autocontinue``. The line with
  seq 0 is the planned home position and is not flown; a seq-0 line that is not a
  waypoint (Mission Planner writes a TAKEOFF there) is read the same way, and a note
  says so. DO_JUMP targets count the home line.
- .plan: ``mission.items`` of ``SimpleItem`` (``command``, ``frame``, ``params`` =
  [p1..p4, lat, lon, alt], ``autoContinue``, ``doJumpId``), or QGroundControl's older
  form of the same item, ``coordinate`` [lat, lon, alt] plus 4 ``params``; a DO_JUMP's
  param1 names a ``doJumpId`` and becomes the item's index. ``plannedHomePosition`` is
  the home. A ``ComplexItem`` (survey, corridor scan) is flown as the simple items
  QGroundControl saved with it (``TransectStyleComplexItem.Items``); one without them
  (a structure scan, a landing pattern) is refused. A pre-.plan ``.mission`` file
  (version 2: the mission object itself) is read the same way.
- ``null`` (QGroundControl's word for NaN) and ``nan``: in p1..p4 they stay NaN, which
  MAVLink reads as "default / unchanged" (a waypoint's yaw). In the position of an item
  that flies to one (:data:`~imflysim.autopilot.mission.NAV_COMMANDS`) they are refused
  with the item and field — never read as 0, which is a point on the equator or the
  sea. An item without a position (a camera command) has its unused latitude and
  longitude sent as 0 (MISSION_ITEM_INT carries them as integers) and its altitude as NaN.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

from pymavlink.dialects.v20 import common as mav

from imflysim.autopilot.interface import MissionItem
from imflysim.autopilot.mission import DO_JUMP, NAMES, NAV_COMMANDS, NAV_WAYPOINT, validate_mission

Home = tuple[float, float, float]
"""A planned home position: (latitude °, longitude °, altitude m AMSL)."""


class MissionFileError(ValueError):
    def __init__(self, source: str, where: str, message: str):
        self.source, self.where, self.message = source, where, message
        super().__init__(f"{source}: {where}: {message}" if where else f"{source}: {message}")


@dataclass(frozen=True)
class MissionFileContent:
    """What a mission file holds: the items to fly, its planned home, and notes on what is not flown."""

    items: list[MissionItem]
    home: Home | None = None
    notes: list[str] = field(default_factory=list)


POSITION_FIELDS = ("latitude", "longitude", "altitude")


def command_name(command: int) -> str:
    """``NAV_TAKEOFF (22)``: the MAV_CMD's name (pymavlink's table) and number."""
    entry = mav.enums["MAV_CMD"].get(int(command))
    name = NAMES.get(command) or (entry.name.removeprefix("MAV_CMD_") if entry and entry.name else "")
    return f"{name} ({command})" if name else f"command {command}"


def _position(value: float, command: int, index: int, source: str, where: str, given: str) -> float:
    """Latitude, longitude or altitude (``index`` 0, 1, 2) of an item; NaN is refused where it matters."""
    if math.isfinite(value):
        return value
    if command in NAV_COMMANDS or math.isinf(value):
        why = (
            "QGroundControl writes null for a value it could not compute, e.g. an altitude above terrain "
            "without terrain data"
            if given == "null"
            else "it is not a number"
        )
        raise MissionFileError(
            source,
            where,
            f"{POSITION_FIELDS[index]} is {given} in a {command_name(command)} "
            f"item, which flies to that position ({why}); give the value",
        )
    return value if index == 2 else 0.0  # unused by this command: lat/lon travel as integers, altitude as a float


def _param(value: float, source: str, where: str) -> float:
    if math.isinf(value):
        raise MissionFileError(source, where, f"{value} is not finite")
    return value  # NaN stays NaN: MAVLink's "default / unchanged"


# -- WPL ------------------------------------------------------------------------------------
_WPL_FIELDS = (
    "seq",
    "current",
    "frame",
    "command",
    "param1",
    "param2",
    "param3",
    "param4",
    "latitude",
    "longitude",
    "altitude",
    "autocontinue",
)


def _num(text: str, source: str, where: str, name: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise MissionFileError(source, where, f"{name} {text!r} is not a number") from None


def read_wpl(text: str, source: str = "<waypoints>") -> MissionFileContent:
    lines = text.splitlines()
    if not lines or not lines[0].strip().startswith("QGC WPL"):
        raise MissionFileError(source, "line 1", "not a QGC WPL file (the first line must be 'QGC WPL 110')")
    version = lines[0].split()[-1]
    if version != "110":
        raise MissionFileError(source, "line 1", f"unsupported WPL version {version} (expected 110)")
    items: list[MissionItem] = []
    notes: list[str] = []
    home: Home | None = None
    home_line_seen = False
    for lineno, line in enumerate(lines[1:], start=2):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        fields = line.split()
        where = f"line {lineno}"
        if len(fields) != 12:
            raise MissionFileError(source, where, f"expected 12 fields ({' '.join(_WPL_FIELDS)}), found {len(fields)}")
        v = [_num(f, source, where, name) for f, name in zip(fields, _WPL_FIELDS)]
        for idx in (0, 1, 2, 3, 11):
            if not math.isfinite(v[idx]) or v[idx] != int(v[idx]):
                raise MissionFileError(source, where, f"{_WPL_FIELDS[idx]} must be an integer, not {fields[idx]}")
        command = int(v[3])
        if int(v[0]) == 0 and not items and not home_line_seen:
            home_line_seen = True  # the planned home position, as QGroundControl reads it whatever its command
            lat, lon, alt = v[8], v[9], v[10]
            if all(math.isfinite(x) for x in (lat, lon, alt)) and not (lat == 0 and lon == 0):
                home = (lat, lon, alt)
            if command != NAV_WAYPOINT:
                notes.append(
                    f"{where} (seq 0, {command_name(command)}) is read as the planned home position, as "
                    f"QGroundControl and Mission Planner read a WPL file's seq 0; it is not flown"
                )
            continue
        for idx in range(4, 8):
            v[idx] = _param(v[idx], source, f"{where}, field {_WPL_FIELDS[idx]}")
        lat, lon, alt = (
            _position(v[8 + k], command, k, source, f"{where}, field {POSITION_FIELDS[k]}", fields[8 + k])
            for k in range(3)
        )
        if command == DO_JUMP and home_line_seen:
            v[4] -= 1  # jump targets count the home line; the items start after it
        items.append(
            MissionItem(
                seq=len(items),
                command=command,
                frame=int(v[2]),
                param1=v[4],
                param2=v[5],
                param3=v[6],
                param4=v[7],
                lat_deg=lat,
                lon_deg=lon,
                alt_m=alt,
                autocontinue=bool(int(v[11])),
            )
        )
    _check(items, source)
    return MissionFileContent(items, home, notes)


def parse_wpl(text: str, source: str = "<waypoints>") -> list[MissionItem]:
    return read_wpl(text, source).items


# -- .plan -------------------------------------------------------------------------------------
def _plan_number(value, source: str, where: str) -> tuple[float, str]:
    """(value, how the file wrote it): ``null`` is NaN, as QGroundControl reads it."""
    if value is None:
        return math.nan, "null"
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return float(value), repr(value)
    raise MissionFileError(source, where, f"{value!r} is not a number")


def _plan_params(it: dict, source: str, where: str) -> list[tuple[object, str]]:
    """The 7 values [p1..p4, lat, lon, alt], each with its JSON path, whichever form the item has."""
    if "coordinate" in it:  # QGroundControl's older item: coordinate [lat, lon, alt] + 4 params
        coordinate, params = it["coordinate"], it.get("params")
        if not isinstance(coordinate, list) or len(coordinate) != 3:
            raise MissionFileError(source, f"{where}.coordinate", "must be a list [lat, lon, alt]")
        if not isinstance(params, list) or len(params) != 4:
            raise MissionFileError(
                source,
                f"{where}.params",
                "with a coordinate, params must be a list of 4 numbers "
                "[p1, p2, p3, p4] (QGroundControl's older item form)",
            )
        paths = [f"{where}.params[{j}]" for j in range(4)] + [f"{where}.coordinate[{j}]" for j in range(3)]
        return list(zip(params + coordinate, paths))
    if "params" not in it:
        raise MissionFileError(source, f"{where}.params", "missing")
    params = it["params"]
    if not isinstance(params, list) or len(params) != 7:
        raise MissionFileError(
            source,
            f"{where}.params",
            "must be a list of 7 numbers [p1, p2, p3, p4, lat, lon, alt] (or 4, with a coordinate [lat, lon, alt])",
        )
    return [(p, f"{where}.params[{j}]") for j, p in enumerate(params)]


Parsed = tuple[MissionItem, int | None, str]
"""An item, its doJumpId and its JSON path."""


def _simple_item(it, source: str, where: str, seq: int) -> Parsed:
    if not isinstance(it, dict):
        raise MissionFileError(source, where, "an item must be an object")
    if "command" not in it:
        raise MissionFileError(source, f"{where}.command", "missing")
    cmd, frame = it["command"], it.get("frame", 3)
    if not isinstance(cmd, int) or isinstance(cmd, bool):
        raise MissionFileError(source, f"{where}.command", f"{cmd!r} is not an integer")
    if not isinstance(frame, int) or isinstance(frame, bool):
        raise MissionFileError(source, f"{where}.frame", f"{frame!r} is not an integer")
    vals = []
    for j, (raw, path) in enumerate(_plan_params(it, source, where)):
        v, given = _plan_number(raw, source, path)
        vals.append(_param(v, source, path) if j < 4 else _position(v, cmd, j - 4, source, path, given))
    jump_id = it.get("doJumpId")
    if jump_id is not None and (not isinstance(jump_id, int) or isinstance(jump_id, bool)):
        raise MissionFileError(source, f"{where}.doJumpId", f"{jump_id!r} is not an integer")
    item = MissionItem(
        seq=seq,
        command=cmd,
        frame=frame,
        param1=vals[0],
        param2=vals[1],
        param3=vals[2],
        param4=vals[3],
        lat_deg=vals[4],
        lon_deg=vals[5],
        alt_m=vals[6],
        autocontinue=bool(it.get("autoContinue", True)),
    )
    return item, jump_id, where


def _complex_items(it: dict, source: str, where: str, first_seq: int, notes: list[str]) -> list[Parsed]:
    """A survey's or corridor scan's saved simple items; a complex item without them is refused."""
    kind = it.get("complexItemType", "?")
    transect = it.get("TransectStyleComplexItem")
    saved = transect.get("Items") if isinstance(transect, dict) else None
    if isinstance(saved, list):
        out = [
            _simple_item(sub, source, f"{where}.TransectStyleComplexItem.Items[{j}]", first_seq + j)
            for j, sub in enumerate(saved)
        ]
        notes.append(
            f"{where} ({kind}): flown as the {len(out)} items QGroundControl saved with it "
            f"(TransectStyleComplexItem.Items); its polygon and camera settings are not read"
        )
        return out
    if isinstance(transect, dict):
        raise MissionFileError(
            source,
            f"{where}.TransectStyleComplexItem.Items",
            f"missing: this {kind} has no saved items (QGroundControl saves them with the plan; "
            f"open and save it again in QGroundControl)",
        )
    raise MissionFileError(
        source,
        f"{where}.complexItemType",
        f"{kind} is not supported: QGroundControl saves only its settings, no items to fly "
        f"(convert it to waypoints in QGroundControl)",
    )


def _plan_home(mission: dict, source: str, prefix: str) -> Home | None:
    home = mission.get("plannedHomePosition")
    where = f"{prefix}plannedHomePosition"
    if home is None:
        return None
    if not isinstance(home, list) or len(home) != 3:
        raise MissionFileError(source, where, "must be a list [lat, lon, alt AMSL]")
    values = [_plan_number(x, source, f"{where}[{j}]")[0] for j, x in enumerate(home)]
    if not all(math.isfinite(x) for x in values):
        return None  # null: QGroundControl did not know it
    lat, lon, alt = values
    if not (-90 <= lat <= 90 and -180 <= lon <= 180):
        raise MissionFileError(source, where, f"latitude/longitude out of range ({lat}, {lon})")
    return None if lat == 0 and lon == 0 else (lat, lon, alt)  # 0, 0: QGroundControl had no home either


def read_plan(text: str, source: str = "<plan>") -> MissionFileContent:
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise MissionFileError(
            source, f"line {exc.lineno}, column {exc.colno}", f"JSON syntax error: {exc.msg}"
        ) from None
    if isinstance(data, dict) and "fileType" not in data and "items" in data:
        # a pre-.plan QGroundControl .mission file: the mission object itself
        if data.get("version") != 2:
            raise MissionFileError(
                source,
                "version",
                f"QGroundControl .mission version {data.get('version')!r} is "
                f"not supported (2 is; open it in QGroundControl, save as .plan)",
            )
        mission, prefix = data, ""
    elif not isinstance(data, dict) or data.get("fileType") != "Plan":
        raise MissionFileError(source, "fileType", "not a QGroundControl plan (fileType must be 'Plan')")
    else:
        mission, prefix = data.get("mission"), "mission."  # type: ignore[assignment]  # checked just below
    if not isinstance(mission, dict) or not isinstance(mission.get("items"), list):
        raise MissionFileError(source, f"{prefix}items", "missing or not a list")
    notes: list[str] = []
    raw: list[Parsed] = []
    for k, it in enumerate(mission["items"]):
        where = f"{prefix}items[{k}]"
        kind = it.get("type", "SimpleItem") if isinstance(it, dict) else None
        if kind == "ComplexItem":
            raw.extend(_complex_items(it, source, where, len(raw), notes))
        elif kind in ("SimpleItem", None):
            raw.append(_simple_item(it, source, where, len(raw)))
        else:
            raise MissionFileError(source, f"{where}.type", f"{kind!r} is not an item type (SimpleItem or ComplexItem)")
    by_jump_id = {jid: item.seq for item, jid, _ in raw if jid is not None}
    items = []
    for item, _, where in raw:
        if item.command == DO_JUMP:
            p1 = item.param1
            target = by_jump_id.get(int(p1)) if math.isfinite(p1) and p1 == int(p1) else None
            if target is None:
                raise MissionFileError(source, f"{where}.params[0]", f"DO_JUMP target doJumpId {p1:g} does not exist")
            item = MissionItem(**{**item.__dict__, "param1": float(target)})
        items.append(item)
    _check(items, source)
    return MissionFileContent(items, _plan_home(mission, source, prefix), notes)


def parse_plan(text: str, source: str = "<plan>") -> list[MissionItem]:
    return read_plan(text, source).items


def _check(items: list[MissionItem], source: str) -> None:
    reason = validate_mission(items)
    if reason:
        raise MissionFileError(source, "", reason)


def load_mission_file(path: str | Path) -> list[MissionItem]:
    """Read a ``.plan`` (JSON) or QGC WPL file; the format is told by the content."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise MissionFileError(str(path), "", f"cannot read file: {exc.strerror or exc}") from None
    return parse_mission_text(text, str(path))


def parse_mission_text(text: str, source: str) -> list[MissionItem]:
    if text.lstrip().startswith("{"):
        return parse_plan(text, source)
    return parse_wpl(text, source)


def format_wpl(items: list[MissionItem], home: Home) -> str:
    """Write a QGC WPL 110 file: the planned home as seq 0, then the items (NaN written ``nan``)."""
    lat, lon, alt = home
    out = ["QGC WPL 110", f"0\t1\t0\t16\t0\t0\t0\t0\t{lat:.8f}\t{lon:.8f}\t{alt:.3f}\t1"]
    for it in items:
        p1 = it.param1 + 1 if it.command == DO_JUMP else it.param1  # jump targets count the home line
        out.append(
            "\t".join(
                str(x)
                for x in (
                    it.seq + 1,
                    0,
                    it.frame,
                    it.command,
                    p1,
                    it.param2,
                    it.param3,
                    it.param4,
                    f"{it.lat_deg:.8f}",
                    f"{it.lon_deg:.8f}",
                    f"{it.alt_m:.3f}",
                    int(it.autocontinue),
                )
            )
        )
    return "\n".join(out) + "\n"
