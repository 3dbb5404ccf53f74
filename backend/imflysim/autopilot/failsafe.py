"""Failsafes: what the autopilot does by itself when the battery runs down or offboard control stops.

- **Battery** (PX4 ``BAT_LOW_THR``, ``BAT_CRIT_THR``, ``BAT_EMERGEN_THR``, ``COM_LOW_BAT_ACT``):
  the remaining charge passes three levels, each said once (STATUSTEXT) as it is reached;
  the group watches for the next threshold (``Group.bat_next``), so no per-vehicle Python
  runs until it is crossed. In the air, COM_LOW_BAT_ACT 2 lands at *critical*, 3 returns
  at *critical* and lands at *emergency* (0 and 1 only warn). A recharged battery
  (``SetBattery``) re-arms the lower thresholds.
- **Offboard loss** (``COM_OF_LOSS_T``): in Offboard, no setpoint for this long (simulated
  time) switches to Hold.
- **Position loss** (the estimator's horizontal position invalid: GPS lost past EKF2_NOAID_TOUT):
  PX4's commander falls back from a mode that needs a position through Return and Land to the first
  mode that runs without one, Descend (``failsafe.cpp`` ``checkModeFallback``, ``framework.cpp``),
  reported as AUTO.LAND and announced "Failsafe activated: Autopilot disengaged, switching to
  Descend". A multicopter descends level at MPC_LAND_SPEED, heading held (``FlightTaskDescend``),
  until its land detector and COM_DISARM_LAND; a fixed wing circles at FW_GPSF_R holding its
  altitude for FW_GPSF_LT, then sinks at :data:`FW_GPSF_SINK_MPS` on the same bank
  (``control_auto_fixed_bank_alt_hold`` / ``control_auto_descend``). A position back in the air
  takes the intended mode up again. (COM_POSCTL_NAVL only changes Position mode's fallback, a stick
  mode this simulation refuses.)

:class:`BatteryFailsafe` holds one vehicle's level; :func:`offboard_lost` is the one test
of the offboard timeout.
"""

from __future__ import annotations

import enum
import math

from imflysim.autopilot.interface import FlightMode

POSITION_LOSS_MODE = FlightMode.DESCEND
"""Where PX4's mode fallback ends without a horizontal position (NAVIGATION_STATE_DESCEND)."""
POSITION_LOSS_TEXT = "Failsafe activated: Autopilot disengaged, switching to Descend"
"""PX4's event ``commander_failsafe_enter_autopilot_disengaged`` for Descend, sent as STATUSTEXT (CRITICAL)."""
FW_GPSF_SINK_MPS = 0.5
"""PX4's fixed-wing Descend sink rate, hard-coded in ``control_auto_descend`` (not a parameter)."""


class BatteryLevel(enum.IntEnum):
    OK = 0
    LOW = 1
    CRITICAL = 2
    EMERGENCY = 3


LEVEL_NAMES = {BatteryLevel.LOW: "low", BatteryLevel.CRITICAL: "critical", BatteryLevel.EMERGENCY: "emergency"}
_THRESHOLDS = (
    (BatteryLevel.EMERGENCY, "BAT_EMERGEN_THR"),
    (BatteryLevel.CRITICAL, "BAT_CRIT_THR"),
    (BatteryLevel.LOW, "BAT_LOW_THR"),
)
_NEXT = {BatteryLevel.OK: "BAT_LOW_THR", BatteryLevel.LOW: "BAT_CRIT_THR", BatteryLevel.CRITICAL: "BAT_EMERGEN_THR"}


def battery_level(remaining: float, params) -> BatteryLevel:
    """The level a remaining charge (0..1) is at."""
    for level, name in _THRESHOLDS:
        if remaining <= params[name]:
            return level
    return BatteryLevel.OK


def battery_action(level: BatteryLevel, action: int, mode: FlightMode) -> FlightMode | None:
    """The mode COM_LOW_BAT_ACT ``action`` switches to on reaching ``level`` in ``mode`` (None: none)."""
    if mode is POSITION_LOSS_MODE:  # Return and Land cannot run without a position: Descend goes on
        return None
    if action == 2 and level >= BatteryLevel.CRITICAL and mode is not FlightMode.LAND:
        return FlightMode.LAND
    if action == 3 and level == BatteryLevel.CRITICAL and mode not in (FlightMode.RTL, FlightMode.LAND):
        return FlightMode.RTL
    if action == 3 and level >= BatteryLevel.EMERGENCY and mode is not FlightMode.LAND:
        return FlightMode.LAND
    return None


def offboard_lost(time_s: float, last_setpoint_s: float, params) -> bool:
    """Whether the offboard setpoint stream has stopped (COM_OF_LOSS_T, simulated time)."""
    return time_s - last_setpoint_s > params["COM_OF_LOSS_T"]


class BatteryFailsafe:
    """One vehicle's battery level and the threshold the group watches for next."""

    def __init__(self) -> None:
        self.level = BatteryLevel.OK

    def next_threshold(self, params) -> float:
        """The remaining charge at which the next level starts (−inf: none left)."""
        name = _NEXT.get(self.level)
        return params[name] if name is not None else -math.inf

    def rise(self, remaining: float, params) -> BatteryLevel | None:
        """The new level if ``remaining`` is past the next threshold (None: no change)."""
        level = battery_level(remaining, params)
        if level <= self.level:
            return None
        self.level = level
        return level

    def recharge(self, remaining: float, params) -> None:
        """A recharged battery (fault injection released): the lower thresholds count again."""
        level = battery_level(remaining, params)
        if level < self.level:
            self.level = level
