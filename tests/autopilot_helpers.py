"""Helpers for the autopilot tests: one-vehicle scenarios, missions in local metres, flights."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from imflysim.autopilot.interface import FlightMode, MissionItem
from imflysim.frames import LocalFrame
from imflysim.sim.client import NodeClient
from imflysim.sim.simulation import Simulation
from scenario_factory import make_scenario

ORIGIN = (32.568, 116.785, 25.0)
FRAME = LocalFrame(*ORIGIN)


def one(model: str, altitude_m: float = 0.0, heading_deg: float = 0.0, estimator: str = "truth", **group) -> Simulation:
    """One vehicle. The autopilot's logic tests fly on ground truth (exact positions, arming at t = 0);
    ``estimator="ekf"`` flies the navigation EKF on the node's sensors (tests/test_estimator.py)."""
    g = {
        "name": "v",
        "model": model,
        "camp": "red",
        "altitude_m": altitude_m,
        "heading_deg": heading_deg,
        "estimator": estimator,
        **group,
    }
    return Simulation(make_scenario(groups=[g]))


def wp(seq: int, north: float, east: float, alt: float, command: int = 16, **kw) -> MissionItem:
    lat, lon, _ = FRAME.geodetic(north, east, 0.0)
    return MissionItem(seq=seq, command=command, lat_deg=float(lat), lon_deg=float(lon), alt_m=alt, **kw)


def node(target, index: int = 0) -> NodeClient:
    """Node ``index``'s autopilot, driven through the shard boundary (``target``: a Simulation or a SimRunner)."""
    return NodeClient(target, index)


def step(target):
    """One snapshot period: ``Simulation.step``, or through a runner (``run_until``) when one owns the simulation."""
    sim = getattr(target, "simulation", None)
    if sim is None:
        return target.step()
    return target.run_until(sim.time_s + sim.snapshot_period_s)


def vehicle(sim: Simulation, index: int = 0):
    """White box, for tests that look inside an in-process shard: node ``index``'s autopilot object."""
    for shard in sim.shards:
        rows = np.nonzero(shard.indices == index)[0]
        if rows.size:
            group, k = shard.fleet._by_row[int(rows[0])]
            return group.vehicles[k]
    raise IndexError(index)


def local(sim: Simulation, index: int = 0) -> np.ndarray:
    """The node's position in the scenario's local frame (N, E, up above the field)."""
    st = sim.latest.states[index]
    n, e, _ = FRAME.ned(st[0], st[1], ORIGIN[2])
    return np.array([float(n), float(e), float(st[2]) - ORIGIN[2]])


@dataclass
class Flight:
    times: list = field(default_factory=list)
    pos: list = field(default_factory=list)
    agl: list = field(default_factory=list)
    speed: list = field(default_factory=list)
    airspeed: list = field(default_factory=list)
    modes: list = field(default_factory=list)
    events: list = field(default_factory=list)
    reached_at: dict = field(default_factory=dict)


def fly(target, until_s: float, stop=None, index: int = 0) -> Flight:
    """Step ``target`` (a Simulation, or a SimRunner that owns one) until ``until_s`` or ``stop(node)``."""
    sim = getattr(target, "simulation", target)
    h = node(target, index)
    f = Flight()
    while sim.time_s < until_s - 1e-9:
        snap = step(target)
        p = local(sim, index)
        f.times.append(sim.time_s)
        f.pos.append(p)
        st = snap.states[index]
        f.agl.append(float(st[3]))
        f.speed.append(math.hypot(st[4], st[5]))
        f.airspeed.append(float(st[13]))
        f.modes.append(h.mode)
        assert snap.status[index] == 0, snap.crash_reasons
        for ev in h.drain_events():
            f.events.append(ev)
            if ev.kind == "mission_item_reached":
                f.reached_at.setdefault(ev.seq, p)
        if stop is not None and stop(h):
            break
    h.close()
    return f


def wait_ready(target, index: int = 0, within_s: float = 15.0) -> NodeClient:
    """Step until the node's preflight checks pass (its estimator has converged), as a pilot waits."""
    h = node(target, index)
    while not (h.armed or h.status().ready_to_arm):
        assert h.simulation.time_s < within_s, h.status().not_ready_reason
        step(target)
    return h


def start_mission(target, items: list[MissionItem], index: int = 0, **params) -> NodeClient:
    h = node(target, index)
    for k, v in params.items():
        ok, _, why = h.param_set(k, v)
        assert ok, why
    assert h.mission_upload(items).ok
    assert h.set_mode(FlightMode.MISSION).ok
    wait_ready(target, index)
    assert h.arm().ok
    return h
