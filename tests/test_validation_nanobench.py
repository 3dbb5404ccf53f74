"""The NanoBench replays: the log's conventions, the Crazyflie model, determinism, honest tuning, regression pins."""

from dataclasses import replace

import numpy as np
import pytest

from imflysim.validation import nanobench_replay as NR
from imflysim.validation import tuning
from imflysim.validation.logs import read_columns
from imflysim.validation.nanobench import REPORTED_RUN, TUNING_RUN, load_run, quat_to_euler, run_path
from imflysim.validation.tool import NANOBENCH_DIR


@pytest.fixture(scope="module")
def b2():
    return load_run(run_path(NANOBENCH_DIR, TUNING_RUN))


@pytest.fixture(scope="module")
def b3():
    return load_run(run_path(NANOBENCH_DIR, REPORTED_RUN))


def test_vicon_euler_columns_are_radians(b3):
    """The dataset's caution: the Vicon roll/pitch columns are radians (its README says degrees)."""
    c = read_columns(run_path(NANOBENCH_DIR, REPORTED_RUN), ("roll", "pitch"))
    euler = quat_to_euler(b3.quat_wxyz)  # FRD/NED: roll as Vicon's, pitch negated
    assert np.allclose(c["roll"], euler[:, 0], atol=1e-5)
    assert np.allclose(c["pitch"], -euler[:, 1], atol=1e-5)
    assert np.abs(c["pitch"]).max() < 0.5  # a figure eight tilts a few degrees, in radians


def test_the_run_is_read_in_ned_and_px4_motor_order(b3):
    fly = b3.flying()
    assert b3.rate_hz == pytest.approx(100.0, abs=0.5)
    assert np.all(b3.pos_ned_m[fly, 2] < -0.3)  # up is negative down
    assert 0.5 < b3.motors[fly].mean() < 1.0 and np.all(b3.motors <= 1.0)
    # the gyro agrees with the Vicon attitude's rate of change (body FRD)
    roll_rate = np.gradient(np.unwrap(quat_to_euler(b3.quat_wxyz)[:, 0]), b3.time_s)
    assert np.corrcoef(roll_rate[fly], b3.body_rates_radps[fly, 0])[0, 1] > 0.8


def test_the_crazyflie_hovers_on_bitcraze_s_curve_at_the_yaml_hover_command():
    craft = NR.SimCrazyflie(NR.UNTUNED)
    craft.set_vbat(3.7)
    hover = craft.fdm.spec.hover_throttle
    craft.fdm.set_actuators([hover] * 4)
    for setter in craft.motor_state:
        setter(hover)
    for _ in range(250):
        craft.fdm.run()
    row = craft.row()
    assert abs(row[NR.FIELD_INDEX["vel_d_mps"]]) < 0.05  # 0.5 s: weight and thrust balance within 1 %
    assert np.allclose(row[NR.FIELD_INDEX["p_radps"]:NR.FIELD_INDEX["r_radps"] + 1], 0.0, atol=1e-4)


def test_identification_finds_the_motors_weaker_than_the_curve_and_the_flapping(b2):
    ident = tuning.identify_crazyflie(b2, motor_tau_s=0.03, command_delay_s=0.0)
    assert all(0.4 < s < 0.8 for s in ident.thrust_scales)
    assert ident.flapping_roll_nm_per_mps > 0 and ident.flapping_pitch_nm_per_mps > 0
    assert ident.rows > 1500


def test_the_tuning_refuses_the_reported_run(b3):
    with pytest.raises(ValueError, match="tuned on B2_circle_slow_rep1 only"):
        tuning.tune_crazyflie(b3, NR.UNTUNED)


def test_the_horizon_replays_are_deterministic(b3):
    for mode in NR.ReplayMode:
        a = NR.horizon_replay(b3, mode, max_starts=3)
        b = NR.horizon_replay(b3, mode, max_starts=3)
        for h in NR.HORIZONS_S:
            assert np.array_equal(a.attitude_deg[h], b.attitude_deg[h])
            assert np.array_equal(a.position_m[h], b.position_m[h])


def test_regression_horizon_errors_of_the_first_starts(b3):
    """REGRESSION TEST (not a validation figure): open- and closed-loop horizon errors of the reported run's
    first 10 start points, pinned to catch unintended changes. Re-pin after a deliberate change."""
    for mode in NR.ReplayMode:
        r = NR.horizon_replay(b3, mode, max_starts=10)
        assert not r.diverged
        for h in r.horizons:
            pinned_att, pinned_pos = PINNED[(mode.value, h.horizon_s)]
            assert h.attitude_deg.n == 10
            assert h.attitude_deg.mean == pytest.approx(pinned_att, rel=0.05, abs=0.05)
            assert h.position_m.mean == pytest.approx(pinned_pos, rel=0.05, abs=0.002)


PINNED = {("open-loop", 0.1): (2.724, 0.00250), ("open-loop", 0.5): (56.59, 0.2194),  # pinned 2026-12-17, TUNED
          ("closed-loop", 0.1): (0.976, 0.00726), ("closed-loop", 0.5): (2.096, 0.1557)}


def test_the_closed_loop_follows_the_setpoints_through_our_controller(b3):
    f = NR.follow(b3, max_duration_s=6.0)
    assert not f.diverged
    to_setpoint = np.linalg.norm(f.sim_pos_ned_m - f.setpoint_ned_m, axis=1).mean()
    staying_put = np.linalg.norm(f.sim_pos_ned_m[0] - f.setpoint_ned_m, axis=1).mean()
    real = np.linalg.norm(f.log_pos_ned_m - f.setpoint_ned_m, axis=1).mean()
    assert staying_put > 0.8  # the setpoints do go somewhere
    assert to_setpoint < 0.7 * staying_put  # the controller took the vehicle along
    assert to_setpoint < 1.5 * real  # about as closely as the real Crazyflie's own controller (it lags too)


def test_a_crazyflie_without_thrust_goes_through_the_floor_and_says_so(b3):
    weak = replace(NR.TUNED, thrust_scales=(0.05, 0.05, 0.05, 0.05))
    f = NR.follow(b3, weak, max_duration_s=6.0)
    assert "floor" in f.diverged or "from the logged position" in f.diverged
