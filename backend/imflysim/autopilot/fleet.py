"""The fleet: every autopilot of one shard, the commands it applies and the table it reports.

The shard calls :meth:`Fleet.update` once per outer step (after sampling), applies the
commands of a snapshot boundary with :meth:`Fleet.execute` (``autopilot/dispatch.py``),
and reports with :meth:`Fleet.table` (the status table the snapshot carries) and
:meth:`Fleet.drain_events` (MISSION_ITEM_REACHED, MISSION_CURRENT, STATUSTEXT). All of it
runs on the one thread that steps the shard: no locks. Models without the IMFlySim
inner loops (no ``ap/enable`` property, e.g. stock JSBSim aircraft) get no autopilot:
commands to them answer :data:`~imflysim.autopilot.commands.NO_AUTOPILOT` and they stay
under direct actuator control.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from imflysim.autopilot.commands import AutopilotCommand, no_autopilot_answer
from imflysim.autopilot.dispatch import execute
from imflysim.autopilot.fixedwing import FixedWingGroup
from imflysim.autopilot.group import Group, Member
from imflysim.autopilot.interface import Event
from imflysim.autopilot.multicopter import MulticopterGroup
from imflysim.autopilot.status import AutopilotTable
from imflysim.autopilot.table_kernel import status_moving


def supports(fdm) -> bool:
    """Whether a loaded model carries the IMFlySim inner loops."""
    return bool(fdm.fdm.get_property_manager().hasNode("ap/enable"))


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
            if a.flags.writeable:  # (a shared column is already read-only: reading the flag is the cheap half)
                a.setflags(write=False)

    @staticmethod
    def empty(n: int) -> EstimateTable:
        return EstimateTable(
            np.zeros(n, np.int8),
            np.full(n, np.nan),
            np.full(n, np.nan),
            np.full(n, np.nan),
            np.full((n, 3), np.nan),
            np.full((n, 3), np.nan),
            np.zeros(n, bool),
            np.zeros(n, bool),
            np.full(n, np.nan),
            np.full(n, np.nan),
        )

    def node(self, index: int) -> dict | None:
        """One node's estimate for the REST API (``None``: no autopilot)."""
        if self.kind[index] == 0:
            return None
        nan_none = lambda v: None if not np.isfinite(v) else float(v)  # noqa: E731
        return {
            "source": self.KINDS[int(self.kind[index])],
            "lat_deg": nan_none(self.lat_deg[index]),
            "lon_deg": nan_none(self.lon_deg[index]),
            "alt_amsl_m": nan_none(self.alt_amsl_m[index]),
            "vel_ned_mps": [nan_none(v) for v in self.vel_ned_mps[index]],
            "euler_deg": [nan_none(np.degrees(v)) for v in self.euler_rad[index]],
            "converged": bool(self.valid[index]),
            "position_valid": bool(self.pos_valid[index]),
        }


class Fleet:
    def __init__(
        self,
        members: list[Member],
        n_rows: int,
        ref: tuple[float, float, float],
        period_s: float = 1 / 30,
        terrain=None,
    ):
        self.n_rows = n_rows
        mc = [m for m in members if m.model.type == "multicopter"]
        fw = [m for m in members if m.model.type == "fixed_wing"]
        self.groups: list[Group] = []
        if mc:
            self.groups.append(MulticopterGroup(mc, ref, period_s))
        if fw:
            self.groups.append(FixedWingGroup(fw, ref, period_s))
        for g in self.groups:
            g.terrain = terrain
        self._by_row: dict[int, tuple[Group, int]] = {}
        for g in self.groups:
            for k, row in enumerate(g.rows.tolist()):
                self._by_row[row] = (g, k)
        self._whole = (
            len(self.groups) == 1
            and self.groups[0].n == n_rows
            and bool((self.groups[0].rows == np.arange(n_rows)).all())
        )
        """One group holding every row in order: its columns are the shard's table as they are."""
        self._steady: dict[str, np.ndarray] = {}
        self._steady_version = -1
        """The steady columns' copies (read-only, shared by the snapshots) and the group version they are of."""
        self._estimate_kinds: np.ndarray | None = None
        """The estimate table's ``kind`` column of a whole-shard group (read-only, shared by the snapshots)."""

    def update(self, states: np.ndarray, status: np.ndarray, time_s: float, dt_s: float, inputs=None) -> None:
        if self._whole:  # (the one group's rows are the shard's: its status as it is, no fancy index)
            g = self.groups[0]
            g.step(g.gather(states), time_s, dt_s, status == 0, inputs)
            return
        for g in self.groups:
            g.step(g.gather(states), time_s, dt_s, status[g.rows] == 0, inputs)

    def has_autopilot(self, row: int) -> bool:
        return row in self._by_row

    def estimate_table(self) -> EstimateTable:
        if self._whole and self.groups[0].est is not None:
            return self._whole_estimate_table(self.groups[0])
        t = EstimateTable.empty(self.n_rows)
        arrays = [np.array(a) for a in t.__dict__.values()]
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

    def _whole_estimate_table(self, g: Group) -> EstimateTable:
        """The table of one group holding every row in order: the estimate's own arrays (with its position
        deviations), the same values :meth:`estimate_table` assembles row by row in ~40 numpy calls
        (docs/benchmarks.md §9)."""
        est = g.est
        assert est is not None
        use_truth = getattr(g.estimator, "use_truth", None)
        if self._estimate_kinds is None:  # which rows fly on truth is fixed when the group is built
            kinds = np.full(g.n, 2, np.int8) if use_truth is None else np.where(use_truth, 2, 1).astype(np.int8)
            kinds.flags.writeable = False
            self._estimate_kinds = kinds
        # the estimate's own columns (the estimate kernels' blocks, the EKF's or ground truth's): new arrays each step,
        # never written once the step is over, so the snapshot shares them (no copy; the table makes them read-only)
        return EstimateTable(
            self._estimate_kinds, est.lat_deg, est.lon_deg, est.alt_amsl_m, est.vel, est.euler, est.valid,
            est.pos_valid, est.pos_h_std_m, est.pos_v_std_m,
        )  # fmt: skip

    def execute(self, row: int, command: AutopilotCommand):
        """Apply ``command`` to the autopilot of shard row ``row`` and return its result."""
        hit = self._by_row.get(row)
        if hit is None:
            return no_autopilot_answer(command)
        return execute(hit[0].vehicles[hit[1]], command)

    def set_direct(self, row: int) -> None:
        hit = self._by_row.get(row)
        if hit is not None:
            hit[0].set_direct(hit[1])

    def drain_events(self) -> list[tuple[int, Event]]:
        """The events since the last drain, as (shard row, event), in the order they happened per group."""
        out: list[tuple[int, Event]] = []
        for g in self.groups:
            if g.events:
                rows = g.rows
                out.extend((int(rows[k]), ev) for k, ev in g.events)
                g.events.clear()
        return out

    def table(self) -> AutopilotTable:
        """The status table of the shard's rows (rows without an autopilot: ``mode`` −1)."""
        if self._whole:
            g = self.groups[0]
            if g.status_version != self._steady_version:  # copied only when written (snapshots share them)
                self._steady = {name: _read_only(column.copy()) for name, column in g.status_steady().items()}
                self._steady_version = g.status_version
            b, est = g.battery, g.est
            landed, alive, battery = status_moving(
                g.landed, g.alive, b.voltage_v, b.current_a, b.remaining, g.bat_override, b.consumed_mah
            )  # (the columns of g.status_moving(), new)
            # the estimate's validity is its own new array each step (shared, as the estimate table shares its columns)
            valid = est.valid if est is not None else g.no_estimate.copy()
            columns = {
                **self._steady,
                "landed": _read_only(landed),
                "alive": _read_only(alive),
                "estimate_valid": _read_only(valid),
                "battery": _read_only(battery),
            }
            return AutopilotTable.of_read_only(columns, g.infeasible_reasons())
        return AutopilotTable.assemble(
            self.n_rows, [(g.rows, g.status_columns(), g.infeasible_reasons()) for g in self.groups]
        )


def _read_only(column: np.ndarray) -> np.ndarray:
    column.flags.writeable = False
    return column
