"""Helpers for the PX4-in-the-loop tests: free TCP port blocks and small PX4 scenarios."""

from __future__ import annotations

import itertools
import os
import socket

from scenario_factory import make_scenario

_counter = itertools.count()


def free_tcp_base(count: int) -> int:
    """A TCP port base whose ``count`` ports are free now (distinct per process and call)."""
    for _ in range(400):
        base = 20_000 + (((os.getpid() % 500) * 7 + next(_counter) * 13) % 3000) * 10
        socks = []
        try:
            for i in range(count):
                s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
                socks.append(s)
                s.bind(("127.0.0.1", base + i))
            return base
        except OSError:
            continue
        finally:
            for s in socks:
                s.close()
    raise RuntimeError("no free TCP port block")


# PX4 groups start airborne (trimmed hover) in these tests: imfly_quad spawned on the ground at
# 250 Hz bounces off its gear and trips the impact check (seen on main too, with autopilot: none).
def px4_group(base: int, count: int = 1, name: str = "px", altitude_m: float = 20.0, trim: bool = True, **px4) -> dict:
    spec = {"tcp_port_base": base, "stall_report_s": 0.2, "lost_timeout_s": 1.0}
    spec.update(px4)
    return {
        "name": name,
        "count": count,
        "model": "imfly_quad",
        "camp": "blue",
        "altitude_m": altitude_m,
        "trim": trim,
        "layout": {"type": "line", "spacing_m": 10},
        "autopilot": "px4",
        "px4": spec,
    }


def builtin_group(count: int = 1, name: str = "quad") -> dict:
    return {
        "name": name,
        "count": count,
        "model": "imfly_quad",
        "camp": "red",
        "altitude_m": 30,
        "layout": {"type": "line", "spacing_m": 20, "center": {"north_m": 200}},
    }


def stock_wing_group() -> dict:
    """A stock JSBSim c172x in the air: a node no autopilot flies (the built-in one has no inner loops for it)."""
    return {
        "name": "wing",
        "count": 1,
        "model": "c172x",
        "camp": "red",
        "altitude_m": 300,
        "airspeed_mps": 50,
        "layout": {"type": "line", "spacing_m": 20, "center": {"north_m": -300}},
    }


def px4_scenario(*groups: dict, rate_hz: float = 250.0, snapshot_hz: float = 50.0):
    """PX4 groups come first, so their nodes are indices 0…n-1 (PX4 instances 0…n-1)."""
    return make_scenario(groups=list(groups), physics={"rate_hz": rate_hz, "snapshot_hz": snapshot_hz})
