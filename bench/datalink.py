"""Data-link figures (docs/benchmarks.md, "Data link"): inter-UAV routing and the ground link.

1. **Routing.** ``--nodes`` nodes (two camps, each on its own channel, the ``wifi_mesh_2g4``
   preset with ``--range-m`` hard range) spread uniformly over a square of ``--side-km`` at
   50–150 m, flying at 15 m/s, each broadcasting a ``--bytes`` beacon at ``--rate-hz`` (phases
   random). The router is stepped at the snapshot rate (30 Hz) as the coordinator will:
   ``update_positions`` (from both frames, as a snapshot has them) and ``step`` with the
   beacons sent in the period. CPU time of this process per simulated second (what the
   coordinator's core spends), over ``--seconds`` simulated seconds, median of ``--rounds``
   rounds after one warm-up round; also hearers per beacon and deliveries per second.
2. **Ground link.** ``--ground-nodes`` nodes in range of one station (SiK preset), each
   sending 40-byte datagrams down and 21-byte heartbeats up at the rates of PX4's telemetry;
   µs of CPU per ``GroundLink.transmit`` (median of rounds), and per node of the per-snapshot
   ``update``.
3. **The MAVLink gate.** The same traffic through ``mavlink/ground.GroundGate`` as the MAVLink
   I/O thread and the streamer use it (built from a scenario; ``send`` per datagram; per snapshot
   the clock and the coordinator's ground-link state, ``tick`` and ``follow``): µs of CPU per datagram.
Usage: .venv/bin/python bench/datalink.py [--nodes 1000] [--side-km 20] [--range-m 2000]
       [--seconds 5] [--rounds 5] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time
from collections import Counter

import numpy as np

from imflysim.datalink.ground import Direction, GroundLink
from imflysim.datalink.messages import DROP_CAUSES, MessageBatch, MessageKind
from imflysim.datalink.network import DataLink, DatalinkNode
from imflysim.datalink.positions import NodePositions
from imflysim.datalink.terrain import Ground
from imflysim.frames import ned_to_geodetic
from imflysim.schema.datalink import DatalinkSpec

ORIGIN = (32.568, 116.785, 25.0)
GROUND = Ground(None, ORIGIN[2])
SNAPSHOT_HZ = 30.0
SPEED_MPS = 15.0


class Swarm:
    """Nodes flying north at a constant speed; their positions in both frames at a time."""

    def __init__(self, count: int, side_m: float, seed: int = 1):
        rng = np.random.default_rng(seed)
        self.north0 = rng.uniform(-side_m / 2, side_m / 2, count)
        self.east = rng.uniform(-side_m / 2, side_m / 2, count)
        self.down = -rng.uniform(50.0, 150.0, count)
        self.heading = rng.uniform(0, 2 * np.pi, count)

    def at(self, time_s: float) -> tuple[np.ndarray, ...]:
        north = self.north0 + SPEED_MPS * time_s * np.cos(self.heading)
        east = self.east + SPEED_MPS * time_s * np.sin(self.heading)
        lat, lon, alt = ned_to_geodetic(north, east, self.down, *ORIGIN)
        return north, east, self.down, lat, lon, alt


def routing_round(
    link: DataLink, frames: list, phase: np.ndarray, first_step: int, steps: int, rate_hz: float, size: int
) -> tuple[float, int, int, Counter]:
    """CPU seconds of ``steps`` snapshot periods, deliveries, beacons and drops by cause."""
    period = 1.0 / rate_hz
    payload = bytes(size)
    cpu = 0.0
    deliveries = beacons = 0
    drops: Counter = Counter()
    for step in range(first_step, first_step + steps):
        t_prev, t = (step - 1) / SNAPSHOT_HZ, step / SNAPSHOT_HZ
        before = np.floor((t_prev - phase) / period)
        now = np.floor((t - phase) / period)
        senders = np.flatnonzero(now > before)
        times = phase[senders] + now[senders] * period
        batch = MessageBatch(
            senders.astype(np.int64),
            np.full(senders.size, MessageKind.BROADCAST, dtype=np.int8),
            np.full(senders.size, -1, dtype=np.int64),
            np.full(senders.size, size, dtype=np.int64),
            times,
            (payload,) * senders.size,
        )
        frame = frames[step % len(frames)]
        start = time.process_time()
        link.update_positions(NodePositions.from_frames(*frame, GROUND))
        result = link.step(t, batch)
        cpu += time.process_time() - start
        deliveries += len(result.deliveries)
        beacons += senders.size
        drops.update(DROP_CAUSES[c].value for c in result.drops.cause.tolist())
    return cpu, deliveries, beacons, drops


def reference_ms() -> float:
    """CPU time of a fixed numpy workload (log, sqrt, argsort of 100,000 floats, 20 times): a
    yardstick for the machine's state while the rounds ran (about 50 ms on a quiet core)."""
    x = np.random.default_rng(0).random(100_000)
    start = time.process_time()
    for _ in range(20):
        np.log10(x)
        np.sqrt(x)
        np.argsort(x)
    return (time.process_time() - start) * 1e3


def bench_routing(args) -> dict:
    spec = DatalinkSpec.model_validate(
        {"inter_uav": {"radio": {"preset": "wifi_mesh_2g4", "max_range_m": args.range_m}}}
    )
    nodes = [DatalinkNode(f"n{k}", "red" if k % 2 else "blue", "swarm") for k in range(args.nodes)]
    link = DataLink(spec, nodes, ["red", "blue"], ORIGIN, 42, None, ORIGIN[2])
    swarm = Swarm(args.nodes, args.side_km * 1000.0)
    steps = int(round(args.seconds * SNAPSHOT_HZ))
    # positions are precomputed (the snapshot has them): only the router is timed
    frames = [swarm.at(k / SNAPSHOT_HZ) for k in range(steps * (args.rounds + 1) + 1)]
    phase = np.random.default_rng(2).uniform(0.0, 1.0 / args.rate_hz, args.nodes)
    results, yardstick = [], []
    step = 1
    for _ in range(args.rounds + 1):
        results.append(routing_round(link, frames, phase, step, steps, args.rate_hz, args.bytes))
        yardstick.append(reference_ms())
        step += steps
    timed = results[1:]
    cpu_per_s = [r[0] / args.seconds for r in timed]
    deliveries = sum(r[1] for r in timed)
    beacons = sum(r[2] for r in timed)
    drops = sum((r[3] for r in timed), Counter())
    simulated = args.seconds * args.rounds
    return {
        "nodes": args.nodes,
        "side_km": args.side_km,
        "range_m": args.range_m,
        "rate_hz": args.rate_hz,
        "bytes": args.bytes,
        "sim_seconds_per_round": args.seconds,
        "rounds": args.rounds,
        "cpu_s_per_sim_s_median": statistics.median(cpu_per_s),
        "cpu_s_per_sim_s_all": cpu_per_s,
        "beacons_per_s": beacons / simulated,
        "deliveries_per_s": deliveries / simulated,
        "drops_per_s": {cause: n / simulated for cause, n in sorted(drops.items())},
        "receivers_per_beacon": (deliveries + sum(drops.values())) / beacons,
        "links": len(link.links),
        "reference_ms_median": statistics.median(yardstick[1:]),
    }


def bench_ground(args) -> dict:
    spec = DatalinkSpec.model_validate({"ground_stations": [{"name": "gcs", "position": {"north_m": 0, "east_m": 0}}]})
    count = args.ground_nodes
    nodes = [DatalinkNode(f"n{k}", "red", "swarm") for k in range(count)]
    link = GroundLink(spec, nodes, ["red"], ORIGIN, 42, None, ORIGIN[2])
    rng = np.random.default_rng(3)
    north, east = rng.uniform(-3000, 3000, count), rng.uniform(-3000, 3000, count)
    down = -rng.uniform(50, 150, count)
    lat, lon, alt = ned_to_geodetic(north, east, down, *ORIGIN)
    where = NodePositions.from_frames(north, east, down, lat, lon, alt, GROUND)
    # one simulated second of PX4-like traffic: 16 datagrams down (40 bytes), 1 heartbeat up, per node
    per_node_down, per_node_up = 16, 1
    transmit = link.transmit
    update_us, datagram_us = [], []
    time_s = 0.0
    for _ in range(args.rounds + 1):
        start = time.process_time()
        link.update(time_s, where)
        update_us.append((time.process_time() - start) / count * 1e6)
        sends = [
            (k, Direction.DOWN, 40, time_s + j / per_node_down) for k in range(count) for j in range(per_node_down)
        ]
        sends += [(k, Direction.UP, 21, time_s + 0.5) for k in range(count) for _ in range(per_node_up)]
        start = time.process_time()
        for node, direction, size, at in sends:
            transmit(node, direction, size, at)
        datagram_us.append((time.process_time() - start) / len(sends) * 1e6)
        time_s += 1.0
    rows = link.link_stats()
    delivered, sent = sum(r["delivered"] for r in rows), sum(r["sent"] for r in rows)
    return {
        "nodes": count,
        "datagram_us_median": statistics.median(datagram_us[1:]),
        "datagram_us_all": datagram_us[1:],
        "update_us_per_node_median": statistics.median(update_us[1:]),
        "delivered_fraction": delivered / sent,
    }


def bench_gate(args) -> dict:
    """µs per datagram through the MAVLink gate (both directions), ``--ground-nodes`` nodes within 3 km."""
    from imflysim.mavlink.ground import GroundGate, GroundSetup
    from imflysim.sim.scenarios import validate_scenario

    count = args.ground_nodes
    scenario = validate_scenario(
        {
            "name": "gate-bench",
            "origin": {"lat_deg": ORIGIN[0], "lon_deg": ORIGIN[1], "alt_m": ORIGIN[2]},
            "camps": [{"name": "red"}],
            "groups": [{"name": "n", "count": count, "model": "imfly_quad", "camp": "red", "altitude_m": 100}],
            "datalink": {"ground_stations": [{"name": "gcs", "position": {"north_m": 0, "east_m": 0}}]},
        },
        "<bench>",
    )
    setup = GroundSetup.of(scenario)
    assert setup is not None
    owner = setup.build()  # the coordinator's ground link: the one that updates the state
    down, up = GroundGate(setup, Direction.DOWN), GroundGate(setup, Direction.UP)
    rng = np.random.default_rng(3)
    north, east = rng.uniform(-3000, 3000, count), rng.uniform(-3000, 3000, count)
    where = NodePositions.from_ned(north, east, -rng.uniform(50, 150, count), ORIGIN, GROUND)
    per_snapshot_us, datagram_us = [], []
    for r in range(args.rounds + 1):
        cpu = 0.0
        sent = 0
        for step in range(30):  # one simulated second at 30 snapshots a second
            t = r + step / 30.0
            if step % 3 == 0:  # the coordinator updates every 0.1 s (not timed: the gates' cost is)
                owner.update(t, where)
            start = time.process_time()
            for gate in (down, up):
                gate.tick(t)
                gate.follow(owner.state)
            per_snapshot_us.append((time.process_time() - start) * 1e6)
            start = time.process_time()
            for k in range(count):  # ≈ 16 datagrams down and 1 up a node a second
                if step % 2 == 0:
                    down.send(k, 40)
                    sent += 1
                if step == 15:
                    up.send(k, 21)
                    sent += 1
            cpu += time.process_time() - start
        datagram_us.append(cpu / sent * 1e6)
    return {
        "nodes": count,
        "datagram_us_median": statistics.median(datagram_us[1:]),
        "datagram_us_all": datagram_us[1:],
        "update_us_per_snapshot_mean": statistics.fmean(per_snapshot_us[30:]),
        # (the gates take the coordinator's state: they compute no levels)
        "dropped": down.dropped + up.dropped,
        "passed": down.passed + up.passed,
    }


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--nodes", type=int, default=1000)
    p.add_argument("--side-km", type=float, default=20.0)
    p.add_argument("--range-m", type=float, default=2000.0)
    p.add_argument("--rate-hz", type=float, default=10.0)
    p.add_argument("--bytes", type=int, default=100)
    p.add_argument("--seconds", type=float, default=5.0)
    p.add_argument("--rounds", type=int, default=5)
    p.add_argument("--ground-nodes", type=int, default=100)
    p.add_argument("--json")
    args = p.parse_args()
    load = os.getloadavg()
    routing = bench_routing(args)
    ground = bench_ground(args)
    gate = bench_gate(args)
    load_after = os.getloadavg()
    print(f"load average before {load[0]:.1f}, after {load_after[0]:.1f} ({os.cpu_count()} cores)")
    print(
        "| nodes | area | range | beacons/s | receptions per beacon | delivered/s | dropped/s by cause "
        "| CPU per sim s (median) | share of one core | rounds |"
    )
    print("|---:|---:|---:|---:|---:|---:|---|---:|---:|---|")
    r = routing
    dropped = ", ".join(f"{cause} {n:.0f}" for cause, n in r["drops_per_s"].items())
    print(
        f"| {r['nodes']} | {r['side_km']:g} × {r['side_km']:g} km | {r['range_m']:g} m | {r['beacons_per_s']:.0f} | "
        f"{r['receivers_per_beacon']:.1f} | {r['deliveries_per_s']:.0f} | {dropped} | "
        f"{r['cpu_s_per_sim_s_median'] * 1e3:.1f} ms | **{r['cpu_s_per_sim_s_median']:.1%}** | "
        f"{', '.join(f'{x * 1e3:.0f}' for x in r['cpu_s_per_sim_s_all'])} ms |"
    )
    print(
        f"\nreference numpy workload (20 × log10, sqrt, argsort of 100,000 floats): "
        f"{r['reference_ms_median']:.1f} ms CPU (median of the rounds)"
    )
    g = ground
    print(
        f"\nground link: {g['datagram_us_median']:.2f} µs per datagram (median; rounds "
        f"{', '.join(f'{x:.2f}' for x in g['datagram_us_all'])}), update {g['update_us_per_node_median']:.1f} µs "
        f"per node per snapshot, {g['delivered_fraction']:.1%} delivered, {g['nodes']} nodes"
    )
    print(
        f"MAVLink gate: {gate['datagram_us_median']:.2f} µs per datagram (median; rounds "
        f"{', '.join(f'{x:.2f}' for x in gate['datagram_us_all'])}), both gates' update "
        f"{gate['update_us_per_snapshot_mean']:.0f} µs per snapshot (mean; levels every 0.1 s), {gate['nodes']} nodes"
    )
    if args.json:
        with open(args.json, "w") as f:
            data = {"load_average": [load, load_after], "routing": routing, "ground": ground, "gate": gate}
            json.dump(data, f, indent=2)


if __name__ == "__main__":
    main()
