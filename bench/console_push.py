"""Console fan-out benchmark (issue 5): parameters and missions to 100 real nodes, parallel vs one at a time.

100 quadrotors (JSBSim + autopilot) behind their real MAVLink endpoints, the console
on its own links. Measured in the same run:

- push 20 parameters with read-back (read types, set + echo, read back) to 100 nodes;
- push a 50-item mission (upload + download to verify) to 100 nodes;

each in parallel (the console's fan-out) and as the one-vehicle-at-a-time baseline
(QGroundControl's way: the same per-node work, one node after the other), in
``--rounds`` alternating rounds; medians of the times and of the per-round ratios.
The console runs in its own process, as the API server runs it.
Targets: under 2 s and under 3 s wall, and ≥ 20× faster than the baseline.
Usage: .venv/bin/python bench/console_push.py [--nodes 100] [--rounds 3] [--what params mission]
       [--link-delay-ms D] [--json FILE]   (D > 0: every node behind bench/ground_link.py)
"""

from __future__ import annotations

import argparse
import json
import random
import statistics
import time

from ground_link import GroundLink  # bench/
from imflysim.autopilot.interface import MissionItem
from imflysim.console import NodeSpec
from imflysim.console.process import ConsoleProcess
from imflysim.mavlink.service import MavlinkPortError, MavlinkService
from imflysim.ports import node_ports
from imflysim.sim.runner import SimRunner
from imflysim.sim.scenarios import validate_scenario

PARAMS = {
    "MPC_XY_CRUISE": 6.5,
    "MPC_XY_VEL_MAX": 11.0,
    "MPC_Z_VEL_MAX_UP": 2.8,
    "MPC_Z_VEL_MAX_DN": 1.2,
    "MPC_TKO_SPEED": 1.8,
    "MPC_LAND_SPEED": 0.8,
    "MIS_TAKEOFF_ALT": 12.0,
    "NAV_ACC_RAD": 3.0,
    "RTL_RETURN_ALT": 40.0,
    "RTL_DESCEND_ALT": 20.0,
    "COM_DISARM_LAND": 3.0,
    "BAT_LOW_THR": 0.2,
    "BAT_CRIT_THR": 0.1,
    "BAT_EMERGEN_THR": 0.06,
    "BAT1_CAPACITY": 4500.0,
    "BAT1_N_CELLS": 4,
    "COM_LOW_BAT_ACT": 3,
    "COM_ARM_WO_GPS": 1,
    "RTL_LAND_DELAY": 1.0,
    "COM_OF_LOSS_T": 2.0,
}


def scenario(n: int):
    return validate_scenario(
        {
            "name": "console-bench",
            "origin": {"lat_deg": 32.568, "lon_deg": 116.785, "alt_m": 25.0},
            "camps": [{"name": "blue"}],
            "groups": [
                {
                    "name": "q",
                    "count": n,
                    "model": "imfly_quad",
                    "camp": "blue",
                    "altitude_m": 0,
                    "layout": {"type": "grid", "spacing_m": 10},
                }
            ],
        }
    )


def mission(n_items: int = 50) -> list[MissionItem]:
    items = [MissionItem(seq=0, command=22, lat_deg=32.568, lon_deg=116.785, alt_m=20.0)]
    items += [
        MissionItem(
            seq=k, command=16, lat_deg=32.568 + 0.0004 * k, lon_deg=116.785 + 0.0003 * (k % 7), alt_m=30.0 + k % 5
        )
        for k in range(1, n_items - 1)
    ]
    items.append(MissionItem(seq=n_items - 1, command=20, frame=2))
    return items


def run(n: int, rounds: int = 3, link_delay_ms: float = 0.0, what: tuple[str, ...] = ("params", "mission")) -> dict:
    runner = SimRunner(scenario(n), speed=1.0)
    endpoints = console = link = None
    try:
        for offset in random.Random(1).sample(range(3000, 9000, 300), 12):
            try:
                endpoints = MavlinkService.for_runner(runner, port_offset=offset)
                break
            except MavlinkPortError:
                continue
        runner.start()
        console = ConsoleProcess(port_offset=offset)  # as the API server runs it
        nodes = runner.latest.nodes
        ids = [i.node_id for i in nodes]
        if link_delay_ms > 0:  # every node behind the emulated ground link, added by address
            link = GroundLink([node_ports(i.index, offset).console_local for i in nodes], link_delay_ms / 1e3)
            for info, port in zip(nodes, link.ports):
                console.add_external(
                    info.node_id, "127.0.0.1", port, info.camp, node_ports(info.index, offset).system_id
                )
        else:
            console.sync_nodes([NodeSpec(i.node_id, i.index, i.camp) for i in nodes])
        assert console.wait_connected(timeout_s=20) == [], "nodes did not connect"
        items = mission()
        out: dict = {
            "nodes": n,
            "params": len(PARAMS),
            "mission_items": len(items),
            "rounds": rounds,
            "link_delay_ms": link_delay_ms,
        }
        console.read_params(ids, list(PARAMS))  # a first read learns every type, for both variants alike
        times: dict[str, list[float]] = {f"{w}_{m}": [] for w in what for m in ("parallel", "baseline")}
        for r in range(rounds):
            order = ("parallel", "baseline") if r % 2 == 0 else ("baseline", "parallel")
            for push in what:
                for mode in order:
                    limit = (
                        1 if mode == "baseline" else None
                    )  # baseline: the same per-node work, one node after the other
                    t0 = time.perf_counter()
                    if push == "params":
                        values = {
                            k: v + 0.5 * ((r + (mode == "baseline")) % 2) if k.startswith("MPC_XY") else v
                            for k, v in PARAMS.items()
                        }  # every push changes values
                        res = console.push_params(ids, values, max_parallel=limit)
                    else:
                        res = console.push_mission(ids, items, max_parallel=limit)
                    wall = time.perf_counter() - t0
                    assert res.ok_count == n, [x for x in res.results if x.status != "ok"][:3]
                    times[f"{push}_{mode}"].append(wall)
        for key, walls in times.items():
            out[f"{key}_s"] = round(statistics.median(walls), 3)
            out[f"{key}_all_s"] = [round(w, 3) for w in walls]
        targets = {"params": 2.0, "mission": 3.0}
        out["targets_met"] = {}
        for push in what:
            ratios = [b / p for b, p in zip(times[f"{push}_baseline"], times[f"{push}_parallel"])]
            out[f"{push}_speedup"] = round(statistics.median(ratios), 1)
            out["targets_met"][f"{push}_under_{targets[push]:g}s"] = out[f"{push}_parallel_s"] < targets[push]
            out["targets_met"][f"{push}_20x"] = out[f"{push}_speedup"] >= 20
        if link is not None:
            out["link"] = link.close()
        return out
    finally:
        if console is not None:
            console.close()
        if link is not None:
            link.close()
        if endpoints is not None:
            endpoints.close()
        runner.close()


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--nodes", type=int, default=100)
    p.add_argument("--rounds", type=int, default=3, help="alternating rounds; medians are reported")
    p.add_argument("--what", nargs="+", choices=("params", "mission"), default=["params", "mission"])
    p.add_argument(
        "--link-delay-ms",
        type=float,
        default=0.0,
        help="one-way delay of an emulated ground link between console and nodes (0: loopback)",
    )
    p.add_argument("--json")
    args = p.parse_args()
    out = run(args.nodes, args.rounds, args.link_delay_ms, tuple(args.what))
    print(json.dumps(out, indent=2))
    cells = []
    for push in ("params", "mission"):
        if f"{push}_parallel_s" in out:
            cells += [
                f"{out[f'{push}_parallel_s']:.2f} s",
                f"{out[f'{push}_baseline_s']:.2f} s",
                f"{out[f'{push}_speedup']:.0f}×",
            ]
        else:
            cells += ["–"] * 3
    print(
        "| nodes | one-way delay | push 20 params + read-back | baseline | speed-up | 50-item mission + verify "
        "| baseline | speed-up |"
    )
    print("|---:|---:|---:|---:|---:|---:|---:|---:|")
    print(f"| {out['nodes']} | {out['link_delay_ms']:g} ms | " + " | ".join(cells) + " |")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=2)


if __name__ == "__main__":
    main()
