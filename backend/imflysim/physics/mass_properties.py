"""A loaded model's mass, inertia and force application points, in SI and body FRD.

What a system identification on logged flights needs to know of a model without
reading its XML: :func:`mass_properties` (mass and principal moments of inertia) and
:func:`force_location_frd_m` (where one of the model's external forces, e.g. a rotor's
thrust, acts, relative to the centre of gravity). JSBSim's structural frame (X aft,
Y right, Z up, inches) and slugs stay inside this module.
"""

from __future__ import annotations

from dataclasses import dataclass

from imflysim.errors import ModelError
from imflysim.frames import FT_TO_M
from imflysim.physics.fdm import JSBSimFDM

SLUG_TO_KG = 14.593902937
SLUGFT2_TO_KGM2 = SLUG_TO_KG * FT_TO_M * FT_TO_M
IN_TO_M = 0.0254


@dataclass(frozen=True)
class MassProperties:
    mass_kg: float
    inertia_kgm2: tuple[float, float, float]
    """Ixx, Iyy, Izz about the CG, body axes."""


def mass_properties(fdm: JSBSimFDM) -> MassProperties:
    """Mass and principal inertia of an initialised model (after ``initialize``/``run_ic``)."""
    f = fdm.fdm
    return MassProperties(
        f["inertia/mass-slugs"] * SLUG_TO_KG,
        (
            f["inertia/ixx-slugs_ft2"] * SLUGFT2_TO_KGM2,
            f["inertia/iyy-slugs_ft2"] * SLUGFT2_TO_KGM2,
            f["inertia/izz-slugs_ft2"] * SLUGFT2_TO_KGM2,
        ),
    )


def force_location_frd_m(fdm: JSBSimFDM, force_name: str) -> tuple[float, float, float]:
    """Where the external force ``force_name`` acts: (forward, right, down) metres from the CG."""
    f = fdm.fdm
    base = f"external_reactions/{force_name}/location-"
    if not f.get_property_manager().hasNode(base + "x-in"):
        raise ModelError(f"model {fdm.spec.name!r} has no external force {force_name!r}")
    x, y, z = (f[base + a + "-in"] for a in "xyz")
    cx, cy, cz = (f[f"inertia/cg-{a}-in"] for a in "xyz")
    # structural frame: X aft, Y right, Z up
    return (-(x - cx) * IN_TO_M, (y - cy) * IN_TO_M, -(z - cz) * IN_TO_M)
