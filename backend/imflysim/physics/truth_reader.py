"""Ground truth of one JSBSim vehicle for its sensor models, read every physics frame.

A :class:`TruthReader` reads what a node's sensors measure through the same bound getters and
conversions the shard uses (``fdm.py``: the state row, :attr:`~imflysim.physics.fdm.JSBSimFDM.imu_getters`
with :func:`~imflysim.physics.fdm.imu_si`, :attr:`~imflysim.physics.fdm.JSBSimFDM.air_getters` with
:data:`~imflysim.physics.fdm.AIR_SCALE`: one table of JSBSim properties and units) and returns a one-row
:class:`~imflysim.sensors.truth.GroundTruth` in SI units. It serves the nodes whose sensors are read at
the physics rate (PX4 in the loop: one HIL_SENSOR per frame).
"""

from __future__ import annotations

import numpy as np

from imflysim import frames
from imflysim.physics.fdm import AIR_FIELDS, AIR_SCALE, FIELD_INDEX, STATE_SCALE, JSBSimFDM, imu_si
from imflysim.sensors.truth import GroundTruth

_F = FIELD_INDEX
_A = {name: i for i, name in enumerate(AIR_FIELDS)}


class TruthReader:
    """Reads one vehicle's :class:`GroundTruth` from its FDM."""

    def __init__(self, fdm: JSBSimFDM):
        self.fdm = fdm

    def read(self, time_s: float) -> tuple[GroundTruth, float]:
        """The vehicle's truth now (``time_s`` is the node's simulated time) and its indicated airspeed (m/s)."""
        fdm = self.fdm
        st = np.asarray(fdm.read_raw()) * STATE_SCALE
        air = np.array([g() for g in fdm.air_getters]) * AIR_SCALE
        mass = air[_A["mass_slugs"]]
        imu = imu_si(np.array([[g() for g in fdm.imu_getters]]), np.array([mass if mass > 0 else 1.0]))
        quat = np.array(
            frames.euler_to_quat(st[_F["roll_rad"]], st[_F["pitch_rad"]], st[_F["yaw_rad"]]), dtype=float
        ).reshape(1, 4)
        truth = GroundTruth(
            time_s=time_s,
            lat_deg=st[_F["lat_deg"] : _F["lat_deg"] + 1],
            lon_deg=st[_F["lon_deg"] : _F["lon_deg"] + 1],
            alt_amsl_m=st[_F["alt_amsl_m"] : _F["alt_amsl_m"] + 1],
            alt_agl_m=st[_F["alt_agl_m"] : _F["alt_agl_m"] + 1],
            vel_ned_mps=st[_F["vel_n_mps"] : _F["vel_d_mps"] + 1].reshape(1, 3),
            quat_wxyz=quat,
            rates_body_radps=imu[:, 3:6],
            specific_force_body_mps2=imu[:, 0:3],
            true_airspeed_mps=st[_F["tas_mps"] : _F["tas_mps"] + 1],
            static_pressure_pa=air[_A["static_pressure_pa"] : _A["static_pressure_pa"] + 1],
            temperature_k=air[_A["temperature_k"] : _A["temperature_k"] + 1],
            air_density_kgpm3=air[_A["air_density_kgpm3"] : _A["air_density_kgpm3"] + 1],
        )
        return truth, float(st[_F["airspeed_mps"]])
