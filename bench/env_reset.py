"""What a learning episode's reset costs: from the ground with a take-off, or airborne (``start_altitude_m``).

A scenario whose quadrotor starts on the ground (``altitude_m: 0``). Two variants, alternating round by round:

* ``ground + take-off``: what an episode had to do before ``EnvConfig.start_altitude_m`` — build the simulation,
  arm when ready, take off to ``--altitude`` m (the autopilot's Takeoff mode; a landed multicopter does not climb
  on Offboard setpoints), and switch to Offboard once there, as a ground station would;
* ``airborne``: ``NodeEnv(start_altitude_m=...)``'s ``reset()``: the simulation built with the node hovering at
  that height, warmed up (estimator converged, armed, Offboard).

Per round: wall seconds and simulated seconds until the agent flies Offboard at altitude. Prints a Markdown table
(medians over ``--rounds``) and the load average. Usage: .venv/bin/python bench/env_reset.py [--rounds 5]
[--altitude 20] [--estimator ekf|truth]
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import numpy as np

from imflysim.autopilot.commands import ArmWhenReady, Offboard, SetMode, Takeoff
from imflysim.autopilot.interface import MODE_CODES, FlightMode, OffboardSetpoint
from imflysim.envs import NodeEnv
from imflysim.envs.config import EnvConfig
from imflysim.envs.flight import scenario_for
from imflysim.sim.scenarios import validate_scenario
from imflysim.sim.simulation import Simulation
from imflysim.sim.snapshot import FIELD_INDEX

GROUND = {
    "name": "env-reset-ground",
    "origin": {"lat_deg": 32.568, "lon_deg": 116.785, "alt_m": 25.0},
    "camps": [{"name": "blue"}],
    "groups": [{"name": "quad", "model": "imfly_quad", "camp": "blue", "altitude_m": 0}],
}
_OFFBOARD = MODE_CODES[FlightMode.OFFBOARD]
_TAKEOFF = MODE_CODES[FlightMode.TAKEOFF]
_TAKEOFF_LIMIT_S = 120.0


def ground_takeoff(config: EnvConfig, altitude_m: float) -> tuple[float, float]:
    """(wall s, simulated s) from building the simulation to Offboard at ``altitude_m`` after a take-off."""
    start = time.perf_counter()
    sim = Simulation(scenario_for(config))
    try:
        ground_m = float(sim.latest.states[0, FIELD_INDEX["alt_amsl_m"]])
        sim.submit(0, ArmWhenReady())
        asked_takeoff = climbed = False
        streamed = 0
        while sim.time_s < _TAKEOFF_LIMIT_S:
            snap = sim.step()
            table = snap.autopilot
            assert table is not None
            height = float(snap.states[0, FIELD_INDEX["alt_amsl_m"]]) - ground_m
            if not asked_takeoff and table.armed[0]:
                sim.submit(0, Takeoff(alt_m=altitude_m))
                asked_takeoff = True
            climbed = climbed or (table.mode[0] == _TAKEOFF and height > 1.0)
            if climbed and table.mode[0] != _TAKEOFF:  # the take-off is done (the autopilot holds there)
                sim.submit(0, Offboard(OffboardSetpoint(velocity_ned_mps=(0.0, 0.0, 0.0))))
                streamed += 1
                if streamed % 25 == 2:  # after a setpoint or two (PX4 wants the stream first), again if refused
                    sim.submit(0, SetMode(FlightMode.OFFBOARD))
                if table.mode[0] == _OFFBOARD:
                    return time.perf_counter() - start, snap.time_s
        raise RuntimeError(f"no take-off to {altitude_m} m within {_TAKEOFF_LIMIT_S} s")
    finally:
        sim.close()


def airborne(env: NodeEnv, seed: int) -> tuple[float, float]:
    start = time.perf_counter()
    env.reset(seed=seed)
    assert env.flight.snapshot is not None
    return time.perf_counter() - start, env.flight.snapshot.time_s


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--altitude", type=float, default=20.0)
    parser.add_argument("--estimator", choices=["ekf", "truth"], default="ekf")
    args = parser.parse_args()
    scenario = validate_scenario(GROUND, "<bench env_reset>")
    config = EnvConfig(scenario=scenario, estimator=args.estimator)
    env = NodeEnv(EnvConfig(scenario=scenario, estimator=args.estimator, start_altitude_m=args.altitude))
    rows: dict[str, list[tuple[float, float]]] = {"ground + take-off": [], "airborne": []}
    for k in range(args.rounds):
        rows["ground + take-off"].append(ground_takeoff(config, args.altitude))
        rows["airborne"].append(airborne(env, k))
        height = float(-env.flight.snapshot.ned_m[0, 2]) if env.flight.snapshot is not None else np.nan
        assert abs(height - args.altitude) < 3.0, f"the airborne start is at {height:.1f} m, not {args.altitude}"
    env.close()
    load = os.getloadavg()
    print(
        f"load average {load[0]:.1f} / {load[1]:.1f} / {load[2]:.1f}, estimator {args.estimator}, "
        f"{args.rounds} rounds, {args.altitude:g} m"
    )
    print("| reset | wall s | simulated s |\n|---|---:|---:|")
    for name, values in rows.items():
        wall = statistics.median(v[0] for v in values)
        simulated = statistics.median(v[1] for v in values)
        print(f"| {name} | {wall:.2f} | {simulated:.2f} |")


if __name__ == "__main__":
    main()
