"""Missions: the MAVLink commands the executor flies and the checks an upload must pass.

Items are :class:`~imflysim.autopilot.interface.MissionItem` (``MISSION_ITEM_INT``
semantics). Two checks, both giving the reason a refusal is sent with:

- :func:`validate_mission`, on the items alone (also run on scenario files): an
  unsupported command or frame, a bad position, a DO_JUMP to a missing item or to
  itself, non-contiguous sequence numbers.
- :func:`check_feasibility`, on the items and the vehicle (home, ground, airframe,
  parameters): what PX4's navigator ``FeasibilityChecker`` rejects — the first waypoint
  farther from home than MIS_DIST_1WP, a takeoff item too low (NAV_ACC_RAD + 1 m) or
  after a position item, a mission that starts with a landing (multicopter on the
  ground; fixed wing always), a fixed-wing landing whose approach waypoint is not above
  the landing point, is not a waypoint, or is steeper than FW_LND_ANG, and missing
  takeoff/landing items that MIS_TKO_LAND_REQ requires — plus an item below the ground,
  which PX4 (knowing no terrain) only warns about as "below home" but which here would
  fly into the flat terrain. The reasons are PX4's texts (the MAVLink layer puts PX4's
  "Mission rejected: " in front).

As in PX4, a mission that fails these checks is stored (MISSION_ACK ACCEPTED, a
ground station can read it back and fix it) but not flown: the upload's result
carries the reason as a warning (sent as a CRITICAL STATUSTEXT), and starting the
mission is refused with it ("No valid mission available: ...").
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass

from imflysim.autopilot.interface import MissionItem

NAV_WAYPOINT = 16
NAV_LOITER_UNLIM = 17
NAV_LOITER_TURNS = 18
NAV_LOITER_TIME = 19
NAV_RETURN_TO_LAUNCH = 20
NAV_LAND = 21
NAV_TAKEOFF = 22
NAV_DELAY = 93
DO_JUMP = 177
DO_CHANGE_SPEED = 178

NAV_COMMANDS = {NAV_WAYPOINT, NAV_LOITER_UNLIM, NAV_LOITER_TURNS, NAV_LOITER_TIME, NAV_LAND, NAV_TAKEOFF}
"""Commands with a position."""
SUPPORTED = NAV_COMMANDS | {NAV_RETURN_TO_LAUNCH, NAV_DELAY, DO_JUMP, DO_CHANGE_SPEED}
IGNORED = {
    176,  # DO_SET_MODE
    179,  # DO_SET_HOME
    183,
    184,  # DO_SET_SERVO, DO_REPEAT_SERVO
    189,  # DO_LAND_START
    201,
    203,
    205,
    206,  # DO_SET_ROI, DO_DIGICAM_CONTROL, DO_MOUNT_CONTROL, DO_SET_CAM_TRIGG_DIST
    214,  # DO_SET_CAM_TRIGG_INTERVAL
    530,  # SET_CAMERA_MODE (QGroundControl's surveys start with one)
    2000,
    2001,
    2500,
    2501,  # image / video capture
}
"""Accepted and stepped over (no payloads or gimbals in the simulation yet)."""

NAMES = {
    NAV_WAYPOINT: "NAV_WAYPOINT",
    NAV_LOITER_UNLIM: "NAV_LOITER_UNLIM",
    NAV_LOITER_TURNS: "NAV_LOITER_TURNS",
    NAV_LOITER_TIME: "NAV_LOITER_TIME",
    NAV_RETURN_TO_LAUNCH: "NAV_RETURN_TO_LAUNCH",
    NAV_LAND: "NAV_LAND",
    NAV_TAKEOFF: "NAV_TAKEOFF",
    NAV_DELAY: "NAV_DELAY",
    DO_JUMP: "DO_JUMP",
    DO_CHANGE_SPEED: "DO_CHANGE_SPEED",
}
COMMAND_IDS = {v: k for k, v in NAMES.items()}

FRAME_GLOBAL = {0, 5}  # AMSL
FRAME_RELATIVE = {3, 6}  # above home
FRAME_TERRAIN = {10, 11}  # above ground (flat terrain: ground elevation)
FRAME_MISSION = 2  # MAV_FRAME_MISSION (no position)
FRAMES = FRAME_GLOBAL | FRAME_RELATIVE | FRAME_TERRAIN | {FRAME_MISSION}


def describe(item: MissionItem) -> str:
    return f"item {item.seq} ({NAMES.get(item.command, f'command {item.command}')})"


def validate_mission(items: list[MissionItem]) -> str:
    """Why the mission cannot be flown; an empty string when it can."""
    for k, it in enumerate(items):
        if it.seq != k:
            return f"item {k}: sequence number {it.seq}, expected {k}"
        if it.command not in SUPPORTED and it.command not in IGNORED:
            return f"{describe(it)}: unsupported command {it.command}"
        if it.command in NAV_COMMANDS:
            if it.frame not in FRAMES - {FRAME_MISSION}:
                return f"{describe(it)}: unsupported frame {it.frame}"
            if not all(math.isfinite(v) for v in (it.lat_deg, it.lon_deg, it.alt_m)):
                return f"{describe(it)}: position is not finite"
            if not (-90 <= it.lat_deg <= 90 and -180 <= it.lon_deg <= 180):
                return f"{describe(it)}: latitude/longitude out of range ({it.lat_deg}, {it.lon_deg})"
            if it.command != NAV_LAND and it.lat_deg == 0 and it.lon_deg == 0 and it.command != NAV_TAKEOFF:
                return f"{describe(it)}: no position (latitude and longitude are 0)"
        if it.command == DO_JUMP:
            target = it.param1
            if not math.isfinite(target) or target != int(target) or not 0 <= target < len(items):
                return f"{describe(it)}: jump target {target:g} is not an item of this mission (0..{len(items) - 1})"
            if int(target) == k:
                return f"{describe(it)}: jumps to itself"
            if not math.isfinite(it.param2) or it.param2 < -1:
                return f"{describe(it)}: repeat count {it.param2:g} must be -1 (forever) or ≥ 0"
        if it.command == DO_CHANGE_SPEED and not (math.isfinite(it.param2)):
            return f"{describe(it)}: speed is not finite"
        if it.command in (NAV_LOITER_TIME, NAV_LOITER_TURNS, NAV_DELAY) and not (
            math.isfinite(it.param1) and it.param1 >= 0
        ):
            return f"{describe(it)}: param1 must be ≥ 0"
    return ""


def nan_params_to_defaults(item: MissionItem) -> MissionItem:
    """PX4 reads a NaN param1..4 as "use the default" (QGroundControl and MAVSDK send NaN
    yaw on every waypoint); 0 means the default for every parameter this autopilot reads."""
    params = (item.param1, item.param2, item.param3, item.param4)
    if not any(math.isnan(v) for v in params):
        return item
    clean = [0.0 if math.isnan(v) else v for v in params]
    return dataclasses.replace(item, param1=clean[0], param2=clean[1], param3=clean[2], param4=clean[3])


def item_amsl(item: MissionItem, home_alt_amsl_m: float, ground_alt_amsl_m: float) -> float:
    """The item's altitude as metres AMSL."""
    if item.frame in FRAME_GLOBAL:
        return item.alt_m
    if item.frame in FRAME_TERRAIN:
        return ground_alt_amsl_m + item.alt_m
    return home_alt_amsl_m + item.alt_m


TAKEOFF_LAND_REQUIRED = {
    1: "Takeoff waypoint required.",
    2: "Landing waypoint/pattern required.",
    3: "Takeoff or Landing item missing.",
}
"""MIS_TKO_LAND_REQ 1..3: what is missing (4 is "both or neither", see :func:`check_feasibility`)."""


@dataclass(frozen=True)
class Feasibility:
    """What the feasibility checks know about the vehicle when a mission arrives."""

    fixed_wing: bool
    landed: bool
    home_alt_amsl_m: float
    ground_alt_amsl_m: float
    first_wp_max_m: float
    """MIS_DIST_1WP: the first position item's largest horizontal distance from home (≤ 0: no check)."""
    acceptance_radius_m: float
    """NAV_ACC_RAD: a takeoff item must climb at least 1 m more than this."""
    land_angle_deg: float
    """FW_LND_ANG: the steepest fixed-wing landing approach."""
    takeoff_land_req: int
    """MIS_TKO_LAND_REQ: 0 none, 1 takeoff, 2 landing, 3 both, 4 both or neither."""
    offset_from_home_m: Callable[[MissionItem], tuple[float, float]]
    """(north, east) of an item's position from home in the local frame, metres (latitude/longitude 0:
    where the vehicle is); for slopes near home."""
    distance_from_home_m: Callable[[MissionItem], float]
    """An item's distance from home along the ellipsoid, metres (latitude/longitude 0: where the vehicle is)."""


def _counts_as_position(item: MissionItem) -> bool:
    """PX4's "item with a position" for the takeoff-first rule: anything but DO items and delays."""
    return item.command not in IGNORED and item.command not in (NAV_DELAY, DO_JUMP, DO_CHANGE_SPEED)


def check_feasibility(items: list[MissionItem], f: Feasibility) -> str:
    """Why PX4 would not fly ``items`` on this vehicle (see the module docstring); "" when it would."""
    first_wp_checked = found_position = has_takeoff = landing_valid = False
    previous: MissionItem | None = None
    for k, it in enumerate(items):
        cmd, has_pos = it.command, it.command in NAV_COMMANDS
        if k == 0 and cmd == NAV_LAND and (f.fixed_wing or f.landed):
            return "starts with landing"
        if has_pos and not first_wp_checked:
            first_wp_checked = True
            if f.first_wp_max_m > 0:
                d = f.distance_from_home_m(it)
                if d >= f.first_wp_max_m:
                    return f"First waypoint too far away: {int(d)}m, {int(f.first_wp_max_m)} max"
        alt_amsl = item_amsl(it, f.home_alt_amsl_m, f.ground_alt_amsl_m)
        if has_pos and cmd != NAV_LAND and alt_amsl < f.ground_alt_amsl_m:  # a land item's altitude is not flown
            return f"{describe(it)} is below the ground ({alt_amsl:.1f} m AMSL, ground {f.ground_alt_amsl_m:.1f} m)"
        if cmd == NAV_TAKEOFF:
            climb = alt_amsl - f.home_alt_amsl_m
            if climb - 1.0 < f.acceptance_radius_m:
                return f"Takeoff altitude too low! {climb:.1f} m, minimum {f.acceptance_radius_m + 1.0:.1f} m"
            if found_position:
                return "takeoff not first waypoint item"
            has_takeoff = True
        found_position = found_position or _counts_as_position(it)
        if cmd == NAV_LAND and k > 0:
            if f.fixed_wing and previous is not None and previous.command in NAV_COMMANDS:
                reason = _fixed_wing_approach(previous, it, f)
                if reason:
                    return reason
            landing_valid = True
        previous = it
    req = f.takeoff_land_req
    if req in TAKEOFF_LAND_REQUIRED:
        if (req in (1, 3) and not has_takeoff) or (req in (2, 3) and not landing_valid):
            return TAKEOFF_LAND_REQUIRED[req]
    if req == 4 and has_takeoff != landing_valid:
        return "Add Landing item or remove Takeoff." if has_takeoff else "Add Takeoff item or remove Landing."
    return ""


def _fixed_wing_approach(entrance: MissionItem, land: MissionItem, f: Feasibility) -> str:
    """PX4's fixed-wing landing approach rules for the position item before a land item."""
    if land.lat_deg == 0 and land.lon_deg == 0:
        return ""  # land straight ahead, wherever the vehicle is: no approach to check
    land_amsl = item_amsl(land, f.home_alt_amsl_m, f.ground_alt_amsl_m)
    entrance_amsl = item_amsl(entrance, f.home_alt_amsl_m, f.ground_alt_amsl_m)
    height = entrance_amsl - land_amsl
    if height < 1e-6:
        return "the approach waypoint must be above the landing point."
    if entrance.command != NAV_WAYPOINT:
        return "unsupported landing approach entrance waypoint type. Only ORBIT_TO_ALT or WAYPOINT allowed."
    (n0, e0), (n1, e1) = f.offset_from_home_m(entrance), f.offset_from_home_m(land)
    max_slope = math.tan(math.radians(f.land_angle_deg + 0.1))
    if height / max(math.hypot(n1 - n0, e1 - e0), 1e-6) > max_slope:
        return f"the landing glide slope is steeper than the vehicle setting of {f.land_angle_deg:.1f} degrees."
    return ""
