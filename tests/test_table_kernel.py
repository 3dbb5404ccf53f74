"""The snapshot's autopilot columns (autopilot/table_kernel.py) against the numpy code they replaced (``Group.
status_moving`` copied), bit for bit, and new arrays each time; the estimate table of an EKF group shares the
estimate's own columns (autopilot/fleet.py)."""

from __future__ import annotations

import numpy as np
import pytest

from imflysim.autopilot.commands import SetMode
from imflysim.autopilot.interface import MODE_CODES, FlightMode
from imflysim.autopilot.table_kernel import status_moving
from imflysim.envs import EnvConfig, NodeEnv


@pytest.mark.parametrize("n", [1, 3, 50])
def test_the_moving_status_columns_are_the_numpy_codes(n):
    rng = np.random.default_rng(n)
    for _ in range(50):
        landed, alive = (rng.random(n) < 0.5 for _ in range(2))
        voltage, current, remaining, consumed = (rng.uniform(0.0, 20.0, n) for _ in range(4))
        override = np.where(rng.random(n) < 0.3, rng.uniform(0.0, 1.0, n), np.nan)
        override[rng.random(n) < 0.1] = np.inf
        want_battery = np.stack([voltage, current, np.where(np.isnan(override), remaining, override), consumed], axis=1)
        got = status_moving(landed, alive, voltage, current, remaining, override, consumed)
        for g, w in zip(got, (landed, alive, want_battery)):
            assert g.dtype == w.dtype and g.shape == w.shape and g.tobytes() == w.tobytes()
            assert g.flags.c_contiguous and g.flags.writeable
        assert got[0] is not landed and got[1] is not alive  # copies: the group moves on


def test_an_ekf_groups_snapshot_tables_share_the_estimates_columns_and_leave_them_unchanged():
    """The estimate table's columns of an EKF group (and the status table's ``estimate_valid``) are the estimate's
    own new arrays, read-only from then on: the next period's estimate is new arrays, the earlier table keeps its
    values; the position deviations are the numpy formula's from the filter's covariance."""
    env = NodeEnv(EnvConfig(episode_s=5.0))
    try:
        env.reset(seed=2)
        group = env.flight.simulation.hosts[0].shard.fleet.groups[0]
        node = int(env.flight.indices[0])
        earlier = None
        for _ in range(4):
            env.step(np.full(env.action_space.shape, 0.5, np.float32))
            snapshot = env.flight.snapshot
            table, est, cov = snapshot.estimates, group.est, group.estimator.ekf.cov
            assert table.lat_deg is est.lat_deg and table.vel_ned_mps is est.vel and table.valid is est.valid
            assert snapshot.autopilot.estimate_valid is est.valid
            assert not (est.lat_deg.flags.writeable or est.vel.flags.writeable or est.valid.flags.writeable)
            assert table.pos_h_std_m.tobytes() == np.sqrt(cov[:, 0, 0] + cov[:, 1, 1]).tobytes()
            assert table.pos_v_std_m.tobytes() == np.sqrt(cov[:, 2, 2]).tobytes()
            if earlier is not None:
                before, values = earlier
                assert before.lat_deg is not table.lat_deg
                assert before.vel_ned_mps[node].tobytes() == values  # not written by the later periods
            earlier = (table, table.vel_ned_mps[node].tobytes())
    finally:
        env.close()


def test_a_steady_offboard_stream_shares_the_steady_status_columns_between_snapshots():
    """An Offboard setpoint every period sets the phase the vehicle is already in: the status table's steady
    columns (mode, phase, home, mission, …) are not copied again, the snapshots share them; a mode change copies."""
    env = NodeEnv(EnvConfig(estimator="truth", episode_s=5.0))
    try:
        env.reset(seed=1)
        tables = []
        for _ in range(4):
            env.step(np.zeros(env.action_space.shape, np.float32))
            tables.append(env.flight.snapshot.autopilot)
        assert all(t.mode is tables[0].mode and t.phase is tables[0].phase for t in tables[1:])
        assert all(t.battery is not tables[0].battery for t in tables[1:])  # the moving columns are new each period
        env.flight.simulation.submit(int(env.flight.indices[0]), SetMode(FlightMode.HOLD))
        env.step(np.zeros(env.action_space.shape, np.float32))
        after = env.flight.snapshot.autopilot
        assert after.mode is not tables[0].mode and after.mode[env.flight.indices[0]] == MODE_CODES[FlightMode.HOLD]
        assert tables[-1].mode[env.flight.indices[0]] == MODE_CODES[FlightMode.OFFBOARD]  # the old table unchanged
    finally:
        env.close()


def test_the_fleets_status_table_is_the_dataclasss_and_read_only():
    """``AutopilotTable.of_read_only`` (the fleet's table each snapshot, without the dataclass's per-column pass)
    gives the table ``AutopilotTable(**columns)`` gives: the same columns, every one read-only, the derived columns
    alike; columns not the table's are a ``ValueError`` naming them."""
    from imflysim.autopilot.status import COLUMNS, AutopilotTable

    env = NodeEnv(EnvConfig(episode_s=5.0))
    try:
        env.reset(seed=3)
        for _ in range(3):
            env.step(np.zeros(env.action_space.shape, np.float32))
            table = env.flight.snapshot.autopilot
            columns = {name: getattr(table, name) for name in COLUMNS}
            plain = AutopilotTable(**columns, infeasible_reasons=dict(table.infeasible_reasons))
            assert all(not column.flags.writeable for column in columns.values())
            for name in (*COLUMNS, "landed_state", "system_status", "arm_check"):
                assert getattr(table, name).tobytes() == getattr(plain, name).tobytes(), name
            assert table.infeasible_reasons == plain.infeasible_reasons
            node = int(env.flight.indices[0])
            assert table.status(node, 1.0) == plain.status(node, 1.0) and table.node(node) == plain.node(node)
        with pytest.raises(ValueError, match="missing \\['battery'\\]"):
            AutopilotTable.of_read_only({k: v for k, v in columns.items() if k != "battery"}, {})
        with pytest.raises(ValueError, match="unknown \\['speed'\\]"):
            AutopilotTable.of_read_only({**columns, "speed": columns["battery"]}, {})
    finally:
        env.close()
