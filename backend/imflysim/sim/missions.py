"""Scenario missions: a node group's ``mission:`` section → MAVLink mission items per node.

Inline items (``schema.scenario.MissionItemSpec``) and mission files (QGC WPL 110 or
``.plan``, relative to the scenario file) become :class:`MissionItem` lists; with
``formation: true`` each node's copy is shifted by the node's offset from the group's
layout centre. :func:`apply_missions` uploads them at simulation start, sets the
group's parameters, and (``autostart``) switches to Mission and arms as soon as the
preflight checks pass (``arm_when_ready``: the estimate has converged, as PX4 waits). North/east metres
are in the scenario's local frame (:class:`imflysim.frames.LocalFrame` about the origin),
on the plane through the origin (down 0), as layouts are.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from imflysim.autopilot import mission as M
from imflysim.autopilot.commands import ArmWhenReady, MissionUpload, ParamSet, SetMode
from imflysim.autopilot.interface import FlightMode, MissionItem
from imflysim.autopilot.mission_files import MissionFileError, load_mission_file
from imflysim.autopilot.params import ParamStore, is_known
from imflysim.frames import LocalFrame
from imflysim.physics.models import DEFAULT_AIRCRAFT_DIR, resolve_model
from imflysim.schema.scenario import MissionItemSpec, NodeGroup, Scenario

DEFAULT_SCENARIOS_DIR = DEFAULT_AIRCRAFT_DIR.parent / "scenarios"

_COMMANDS = {
    "takeoff": M.NAV_TAKEOFF,
    "waypoint": M.NAV_WAYPOINT,
    "loiter_unlim": M.NAV_LOITER_UNLIM,
    "loiter_time": M.NAV_LOITER_TIME,
    "loiter_turns": M.NAV_LOITER_TURNS,
    "rtl": M.NAV_RETURN_TO_LAUNCH,
    "land": M.NAV_LAND,
    "change_speed": M.DO_CHANGE_SPEED,
    "jump": M.DO_JUMP,
    "delay": M.NAV_DELAY,
}
_FRAMES = {"relative": 3, "amsl": 0, "terrain": 10}


def spec_to_item(seq: int, s: MissionItemSpec, origin: tuple[float, float, float]) -> MissionItem:
    lat, lon = s.lat_deg, s.lon_deg
    if s.north_m is not None or s.east_m is not None:
        la, lo, _ = LocalFrame(*origin).geodetic(s.north_m or 0.0, s.east_m or 0.0, 0.0)
        lat, lon = float(la), float(lo)
    cmd = _COMMANDS[s.command]
    p1 = p2 = p3 = 0.0
    if cmd == M.NAV_WAYPOINT:
        p1, p2 = s.hold_s or 0.0, s.acceptance_m or 0.0
    elif cmd in (M.NAV_LOITER_TIME, M.NAV_DELAY):
        p1, p3 = s.time_s or 0.0, s.radius_m or 0.0
    elif cmd == M.NAV_LOITER_TURNS:
        p1, p3 = s.turns or 0.0, s.radius_m or 0.0
    elif cmd == M.NAV_LOITER_UNLIM:
        p3 = s.radius_m or 0.0
    elif cmd == M.DO_CHANGE_SPEED:
        p1, p2 = 1.0, s.speed_mps
    elif cmd == M.DO_JUMP:
        p1, p2 = float(s.to), float(1 if s.repeat is None else s.repeat)
    frame = (
        M.FRAME_MISSION
        if cmd in (M.DO_CHANGE_SPEED, M.DO_JUMP, M.NAV_DELAY, M.NAV_RETURN_TO_LAUNCH)
        else _FRAMES[s.alt_frame]
    )
    return MissionItem(
        seq=seq,
        command=cmd,
        frame=frame,
        param1=p1,
        param2=p2,
        param3=p3,
        lat_deg=lat or 0.0,
        lon_deg=lon or 0.0,
        alt_m=s.alt_m or 0.0,
    )


def resolve_file(name: str, base_dir: Path | None) -> Path:
    path = Path(name)
    if path.is_absolute():
        return path
    return (base_dir or DEFAULT_SCENARIOS_DIR) / path


def group_items(
    group: NodeGroup, origin: tuple[float, float, float], base_dir: Path | None = None
) -> list[MissionItem]:
    m = group.mission
    if m is None:
        return []
    if m.file is not None:
        return load_mission_file(resolve_file(m.file, base_dir))
    return [spec_to_item(k, s, origin) for k, s in enumerate(m.items)]


def shift_items(
    items: list[MissionItem], d_north: float, d_east: float, origin: tuple[float, float, float]
) -> list[MissionItem]:
    frame = LocalFrame(*origin)
    out = []
    for it in items:
        if it.command in M.NAV_COMMANDS and not (it.lat_deg == 0 and it.lon_deg == 0):
            n, e, d = frame.ned(it.lat_deg, it.lon_deg, frame.alt_m)
            lat, lon, _ = frame.geodetic(n + d_north, e + d_east, d)
            it = MissionItem(**{**it.__dict__, "lat_deg": float(lat), "lon_deg": float(lon)})
        out.append(it)
    return out


def check_missions(scenario: Scenario, base_dir: Path | None) -> tuple[Scenario, list[tuple[str, str]]]:
    """Load mission files (made absolute in the returned scenario), check items and parameters."""
    problems: list[tuple[str, str]] = []
    groups = list(scenario.groups)
    origin = (scenario.origin.lat_deg, scenario.origin.lon_deg, scenario.origin.alt_m)
    for i, g in enumerate(scenario.groups):
        m = g.mission
        if m is None:
            continue
        where = f"groups[{i}].mission"
        if m.file is not None:
            path = resolve_file(m.file, base_dir)
            groups[i] = g.model_copy(update={"mission": m.model_copy(update={"file": str(path)})})
        try:
            items = group_items(groups[i], origin, base_dir)
        except MissionFileError as exc:
            problems.append((f"{where}.file", str(exc)))
            continue
        reason = M.validate_mission(items)
        if reason:
            problems.append((f"{where}.items", reason))
        try:
            vtype = resolve_model(g.model).type
        except Exception:  # unknown models are reported by the caller
            continue
        store = ParamStore(vtype, g.model)
        for name, value in m.params.items():
            if not is_known(name) or name not in store:
                problems.append(
                    (f"{where}.params.{name}", f"unknown parameter for a {vtype.replace('_', '-')} vehicle")
                )
                continue
            why = store.check(name, value)
            if why:
                problems.append((f"{where}.params.{name}", why))
    return scenario.model_copy(update={"groups": groups}), problems


def apply_missions(sim, base_dir: Path | None = None) -> None:
    """Upload each group's mission to its nodes; set parameters; autostart (mode Mission + arm).

    The commands go through the shard boundary like anybody's (``Simulation.submit``), all
    applied at frame 0 in one boundary; a mission a node refuses (or will not fly) raises."""
    scenario = sim.scenario
    origin = (scenario.origin.lat_deg, scenario.origin.lon_deg, scenario.origin.alt_m)
    table = sim.latest.autopilot
    uploads: list[tuple[str, list]] = []
    index = 0
    for g in scenario.groups:
        count = g.count
        nodes = list(range(index, index + count))
        index += count
        if g.mission is None:
            continue
        items = group_items(g, origin, base_dir)
        if g.positions is not None:
            cn = float(np.mean([p.north_m for p in g.positions]))
            ce = float(np.mean([p.east_m for p in g.positions]))
        else:
            cn, ce = g.layout.center.north_m, g.layout.center.east_m
        for node in nodes:
            if table is None or not table.has_autopilot(node):
                continue
            for name, value in g.mission.params.items():
                sim.submit(node, ParamSet(name, value))
            mine = items
            if g.mission.formation and count > 1:
                st = sim.latest.states[node]
                n, e, _ = LocalFrame(*origin).ned(st[0], st[1], origin[2])
                mine = shift_items(items, float(n) - cn, float(e) - ce, origin)
            result: list = []
            uploads.append((g.name, result))
            sim.submit(node, MissionUpload(tuple(mine)), result.append)
            if g.mission.autostart:  # arms once the preflight checks pass (the estimator has converged)
                sim.submit(node, SetMode(FlightMode.MISSION))
                sim.submit(node, ArmWhenReady())
    sim.apply_pending()
    for name, (result,) in uploads:
        if not result.ok or result.warning:  # a scenario's mission must be one the node will fly
            raise ValueError(f"group {name!r}: mission refused: {result.reason or result.warning}")
