"""The fleet: every autopilot of one shard, its lock, and the table the snapshot carries.

The shard calls :meth:`Fleet.update` once per outer step (after sampling) from the
simulation thread; it takes :attr:`Fleet.lock` once and steps each airframe group.
Handles (``Fleet.handle(row)``) take the same lock per call. Models without the
IMFlySim inner loops (no ``ap/enable`` property, e.g. stock JSBSim aircraft) get no
autopilot: their handle is ``None`` and they stay under direct actuator control.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass

import numpy as np

from imflysim.autopilot.fixedwing import FixedWingGroup
from imflysim.autopilot.group import Group, Member
from imflysim.autopilot.interface import FlightMode
from imflysim.autopilot.multicopter import MulticopterGroup
from imflysim.autopilot.vehicle import Autopilot

MODE_NAMES = tuple(m.value for m in FlightMode)


def supports(fdm) -> bool:
    """Whether a loaded model carries the IMFlySim inner loops."""
    return bool(fdm.fdm.get_property_manager().hasNode("ap/enable"))


@dataclass(frozen=True, eq=False)
class AutopilotTable:
    """Per-node autopilot status in bulk (read-only arrays; ``mode`` −1 = no autopilot)."""

    mode: np.ndarray
    armed: np.ndarray
    landed: np.ndarray
    mission_current: np.ndarray
    mission_count: np.ndarray
    battery_pct: np.ndarray

    def __post_init__(self):
        for a in (self.mode, self.armed, self.landed, self.mission_current, self.mission_count, self.battery_pct):
            a.flags.writeable = False

    @staticmethod
    def empty(n: int) -> "AutopilotTable":
        return AutopilotTable(np.full(n, -1, np.int8), np.zeros(n, bool), np.zeros(n, bool), np.zeros(n, np.int32),
                              np.zeros(n, np.int32), np.full(n, np.nan))

    def node(self, index: int) -> dict | None:
        """One node's autopilot status for the REST API (``None``: no autopilot)."""
        if self.mode[index] < 0:
            return None
        return {
            "mode": MODE_NAMES[int(self.mode[index])],
            "armed": bool(self.armed[index]),
            "landed": bool(self.landed[index]),
            "mission_current": int(self.mission_current[index]),
            "mission_count": int(self.mission_count[index]),
            "battery_pct": float(self.battery_pct[index]),
        }


@dataclass(frozen=True, eq=False)
class EstimateTable:
    """Per-node estimates in bulk, for the snapshot (read-only; ``valid`` false and NaN without one).

    ``kind`` is 0 without an autopilot, 1 for the EKF, 2 for ground truth (``estimator: truth``)."""

    kind: np.ndarray
    lat_deg: np.ndarray
    lon_deg: np.ndarray
    alt_amsl_m: np.ndarray
    vel_ned_mps: np.ndarray
    euler_rad: np.ndarray
    valid: np.ndarray
    pos_valid: np.ndarray
    pos_h_std_m: np.ndarray
    """1σ horizontal position uncertainty (the EKF's covariance; 0 for truth)."""
    pos_v_std_m: np.ndarray

    KINDS = ("none", "ekf", "truth")

    def __post_init__(self):
        for a in self.__dict__.values():
            a.flags.writeable = False

    @staticmethod
    def empty(n: int) -> "EstimateTable":
        return EstimateTable(np.zeros(n, np.int8), np.full(n, np.nan), np.full(n, np.nan), np.full(n, np.nan),
                             np.full((n, 3), np.nan), np.full((n, 3), np.nan), np.zeros(n, bool), np.zeros(n, bool),
                             np.full(n, np.nan), np.full(n, np.nan))

    def node(self, index: int) -> dict | None:
        """One node's estimate for the REST API (``None``: no autopilot)."""
        if self.kind[index] == 0:
            return None
        nan_none = lambda v: None if not np.isfinite(v) else float(v)  # noqa: E731
        return {"source": self.KINDS[int(self.kind[index])], "lat_deg": nan_none(self.lat_deg[index]),
                "lon_deg": nan_none(self.lon_deg[index]), "alt_amsl_m": nan_none(self.alt_amsl_m[index]),
                "vel_ned_mps": [nan_none(v) for v in self.vel_ned_mps[index]],
                "euler_deg": [nan_none(np.degrees(v)) for v in self.euler_rad[index]],
                "converged": bool(self.valid[index]), "position_valid": bool(self.pos_valid[index])}


class Fleet:
    def __init__(self, members: list[Member], n_rows: int, ref: tuple[float, float, float], period_s: float = 1 / 30,
                 terrain=None):
        self.lock = threading.RLock()
        self.n_rows = n_rows
        mc = [m for m in members if m.model.type == "multicopter"]
        fw = [m for m in members if m.model.type == "fixed_wing"]
        self.groups: list[Group] = []
        if mc:
            self.groups.append(MulticopterGroup(mc, ref, self.lock, period_s))
        if fw:
            self.groups.append(FixedWingGroup(fw, ref, self.lock, period_s))
        for g in self.groups:
            g.terrain = terrain
        self._by_row: dict[int, tuple[Group, int]] = {}
        for g in self.groups:
            for k, row in enumerate(g.rows.tolist()):
                self._by_row[row] = (g, k)

    def update(self, states: np.ndarray, status: np.ndarray, time_s: float, dt_s: float, inputs=None) -> None:
        with self.lock:
            for g in self.groups:
                g.step(g.gather(states), time_s, dt_s, status[g.rows] == 0, inputs)

    def estimate_table(self) -> EstimateTable:
        t = EstimateTable.empty(self.n_rows)
        arrays = [np.array(a) for a in t.__dict__.values()]
        with self.lock:
            for g in self.groups:
                est, r = g.est, g.rows
                if est is None:
                    continue
                use_truth = getattr(g.estimator, "use_truth", None)
                arrays[0][r] = 2 if use_truth is None else np.where(use_truth, 2, 1)
                arrays[1][r] = est.lat_deg
                arrays[2][r] = est.lon_deg
                arrays[3][r] = est.alt_amsl_m
                arrays[4][r] = est.vel
                arrays[5][r] = est.euler
                arrays[6][r] = est.valid
                arrays[7][r] = est.pos_valid
                ekf = getattr(g.estimator, "ekf", None)
                if ekf is None:
                    arrays[8][r] = arrays[9][r] = 0.0
                else:
                    d = np.diagonal(ekf.cov, axis1=1, axis2=2)
                    arrays[8][r] = np.where(use_truth, 0.0, np.sqrt(d[:, 0] + d[:, 1]))
                    arrays[9][r] = np.where(use_truth, 0.0, np.sqrt(d[:, 2]))
        return EstimateTable(*arrays)

    def handle(self, row: int) -> Autopilot | None:
        hit = self._by_row.get(row)
        return None if hit is None else hit[0].vehicles[hit[1]]

    def set_direct(self, row: int) -> None:
        hit = self._by_row.get(row)
        if hit is not None:
            with self.lock:
                hit[0].set_direct(hit[1])

    def table(self) -> AutopilotTable:
        t = AutopilotTable.empty(self.n_rows)
        arrays = [np.array(a) for a in (t.mode, t.armed, t.landed, t.mission_current, t.mission_count, t.battery_pct)]
        with self.lock:
            for g in self.groups:
                r = g.rows
                arrays[0][r] = g.mode_code
                arrays[1][r] = g.armed
                arrays[2][r] = g.landed
                arrays[3][r] = g.mission_cur
                arrays[4][r] = [len(v.mission) for v in g.vehicles]
                arrays[5][r] = g.bat_eff * 100.0
        return AutopilotTable(*arrays)
