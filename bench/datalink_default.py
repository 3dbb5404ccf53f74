"""The default scenario's ground link carrying a console's traffic (docs/benchmarks.md §7, phase B).

Flies ``scenarios/default.yaml`` (data link on) in real time with MAVLink endpoints on a free
port block and the built-in console talking to every node, for ``--seconds`` of wall time;
prints the ground link's datagrams per direction (sent, delivered, dropped by cause), the
MAVLink counters and which nodes the console does not see connected.
Usage: .venv/bin/python bench/datalink_default.py [--seconds 10]
"""

from __future__ import annotations

import argparse
import collections
import os
import random
import time

from imflysim.console import ConsoleService, NodeSpec
from imflysim.mavlink.service import MavlinkPortError, MavlinkService
from imflysim.settings import PROJECT_ROOT
from imflysim.sim.runner import SimRunner
from imflysim.sim.scenarios import load_scenario


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--seconds", type=float, default=10.0)
    args = p.parse_args()
    runner = SimRunner(load_scenario(PROJECT_ROOT / "scenarios" / "default.yaml"))
    service = None
    for offset in random.Random().sample(range(3000, 9000, 300), 12):
        try:
            service = MavlinkService.for_runner(runner, port_offset=offset)
            break
        except MavlinkPortError:
            continue
    if service is None:
        raise SystemExit("no free MAVLink port block")
    runner.start()
    console = ConsoleService(port_offset=offset)
    try:
        nodes = runner.latest.nodes
        console.sync_nodes([NodeSpec(n.node_id, n.index, n.camp, n.group) for n in nodes])
        missing = console.wait_connected(timeout_s=15)
        time.sleep(args.seconds)
        ids = {n.node_id for n in nodes}
        totals: collections.Counter = collections.Counter()
        for row in service.ground_link_rows():
            way = "down" if row["src"] in ids else "up"
            totals[f"{way} sent"] += row["sent"]
            totals[f"{way} delivered"] += row["delivered"]
            for cause, n in row["dropped"].items():
                totals[f"{way} dropped {cause}"] += n
        print(f"load average {os.getloadavg()[0]:.1f} ({os.cpu_count()} cores); simulated {runner.latest.time_s:.1f} s")
        print("not connected at start:", missing)
        print("ground link:", dict(sorted(totals.items())))
        print("MAVLink totals:", service.totals())
        print("not connected now:", [n.node_id for n in console.nodes() if n.link.state != "connected"])
    finally:
        console.close()
        service.close()
        runner.close()


if __name__ == "__main__":
    main()
