"""Real-PX4 flights on JSBSim physics, driven by the console over MAVLink (test_px4_real.py, bench/px4_flights.py).

Each flight starts a runtime whose PX4 groups name a PX4 SITL build (the launcher starts
``bin/px4 -i i``), adds every PX4 instance to a console process as an external node (PX4's GCS
port 18570 + i, system id i + 1), pushes parameters and one mission to all of them, arms them
and starts the mission with one console command each, and samples, until every node has
landed and disarmed (or a limit of simulated time), each node's truth state and the mission
item PX4 reports. The caller asserts on the :class:`Flight` it returns; the bench prints its
figures (simulated and wall time, real-time factor, load average).
"""

from __future__ import annotations

import contextlib
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

ORIGIN = {"lat_deg": 47.397742, "lon_deg": 8.545594, "alt_m": 488.0}  # PX4 SITL's default home
SEA_LEVEL_ORIGIN = dict(ORIGIN, alt_m=0.0)
"""The fixed wing flies from an origin at sea level: PX4 (main of 2026-03, the build here) initialises TECS's
altitude reference at boot, before EKF2 has its GPS origin, and keeps it (PX4-Autopilot PR 25473 and PR 27670,
both open): from a 488 m origin the reference then climbs at 3 m/s from about 0 m AMSL, and after its takeoff
PX4 commands a steady descent into the ground (what the fixed-wing test saw before). From sea level the step is
about 0 (docs/px4.md)."""
SPEED = 4.0
PLANE_PARAMS = {"FW_THR_MIN": 0.0}
"""PX4's generic fixed-wing minimum throttle (airframe 1030 sets 0.05 for Gazebo's plane): at 0.05 imfly_fw's
motor still pushes it along the runway at about 5.3 m/s after touchdown, above the land detector's 5 m/s
(LNDFW_VEL_XY_MAX), so PX4 never detects the landing (this PX4 keeps at least FW_THR_MIN in the flare)."""
HIGH_ORIGIN = dict(ORIGIN, alt_m=500.0)
"""The fixed wing's high origin (PX4's TECS bug): 500 m AMSL."""
TECS_CLIMB_MPS = 3.0
"""How fast PX4's TECS altitude reference moves towards the altitude on the ground (FW_T_CLMB_MAX, airframe 1030's
default; seen in PX4's log: 3 m/s)."""


def tecs_ground_wait_s(origin_alt_m: float, margin_s: float = 30.0) -> float:
    """How long a PX4 fixed wing of this PX4 must wait on the ground, disarmed, before its takeoff from an origin
    ``origin_alt_m`` AMSL: TECS's altitude reference starts near 0 m AMSL at boot (before EKF2's GPS origin) and,
    on the ground, moves towards the altitude at :data:`TECS_CLIMB_MPS` (docs/px4.md)."""
    return origin_alt_m / TECS_CLIMB_MPS + margin_s if origin_alt_m > 0 else 0.0


PLANE_CRUISE_ALT_M = 40.0
PLANE_CRUISE_NE_M = ((500.0, 0.0), (500.0, 300.0), (-300.0, 300.0))
"""The plane's three cruise waypoints (north, east of its home)."""
QUAD_ALT_M = 10.0
QUAD_SQUARE_NE_M = ((20.0, 0.0), (20.0, 20.0), (0.0, 20.0), (0.0, 0.0))
"""Each quadrotor's square (north, east of its own home)."""
TAKEOFF, WAYPOINT, RTL, LAND, DO_LAND_START = 22, 16, 20, 21, 189
"""MAV_CMD numbers of the mission items (mavlink common)."""
PX4_GCS_PORT_BASE = 18570
"""PX4 SITL instance i's GCS link is bound on 18570 + i (its rcS; the same layout as ours, imflysim/ports.py)."""
MIXED_PARAMS = {"MPC_XY_CRUISE": 4.5, "NAV_ACC_RAD": 2.5}
"""The parameter set the console pushes to every node of the mixed swarm and reads back (PX4's defaults are 5 m/s
and 2 m for a multicopter, the built-in autopilot's too: read back, the pushed values say the push arrived)."""


@dataclass
class Flight:
    """What one flight did, for the assertions and the figures."""

    node_ids: list[str]
    origin_lat_lon: tuple[float, float]
    """Node 0's start: the reference of every north/east below."""
    homes_ne_m: list[tuple[float, float]]
    samples: list[tuple[tuple[int, ...], np.ndarray]] = field(default_factory=list)
    """(PX4's current mission item per node, every node's truth state row) at each poll."""
    messages: dict[str, list[str]] = field(default_factory=dict)
    """Every STATUSTEXT each node's telemetry showed while polled, once each, in order (the console keeps only
    the last few: PX4 repeats its preflight warnings after landing)."""
    done: bool = False
    """Every node landed (PX4's land detector) and disarmed within the limit."""
    final_states: np.ndarray | None = None
    final_status: np.ndarray | None = None
    crash_reasons: object = None
    params_read: dict[str, dict[str, float]] = field(default_factory=dict)
    """Per node, the parameters the console read back after pushing them (its own result per node)."""
    flown_by: dict[str, tuple[str, str, str]] = field(default_factory=dict)
    """Per node, (``GET /api/nodes``' ``flown_by``, its ``link``, the referee's SIL/HIL column) at the start."""
    sim_s: float = 0.0
    """Simulated seconds from the runtime's start to the end of the flight."""
    wall_s: float = 0.0
    load_start: float = 0.0
    load_end: float = 0.0

    @property
    def real_time_factor(self) -> float:
        return self.sim_s / self.wall_s if self.wall_s > 0 else 0.0

    def path_ne_m(self, node: int) -> np.ndarray:
        """Node ``node``'s truth track, (samples, 2) north/east metres of the origin."""
        from imflysim.physics.fdm import FIELD_INDEX

        lat, lon = FIELD_INDEX["lat_deg"], FIELD_INDEX["lon_deg"]
        lat0, lon0 = self.origin_lat_lon
        return np.array([ned_m(float(s[node, lat]), float(s[node, lon]), lat0, lon0) for _, s in self.samples])

    def figures(self) -> dict:
        return {
            "nodes": len(self.node_ids),
            "done": self.done,
            "sim_s": round(self.sim_s, 1),
            "wall_s": round(self.wall_s, 1),
            "real_time_factor": round(self.real_time_factor, 2),
            "load_start": self.load_start,
            "load_end": self.load_end,
        }


def ned_m(lat_deg: float, lon_deg: float, lat0_deg: float, lon0_deg: float) -> tuple[float, float]:
    from imflysim import frames

    north, east, _ = frames.geodetic_to_ned(lat_deg, lon_deg, 0.0, lat0_deg, lon0_deg, 0.0)
    return float(north), float(east)


def at_ne(lat0_deg: float, lon0_deg: float, north_m: float, east_m: float) -> tuple[float, float]:
    from imflysim import frames

    lat, lon, _ = frames.ned_to_geodetic(north_m, east_m, 0.0, lat0_deg, lon0_deg, 0.0)
    return float(lat), float(lon)


def runtime_for(groups: list[dict], origin: dict = ORIGIN, speed: float = SPEED, port_offset: int | None = None):
    """A runtime on ``groups``; ``port_offset`` given: the built-in nodes get their MAVLink endpoints there
    (PX4 nodes have none of ours: PX4 owns theirs), none otherwise."""
    from imflysim.runtime import Runtime
    from imflysim.settings import Settings
    from imflysim.sim.scenarios import validate_scenario

    scenario = validate_scenario(
        {
            "name": "px4-real",
            "origin": origin,
            "physics": {"rate_hz": 250, "snapshot_hz": 50},
            "camps": [{"name": "blue"}],
            "groups": groups,
        },
        "<px4-real>",
    )
    mavlink = {"mavlink": False} if port_offset is None else {"mavlink": True, "mavlink_port_offset": port_offset}
    runtime = Runtime(Settings(**mavlink, referee_port=0, autostart=False), scenario=scenario, speed=speed)
    runtime.start()
    return runtime


def until(runtime, done, sim_s: float) -> bool:
    """Poll ``done`` every 50 ms of wall time until it holds or ``sim_s`` simulated seconds passed."""
    end = runtime.runner.simulation.time_s + sim_s
    while not done():
        if runtime.runner.simulation.time_s > end or runtime.runner.step_error:
            return bool(done())
        time.sleep(0.05)
    return True


def _load() -> float:
    return round(os.getloadavg()[0], 1)


def px4_endpoint(instance: int) -> tuple[int, int]:
    """PX4 SITL instance ``instance``'s GCS port and system id (PX4's own layout: 18570 + i, i + 1)."""
    return PX4_GCS_PORT_BASE + instance, instance + 1


def _fly(
    runtime,
    node_ids: list[str],
    params: dict,
    items,
    formation,
    limit_s: float,
    flight: Flight,
    console=None,
    arm_after_s: float = 0.0,
) -> Flight:
    """``console``: a console that links to the nodes already (the server's); default: a console process of its
    own, each node added as an external endpoint, node i as PX4 instance i (its GCS port, 18570 + i).
    ``arm_after_s``: the first arm command waits until that simulated time (PX4 on the ground, disarmed)."""
    from imflysim.console.process import ConsoleProcess

    with contextlib.nullcontext(console) if console is not None else ConsoleProcess() as console:
        if not console.node_ids():
            for i, node_id in enumerate(node_ids):
                port, system_id = px4_endpoint(i)
                console.add_external(node_id, "127.0.0.1", port, camp="blue", system_id=system_id)
        missing = console.wait_connected(timeout_s=120.0)
        assert missing == [], f"the console never heard of {missing}"
        if params:
            pushed = console.push_params(node_ids, params)
            assert [r.status for r in pushed.results] == ["ok"] * len(node_ids), pushed.results
            read = console.read_params(node_ids, sorted(params))
            for result in read.results:
                assert result.status == "ok", (result.node_id, result.message)
                flight.params_read[result.node_id] = {name: p.value for name, p in result.values.items()}
        sent = console.push_mission(node_ids, items, formation_=formation)
        assert [r.status for r in sent.results] == ["ok"] * len(node_ids), sent.results
        until(runtime, lambda: runtime.runner.simulation.time_s >= arm_after_s, arm_after_s + 5.0)
        started: set[str] = set()
        end = runtime.runner.simulation.time_s + 120.0
        while len(started) < len(node_ids):
            # PX4 refuses to arm until its preflight checks pass, and a mission start until its navigator has the
            # mission ("Switching to Mission is currently not available"): retry both, one simulated second apart
            assert runtime.runner.simulation.time_s < end, f"PX4 never started the mission of {set(node_ids) - started}"
            waiting = sorted(set(node_ids) - started)
            armed = {r.node_id for r in console.command(waiting, "arm").results if r.ok}
            if armed:
                started |= {r.node_id for r in console.command(sorted(armed), "mission_start").results if r.ok}
            if len(started) < len(node_ids):
                until(runtime, lambda t=runtime.runner.simulation.time_s: runtime.runner.simulation.time_s > t + 1, 5)
        flight.messages = {n: [] for n in node_ids}

        def landed_and_disarmed() -> bool:
            nodes = console.nodes(node_ids)
            for node in nodes:
                seen = flight.messages[node.node_id]
                seen.extend(m for m in node.telemetry.messages if m not in seen)
            tel = [n.telemetry for n in nodes]
            flight.samples.append((tuple(t.mission_current or 0 for t in tel), runtime.runner.latest.states.copy()))
            return len(flight.samples) > 20 and all(t.armed is False and t.landed == "on_ground" for t in tel)

        flight.done = until(runtime, landed_and_disarmed, limit_s)
    return flight


def _finish(runtime, flight: Flight, wall0: float) -> Flight:
    latest = runtime.runner.latest
    flight.final_states = latest.states.copy()
    flight.final_status = latest.status.copy()
    flight.crash_reasons = latest.crash_reasons
    flight.sim_s = runtime.runner.simulation.time_s
    flight.wall_s = time.monotonic() - wall0
    flight.load_end = _load()
    return flight


def fly_quads(build: str, count: int, speed: float = SPEED, limit_s: float = 400.0) -> Flight:
    """``count`` PX4 quadrotors (airframe 10016), 8 m apart on the ground: one mission (takeoff to 10 m, a 20 m
    square, RTL) pushed to all with a per-node offset (each flies the square from its own home, docs/console.md
    "formation"), then RTL and land."""
    from imflysim.physics.fdm import FIELD_INDEX

    wall0, load0 = time.monotonic(), _load()
    group = {
        "name": "px4quad",
        "count": count,
        "model": "imfly_quad",
        "camp": "blue",
        "altitude_m": 0,
        "layout": {"type": "line", "spacing_m": 8},
        "autopilot": "px4",
        "px4": {"build_dir": str(Path(build).expanduser()), "airframe": 10016},
    }
    runtime = runtime_for([group], speed=speed)
    try:
        node_ids = [f"px4quad-{i + 1}" for i in range(count)]
        start = runtime.runner.latest.states
        lat, lon = FIELD_INDEX["lat_deg"], FIELD_INDEX["lon_deg"]
        lat0, lon0 = float(start[0, lat]), float(start[0, lon])
        homes = [ned_m(float(s[lat]), float(s[lon]), lat0, lon0) for s in start]
        flight = Flight(node_ids, (lat0, lon0), homes, load_start=load0)
        items, formation = quad_mission(lat0, lon0, node_ids, homes)
        _fly(runtime, node_ids, {}, items, formation, limit_s, flight)
        return _finish(runtime, flight, wall0)
    finally:
        runtime.close()


def quad_mission(lat0: float, lon0: float, node_ids: list[str], homes_ne_m: list[tuple[float, float]]):
    """The quadrotors' mission (takeoff to 10 m, the 20 m square, RTL) from ``lat0, lon0`` and the console's
    formation that moves it to each node's home."""
    from imflysim.autopilot.interface import MissionItem
    from imflysim.schema.console import Formation, NedOffset

    items = [MissionItem(seq=0, command=TAKEOFF, lat_deg=lat0, lon_deg=lon0, alt_m=QUAD_ALT_M)]
    for north, east in QUAD_SQUARE_NE_M:
        la, lo = at_ne(lat0, lon0, north, east)
        items.append(MissionItem(seq=len(items), command=WAYPOINT, lat_deg=la, lon_deg=lo, alt_m=QUAD_ALT_M))
    items.append(MissionItem(seq=len(items), command=RTL, frame=2))
    offsets = {n: NedOffset(north_m=h[0], east_m=h[1]) for n, h in zip(node_ids, homes_ne_m)}
    return items, Formation(type="ned", offsets=offsets)


def free_port_offset(nodes: int) -> int:
    """A MAVLink port offset whose block for ``nodes`` nodes is free now (PX4 SITL's own ports are at offset 0)."""
    from imflysim.ports import port_block_free

    for k in range(200):
        offset = 10_000 + (((os.getpid() % 360) * 2 + k) % 720) * 50
        if port_block_free(nodes, offset):
            return offset
    raise RuntimeError("no free MAVLink port block")


def mixed_groups(build: str, px4_count: int, builtin_count: int) -> list[dict]:
    """``px4_count`` PX4 quadrotors (airframe 10016; first: node i is PX4 instance i) and ``builtin_count``
    built-in ones, each group in a line 8 m apart on the ground, the built-in line 40 m south of PX4's."""
    common = {"model": "imfly_quad", "camp": "blue", "altitude_m": 0}
    return [
        {
            **common,
            "name": "px4quad",
            "count": px4_count,
            "layout": {"type": "line", "spacing_m": 8},
            "autopilot": "px4",
            "px4": {"build_dir": str(Path(build).expanduser()), "airframe": 10016},
        },
        {
            **common,
            "name": "quad",
            "count": builtin_count,
            "layout": {"type": "line", "spacing_m": 8, "center": {"north_m": -40}},
        },
    ]


def fly_mixed(
    build: str,
    px4_count: int = 2,
    builtin_count: int = 2,
    speed: float = SPEED,
    limit_s: float = 400.0,
    port_offset: int | None = None,
) -> Flight:
    """A mixed swarm, ``px4_count`` PX4 quadrotors and ``builtin_count`` built-in ones, flown through the server's
    own console (the REST API's, ``api/routes/console.py``), which links to each node where it answers: a PX4
    node at PX4's own GCS port (18570 + i), a built-in one at its console link (15060 + i + ``port_offset``;
    default: a free block). The parameter set :data:`MIXED_PARAMS` pushed to every node and read back, one
    mission (:func:`quad_mission`, each from its own home), arm, start, RTL, land, disarm. ``GET /api/nodes``
    and the referee's SIL/HIL column are read at the start (:attr:`Flight.flown_by`)."""
    from fastapi.testclient import TestClient

    from imflysim.api import create_app
    from imflysim.physics.fdm import FIELD_INDEX
    from imflysim.referee import status as referee_status

    count = px4_count + builtin_count
    offset = free_port_offset(count) if port_offset is None else port_offset
    wall0, load0 = time.monotonic(), _load()
    runtime = runtime_for(mixed_groups(build, px4_count, builtin_count), speed=speed, port_offset=offset)
    try:
        snap = runtime.runner.latest
        node_ids = [info.node_id for info in snap.nodes]
        lat, lon = FIELD_INDEX["lat_deg"], FIELD_INDEX["lon_deg"]
        lat0, lon0 = float(snap.states[0, lat]), float(snap.states[0, lon])
        homes = [ned_m(float(s[lat]), float(s[lon]), lat0, lon0) for s in snap.states]
        flight = Flight(node_ids, (lat0, lon0), homes, load_start=load0)
        with TestClient(create_app(runtime.settings, runtime)) as client:  # its lifespan starts the console
            listed = {n["node_id"]: n for n in client.get("/api/nodes").json()}
            table = referee_status.StatusTable()
            sil_hil = [c.key for c in table.columns].index("link")
            column = [row[sil_hil] for row in table.rows(snap)]
            flight.flown_by = {n: (listed[n]["flown_by"], listed[n]["link"], column[k]) for k, n in enumerate(node_ids)}
            items, formation = quad_mission(lat0, lon0, node_ids, homes)
            _fly(runtime, node_ids, MIXED_PARAMS, items, formation, limit_s, flight, console=client.app.state.console)
        return _finish(runtime, flight, wall0)
    finally:
        runtime.close()


def plane_mission(lat0: float, lon0: float) -> list:
    """Takeoff north to 30 m, three legs at 40 m, then a landing north along the same runway: DO_LAND_START, the
    approach 300 m south of home at 30 m, touchdown 100 m north (PX4's fixed wing needs a landing in its mission,
    MIS_TKO_LAND_REQ 2 of rc.fw_defaults, and glides in at FW_LND_ANG, 8 degrees)."""
    from imflysim.autopilot.interface import MissionItem

    def item(command: int, north_m: float, east_m: float, alt_m: float) -> MissionItem:
        la, lo = at_ne(lat0, lon0, north_m, east_m)
        return MissionItem(seq=0, command=command, lat_deg=la, lon_deg=lo, alt_m=alt_m)

    items = [item(TAKEOFF, 300.0, 0.0, 30.0)]
    items += [item(WAYPOINT, n, e, PLANE_CRUISE_ALT_M) for n, e in PLANE_CRUISE_NE_M]
    items += [MissionItem(seq=0, command=DO_LAND_START, frame=2)]
    items += [item(WAYPOINT, -300.0, 0.0, 30.0), item(LAND, 100.0, 0.0, 0.0)]
    return [MissionItem(**{**vars(it), "seq": k}) for k, it in enumerate(items)]


def fly_plane(
    build: str,
    speed: float = SPEED,
    limit_s: float = 500.0,
    origin: dict = SEA_LEVEL_ORIGIN,
    ground_wait_s: float = 0.0,
) -> Flight:
    """Airframe 1030 on imfly_fw with a rangefinder (DISTANCE_SENSOR: PX4's terrain estimate for its landing),
    from ``origin`` (default: sea level): runway takeoff, three waypoints, the landing. ``ground_wait_s``: PX4
    stays disarmed on the ground that long (simulated seconds from the start) before the console arms it: the
    workaround for PX4's TECS altitude reference from a high origin (:func:`tecs_ground_wait_s`)."""
    from imflysim.physics.fdm import FIELD_INDEX

    wall0, load0 = time.monotonic(), _load()
    group = {
        "name": "px4wing",
        "model": "imfly_fw",
        "camp": "blue",
        "altitude_m": 0,
        "autopilot": "px4",
        "px4": {"build_dir": str(Path(build).expanduser()), "airframe": 1030},
        "sensors": {"rangefinder": {"enabled": True}},
    }
    runtime = runtime_for([group], origin=origin, speed=speed)
    try:
        start = runtime.runner.latest.states
        lat0, lon0 = float(start[0, FIELD_INDEX["lat_deg"]]), float(start[0, FIELD_INDEX["lon_deg"]])
        flight = Flight(["px4wing-1"], (lat0, lon0), [(0.0, 0.0)], load_start=load0)
        items = plane_mission(lat0, lon0)
        _fly(runtime, flight.node_ids, PLANE_PARAMS, items, None, limit_s, flight, arm_after_s=ground_wait_s)
        return _finish(runtime, flight, wall0)
    finally:
        runtime.close()


def closest_approach_m(flight: Flight, node: int, targets_ne_m) -> list[float]:
    """The closest the node's track came to each target (north/east of its home), metres; checked by the caller."""
    path = flight.path_ne_m(node)
    home_n, home_e = flight.homes_ne_m[node]
    return [float(np.hypot(path[:, 0] - (n + home_n), path[:, 1] - (e + home_e)).min()) for n, e in targets_ne_m]


def plane_measures(flight: Flight) -> dict:
    """What the fixed-wing test checks, measured: closest approach to each cruise waypoint, the height range on the
    cruise legs (PX4's mission items 2–4), the final height and the rest position (north, east of home)."""
    from imflysim.physics.fdm import FIELD_INDEX

    alt = FIELD_INDEX["alt_agl_m"]
    cruising = [float(s[0, alt]) for current, s in flight.samples if 2 <= current[0] <= 4]
    end_n, end_e = flight.path_ne_m(0)[-1]
    return {
        "waypoint_miss_m": [round(m, 1) for m in closest_approach_m(flight, 0, PLANE_CRUISE_NE_M)],
        "cruise_samples": len(cruising),
        "cruise_height_m": (round(min(cruising), 1), round(max(cruising), 1)) if cruising else None,
        "final_height_m": round(float(flight.final_states[0, alt]), 2) if flight.final_states is not None else None,
        "rest_ne_m": (round(float(end_n), 1), round(float(end_e), 1)),
    }


def quad_measures(flight: Flight) -> dict:
    """What the quadrotor test checks, measured per node: the mission items PX4 reported as current, closest approach
    to its first three square corners, the north and east extent of its track, its highest height, its final height
    and how far from its home it came to rest (truth; PX4 flies on the GPS model's position, 2.1 m 1σ per axis)."""
    from imflysim.physics.fdm import FIELD_INDEX

    alt = FIELD_INDEX["alt_agl_m"]
    heights = np.array([s[:, alt] for _, s in flight.samples])
    out = {}
    for k, node_id in enumerate(flight.node_ids):
        end_n, end_e = flight.path_ne_m(k)[-1]
        home_n, home_e = flight.homes_ne_m[k]
        path = flight.path_ne_m(k)
        out[node_id] = {
            "items_current": sorted({current[k] for current, _ in flight.samples}),
            "waypoint_miss_m": [round(m, 2) for m in closest_approach_m(flight, k, QUAD_SQUARE_NE_M[:3])],
            "extent_ne_m": (round(float(np.ptp(path[:, 0])), 1), round(float(np.ptp(path[:, 1])), 1)),
            "max_height_m": round(float(heights[:, k].max()), 1),
            "final_height_m": round(float(flight.final_states[k, alt]), 2) if flight.final_states is not None else None,
            "rest_from_home_m": round(float(np.hypot(end_n - home_n, end_e - home_e)), 2),
        }
    return out
