"""Recording trajectories: snapshots accumulated in memory, written as Parquet per node.

Columns: ``time_s``, every :data:`STATE_FIELDS` column (ground truth), ``qw qx qy qz`` and
``status``; beside truth the autopilot's estimate (``est_*``: what it flew on) and each
sensor's latest sample (``gps_*``, ``imu_*``, ``baro_*``, ``mag_*``, ``airspeed_*``,
``rangefinder_*``; NaN where the node has no such sensor): ``snapshot.SENSOR_FIELDS``, so
estimate and truth can be plotted together. File metadata carries the node's id, model, camp and the
scenario name.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from imflysim.physics.fdm import STATE_FIELDS
from imflysim.sim.snapshot import SENSOR_FIELDS, Snapshot


class TrajectoryRecorder:
    """Collects snapshots (call :meth:`add` per snapshot) and writes one file per node."""

    def __init__(self):
        self._times: list[float] = []
        self._states: list[np.ndarray] = []
        self._quats: list[np.ndarray] = []
        self._status: list[np.ndarray] = []
        self._sensors: list[np.ndarray] = []
        self._nodes = ()

    def add(self, snapshot: Snapshot) -> None:
        self._nodes = snapshot.nodes
        self._times.append(snapshot.time_s)
        self._states.append(snapshot.states)
        self._quats.append(snapshot.quat_wxyz)
        self._status.append(snapshot.status)
        self._sensors.append(snapshot.sensor_rows)

    def __len__(self) -> int:
        return len(self._times)

    def write_parquet(self, out_dir: str | Path, scenario_name: str = "") -> list[Path]:
        """Write ``<node_id>.parquet`` per node under ``out_dir``; returns the paths."""
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        if not self._times:
            return []
        times = np.asarray(self._times)
        states = np.stack(self._states)  # (T, N, F)
        quats = np.stack(self._quats)
        status = np.stack(self._status)
        sensors = np.stack(self._sensors)
        paths = []
        for info in self._nodes:
            i = info.index
            cols = {"time_s": times}
            for f, name in enumerate(STATE_FIELDS):
                cols[name] = states[:, i, f]
            for k, name in enumerate(("qw", "qx", "qy", "qz")):
                cols[name] = quats[:, i, k]
            cols["status"] = status[:, i]
            for k, name in enumerate(SENSOR_FIELDS):
                cols[name] = sensors[:, i, k]
            table = pa.table(cols)
            meta = {
                "node_id": info.node_id, "model": info.model, "camp": info.camp, "group": info.group,
                "vehicle_type": info.vehicle_type, "scenario": scenario_name,
                "controls": list(info.control_names),
            }
            table = table.replace_schema_metadata({b"imflysim": json.dumps(meta).encode()})
            path = out / f"{info.node_id}.parquet"
            pq.write_table(table, path)
            paths.append(path)
        return paths
