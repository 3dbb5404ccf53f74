"""Environment steps per second: :class:`NodeEnv` (one node) and :class:`SwarmEnv` (``--swarm`` nodes).

Each environment is reset once and stepped ``--steps`` control periods a round (resets between rounds, not
timed), ``--rounds`` rounds, the variants alternating round by round so a loaded machine weighs on all alike.
Per round: wall-clock steps per second and the stepping thread's CPU time per step (``time.thread_time``,
less sensitive to load), split into the simulation's own step (``Simulation.step``: the shards, the
autopilots, the sensors, the snapshot) and the environment's part (actions → setpoints, observations,
rewards). Prints a Markdown table (medians, quartiles, the fastest round) and, with ``--json``, the rounds.
With ``--camera`` a fourth variant adds an EO camera frame to every observation (rendered in the camera
process: its CPU is not in this process's figures, the wall-clock steps per second include it).
With ``--digest`` it measures nothing and prints the SHA-256 of three seeded trajectories (a ``NodeEnv`` under
random actions, a ``SwarmEnv``: every snapshot's states and sensor table, every observation and reward; and a
mission flight of every mode and failsafe, :func:`missions_scenario`: the states, sensor, autopilot and estimate
tables and the events): run it on two checkouts (``PYTHONPATH=<copy>/backend``) to see that a change leaves the
flight bit for bit as it was.
Usage: .venv/bin/python bench/envs.py [--steps 400] [--rounds 7] [--swarm 14] [--camera] [--json FILE] [--digest]
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import time

import numpy as np

from imflysim.envs import EnvConfig, NodeEnv, SwarmEnv
from imflysim.sim.scenarios import validate_scenario


def camera_scenario(width_px: int, height_px: int):
    """One quadrotor with an EO camera of that size, a second one 8 m ahead in its view."""
    camera = {"kind": "eo", "width_px": width_px, "height_px": height_px, "hfov_deg": 60.0, "frame_rate_hz": 50.0}
    return validate_scenario(
        {
            "name": "env-bench-camera",
            "origin": {"lat_deg": 32.568, "lon_deg": 116.785, "alt_m": 25.0},
            "camps": [{"name": "blue"}],
            "groups": [
                {"name": "eye", "model": "imfly_quad", "camp": "blue", "altitude_m": 20, "cameras": [camera]},
                {
                    "name": "other",
                    "model": "imfly_quad",
                    "camp": "blue",
                    "altitude_m": 20,
                    "layout": {"center": {"north_m": 8.0}},
                },
            ],
        }
    )


def swarm_scenario(n: int):
    """``n`` quadrotors on a grid 10 m apart, 20 m up, one camp."""
    return validate_scenario(
        {
            "name": f"env-bench-{n}",
            "origin": {"lat_deg": 32.568, "lon_deg": 116.785, "alt_m": 25.0},
            "camps": [{"name": "blue"}],
            "groups": [
                {
                    "name": "quad",
                    "count": n,
                    "model": "imfly_quad",
                    "camp": "blue",
                    "altitude_m": 20,
                    "layout": {"type": "grid", "spacing_m": 10},
                }
            ],
        }
    )


MISSION_SNAPSHOTS = 1500
"""``--digest``'s mission flight: 50 s at the default 30 Hz snapshots, from the take-offs to the landing and
auto-disarm of the group that crossed the GPS outage (the other quadrotors are on their return by then)."""


class Timed:
    """Wraps one simulation's ``step`` to sum its CPU time (the environment's simulation is rebuilt per reset)."""

    def __init__(self):
        self.cpu_s = 0.0

    def attach(self, simulation) -> None:
        inner = simulation.step

        def step():
            c0 = time.thread_time()
            out = inner()
            self.cpu_s += time.thread_time() - c0
            return out

        simulation.step = step


def one_round(env, steps: int, seed: int, swarm: bool) -> dict:
    env.reset(seed=seed)
    timer = Timed()
    timer.attach(env.flight.simulation)
    action = np.zeros(
        env.action_space.shape if not swarm else env.action_space(env.possible_agents[0]).shape, np.float32
    )
    w0, c0 = time.perf_counter(), time.thread_time()
    for _ in range(steps):
        if swarm:
            env.step({a: action for a in env.agents})
        else:
            env.step(action)
    wall_s, cpu_s = time.perf_counter() - w0, time.thread_time() - c0
    return {
        "steps_per_s": steps / wall_s,
        "cpu_us_per_step": 1e6 * cpu_s / steps,
        "simulation_cpu_us_per_step": 1e6 * timer.cpu_s / steps,
        "env_cpu_us_per_step": 1e6 * (cpu_s - timer.cpu_s) / steps,
    }


def missions_scenario():
    """The autopilot's modes in one flight (for ``--digest``): quadrotors from the ground that arm when ready, take
    off, fly waypoints (one with a hold, one with a loiter time) and return; a group of them through a GPS outage
    (the position-loss failsafe, the position regained, then a landing and the auto-disarm); fixed wings in a
    patrol box with loiter turns, a 100 Hz IMU and an airspeed sensor; wind with gusts."""
    box = [
        {"command": "waypoint", "north_m": 400, "east_m": 0, "alt_m": 100},
        {"command": "loiter_turns", "north_m": 400, "east_m": 400, "alt_m": 100, "turns": 1, "radius_m": 80},
        {"command": "waypoint", "north_m": 0, "east_m": 400, "alt_m": 100},
        {"command": "jump", "to": 0, "repeat": -1},
    ]
    hop = [
        {"command": "takeoff", "alt_m": 12},
        {"command": "waypoint", "north_m": 25, "east_m": 0, "alt_m": 15, "hold_s": 1.0},
        {"command": "loiter_time", "north_m": 25, "east_m": 20, "alt_m": 15, "time_s": 1.0},
        {"command": "waypoint", "north_m": 0, "east_m": 20, "alt_m": 10},
        {"command": "rtl"},
    ]
    through = [
        {"command": "takeoff", "alt_m": 10},
        {"command": "waypoint", "north_m": -120, "east_m": 0, "alt_m": 10},
        {"command": "land"},
    ]
    return validate_scenario(
        {
            "name": "env-bench-missions",
            "seed": 5,
            "origin": {"lat_deg": 32.568, "lon_deg": 116.785, "alt_m": 25.0},
            "environment": {
                "wind": {"speed_mps": 3.0, "from_deg": 250, "gusts": {"amplitude_mps": 2.0, "interval_s": 8.0}},
                "gps_outage_zones": [{"circle": {"center": {"north_m": -60, "east_m": 0}, "radius_m": 25}}],
            },
            "camps": [{"name": "blue"}],
            "groups": [
                {"name": "hop", "count": 3, "model": "imfly_quad", "camp": "blue", "altitude_m": 0,
                 "layout": {"type": "line", "spacing_m": 6}, "mission": {"items": hop}},
                {"name": "through", "count": 2, "model": "imfly_quad", "camp": "blue", "altitude_m": 0,
                 "layout": {"type": "line", "spacing_m": 6, "center": {"east_m": 40}}, "mission": {"items": through}},
                {"name": "wing", "count": 2, "model": "imfly_fw", "camp": "blue", "altitude_m": 100,
                 "layout": {"type": "line", "spacing_m": 60, "center": {"north_m": -200}},
                 "sensors": {"imu": {"rate_hz": 100}, "airspeed": {}},
                 "mission": {"items": box, "formation": False}},
            ],
        }
    )  # fmt: skip


def mission_digest(snapshots: int) -> str:
    """SHA-256 of :func:`missions_scenario` flown ``snapshots`` snapshots: every snapshot's states, sensor table,
    autopilot table, estimate table and autopilot events."""
    from imflysim.autopilot.status import COLUMNS  # noqa: PLC0415
    from imflysim.sim.simulation import Simulation  # noqa: PLC0415

    h = hashlib.sha256()
    sim = Simulation(missions_scenario())
    try:
        for _ in range(snapshots):
            snapshot = sim.step()
            h.update(np.ascontiguousarray(snapshot.states).tobytes())
            h.update(np.ascontiguousarray(snapshot.sensor_rows).tobytes())
            table = snapshot.autopilot
            for name in COLUMNS:
                h.update(np.ascontiguousarray(getattr(table, name)).tobytes())
            h.update(repr(sorted(table.infeasible_reasons.items())).encode())
            for column in snapshot.estimates.__dict__.values():
                h.update(np.ascontiguousarray(column).tobytes())
            h.update(repr(snapshot.events).encode())
    finally:
        sim.close()
    return h.hexdigest()


def digests(steps: int, swarm: int) -> dict[str, str]:
    """SHA-256 of a seeded ``NodeEnv`` trajectory under seeded random actions, and of a ``SwarmEnv``'s of ``swarm``
    quadrotors: each step's snapshot states, sensor table (estimates and sensor samples), observations, rewards."""
    out = {}
    rng = np.random.default_rng(0)
    for name, env in (
        ("NodeEnv", NodeEnv(EnvConfig(episode_s=steps / 50.0 + 1.0))),
        (f"SwarmEnv {swarm}", SwarmEnv(EnvConfig(scenario=swarm_scenario(swarm), episode_s=steps / 50.0 + 1.0))),
    ):
        h = hashlib.sha256()
        env.reset(seed=3)
        for _ in range(steps):
            if isinstance(env, SwarmEnv):
                actions = {a: rng.uniform(-1, 1, env.action_space(a).shape).astype(np.float32) for a in env.agents}
                obs, rewards, *_ = env.step(actions)
                pairs = [(obs[a], rewards[a]) for a in sorted(obs)]
            else:
                o, r, *_ = env.step(rng.uniform(-1, 1, env.action_space.shape).astype(np.float32))
                pairs = [(o, r)]
            snapshot = env.flight.snapshot
            h.update(np.ascontiguousarray(snapshot.states).tobytes())
            h.update(np.ascontiguousarray(snapshot.sensor_rows).tobytes())
            for o, r in pairs:
                h.update(np.asarray(o).tobytes() + np.float64(r).tobytes())
        out[name] = h.hexdigest()
        env.close()
    out[f"missions, {MISSION_SNAPSHOTS} snapshots"] = mission_digest(MISSION_SNAPSHOTS)
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=400)
    p.add_argument("--rounds", type=int, default=7)
    p.add_argument("--swarm", type=int, default=14)
    p.add_argument("--camera", action="store_true", help="also NodeEnv with a 160×120 EO camera at 50 Hz")
    p.add_argument("--json")
    p.add_argument("--digest", action="store_true", help="print two trajectories' SHA-256 instead of measuring")
    args = p.parse_args()
    if args.digest:
        for name, digest in digests(args.steps, args.swarm).items():
            print(f"{name}: {digest}")
        return
    long = args.steps / 50.0 + 1.0
    variants = {
        "NodeEnv, 1 quadrotor, EKF": NodeEnv(EnvConfig(episode_s=long)),
        "NodeEnv, 1 quadrotor, estimator truth": NodeEnv(EnvConfig(episode_s=long, estimator="truth")),
        f"SwarmEnv, {args.swarm} quadrotors, EKF": SwarmEnv(
            EnvConfig(scenario=swarm_scenario(args.swarm), episode_s=long)
        ),
    }
    if args.camera:
        config = EnvConfig(scenario=camera_scenario(160, 120), node_id="eye", camera="eo", episode_s=long)
        variants["NodeEnv, 1 quadrotor, EKF, EO camera 160×120 at 50 Hz"] = NodeEnv(config)
    rounds: dict[str, list[dict]] = {k: [] for k in variants}
    for r in range(args.rounds):
        for name, env in variants.items():
            rounds[name].append(one_round(env, args.steps, seed=r, swarm=isinstance(env, SwarmEnv)))
    load = os.getloadavg()
    print(f"load average {load[0]:.1f} {load[1]:.1f} {load[2]:.1f}; {args.rounds} rounds of {args.steps} steps, 50 Hz")
    print(
        "| environment | steps/s [q1–q3] | CPU µs/step | of which Simulation.step | of which the env's own "
        "| fastest CPU µs/step |"
    )
    print("|---|---:|---:|---:|---:|---:|")
    for name, rows in rounds.items():
        q = {k: np.percentile([row[k] for row in rows], [25, 50, 75]) for k in rows[0]}
        s = q["steps_per_s"]
        fastest = min(row["cpu_us_per_step"] for row in rows)  # (the round the loaded machine weighed on least)
        print(
            f"| {name} | {s[1]:,.0f} [{s[0]:,.0f}–{s[2]:,.0f}] | {q['cpu_us_per_step'][1]:,.0f} "
            f"| {q['simulation_cpu_us_per_step'][1]:,.0f} | {q['env_cpu_us_per_step'][1]:,.0f} | {fastest:,.0f} |"
        )
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"load_average": load, "steps": args.steps, "rounds": rounds}, f, indent=1)
    for env in variants.values():
        env.close()


if __name__ == "__main__":
    main()
