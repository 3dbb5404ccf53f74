"""Arming checks: whether each vehicle of a group may arm now, and why not (PX4's preflight checks).

The checks run in a fixed order and the first that fails is the vehicle's
:class:`ArmCheck`; :func:`evaluate` gives every vehicle's at once from the group's
arrays, so the same code answers an ARM command (one vehicle) and fills the status
table every snapshot (SYS_STATUS' pre-arm bit, the referee's Ready column). The
checks, in order:

1. the vehicle crashed;
2. it is under direct actuator control (``Simulation.set_actuators``);
3. no position estimate (no home yet: ``NO_POSITION``; or the estimate has not converged:
   ``NOT_CONVERGED``), unless COM_ARM_WO_GPS;
4. the battery is at or below BAT_LOW_THR;
5. the mode cannot be armed in (Return, Land, and the stick modes);
6. Mission mode without a mission, or with one PX4's feasibility checks reject;
7. the vehicle is in the air (arming is a landed-only action).
"""

from __future__ import annotations

import enum

import numpy as np

from imflysim.autopilot.interface import FLIGHT_MODES, MODE_CODES, FlightMode


class ArmCheck(enum.IntEnum):
    READY = 0
    CRASHED = 1
    DIRECT = 2
    NO_POSITION = 3
    BATTERY_LOW = 4
    MODE = 5
    NO_MISSION = 6
    MISSION_INVALID = 7
    IN_AIR = 8
    NOT_CONVERGED = 9
    """Home is set but the estimate is not valid (the EKF aligning); checked right after NO_POSITION."""


NOT_ARMABLE = (FlightMode.RTL, FlightMode.LAND, FlightMode.MANUAL, FlightMode.STABILIZED, FlightMode.ALTCTL)
_NOT_ARMABLE_CODES = tuple(MODE_CODES[m] for m in NOT_ARMABLE)
_MISSION = MODE_CODES[FlightMode.MISSION]
PARAMS = ("COM_ARM_WO_GPS", "BAT_LOW_THR")
"""The parameters the checks read (kept in the group's ``arm_params`` arrays)."""


def evaluate(g) -> np.ndarray:
    """Every vehicle's first failing :class:`ArmCheck` of group ``g`` (after its first outer step)."""
    return checks(
        g.mode_code,
        g.alive,
        g.direct,
        g.home_set,
        g.est.valid,
        g.arm_params["COM_ARM_WO_GPS"],
        g.battery_remaining(),
        g.arm_params["BAT_LOW_THR"],
        g.mission_count,
        g.mission_infeasible,
        g.landed,
    )


def checks(
    mode: np.ndarray,
    alive: np.ndarray,
    direct: np.ndarray,
    home_set: np.ndarray,
    estimate_valid: np.ndarray,
    arm_without_gps: np.ndarray,
    battery_remaining: np.ndarray,
    battery_low: np.ndarray,
    mission_count: np.ndarray,
    mission_infeasible: np.ndarray,
    landed: np.ndarray,
) -> np.ndarray:
    """The first failing :class:`ArmCheck` of each row (int8; ``READY``: may arm), from plain arrays:
    the group's (an ARM command) or a status table's (what the snapshot reports)."""
    not_armable = np.zeros(len(mode), dtype=bool)
    for code in _NOT_ARMABLE_CODES:
        not_armable |= mode == code
    mission_mode = mode == _MISSION
    failing = (
        (ArmCheck.CRASHED, ~alive),
        (ArmCheck.DIRECT, direct),
        (ArmCheck.NO_POSITION, ~home_set & (arm_without_gps == 0)),
        (ArmCheck.NOT_CONVERGED, ~estimate_valid & (arm_without_gps == 0)),
        (ArmCheck.BATTERY_LOW, battery_remaining <= battery_low),
        (ArmCheck.MODE, not_armable),
        (ArmCheck.NO_MISSION, mission_mode & (mission_count == 0)),
        (ArmCheck.MISSION_INVALID, mission_mode & mission_infeasible),
        (ArmCheck.IN_AIR, ~landed),
    )
    codes = np.zeros(len(mode), dtype=np.int8)
    for check, bad in reversed(failing):  # the first failing check wins
        codes = np.where(bad, np.int8(check), codes)
    return codes


def reason(check: ArmCheck, battery_remaining: float, mode: FlightMode | int, mission_infeasible: str = "") -> str:
    """Why a vehicle may not arm ("" when it may), as PX4 words it after "Arming denied: "."""
    check = ArmCheck(check)
    if check is ArmCheck.READY:
        return ""
    if check is ArmCheck.CRASHED:
        return "vehicle crashed"
    if check is ArmCheck.DIRECT:
        return "under direct actuator control"
    if check is ArmCheck.NO_POSITION:
        return "no position estimate (home not set)"
    if check is ArmCheck.NOT_CONVERGED:
        return "estimate not converged (EKF: alignment, 3D fix, position, tilt and heading accuracy)"
    if check is ArmCheck.BATTERY_LOW:
        return f"battery low ({battery_remaining * 100:.0f} % ≤ BAT_LOW_THR)"
    if check is ArmCheck.MODE:
        mode = mode if isinstance(mode, FlightMode) else FLIGHT_MODES[int(mode)]
        return f"mode {mode.value} is not armable"
    if check is ArmCheck.NO_MISSION:
        return "no mission"
    if check is ArmCheck.MISSION_INVALID:
        return f"mission not valid: {mission_infeasible}"
    return "vehicle is in the air (landed-only check)"
