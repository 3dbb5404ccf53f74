"""Failsafes: what the autopilot does by itself when the battery runs down, offboard control or the data link stops.

- **Battery** (PX4 ``BAT_LOW_THR``, ``BAT_CRIT_THR``, ``BAT_EMERGEN_THR``, ``COM_LOW_BAT_ACT``):
  the remaining charge passes three levels, each said once (STATUSTEXT) as it is reached;
  the group watches for the next threshold (``Group.bat_next``), so no per-vehicle Python
  runs until it is crossed. In the air, COM_LOW_BAT_ACT 2 lands at *critical*, 3 returns
  at *critical* and lands at *emergency* (0 and 1 only warn). A recharged battery
  (``SetBattery``) re-arms the lower thresholds.
- **Offboard loss** (``COM_OF_LOSS_T``): in Offboard, no setpoint for this long (simulated
  time) switches to Hold.
- **Data-link loss** (``NAV_DLL_ACT``, ``COM_DL_LOSS_T``, ``COM_DLL_EXCEPT``, ``COM_FAIL_ACT_T``;
  PX4's ``failsafe.cpp`` ``checkStateAndMode`` and ``framework.cpp``): no ground-station HEARTBEAT for
  COM_DL_LOSS_T is a loss. In the air, armed, and in a mode that COM_DLL_EXCEPT does not except (bit 0
  Mission; 1 the auto modes Hold, Takeoff, Land, Return, Descend; 2 Offboard; 3 and 4 are PX4's
  external modes and Altitude Cruise, which this autopilot has not) and not landing, the action is
  taken: Hold, Return or Land after holding COM_FAIL_ACT_T seconds ("Failsafe activated: entering
  Hold for N seconds"), terminate or disarm at once. The delay comes from PX4's pot
  (``updateStartDelay``): it drains while a delay runs and refills at a quarter of the time since, up
  to COM_FAIL_ACT_T, so a link that toggles cannot put the action off for ever. A mode switch by the
  user during the delay takes over (no action); a link regained during the delay does not cancel it
  (PX4 keeps an action that clears on a mode change). A loss in an excepted mode acts once the
  vehicle leaves that mode with the link still lost.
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
of the offboard timeout; :class:`DatalinkFailsafe` is one vehicle's data-link-loss failsafe.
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


class DllAction(enum.IntEnum):
    """PX4's ``NAV_DLL_ACT`` values (commander_params.yaml; 4 is unused there and only warns here, like 0)."""

    DISABLED = 0
    HOLD = 1
    RETURN = 2
    LAND = 3
    TERMINATE = 5
    DISARM = 6


DELAYED_DLL_ACTIONS = frozenset({DllAction.HOLD, DllAction.RETURN, DllAction.LAND})
"""The actions PX4 puts off by COM_FAIL_ACT_T (terminate and disarm never wait: ``getSelectedAction``)."""


class DllException(enum.IntFlag):
    """PX4's ``COM_DLL_EXCEPT`` bits: the modes in which a data-link loss is ignored (``isFailsafeIgnored``)."""

    MISSION = 1
    AUTO_MODES = 2
    OFFBOARD = 4
    EXTERNAL_MODE = 8
    ALTITUDE_CRUISE = 16


_EXCEPTION_OF_MODE = {
    FlightMode.MISSION: DllException.MISSION,
    FlightMode.HOLD: DllException.AUTO_MODES,
    FlightMode.TAKEOFF: DllException.AUTO_MODES,
    FlightMode.LAND: DllException.AUTO_MODES,
    FlightMode.RTL: DllException.AUTO_MODES,
    FlightMode.DESCEND: DllException.AUTO_MODES,
    FlightMode.OFFBOARD: DllException.OFFBOARD,
}
"""The COM_DLL_EXCEPT bit that covers each mode."""
FAIL_ACT_T_MIN_S = 0.1
"""COM_FAIL_ACT_T at or below this is no delay (``checkFailsafe``: ``_param_com_fail_act_t.get() > 0.1f``)."""


def dll_action(value: float) -> DllAction:
    """NAV_DLL_ACT as an action (an unused value, such as 4, only warns)."""
    try:
        return DllAction(int(value))
    except ValueError:
        return DllAction.DISABLED


def dll_ignored(mode: FlightMode, exceptions: float) -> bool:
    """Whether a data-link loss takes no action in ``mode``: one of COM_DLL_EXCEPT's modes, or Land
    (PX4 ignores the loss while landing: ``dll_loss_ignored_land``)."""
    if mode is FlightMode.LAND:
        return True
    bit = _EXCEPTION_OF_MODE.get(mode)
    return bit is not None and bool(int(exceptions) & bit)


class DatalinkPhase(enum.Enum):
    """Where one vehicle's data-link-loss failsafe stands."""

    IDLE = "idle"
    """No action taken or pending (the link is up, or lost in a mode or state that takes none)."""
    DELAY = "delay"
    """Holding for the delay; the action follows at ``action_at_s``."""
    DONE = "done"
    """The action was taken, or the user took over during the delay: nothing more until the link is back."""


class DatalinkFailsafe:
    """One vehicle's data-link-loss failsafe: its phase, the pending action and PX4's delay pot."""

    def __init__(self, fail_act_t_s: float = 5.0) -> None:
        self.phase = DatalinkPhase.IDLE
        self.action = DllAction.DISABLED
        """The action taken, or the one the delay puts off."""
        self.action_at_s = math.inf
        """When the pending action is taken (inf: none pending)."""
        self.pot_s = float(fail_act_t_s)
        """PX4's ``_current_start_delay``: the delay the next failsafe gets, as of ``pot_at_s``."""
        self.pot_at_s = math.inf
        """When the pot last changed (inf: full since the parameters were set)."""
        self.delay_started_s = math.nan

    def configure(self, fail_act_t_s: float) -> None:
        """The parameters changed: the pot is full again (PX4's ``FailsafeBase::updateParams``)."""
        self.pot_s = float(fail_act_t_s)
        self.pot_at_s = math.inf

    def delay_for(self, t_s: float, fail_act_t_s: float) -> float:
        """The delay a failsafe that starts at ``t_s`` gets: the pot, refilled at ¼ of the time since."""
        if fail_act_t_s <= FAIL_ACT_T_MIN_S:
            return 0.0
        refill = 0.0 if math.isinf(self.pot_at_s) else (t_s - self.pot_at_s) / 4.0
        return max(0.0, min(float(fail_act_t_s), self.pot_s + refill))

    def start(self, t_s: float, action: DllAction, fail_act_t_s: float) -> float:
        """Trigger ``action`` at ``t_s``; returns the delay (0: take the action now)."""
        self.action = action
        delay = self.delay_for(t_s, fail_act_t_s) if action in DELAYED_DLL_ACTIONS else 0.0
        if delay <= 0.0:
            self.phase = DatalinkPhase.DONE
            self.action_at_s = math.inf
            return 0.0
        self.phase = DatalinkPhase.DELAY
        self.pot_s, self.pot_at_s = delay, t_s
        self.delay_started_s = t_s
        self.action_at_s = t_s + delay
        return delay

    def end_delay(self, t_s: float) -> None:
        """The delay is over (its action taken, or the user took over): the pot drained by what ran."""
        if self.phase is DatalinkPhase.DELAY:
            self.pot_s = max(0.0, self.pot_s - (t_s - self.delay_started_s))
            self.pot_at_s = t_s
        self.phase = DatalinkPhase.DONE
        self.action_at_s = math.inf

    def reset(self, t_s: float) -> None:
        """Back to idle (the link regained after the action, or disarmed); a pending delay ends."""
        if self.phase is DatalinkPhase.DELAY:
            self.end_delay(t_s)
        self.phase = DatalinkPhase.IDLE
        self.action = DllAction.DISABLED
