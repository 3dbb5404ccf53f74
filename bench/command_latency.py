"""The latency a MAVLink request sees through the shard boundary: request sent → answer heard.

A pymavlink client on its own UDP socket talks to one node's offboard port of a running
server-like stack (``SimRunner`` stepping the bench scenario's quadrotors, the
``MavlinkService`` following it) and times, at random moments (uniform 0–40 ms apart, so
requests land anywhere in a period), two round trips that both reach the autopilot:

- ``param_read``: PARAM_REQUEST_READ → PARAM_VALUE (a query);
- ``param_set``: PARAM_SET (to the value it has) → PARAM_VALUE (a change, applied and echoed).

With ``--workers 1 2`` each row runs with the shards in this process and in two worker
processes (the endpoints stay in this process and reach their nodes through the boundary).
With ``--direct`` it also times ``SimRunner.command(ParamGet)`` (the boundary alone, no
UDP), where the runner has it. It runs paced at 1× and as fast as possible, and reports the
median, the 90th percentile and the maximum in milliseconds, with the runner's mean wall
time per step (a snapshot period's work) for comparison.

It imports only what main and the shard branch share, so the same file measures both:
``PYTHONPATH=<other checkout>/backend .venv/bin/python bench/command_latency.py``.
"""

from __future__ import annotations

import argparse
import json
import random
import socket
import statistics
import time

from pymavlink.dialects.v20 import common as mav

import imflysim
from imflysim.bench import bench_scenario
from imflysim.mavlink import MavlinkService
from imflysim.ports import port_block_free
from imflysim.sim.runner import SimRunner

PARAM = "MPC_XY_CRUISE"


def free_offset(vehicles: int) -> int:
    """A port offset whose ports for ``vehicles`` nodes are all free now."""
    for offset in range(3000, 30000, 700):
        if port_block_free(vehicles, offset):
            return offset
    raise RuntimeError("no free port block")


class Client:
    def __init__(self, port: int, target: int):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.002)
        self.dest = ("127.0.0.1", port)
        self.target = target
        self.mav = mav.MAVLink(None, srcSystem=255, srcComponent=190)
        self.mav.robust_parsing = True

    def send(self, msg) -> None:
        self.sock.sendto(msg.pack(self.mav), self.dest)
        self.mav.seq = (self.mav.seq + 1) % 256

    def drain(self) -> None:
        self.sock.setblocking(False)
        try:
            while True:
                self.sock.recvfrom(65535)
        except BlockingIOError:
            pass
        finally:
            self.sock.settimeout(0.002)

    def param_value(self, timeout_s: float = 3.0):
        deadline = time.perf_counter() + timeout_s
        while time.perf_counter() < deadline:
            try:
                data, _ = self.sock.recvfrom(65535)
            except TimeoutError:
                continue
            for m in self.mav.parse_buffer(data) or []:
                if m.get_type() == "PARAM_VALUE" and m.param_id == PARAM:
                    return m
        return None


def summary(samples_s: list[float]) -> dict:
    ms = sorted(s * 1e3 for s in samples_s)
    return {"n": len(ms), "median_ms": statistics.median(ms), "p90_ms": ms[int(0.9 * (len(ms) - 1))], "max_ms": ms[-1]}


def measure(vehicles: int, speed: float | None, samples: int, direct: bool, seed: int, workers: int = 1) -> dict:
    if workers == 1:
        runner = SimRunner(bench_scenario(vehicles, "imfly_quad"), speed=speed)
    else:  # the shards in worker processes, the endpoints here (docs/architecture.md, "Shard hosting")
        from imflysim.sim.simulation import Simulation

        factory = lambda s: Simulation(s, workers=workers)  # noqa: E731
        runner = SimRunner(bench_scenario(vehicles, "imfly_quad"), factory=factory, speed=speed)
    service = MavlinkService.for_runner(runner, port_offset=free_offset(vehicles))
    rng = random.Random(seed)
    node = vehicles // 2
    ports = service.ports(node)
    client = Client(ports.offboard_local, ports.system_id)
    steps: list[tuple[float, float]] = []
    runner.add_listener(lambda s: steps.append((time.perf_counter(), s.time_s)))
    out: dict = {"vehicles": vehicles, "workers": workers, "speed": "max" if speed is None else speed}
    try:
        runner.start()
        time.sleep(1.0)
        client.send(mav.MAVLink_param_request_read_message(ports.system_id, 1, PARAM.encode(), -1))
        value = client.param_value(10.0).param_value
        results: dict[str, list[float]] = {"param_read": [], "param_set": []}
        lost = 0
        for k in range(samples):
            time.sleep(rng.uniform(0.0, 0.04))
            client.drain()
            if k % 2 == 0:
                kind, msg = "param_read", mav.MAVLink_param_request_read_message(ports.system_id, 1, PARAM.encode(), -1)
            else:
                kind, msg = (
                    "param_set",
                    mav.MAVLink_param_set_message(ports.system_id, 1, PARAM.encode(), value, mav.MAV_PARAM_TYPE_REAL32),
                )
            t0 = time.perf_counter()
            client.send(msg)
            if client.param_value() is None:
                lost += 1
                continue
            results[kind].append(time.perf_counter() - t0)
        out.update({kind: summary(v) for kind, v in results.items()})
        out["lost"] = lost
        if direct and hasattr(runner, "command"):
            from imflysim.autopilot.commands import ParamGet

            direct_s = []
            for _ in range(samples // 2):
                time.sleep(rng.uniform(0.0, 0.04))
                t0 = time.perf_counter()
                runner.command(node, ParamGet(PARAM))
                direct_s.append(time.perf_counter() - t0)
            out["direct_param_get"] = summary(direct_s)
        (w0, s0), (w1, s1) = steps[0], steps[-1]
        out["achieved_rtf"] = (s1 - s0) / (w1 - w0)
        period_s = runner.simulation.snapshot_period_s
        out["snapshot_period_ms"] = period_s * 1e3
        if speed is None:  # back to back: wall per step is the step's cost
            out["step_wall_ms"] = (w1 - w0) / max(1, len(steps) - 1) * 1e3
    finally:
        client.sock.close()
        runner.close()
        service.close()
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--vehicles", type=int, nargs="+", default=[14, 100])
    parser.add_argument("--samples", type=int, default=200)
    parser.add_argument("--direct", action="store_true")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--workers", type=int, nargs="+", default=[1], help="worker processes (1: in-process)")
    args = parser.parse_args()
    rows = [
        measure(n, speed, args.samples, args.direct, args.seed, w)
        for n in args.vehicles
        for speed in (1.0, None)
        for w in args.workers
    ]
    print(json.dumps({"imflysim": imflysim.__file__, "rows": rows}))


if __name__ == "__main__":
    main()
