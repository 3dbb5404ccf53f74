"""The folded quadrotor models fly bit for bit as the models before the folds.

Two folds, each keeping every floating-point operation and its order (JSBSim's products, sums and differences
are left folds over their arguments):

- ``aircraft/imfly_quad/imfly_quad.xml``: each rotor's thrust and torque with the constants as values in the
  equation's order and the unit conversion as the product's last factor (aircraft/README.md, "Rotor model"),
  computed by the external force's own function instead of an FCS function whose property the force read;
  ``tests/data/imfly_quad_reference.xml`` is the model before both steps (constants read from properties every
  frame, ``pow()`` per frame, the N and N m values as functions of their own, eight FCS functions).
- ``aircraft/imfly_quad/Systems/imfly_quad_autopilot.xml`` (also crazyflie21's inner loops): the roll and pitch
  rate setpoints computed inside the rate errors; ``tests/data/imfly_quad_autopilot_reference.xml`` is the
  system before (a setpoint function, then an error function reading it).

Both models fly the same commands (the inner loops on and off, attitude and rate setpoints, disarmed stretches,
direct motor commands, ground contact, a trim when airborne) on the new files and on the reference files, and
every frame's state row, IMU truth and air data must be the same bits, and every property the two share at the
end. A change of one part in 10⁷ in either fold must be found.
"""

import shutil
import struct
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from imflysim.physics.environment import Environment
from imflysim.physics.fdm import InitialState, JSBSimFDM
from imflysim.physics.models import DEFAULT_AIRCRAFT_DIR, resolve_model

DATA = DEFAULT_AIRCRAFT_DIR.parent / "tests" / "data"
REFERENCE_QUAD = DATA / "imfly_quad_reference.xml"
REFERENCE_INNER_LOOPS = DATA / "imfly_quad_autopilot_reference.xml"
INNER_LOOPS = Path("imfly_quad") / "Systems" / "imfly_quad_autopilot.xml"
FRAMES = 1800
ROTOR_CONSTANTS = ("rotors/C_T", "rotors/C_pow", "rotors/n-max-rps", "rotors/D-m", "rotors/rho-conv-kgm3-per-slugft3")


def _aircraft_copy(root: Path) -> Path:
    """The two models that use the inner loops (imfly_quad, crazyflie21, which includes imfly_quad's Systems
    file), copied to ``root``."""
    for model in ("imfly_quad", "crazyflie21"):
        shutil.copytree(DEFAULT_AIRCRAFT_DIR / model, root / model)
    return root


@pytest.fixture(scope="module")
def reference_dir(tmp_path_factory):
    """An aircraft directory with the models before the folds (their config as now)."""
    root = _aircraft_copy(tmp_path_factory.mktemp("aircraft"))
    shutil.copy(REFERENCE_QUAD, root / "imfly_quad" / "imfly_quad.xml")
    shutil.copy(REFERENCE_INNER_LOOPS, root / INNER_LOOPS)
    return root


def _command(fdm: JSBSimFDM, phase: int) -> None:
    """Phase ``phase``'s commands (a new set every third of a second): a flight that climbs, tilts, spins,
    cuts its motors and lands."""
    fdm["ap/enable"] = 1 if phase % 7 else 0
    fdm["ap/armed"] = 0 if phase in (30, 31) else 1
    fdm["ap/rate-mode"] = 1 if phase % 3 == 0 else 0
    fdm["ap/roll-sp-rad"] = 0.2 * ((phase * 37) % 11 - 5) / 5
    fdm["ap/pitch-sp-rad"] = 0.2 * ((phase * 53) % 13 - 6) / 6
    fdm["ap/rollrate-sp-radps"] = 0.5 * ((phase * 17) % 7 - 3) / 3
    fdm["ap/pitchrate-sp-radps"] = -0.4 * ((phase * 19) % 5 - 2) / 2
    fdm["ap/yawrate-sp-radps"] = 0.3 * ((phase * 23) % 9 - 4) / 4
    fdm["ap/thrust-sp-norm"] = (0.7, 0.4, 0.55, 0.3, 0.0, 0.52)[phase % 6]
    fdm["ap/mc/i-trigger"] = -1 if phase % 5 == 0 else 0
    if phase % 7 == 0:  # the inner loops off: direct motor commands
        fdm.set_actuators([0.6, 0.5, 0.55, 0.45])


def _fly(aircraft_dir: Path, model: str, alt_agl_m: float) -> tuple[list[bytes], dict[str, float], int]:
    """Every frame's state row + IMU truth + air data (as bytes), the property catalog at the end, and the
    frames spent on the ground."""
    fdm = JSBSimFDM(resolve_model(model, aircraft_dir), 1 / 120)
    fdm.initialize(InitialState(47.397, 8.545, alt_agl_m), Environment(), 7)
    getters = (*fdm.state_getters, *fdm.imu_getters, *fdm.air_getters)
    frames, on_ground = [], 0
    for k in range(FRAMES):
        if k % 40 == 0:
            _command(fdm, k // 40)
        fdm.run()
        row = [g() for g in getters]
        on_ground += row[16] > 0.5
        frames.append(struct.pack(f"{len(row)}d", *row))
    names = [line.split(" ")[0] for line in fdm.fdm.query_property_catalog("").split("\n") if line]
    return frames, {name: fdm[name] for name in names}, on_ground


def _differences(new_dir: Path, reference_dir: Path, model: str, alt_agl_m: float) -> tuple[int | None, list[str]]:
    """The first frame whose bits differ between the two flights (``None``: none), and the shared properties
    that differ at the end. Every flight but crazyflie21's from 30 m (which lands late) spends more than 50
    frames on the ground (the gear and the crash contacts)."""
    new, new_props, new_ground = _fly(new_dir, model, alt_agl_m)
    before, before_props, before_ground = _fly(reference_dir, model, alt_agl_m)
    if model == "imfly_quad" or alt_agl_m == 0.0:
        assert before_ground > 50, "the flight must touch the ground (the gear and the crash contacts)"
    first = next((k for k, (a, b) in enumerate(zip(new, before, strict=True)) if a != b), None)
    common = set(new_props) & set(before_props)
    assert len(common) > 500
    differ = sorted(p for p in common if struct.pack("d", new_props[p]) != struct.pack("d", before_props[p]))
    if first is None:
        assert new_ground == before_ground
    return first, differ


@pytest.mark.parametrize("model", ["imfly_quad", "crazyflie21"])
@pytest.mark.parametrize("alt_agl_m", [30.0, 0.0], ids=["airborne", "from-the-ground"])
def test_folded_models_fly_bit_for_bit_as_before(reference_dir, model, alt_agl_m):
    first, differ = _differences(DEFAULT_AIRCRAFT_DIR, reference_dir, model, alt_agl_m)
    assert first is None, f"{model}, frame {first}: the folded model's state differs from the reference's"
    assert not differ, f"{model}: properties that differ at the end: {differ[:10]}"


@pytest.mark.parametrize(
    ("model", "path", "old", "new"),
    [
        # the rotor thrust's unit conversion, one part in 10^7 (motor 1 only)
        (
            "imfly_quad",
            Path("imfly_quad") / "imfly_quad.xml",
            "<value>0.224808943</value>",
            "<value>0.2248089655</value>",
        ),
        # the measured roll rate in the folded rate error, one part in 10^7
        (
            "crazyflie21",
            INNER_LOOPS,
            "          <property>velocities/p-rad_sec</property>\n        </difference>",
            "          <product> <property>velocities/p-rad_sec</property> <value>1.0000001</value> </product>\n"
            "        </difference>",
        ),
    ],
    ids=["rotor-fold", "rate-error-fold"],
)
def test_a_change_of_one_part_in_ten_million_is_found(reference_dir, tmp_path, model, path, old, new):
    changed = _aircraft_copy(tmp_path)
    text = (changed / path).read_text()
    assert old in text
    (changed / path).write_text(text.replace(old, new, 1))
    first, differ = _differences(changed, reference_dir, model, 0.0)
    assert first is not None and first < FRAMES // 2, f"{model}: a changed model flew as the reference (frame {first})"
    assert differ


def test_rotor_forces_compute_their_own_magnitude():
    """Per frame the rotors read ρ and u only (the constants are no properties), in the external forces' own
    functions: the FCS has no rotor functions (eight components a frame fewer); ``rotors/motorN/*`` stay
    readable (the functions' names) and give the force's magnitude."""
    fdm = JSBSimFDM(resolve_model("imfly_quad"), 1 / 120)
    fdm.initialize(InitialState(47.397, 8.545, 30.0), Environment(), 7)
    fdm.set_actuators([0.3, 0.5, 0.7, 1.0])
    for _ in range(60):
        fdm.run()
    catalog = {line.split(" ")[0] for line in fdm.fdm.query_property_catalog("rotors/").split("\n") if line}
    assert not catalog & set(ROTOR_CONSTANTS)
    assert catalog == {f"rotors/motor{i}/{what}" for i in range(1, 5) for what in ("thrust-lbf", "torque-lbft")}
    fcs = fdm.fdm.query_property_catalog("fcs/")
    assert "thrust" not in fcs and "torque" not in fcs
    thrusts_lbf = [fdm[f"rotors/motor{i}/thrust-lbf"] for i in range(1, 5)]
    assert min(thrusts_lbf) > 0.3  # u 0.3..1 → 0.46..1.6 lbf
    assert fdm["forces/fbz-external-lbs"] == pytest.approx(-sum(thrusts_lbf), rel=1e-12)  # body z down, thrust up


def _fcs_components(aircraft_dir: Path) -> list[str]:
    """The FCS components imfly_quad runs every frame, in order (its systems' channels, the included file's
    in its place)."""
    root = ET.parse(aircraft_dir / "imfly_quad" / "imfly_quad.xml").getroot()
    names = []
    for system in root.iter("system"):
        if system.get("file"):
            system = ET.parse(aircraft_dir / "imfly_quad" / "Systems" / f"{system.get('file')}.xml").getroot()
        names += [c.get("name") for channel in system.iter("channel") for c in channel]
    return names


def test_the_fcs_runs_21_components_a_frame(reference_dir):
    """The folds' point: 39 components a frame in the reference files, 31 after the rotor constants' fold (eight
    rotor functions, two rate setpoints among them), 21 now."""
    assert len(_fcs_components(reference_dir)) == 39
    now = _fcs_components(DEFAULT_AIRCRAFT_DIR)
    assert len(now) == 21
    assert not [n for n in now if n.startswith("rotors/") or n.endswith("rate-sp")]
