"""PX4-in-the-loop's per-frame truth (physics/truth_reader.py) and the shard's sensor truth are one reading:
the same JSBSim properties through the same conversions give the same numbers, bit for bit."""

from __future__ import annotations

import numpy as np

from imflysim.physics.fdm import AIR_FIELDS, AIR_SCALE, imu_si
from imflysim.physics.truth_reader import TruthReader
from imflysim.sim.simulation import Simulation
from scenario_factory import make_scenario


def test_the_truth_reader_reads_what_the_shard_gives_the_sensors():
    sim = Simulation(make_scenario())
    for _ in range(45):  # in flight: thrust, rates and air data all nonzero
        sim.step()
    for node in sim.shards[0].nodes[:3]:
        fdm = node.fdm
        truth, _ = TruthReader(fdm).read(sim.time_s)
        air = np.array([g() for g in fdm.air_getters]) * AIR_SCALE
        imu = imu_si(np.array([[g() for g in fdm.imu_getters]]), air[AIR_FIELDS.index("mass_slugs")][None])
        assert np.any(imu[0, 0:3] != 0.0)
        assert np.array_equal(truth.specific_force_body_mps2, imu[:, 0:3])
        assert np.array_equal(truth.rates_body_radps, imu[:, 3:6])
        assert truth.static_pressure_pa[0] == air[AIR_FIELDS.index("static_pressure_pa")]
        assert truth.temperature_k[0] == air[AIR_FIELDS.index("temperature_k")]
        assert truth.air_density_kgpm3[0] == air[AIR_FIELDS.index("air_density_kgpm3")]
