"""The ALFA energy balance (validation/alfa_energy.py) and the T-28's energy corrections (carbonz_t28.xml): the
propeller's steady state is JSBSim's, the corrections do what their properties say, the fit finds a thrust factor the
replay was flown with, and it reads the tuning half only."""

from dataclasses import replace

import numpy as np
import pytest

from imflysim.physics.environment import Environment
from imflysim.physics.fdm import InitialState, JSBSimFDM
from imflysim.physics.models import DEFAULT_AIRCRAFT_DIR, resolve_model
from imflysim.validation import alfa_energy, alfa_replay
from imflysim.validation.alfa import Series, load_alfa
from imflysim.validation.alfa_energy import EnergyParameter
from imflysim.validation.tool import ALFA_DIR

LBF_TO_N = 4.4482216
FT_TO_M = 0.3048
SLUG_FT3_TO_KG_M3 = 515.3788


@pytest.fixture(scope="module")
def flight():
    return load_alfa(ALFA_DIR)


def _t28(airframe: dict[str, float] | None = None, airspeed_mps: float = 16.0) -> JSBSimFDM:
    fdm = JSBSimFDM(resolve_model("carbonz_t28", DEFAULT_AIRCRAFT_DIR), 1 / 120)
    for name, value in (airframe or {}).items():
        fdm[alfa_replay.AIRFRAME_PROPERTIES[name]] = value
    fdm.initialize(InitialState(40.0, -80.0, 300.0, 0.0, airspeed_mps), Environment(), seed=0, trim=True)
    return fdm


def test_the_model_polar_and_mass_are_read_from_the_model_file():
    """CD = 0.040 + CL²/(π·0.75·5.67) is what carbonz_t28.xml's tables hold below the stall; 5.8 kg, 0.692 m²."""
    cd0, k = alfa_energy.model_polar()
    assert cd0 == pytest.approx(0.040, abs=5e-4)
    assert k == pytest.approx(1 / (np.pi * 0.75 * 5.67), rel=0.02)
    assert alfa_energy.model_mass_and_wing() == (5.8, 0.692)


@pytest.mark.parametrize("throttle", [0.25, 0.6])
def test_the_propellers_steady_state_is_jsbsims(throttle):
    """The energy fit's thrust model is the model file's propeller in steady state: at the power JSBSim's electric
    motor gives (throttle × 1000 W) and the inflow JSBSim's propeller sees (u-aero), the thrust JSBSim computes
    once the propeller's speed has settled (the last second of 8 s after the throttle step) agrees within 2 % (ours
    0.5–1.1 % below JSBSim's today: JSBSim's propeller still spinning up with the aircraft's changing speed)."""
    fdm = _t28()
    prop = alfa_energy.Propeller.from_model()
    ratios = []
    for step in range(8 * 120):
        fdm["fcs/throttle-cmd-norm[0]"] = throttle
        fdm.run()
        if step >= 7 * 120:
            power = fdm["fcs/throttle-pos-norm[0]"] * prop.max_power_w
            ours = prop.steady_thrust_n(
                power, fdm["velocities/u-aero-fps"] * FT_TO_M, fdm["atmosphere/rho-slugs_ft3"] * SLUG_FT3_TO_KG_M3
            )
            ratios.append(float(ours) / (fdm["propulsion/engine/thrust-lbs"] * LBF_TO_N))
    assert np.all(np.abs(np.array(ratios) - 1.0) < 0.02), (min(ratios), max(ratios))


def test_the_thrust_scale_scales_the_thrust_along_the_thrust_line():
    """THRUST_SCALE 0.8 adds −0.2 × the propeller's thrust along body x and no pitching moment; the file's 1 adds
    nothing."""
    for scale in (1.0, 0.8):
        fdm = _t28({"THRUST_SCALE": scale})
        fdm["fcs/throttle-cmd-norm[0]"] = 0.5
        for _ in range(120):
            fdm.run()
        thrust = fdm["propulsion/engine/thrust-lbs"]
        assert thrust > 1.0
        assert fdm["forces/fbx-external-lbs"] == pytest.approx((scale - 1.0) * thrust, rel=1e-9, abs=1e-12)
        assert fdm["moments/m-external-lbsft"] == pytest.approx(0.0, abs=1e-9)


def test_the_polar_correction_adds_cd0_and_k_cl_squared():
    """CD0_DELTA and CDI_DELTA add qS·(ΔCD0 + Δk·CL²) to the drag; the file's 0 adds nothing."""
    fdm = _t28({"CD0_DELTA": 0.01, "CDI_DELTA": -0.02})
    fdm.run()
    expected = fdm["aero/qbar-area"] * (0.01 - 0.02 * fdm["aero/cl-squared"])
    assert fdm["aero/force/Drag_polar_correction"] == pytest.approx(expected, rel=1e-6)
    assert _t28()["aero/force/Drag_polar_correction"] == 0.0


def _replay_as_log(flight, settings) -> object:
    """The tuning half as the replay flew it, in the log's fields the energy balance reads (the logged throttle
    stays: it is what the replay flew)."""
    r = alfa_replay.replay(flight, alfa_replay.AlfaSegment.TUNE, settings)
    t, tr = r.trace_time_s, r.trace
    return replace(
        flight,
        airspeed_mps=Series(t, tr["airspeed_mps"]),
        alt_amsl_m=Series(t, tr["alt_amsl_m"]),
        attitude_time_s=t,
        roll_rad=np.radians(tr["roll_deg"]),
    )


def test_the_fit_finds_the_thrust_factor_a_replay_flew_with(flight):
    """The fit, given the replay's own flight (flown with the model's propeller, then with 0.8 of its thrust), finds
    the factor between them within 0.05 (it finds 1.013 and 0.808 today, a ratio of 0.798; the lift from the bank
    alone, the calibrated-to-true airspeed from ISA and the steady propeller are its approximations)."""
    half = alfa_replay.segment_span(flight, alfa_replay.AlfaSegment.TUNE)
    found = []
    for scale in (1.0, 0.8):
        settings = replace(
            alfa_replay.TUNED,
            airframe=tuple(sorted((dict(alfa_replay.TUNED.airframe) | {"THRUST_SCALE": scale}).items())),
        )
        fit = alfa_energy.fit_energy(_replay_as_log(flight, settings), half.start_s, half.end_s, settings.esc_exponent)
        found.append(fit.thrust_scale)
    assert found[1] / found[0] == pytest.approx(0.8, abs=0.05)
    assert found[0] == pytest.approx(1.0, abs=0.1)


def test_the_energy_fit_reads_the_tuning_half_only(flight):
    """Everything logged after the middle of the normal flight scrambled: the same fit."""
    half = alfa_replay.segment_span(flight, alfa_replay.AlfaSegment.TUNE)

    def late(s: Series, value: float) -> Series:
        return Series(s.time_s, np.where(s.time_s > half.end_s, value, s.values))

    scrambled = replace(
        flight,
        airspeed_mps=late(flight.airspeed_mps, 30.0),
        alt_amsl_m=late(flight.alt_amsl_m, 0.0),
        throttle=late(flight.throttle, 0.9),
        roll_rad=np.where(flight.attitude_time_s > half.end_s, 0.7, flight.roll_rad),
    )
    free = (EnergyParameter.THRUST_SCALE, EnergyParameter.CD0)
    n = alfa_replay.TUNED.esc_exponent
    fit = alfa_energy.fit_energy(flight, half.start_s, half.end_s, n, free)
    assert alfa_energy.fit_energy(scrambled, half.start_s, half.end_s, n, free) == fit
    # and the held-out half does move it (the scrambling is real)
    assert alfa_energy.fit_energy(scrambled, half.end_s, half.end_s + 20.0, n, free) != alfa_energy.fit_energy(
        flight, half.end_s, half.end_s + 20.0, n, free
    )


def test_a_fit_without_free_parameters_is_refused(flight):
    with pytest.raises(ValueError, match="free must name"):
        alfa_energy.fit_energy(flight, 0.0, 20.0, 1.8, ())
