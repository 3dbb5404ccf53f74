"""The autopilot status table: every node's autopilot status, as the snapshot carries it outward.

Nothing outside a shard asks an autopilot how it is: what the MAVLink endpoint
(HEARTBEAT, SYS_STATUS, HOME_POSITION, MISSION_CURRENT, …), REST and the referee
show comes from the :class:`AutopilotTable` of the latest snapshot. It is columnar —
one row per node (``mode`` −1: the node has no autopilot), numpy arrays and one small
dict — so a shard in a worker process or a Ray actor ships it as packed rows, and the
coordinator assembles the swarm's table from the shards' (:meth:`AutopilotTable.gather`).

The shard copies the columns from its groups' arrays once per snapshot
(``Fleet.table``); what is derived from them (the landed state, MAV_STATE, the arming
check) is computed on first read, for all nodes at once, with the same code the
autopilot uses (``phases.landed_states``, ``arming.checks``). :meth:`AutopilotTable.status`
gives one node's :class:`~imflysim.autopilot.interface.AutopilotStatus`,
:meth:`AutopilotTable.node` the REST fields.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass, field

import numpy as np

from imflysim.autopilot import arming
from imflysim.autopilot.interface import (
    FLIGHT_MODES,
    AutopilotStatus,
    Battery,
    Home,
    LocalOrigin,
)
from imflysim.autopilot.mission_state import MISSION_STATES
from imflysim.autopilot.phases import LANDED_STATES, landed_states
from imflysim.frames import LocalFrame

MODE_NAMES = tuple(m.value for m in FLIGHT_MODES)
VEHICLE_TYPES = ("multicopter", "fixed_wing")
SYSTEM_STATUSES = ("standby", "active", "critical", "emergency")
"""MAV_STATE as :attr:`AutopilotStatus.system_status` names it, by code."""
_CRITICAL_LEVEL = 2
"""The battery level (``failsafe.BatteryLevel.CRITICAL``) from which the system is critical."""


@functools.lru_cache(maxsize=4096)
def _frame(lat_deg: float, lon_deg: float, alt_m: float) -> LocalFrame:
    return LocalFrame(lat_deg, lon_deg, alt_m)


@dataclass(frozen=True, eq=False)
class AutopilotTable:
    """Per-node autopilot status in bulk (read-only arrays, one row per node; see module docstring)."""

    mode: np.ndarray
    """int8 :data:`~imflysim.autopilot.interface.MODE_CODES`; −1: no autopilot."""
    vehicle_type: np.ndarray
    """int8 index into :data:`VEHICLE_TYPES`."""
    armed: np.ndarray
    landed: np.ndarray
    alive: np.ndarray
    """False once the vehicle crashed."""
    direct: np.ndarray
    """Under direct actuator control."""
    phase: np.ndarray
    item_phase: np.ndarray
    """``phases.PHASE_CODES`` / ``ITEM_PHASE_CODES``."""
    estimate_valid: np.ndarray
    arm_without_gps: np.ndarray
    battery_low: np.ndarray
    """COM_ARM_WO_GPS and BAT_LOW_THR (what the arming checks read)."""
    battery_level: np.ndarray
    """int8 ``failsafe.BatteryLevel``."""
    battery: np.ndarray
    """(n, 4): voltage_v, current_a, remaining (0..1), consumed_mah."""
    home: np.ndarray
    """(n, 3): lat_deg, lon_deg, alt_amsl_m; NaN: no home yet."""
    local_origin: np.ndarray
    """(n, 4): lat_deg, lon_deg, alt_m of the node's local frame and the simulated time it was set; NaN: none."""
    mission_count: np.ndarray
    mission_current: np.ndarray
    mission_state: np.ndarray
    """int8 index into ``mission_state.MISSION_STATES``."""
    mission_infeasible: np.ndarray
    mission_version: np.ndarray
    """Bumped on every upload and clear (a reader of the items knows to read them again)."""
    boot_time_s: np.ndarray
    param_count: np.ndarray
    infeasible_reasons: dict[int, str] = field(default_factory=dict)
    """Row → why PX4's feasibility checks will not fly its stored mission (only those rows; in a
    snapshot's table a row is a node index)."""

    def __post_init__(self):
        for name in COLUMNS:
            column = getattr(self, name)
            if column.flags.writeable:  # (the steady columns a fleet shares are read-only already)
                column.setflags(write=False)

    # -- building -------------------------------------------------------------------------
    @classmethod
    def of_read_only(cls, columns: dict[str, np.ndarray], infeasible_reasons: dict[int, str]) -> AutopilotTable:
        """The table of ``columns`` (each of :data:`COLUMNS`, every one already read-only: a fleet's shared steady
        copies and its new moving columns) as they are: ``AutopilotTable(**columns, infeasible_reasons=…)`` without
        the dataclass's 23 frozen assignments and the pass over the columns' flags (≈ 6 µs a snapshot,
        docs/benchmarks.md §17; the caller makes them read-only). Columns not those of the table are a
        ``ValueError``."""
        if columns.keys() != _COLUMN_SET:
            raise ValueError(
                f"AutopilotTable.of_read_only: columns missing {sorted(_COLUMN_SET - columns.keys())}, "
                f"unknown {sorted(columns.keys() - _COLUMN_SET)}"
            )
        table = object.__new__(cls)
        table.__dict__.update(columns)  # (a frozen dataclass's fields live in its __dict__, as __init__ puts them)
        table.__dict__["infeasible_reasons"] = infeasible_reasons
        return table

    @staticmethod
    def empty(n: int) -> AutopilotTable:
        """``n`` nodes, none with an autopilot."""
        return AutopilotTable(**{f.name: default(n) for f, default in zip(_ARRAY_FIELDS, _DEFAULTS)})

    @staticmethod
    def gather(n: int, parts: list[tuple[np.ndarray, AutopilotTable]]) -> AutopilotTable:
        """The table of ``n`` rows from ``(rows, table)`` parts (the shards of a swarm)."""
        return AutopilotTable.assemble(
            n, [(rows, {name: getattr(t, name) for name in COLUMNS}, t.infeasible_reasons) for rows, t in parts]
        )

    @staticmethod
    def assemble(n: int, parts: list[tuple[np.ndarray, dict[str, np.ndarray], dict[int, str]]]) -> AutopilotTable:
        """The table of ``n`` rows from ``(rows, columns, infeasible reasons by part row)`` parts (copied)."""
        columns = {f.name: default(n) for f, default in zip(_ARRAY_FIELDS, _DEFAULTS)}
        reasons: dict[int, str] = {}
        for rows, part, part_reasons in parts:
            where = _as_slice(rows)
            for name, column in columns.items():
                column[where] = part[name]
            reasons.update({int(rows[k]): text for k, text in part_reasons.items()})
        return AutopilotTable(**columns, infeasible_reasons=reasons)

    @staticmethod
    def from_statuses(
        statuses: list[AutopilotStatus | None],
        time_s: float,
        param_counts: list[int] | None = None,
        mission_versions: list[int] | None = None,
    ) -> AutopilotTable:
        """A table that reports the given statuses (``None``: no autopilot) — for doubles of an autopilot
        (``mavlink/testing.py``). The derived columns are taken from the statuses, not derived."""
        n = len(statuses)
        cols = {f.name: default(n) for f, default in zip(_ARRAY_FIELDS, _DEFAULTS)}
        landed_state = np.zeros(n, np.int8)
        system_status = np.zeros(n, np.int8)
        arm_check = np.zeros(n, np.int8)
        for i, st in enumerate(statuses):
            if st is None:
                continue
            cols["mode"][i] = FLIGHT_MODES.index(st.mode)
            cols["vehicle_type"][i] = VEHICLE_TYPES.index(st.vehicle_type)
            cols["armed"][i] = st.armed
            landed_state[i] = LANDED_STATES.index(st.landed)
            cols["landed"][i] = st.landed in (LANDED_STATES[0], LANDED_STATES[2]) and not st.armed
            system_status[i] = SYSTEM_STATUSES.index(st.system_status)
            arm_check[i] = arming.ArmCheck.READY if st.ready_to_arm else arming.ArmCheck.NO_POSITION
            b = st.battery
            cols["battery"][i] = (b.voltage_v, b.current_a, b.remaining_pct / 100.0, b.consumed_mah)
            if st.home is not None:
                cols["home"][i] = (st.home.lat_deg, st.home.lon_deg, st.home.alt_amsl_m)
            if st.local_origin is not None:
                f = st.local_origin.frame
                cols["local_origin"][i] = (f.lat_deg, f.lon_deg, f.alt_m, st.local_origin.time_s)
            cols["mission_count"][i] = st.mission_count
            cols["mission_current"][i] = st.mission_current
            cols["mission_state"][i] = MISSION_STATES.index(st.mission_state)
            cols["boot_time_s"][i] = time_s - st.time_boot_ms / 1000.0
            cols["param_count"][i] = param_counts[i] if param_counts else 0
            cols["mission_version"][i] = mission_versions[i] if mission_versions else 0
        table = AutopilotTable(**cols)
        for name, column in (
            ("landed_state", landed_state),
            ("system_status", system_status),
            ("arm_check", arm_check),
        ):
            column.flags.writeable = False
            object.__setattr__(table, name, column)  # in place of the cached derivation
        return table

    # -- derived, for every node at once (first use) ------------------------------------
    @functools.cached_property
    def landed_state(self) -> np.ndarray:
        """int8 index into ``phases.LANDED_STATES``."""
        out = landed_states(self.mode, self.phase, self.item_phase, self.landed, self.armed)
        out.flags.writeable = False
        return out

    @functools.cached_property
    def system_status(self) -> np.ndarray:
        """int8 index into :data:`SYSTEM_STATUSES`: emergency once crashed, critical from the
        critical battery level, active when armed, else standby."""
        out = np.where(
            ~self.alive, 3, np.where(self.battery_level >= _CRITICAL_LEVEL, 2, np.where(self.armed, 1, 0))
        ).astype(np.int8)
        out.flags.writeable = False
        return out

    @functools.cached_property
    def arm_check(self) -> np.ndarray:
        """int8 ``arming.ArmCheck``: the first preflight check that fails (0: ready to arm)."""
        out = arming.checks(
            self.mode,
            self.alive,
            self.direct,
            ~np.isnan(self.home[:, 0]),
            self.estimate_valid,
            self.arm_without_gps,
            self.battery[:, 2],
            self.battery_low,
            self.mission_count,
            self.mission_infeasible,
            self.landed,
        )
        out.flags.writeable = False
        return out

    # -- one node -------------------------------------------------------------------------
    def has_autopilot(self, index: int) -> bool:
        return 0 <= index < len(self.mode) and self.mode[index] >= 0

    def home_of(self, index: int) -> Home | None:
        lat, lon, alt = self.home[index].tolist()
        return None if math.isnan(lat) else Home(lat, lon, alt)

    def local_origin_of(self, index: int) -> LocalOrigin | None:
        lat, lon, alt, t = self.local_origin[index].tolist()
        return None if math.isnan(lat) else LocalOrigin(_frame(lat, lon, alt), t)

    def not_ready_reason(self, index: int) -> str:
        check = int(self.arm_check[index])
        return arming.reason(
            arming.ArmCheck(check),
            float(self.battery[index, 2]),
            int(self.mode[index]),
            self.infeasible_reasons.get(index, ""),
        )

    def status(self, index: int, time_s: float) -> AutopilotStatus | None:
        """Node ``index``'s status at simulated time ``time_s`` (``None``: no autopilot)."""
        if not self.has_autopilot(index):
            return None
        voltage, current, remaining, consumed = self.battery[index].tolist()
        return AutopilotStatus(
            vehicle_type=VEHICLE_TYPES[int(self.vehicle_type[index])],
            mode=FLIGHT_MODES[int(self.mode[index])],
            armed=bool(self.armed[index]),
            landed=LANDED_STATES[int(self.landed_state[index])],
            system_status=SYSTEM_STATUSES[int(self.system_status[index])],
            ready_to_arm=int(self.arm_check[index]) == arming.ArmCheck.READY,
            not_ready_reason=self.not_ready_reason(index),
            battery=Battery(voltage, current, round(remaining * 100, 2), consumed),
            home=self.home_of(index),
            mission_count=int(self.mission_count[index]),
            mission_current=int(self.mission_current[index]),
            time_boot_ms=int(round((time_s - float(self.boot_time_s[index])) * 1000)),
            local_origin=self.local_origin_of(index),
            mission_state=MISSION_STATES[int(self.mission_state[index])],
        )

    def node(self, index: int) -> dict | None:
        """One node's autopilot status for the REST API (``None``: no autopilot)."""
        if not self.has_autopilot(index):
            return None
        return {
            "mode": MODE_NAMES[int(self.mode[index])],
            "armed": bool(self.armed[index]),
            "landed": bool(self.landed[index]),
            "mission_current": int(self.mission_current[index]),
            "mission_count": int(self.mission_count[index]),
            "battery_pct": float(self.battery[index, 2]) * 100.0,
        }


def _as_slice(indices: np.ndarray):
    """``indices`` as a slice when they are one run of consecutive numbers (a shard's usually are): a
    slice assignment keeps the GIL, a 2-D fancy one lets go of it (docs/architecture.md)."""
    n = len(indices)
    if n and int(indices[-1]) - int(indices[0]) == n - 1 and (n < 2 or bool((np.diff(indices) == 1).all())):
        return slice(int(indices[0]), int(indices[0]) + n)
    return indices


_ARRAY_FIELDS = [f for f in dataclasses.fields(AutopilotTable) if f.name != "infeasible_reasons"]
_DEFAULTS = {
    "mode": lambda n: np.full(n, -1, np.int8),
    "vehicle_type": lambda n: np.zeros(n, np.int8),
    "armed": lambda n: np.zeros(n, bool),
    "landed": lambda n: np.ones(n, bool),
    "alive": lambda n: np.ones(n, bool),
    "direct": lambda n: np.zeros(n, bool),
    "phase": lambda n: np.zeros(n, np.int8),
    "item_phase": lambda n: np.zeros(n, np.int8),
    "estimate_valid": lambda n: np.zeros(n, bool),
    "arm_without_gps": lambda n: np.zeros(n),
    "battery_low": lambda n: np.zeros(n),
    "battery_level": lambda n: np.zeros(n, np.int8),
    "battery": lambda n: np.full((n, 4), math.nan),
    "home": lambda n: np.full((n, 3), math.nan),
    "local_origin": lambda n: np.full((n, 4), math.nan),
    "mission_count": lambda n: np.zeros(n, np.int32),
    "mission_current": lambda n: np.zeros(n, np.int32),
    "mission_state": lambda n: np.zeros(n, np.int8),
    "mission_infeasible": lambda n: np.zeros(n, bool),
    "mission_version": lambda n: np.zeros(n, np.int32),
    "boot_time_s": lambda n: np.zeros(n),
    "param_count": lambda n: np.zeros(n, np.int32),
}
_DEFAULTS = [_DEFAULTS[f.name] for f in _ARRAY_FIELDS]
COLUMNS = tuple(f.name for f in _ARRAY_FIELDS)
"""The table's array columns, in order."""
_COLUMN_SET = frozenset(COLUMNS)
