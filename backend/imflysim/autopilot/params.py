"""PX4 parameters: names, types, defaults, ranges and descriptions, per airframe.

A :class:`ParamStore` holds one vehicle's values. The table below is the subset of
PX4's parameters this autopilot implements (every one of them changes behaviour);
defaults and ranges are PX4's (v1.14 parameter reference) unless an airframe
override says otherwise — PX4 airframe files set such values too, and here the
airframe value is also reported as the default. Sets are checked against the type
and range; an unknown name or a bad value is refused with the current value and a
reason, and changes nothing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from imflysim.autopilot.interface import ParamInfo

COMMON, MC, FW = "common", "mc", "fw"


@dataclass(frozen=True)
class ParamDef:
    name: str
    type: str  # "int32" | "float"
    default: float
    min: float | None
    max: float | None
    unit: str
    description: str
    group: str = COMMON


def _f(name, default, lo, hi, unit, desc, group=COMMON):
    return ParamDef(name, "float", float(default), lo, hi, unit, desc, group)


def _i(name, default, lo, hi, desc, group=COMMON):
    return ParamDef(name, "int32", float(default), lo, hi, "", desc, group)


PARAMS: tuple[ParamDef, ...] = (
    # -- navigator / mission / return (common) ------------------------------------------
    _f(
        "NAV_ACC_RAD",
        10.0,
        0.05,
        200.0,
        "m",
        "Acceptance radius: horizontal distance at which a waypoint counts as reached "
        "(a waypoint's param2 overrides it)",
    ),
    _f("NAV_MC_ALT_RAD", 0.8, 0.05, 200.0, "m", "Multicopter altitude acceptance radius", MC),
    _f("NAV_FW_ALT_RAD", 10.0, 0.05, 200.0, "m", "Fixed-wing altitude acceptance radius", FW),
    _f(
        "NAV_LOITER_RAD",
        80.0,
        25.0,
        1000.0,
        "m",
        "Loiter radius (fixed wing): Hold, Return and loiter items without a radius",
        FW,
    ),
    _f("NAV_L1_PERIOD", 20.0, 7.0, 50.0, "s", "L1 period: the path-following controller's response time", FW),
    _f("NAV_L1_DAMPING", 0.75, 0.6, 0.9, "", "L1 damping", FW),
    _f(
        "MIS_TAKEOFF_ALT",
        2.5,
        0.0,
        80.0,
        "m",
        "Minimum take-off altitude above home (Takeoff mode; missions started on the ground without takeoff)",
    ),
    _f("MIS_DIST_1WP", 900.0, 0.0, 10000.0, "m", "Farthest first waypoint from home; farther: not flown (0: off)"),
    _i("MIS_TKO_LAND_REQ", 0, 0, 4, "Mission needs 0 nothing, 1 a takeoff, 2 a landing, 3 both, 4 both or neither"),
    _f(
        "RTL_RETURN_ALT",
        60.0,
        0.0,
        150.0,
        "m",
        "Return altitude above home: the vehicle climbs to it (if lower) before flying home",
    ),
    _f(
        "RTL_DESCEND_ALT",
        30.0,
        2.0,
        100.0,
        "m",
        "Return descend altitude above home: loiter/hover altitude before landing",
    ),
    _f(
        "RTL_LAND_DELAY",
        0.0,
        -1.0,
        300.0,
        "s",
        "Return: time to wait at RTL_DESCEND_ALT before landing (-1: wait forever)",
    ),
    _i(
        "RTL_TYPE",
        0,
        0,
        1,
        "Return type (fixed wing): 0 return home and land straight in along the take-off direction "
        "(or loiter when RTL_LAND_DELAY is -1), 1 return home and loiter",
    ),
    _f("COM_DISARM_LAND", 2.0, -1.0, 20.0, "s", "Time after landing before the vehicle disarms itself (-1: never)"),
    _f(
        "COM_OF_LOSS_T",
        1.0,
        0.0,
        60.0,
        "s",
        "Offboard loss timeout: no setpoint for this long (simulated time) switches to Hold",
    ),
    _i("COM_ARM_WO_GPS", 0, 0, 1, "Allow arming without a position estimate (0: refuse)"),
    _i(
        "COM_DL_LOSS_T",
        10,
        5,
        300,
        "GCS connection loss time: no ground-station HEARTBEAT for this long (simulated s) is a data-link loss",
    ),
    _i(
        "NAV_DLL_ACT",
        0,
        0,
        6,
        "Data-link loss action: 0 disabled, 1 Hold, 2 Return, 3 Land, 5 terminate (disarm), 6 disarm",
    ),
    _i(
        "COM_DLL_EXCEPT",
        0,
        0,
        31,
        "Data-link loss exceptions (bitmask): modes in which a data-link loss takes no action; "
        "1 Mission, 2 auto modes (Hold, Takeoff, Land, Return, Descend), 4 Offboard, 8 external modes, "
        "16 Altitude Cruise",
    ),
    _f(
        "COM_FAIL_ACT_T",
        5.0,
        0.0,
        25.0,
        "s",
        "Failsafe delay: hold this long before a data-link-loss Hold, Return or Land (0: none; simulated time)",
    ),
    _i(
        "COM_LOW_BAT_ACT",
        0,
        0,
        3,
        "Low-battery action: 0 warn, 2 land at critical, 3 return at critical and land at emergency",
    ),
    _f(
        "BAT_LOW_THR",
        0.15,
        0.12,
        0.5,
        "",
        "Battery low threshold (fraction remaining): warning, and arming is refused below it",
    ),
    _f("BAT_CRIT_THR", 0.07, 0.05, 0.25, "", "Battery critical threshold (fraction remaining)"),
    _f("BAT_EMERGEN_THR", 0.05, 0.03, 0.1, "", "Battery emergency threshold (fraction remaining)"),
    _f("BAT1_CAPACITY", 5000.0, -1.0, 100000.0, "mAh", "Battery capacity"),
    _i("BAT1_N_CELLS", 3, 1, 16, "Number of cells in series"),
    _f("BAT1_V_CHARGED", 4.05, 0.0, 5.0, "V", "Cell voltage when full"),
    _f("BAT1_V_EMPTY", 3.6, 0.0, 5.0, "V", "Cell voltage when empty (under load)"),
    _f("BAT1_R_INTERNAL", 0.005, -1.0, 0.2, "Ohm", "Internal resistance per cell (voltage sag under load)"),
    # -- multicopter position control -----------------------------------------------------
    _f("MPC_XY_P", 0.95, 0.0, 2.0, "1/s", "Horizontal position gain", MC),
    _f("MPC_Z_P", 1.0, 0.0, 1.5, "1/s", "Vertical position gain", MC),
    _f("MPC_XY_VEL_P_ACC", 1.8, 1.2, 5.0, "1/s", "Horizontal velocity P gain (velocity error → acceleration)", MC),
    _f("MPC_XY_VEL_I_ACC", 0.4, 0.0, 60.0, "1/s²", "Horizontal velocity I gain", MC),
    _f("MPC_XY_VEL_D_ACC", 0.2, 0.1, 2.0, "", "Horizontal velocity D gain", MC),
    _f("MPC_Z_VEL_P_ACC", 4.0, 2.0, 15.0, "1/s", "Vertical velocity P gain", MC),
    _f("MPC_Z_VEL_I_ACC", 2.0, 0.2, 3.0, "1/s²", "Vertical velocity I gain", MC),
    _f("MPC_Z_VEL_D_ACC", 0.0, 0.0, 2.0, "", "Vertical velocity D gain", MC),
    _f("MPC_XY_CRUISE", 5.0, 3.0, 20.0, "m/s", "Horizontal cruise speed in missions and Return", MC),
    _f(
        "MPC_XY_VEL_MAX",
        12.0,
        0.0,
        20.0,
        "m/s",
        "Maximum horizontal speed (bounds every horizontal velocity setpoint)",
        MC,
    ),
    _f("MPC_Z_VEL_MAX_UP", 3.0, 0.5, 8.0, "m/s", "Maximum climb rate", MC),
    _f("MPC_Z_VEL_MAX_DN", 1.5, 0.5, 4.0, "m/s", "Maximum descent rate", MC),
    _f("MPC_TKO_SPEED", 1.5, 1.0, 5.0, "m/s", "Take-off climb rate", MC),
    _f("MPC_LAND_SPEED", 0.7, 0.6, 3.0, "m/s", "Landing descent rate (below MPC_LAND_ALT2)", MC),
    _f(
        "MPC_LAND_ALT1",
        10.0,
        0.0,
        122.0,
        "m",
        "Altitude above home below which the descent slows towards MPC_LAND_SPEED",
        MC,
    ),
    _f("MPC_LAND_ALT2", 5.0, 0.0, 122.0, "m", "Altitude above home below which the descent is MPC_LAND_SPEED", MC),
    _f("MPC_THR_HOVER", 0.5, 0.1, 0.8, "", "Hover thrust (normalised collective)", MC),
    _f("MPC_THR_MIN", 0.12, 0.05, 0.5, "", "Minimum collective thrust in flight", MC),
    _f("MPC_THR_MAX", 1.0, 0.0, 1.0, "", "Maximum collective thrust", MC),
    _f("MPC_TILTMAX_AIR", 45.0, 20.0, 89.0, "deg", "Maximum tilt angle in flight", MC),
    _f("MPC_ACC_HOR", 3.0, 2.0, 15.0, "m/s²", "Horizontal acceleration limit in auto modes", MC),
    _f("MPC_YAWRAUTO_MAX", 45.0, 0.0, 360.0, "deg/s", "Maximum yaw rate in auto modes", MC),
    _f("MC_ROLL_P", 6.5, 0.0, 12.0, "1/s", "Roll attitude gain (runs inside JSBSim)", MC),
    _f("MC_PITCH_P", 6.5, 0.0, 12.0, "1/s", "Pitch attitude gain (runs inside JSBSim)", MC),
    _f("MC_YAW_P", 2.8, 0.0, 5.0, "1/s", "Yaw attitude gain", MC),
    _f("MC_ROLLRATE_P", 0.15, 0.01, 0.5, "", "Roll-rate P gain", MC),
    _f("MC_ROLLRATE_I", 0.2, 0.0, 10.0, "", "Roll-rate I gain", MC),
    _f("MC_ROLLRATE_D", 0.003, 0.0, 0.01, "", "Roll-rate D gain", MC),
    _f("MC_PITCHRATE_P", 0.15, 0.01, 0.6, "", "Pitch-rate P gain", MC),
    _f("MC_PITCHRATE_I", 0.2, 0.0, 10.0, "", "Pitch-rate I gain", MC),
    _f("MC_PITCHRATE_D", 0.003, 0.0, 0.01, "", "Pitch-rate D gain", MC),
    _f("MC_YAWRATE_P", 0.2, 0.0, 0.6, "", "Yaw-rate P gain", MC),
    _f("MC_YAWRATE_I", 0.1, 0.0, 10.0, "", "Yaw-rate I gain", MC),
    _f("MC_ROLLRATE_MAX", 220.0, 0.0, 1800.0, "deg/s", "Maximum roll rate", MC),
    _f("MC_PITCHRATE_MAX", 220.0, 0.0, 1800.0, "deg/s", "Maximum pitch rate", MC),
    _f("MC_YAWRATE_MAX", 200.0, 0.0, 1800.0, "deg/s", "Maximum yaw rate", MC),
    _f("LNDMC_Z_VEL_MAX", 0.5, 0.1, 10.0, "m/s", "Land detector: maximum vertical speed when landed", MC),
    _f("LNDMC_XY_VEL_MAX", 1.5, 0.1, 10.0, "m/s", "Land detector: maximum horizontal speed when landed", MC),
    # -- fixed wing -------------------------------------------------------------------------
    _f("FW_AIRSPD_TRIM", 15.0, 0.5, 40.0, "m/s", "Cruise (trim) airspeed", FW),
    _f("FW_AIRSPD_MIN", 10.0, 0.5, 40.0, "m/s", "Minimum airspeed", FW),
    _f("FW_AIRSPD_MAX", 20.0, 0.5, 40.0, "m/s", "Maximum airspeed", FW),
    _f("FW_AIRSPD_STALL", 7.0, 0.5, 40.0, "m/s", "Stall airspeed", FW),
    _f("FW_R_LIM", 50.0, 35.0, 65.0, "deg", "Maximum roll angle", FW),
    _f("FW_P_LIM_MAX", 30.0, 0.0, 60.0, "deg", "Maximum pitch angle", FW),
    _f("FW_P_LIM_MIN", -30.0, -60.0, 0.0, "deg", "Minimum pitch angle", FW),
    _f("FW_R_TC", 0.4, 0.4, 1.0, "s", "Roll time constant (inside JSBSim)", FW),
    _f("FW_P_TC", 0.4, 0.2, 1.0, "s", "Pitch time constant (inside JSBSim)", FW),
    _f("FW_RR_P", 0.05, 0.0, 1.0, "", "Roll-rate P gain", FW),
    _f("FW_RR_I", 0.1, 0.0, 10.0, "", "Roll-rate I gain", FW),
    _f("FW_RR_FF", 0.5, 0.0, 10.0, "", "Roll-rate feed-forward", FW),
    _f("FW_PR_P", 0.08, 0.0, 2.0, "", "Pitch-rate P gain", FW),
    _f("FW_PR_I", 0.1, 0.0, 10.0, "", "Pitch-rate I gain", FW),
    _f("FW_PR_FF", 0.5, 0.0, 10.0, "", "Pitch-rate feed-forward", FW),
    _f("FW_YR_P", 0.05, 0.0, 2.0, "", "Yaw-rate P gain (yaw damper)", FW),
    _f("FW_YR_FF", 0.3, 0.0, 10.0, "", "Yaw-rate feed-forward (turn coordination)", FW),
    _f("FW_R_RMAX", 70.0, 0.0, 90.0, "deg/s", "Maximum roll rate setpoint", FW),
    _f("FW_P_RMAX_POS", 60.0, 0.0, 90.0, "deg/s", "Maximum positive pitch rate setpoint", FW),
    _f("FW_P_RMAX_NEG", 60.0, 0.0, 90.0, "deg/s", "Maximum negative pitch rate setpoint", FW),
    _f("FW_THR_TRIM", 0.6, 0.0, 1.0, "", "Throttle at trim airspeed in level flight", FW),
    _f("FW_THR_MAX", 1.0, 0.0, 1.0, "", "Maximum throttle", FW),
    _f("FW_THR_MIN", 0.0, 0.0, 1.0, "", "Minimum throttle in flight", FW),
    _f("FW_T_CLMB_MAX", 5.0, 1.0, 15.0, "m/s", "TECS maximum climb rate (at FW_THR_MAX and trim airspeed)", FW),
    _f("FW_T_SINK_MAX", 5.0, 2.0, 15.0, "m/s", "TECS maximum sink rate", FW),
    _f("FW_T_SINK_MIN", 2.0, 1.0, 5.0, "m/s", "TECS minimum sink rate (idle throttle, trim airspeed)", FW),
    _f("FW_T_ALT_TC", 5.0, 2.0, 15.0, "s", "TECS altitude time constant", FW),
    _f("FW_T_TAS_TC", 5.0, 2.0, 15.0, "s", "TECS airspeed time constant", FW),
    _f("FW_T_THR_DAMP", 0.1, 0.0, 2.0, "", "TECS throttle damping (total-energy-rate error gain)", FW),
    _f("FW_T_I_GAIN_THR", 0.3, 0.0, 2.0, "", "TECS throttle integrator gain", FW),
    _f("FW_T_I_GAIN_PIT", 0.1, 0.0, 2.0, "", "TECS pitch integrator gain", FW),
    _f("FW_T_PTCH_DAMP", 0.1, 0.0, 2.0, "", "TECS pitch damping (energy-balance-rate error gain)", FW),
    _f("FW_T_SPDWEIGHT", 1.0, 0.0, 2.0, "", "TECS speed weight: 0 altitude first, 2 airspeed first", FW),
    _f("FW_LND_ANG", 5.0, 1.0, 15.0, "deg", "Landing glide-slope angle", FW),
    _f("FW_LND_FLALT", 3.0, 0.0, 25.0, "m", "Landing flare altitude above ground", FW),
    _f("FW_LND_AIRSPD", 12.0, 0.5, 40.0, "m/s", "Landing approach airspeed", FW),
    _f("FW_TKO_PITCH_MIN", 10.0, 0.0, 45.0, "deg", "Take-off climb-out pitch", FW),
    _f("FW_TKO_AIRSPD", 12.0, 0.5, 40.0, "m/s", "Take-off rotation airspeed (runway)", FW),
    _i(
        "FW_GPSF_LT",
        30,
        0,
        3600,
        "GPS failure loiter time (s): circling at FW_GPSF_R holding altitude without a position, before descending "
        "(0: descend at once)",
        FW,
    ),
    _f(
        "FW_GPSF_R",
        15.0,
        0.0,
        30.0,
        "deg",
        "GPS failure fixed roll angle (the loiter and descent without a position)",
        FW,
    ),
    _f(
        "FW_CLMBOUT_DIFF",
        10.0,
        0.0,
        150.0,
        "m",
        "Climb-out altitude above the runway with the pitch held at FW_TKO_PITCH_MIN",
        FW,
    ),
)

_BY_NAME = {p.name: p for p in PARAMS}

AIRFRAME_DEFAULTS: dict[str, dict[str, float]] = {
    # tuned to the models in aircraft/ (aircraft/README.md): cruise, stall, climb, trim throttle
    "imfly_fw": {
        "FW_AIRSPD_TRIM": 17.0,
        "FW_AIRSPD_MIN": 12.0,
        "FW_AIRSPD_MAX": 24.0,
        "FW_AIRSPD_STALL": 10.0,
        "FW_THR_TRIM": 0.33,
        "FW_T_CLMB_MAX": 3.0,
        "FW_T_SINK_MIN": 2.0,
        "FW_LND_AIRSPD": 13.0,
        "FW_TKO_AIRSPD": 12.0,
        "MIS_TAKEOFF_ALT": 30.0,
        "BAT1_N_CELLS": 4,
        "BAT1_CAPACITY": 5000.0,
    },
    "imfly_quad": {
        "MPC_THR_HOVER": 0.51,
        "BAT1_N_CELLS": 3,
        "BAT1_CAPACITY": 4000.0,
        "NAV_ACC_RAD": 2.0,
    },  # PX4's multicopter default (ROMFS rc.mc_defaults)
    # the ALFA airframe (aircraft/README.md "carbonz_t28"): speeds and throttle measured on the model, ALFA's cruise
    "carbonz_t28": {
        "FW_AIRSPD_TRIM": 16.0,  # ALFA's commanded cruise airspeed
        "FW_AIRSPD_STALL": 10.5,  # the model's 1 g stall, 10.3 m/s (CLmax 1.30)
        "FW_AIRSPD_MIN": 13.0,  # 1.25 x stall
        "FW_AIRSPD_MAX": 22.0,  # the model's fastest level trim
        "FW_THR_TRIM": 0.13,  # the model's level trim at 16 m/s
        "FW_T_CLMB_MAX": 5.0,
        "FW_T_SINK_MIN": 2.0,  # the model: idle glide at 16 m/s sinks 2.0 m/s
        "FW_TKO_AIRSPD": 12.0,
        "FW_LND_AIRSPD": 13.0,  # 1.15 and 1.25 x stall
        "MIS_TAKEOFF_ALT": 30.0,
        "BAT1_N_CELLS": 6,
        "BAT1_CAPACITY": 5000.0,
    },  # E-flite's 6S 5000 mAh pack
    # the NanoBench airframe (aircraft/README.md "crazyflie21"): a 27 g quadrotor flown in a motion-capture room
    "crazyflie21": {
        "MPC_THR_HOVER": 0.8,  # PX4's maximum; the model hovers at 0.797 on 3.7 V
        # PX4's rate gains (an F450's, as imfly_quad's) over the Crazyflie's ~3.6 x larger angular
        # acceleration per unit of normalised torque: derived, not tuned
        "MC_ROLLRATE_P": 0.04,
        "MC_ROLLRATE_I": 0.05,
        "MC_ROLLRATE_D": 0.0008,
        "MC_PITCHRATE_P": 0.04,
        "MC_PITCHRATE_I": 0.05,
        "MC_PITCHRATE_D": 0.0008,
        "MC_YAWRATE_P": 0.05,
        "MC_YAWRATE_I": 0.02,
        "MPC_XY_P": 2.0,
        "MPC_XY_VEL_P_ACC": 4.5,  # tuned on NanoBench B2 (docs/validation.md)
        "MPC_XY_CRUISE": 3.0,  # PX4's minimum; the model's thrust/weight is 1.5 on a 3.7 V cell
        "MPC_Z_VEL_MAX_UP": 1.0,
        "MPC_Z_VEL_MAX_DN": 0.5,
        "MPC_TKO_SPEED": 1.0,
        "MPC_LAND_SPEED": 0.6,
        "MPC_LAND_ALT1": 1.0,
        "MPC_LAND_ALT2": 0.5,  # a room, not a field
        "MIS_TAKEOFF_ALT": 1.0,  # NanoBench's flights are at 1 m
        "NAV_ACC_RAD": 0.2,
        "NAV_MC_ALT_RAD": 0.1,
        "BAT1_N_CELLS": 1,
        "BAT1_CAPACITY": 250.0,
    },  # Bitcraze's 250 mAh 1S LiPo
}


def params_for(vehicle_type: str) -> list[ParamDef]:
    """The parameter set of one airframe class, sorted by name (PX4 lists them sorted)."""
    group = MC if vehicle_type == "multicopter" else FW
    return sorted((p for p in PARAMS if p.group in (COMMON, group)), key=lambda p: p.name)


def is_known(name: str) -> bool:
    return name in _BY_NAME


class ParamStore:
    """One vehicle's parameter values (changed only by the shard's thread, at a snapshot boundary)."""

    def __init__(self, vehicle_type: str, model: str = ""):
        self.defs = params_for(vehicle_type)
        self._index = {p.name: i for i, p in enumerate(self.defs)}
        overrides = AIRFRAME_DEFAULTS.get(model, {})
        self.defaults = {p.name: float(overrides.get(p.name, p.default)) for p in self.defs}
        self.values = dict(self.defaults)
        self.version = 0
        """Bumped on every accepted change (the fleet re-applies gains when it moves)."""

    def __getitem__(self, name: str) -> float:
        return self.values[name]

    def __contains__(self, name: str) -> bool:
        return name in self._index

    def info(self, name_or_index: str | int) -> ParamInfo | None:
        if isinstance(name_or_index, int):
            if not 0 <= name_or_index < len(self.defs):
                return None
            d = self.defs[name_or_index]
        else:
            i = self._index.get(name_or_index)
            if i is None:
                return None
            d = self.defs[i]
        return ParamInfo(
            d.name,
            d.type,
            self.values[d.name],
            self.defaults[d.name],
            d.min,
            d.max,
            d.description + (f" [{d.unit}]" if d.unit else ""),
            self._index[d.name],
        )

    def list(self) -> list[ParamInfo]:
        return [self.info(i) for i in range(len(self.defs))]

    def check(self, name: str, value: float) -> str:
        """Why ``value`` cannot be set (empty string: it can)."""
        i = self._index.get(name)
        if i is None:
            return f"unknown parameter {name!r}"
        d = self.defs[i]
        try:
            value = float(value)
        except (TypeError, ValueError):
            return f"{name}: value {value!r} is not a number"
        if not math.isfinite(value):
            return f"{name}: value {value} is not finite"
        if d.type == "int32" and value != int(value):
            return f"{name} is an integer parameter; {value} is not an integer"
        if d.min is not None and value < d.min:
            return f"{name}: {value:g} is below the minimum {d.min:g}"
        if d.max is not None and value > d.max:
            return f"{name}: {value:g} is above the maximum {d.max:g}"
        return ""

    def set(self, name: str, value: float) -> tuple[bool, ParamInfo | None, str]:
        reason = self.check(name, value)
        if reason:
            return False, self.info(name) if name in self._index else None, reason
        value = float(value)
        if self.values[name] != value:
            self.values[name] = value
            self.version += 1
        return True, self.info(name), ""
