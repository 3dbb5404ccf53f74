"""The telemetry streamer's CPU per node (issue 14): what a GCS link's telemetry costs the streamer process.

``--vehicles N``: N bench quadrotors (``bench.bench_scenario``, one step flown), every node's GCS link streaming
PX4's default GCS set to a listening GCS process, the simulation standing still but its snapshot renewed at
30 Hz (a copy of the one snapshot with the next frame number and time: the streamer reads a new snapshot as
often as in a real-time run, and no CPU goes to physics). Per round (``--window`` seconds after one to settle)
the streamer process's CPU time, read from ``/proc/<pid>/stat`` (its own figure, not what it reports), and the
messages and datagrams it sent: CPU seconds per second, per 100 nodes, µs per message and per datagram; and the
CPU of the simulation process's MAVLink I/O thread per second (``MavlinkService.cpu_s``: its tick's work). The
rounds alternate between this code and, with ``--baseline DIR``, the ``backend`` directory of another checkout
(``git worktree add /tmp/old-stream14 main``: ``--baseline /tmp/old-stream14/backend``), each round in a fresh
process, so the two are measured moments apart on the same machine; the ratio is the median of the per-round
ratios.

    .venv/bin/python bench/streamer.py --vehicles 100 300 --rounds 4 --window 6
    .venv/bin/python bench/streamer.py --vehicles 300 --rounds 6 --baseline /tmp/old-stream14/backend
    .venv/bin/python bench/streamer.py --vehicles 300 --window 10 --profile /tmp/streamer.txt   # py-spy, raw
    .venv/bin/python bench/streamer.py --in-process --vehicles 100 --window 20 --rounds 4 --baseline OLD/backend
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import statistics
import subprocess
import sys
import threading
import time

SNAPSHOT_HZ = 30.0


class RenewedSnapshots:
    """A simulation that stands still but renews its snapshot at :data:`SNAPSHOT_HZ` (the streamer sees a new
    snapshot as often as in a real-time run): everything else is the real simulation's."""

    def __init__(self, simulation):
        self._simulation = simulation
        self._latest = simulation.latest
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._renew, name="bench-snapshots", daemon=True)

    def __getattr__(self, name):
        return getattr(self._simulation, name)

    @property
    def latest(self):
        return self._latest

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(2)

    def _renew(self) -> None:
        period = 1.0 / SNAPSHOT_HZ
        while not self._stop.wait(period):
            snap = self._latest
            self._latest = dataclasses.replace(snap, frame=snap.frame + 4, time_s=snap.time_s + period)


def _process_cpu_s(pid: int) -> float:
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rpartition(")")[2].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def one_round(vehicles: int, window_s: float, profile_to: str | None = None) -> dict:
    """One round in this process: the streamer's CPU and what it sent over ``window_s``; ``profile_to``: py-spy
    (``pip install py-spy``, not a project dependency) samples the streamer over the window into this raw file."""

    from imflysim.bench import GcsListener, bench_scenario
    from imflysim.bench_workers import free_port_offset
    from imflysim.mavlink import MavlinkService
    from imflysim.sim.simulation import Simulation

    sim = Simulation(bench_scenario(vehicles, "imfly_quad"))
    sim.step()
    renewed = RenewedSnapshots(sim)
    offset = free_port_offset(vehicles)
    listener = GcsListener(vehicles, offset)
    service = MavlinkService(renewed, port_offset=offset)
    try:
        renewed.start()
        service.start()
        time.sleep(1.0)  # every stream settles into its phase
        pid = service.streamer_pid
        time.sleep(0.6)  # a report with the counters of the settled streams
        t0, cpu0, w0, io0 = service.totals(), _process_cpu_s(pid), time.monotonic(), service.cpu_s
        if profile_to is None:
            time.sleep(window_s)
        else:
            spy = [os.path.join(os.path.dirname(sys.executable), "py-spy"), "record", "-p", str(pid), "-r", "200"]
            spy += ["-d", str(max(1, round(window_s))), "-f", "raw", "-o", profile_to, "--nonblocking"]
            subprocess.run(spy, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        cpu1, wall, io1 = _process_cpu_s(pid), time.monotonic() - w0, service.cpu_s
        time.sleep(0.6)  # the counters up to the window's end (reported every 0.5 s)
        t1 = service.totals()
    finally:
        service.close()
        renewed.stop()
        listener.stop()
        sim.close()
    cpu = cpu1 - cpu0
    messages, datagrams = t1["tx_messages"] - t0["tx_messages"], t1["tx_datagrams"] - t0["tx_datagrams"]
    return {
        "vehicles": vehicles,
        "cpu_s_per_s": cpu / wall,
        "cpu_s_per_s_per_100_nodes": 100.0 * cpu / wall / vehicles,
        "messages_per_s": messages / wall,
        "datagrams_per_s": datagrams / wall,
        "us_per_message": 1e6 * cpu / messages if messages else None,
        "us_per_datagram": 1e6 * cpu / datagrams if datagrams else None,
        "io_thread_cpu_s_per_s": (io1 - io0) / wall,
        "load_average": [round(x, 2) for x in os.getloadavg()],
    }


def in_process(vehicles: int, seconds: float) -> dict:
    """The streamer's own code in this process, without its process around it: ``vehicles`` nodes' GCS links
    (PX4's default set) sending to a listening socket, ``_Streamer.fire`` called every 10 ms of a clock this
    function sets (``seconds`` of it, as fast as it goes): the CPU time per message and per datagram of this
    thread, and a digest of every byte sent (two checkouts with the same digest send the same telemetry)."""
    import hashlib
    import socket
    from types import SimpleNamespace

    from imflysim.bench import bench_scenario
    from imflysim.mavlink import px4
    from imflysim.mavlink.link import LinkKind
    from imflysim.mavlink.streamer import ROUND_S, LinkSetup, _Streamer, link_id
    from imflysim.ports import node_ports
    from imflysim.sim.simulation import Simulation

    sim = Simulation(bench_scenario(vehicles, "imfly_quad"))
    sim.step()
    snap = sim.latest
    gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    gcs.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 8 << 20)
    gcs.bind(("127.0.0.1", 0))
    gcs.setblocking(False)
    streamer = _Streamer(ctl=None, board=None, start_unix_s=0.0)
    streamer._snapshot = snap
    intervals = {name: 1.0 / hz for name, hz in px4.NORMAL_RATES_HZ.items()}
    setups, socks, meta = [], [], {}
    for i, node in enumerate(sim.nodes):
        meta[i] = SimpleNamespace(node_id=node.node_id, vehicle_type=node.vehicle_type, control_names=())
        phase = (i * 0.6180339887498949) % 1.0
        system_id = node_ports(i).system_id  # past 254 nodes, the next MAVLink network's ids (from 1 again)
        lid = link_id(i, LinkKind.GCS)
        setups.append(LinkSetup(lid, i, LinkKind.GCS, system_id, gcs.getsockname(), intervals, phase))
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.bind(("127.0.0.1", 0))
        socks.append(sock.detach())
    digest = hashlib.sha256()
    messages = datagrams = 0
    try:
        streamer._add(setups, meta, socks)
        for i in range(vehicles):
            streamer.handles[i].current = snap.autopilot.status(i, snap.time_s)
        t0 = time.monotonic()
        streamer.heap.clear()  # the first due times from t0 (not from when each link was added): the same every run
        for setup in setups:
            link = streamer.links[setup.link_id]
            link.due = {name: t0 + setup.phase * iv for name, iv in link.intervals_s.items()}
            streamer._schedule(link)
        cpu = 0.0
        for k in range(round(seconds / ROUND_S)):
            c0 = time.thread_time()
            streamer.fire(t0 + k * ROUND_S)
            cpu += time.thread_time() - c0
            while True:
                try:
                    data = gcs.recv(65535)
                except BlockingIOError:
                    break
                datagrams += 1
                digest.update(data)
        messages = sum(link.counters.tx_messages for link in streamer.links.values())
    finally:
        for link in streamer.links.values():
            link.sock.close()
        gcs.close()
        sim.close()
    return {
        "vehicles": vehicles,
        "clock_s": seconds,
        "messages": messages,
        "datagrams": datagrams,
        "cpu_s": cpu,
        "us_per_message": 1e6 * cpu / messages,
        "us_per_datagram": 1e6 * cpu / datagrams,
        "sha256": digest.hexdigest(),
        "load_average": [round(x, 2) for x in os.getloadavg()],
    }


def _round_in_child(vehicles: int, window_s: float, backend: str | None, in_process_mode: bool = False) -> dict:
    env = dict(os.environ)
    if backend is not None:
        env["PYTHONPATH"] = backend
    mode = ["--in-process"] if in_process_mode else []
    out = subprocess.run(
        [sys.executable, __file__, "--one-round", str(vehicles), "--window", str(window_s)] + mode,
        env=env,
        check=True,
        capture_output=True,
        text=True,
    ).stdout
    return json.loads(out.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--vehicles", type=int, nargs="+", default=[100, 300])
    parser.add_argument("--rounds", type=int, default=4)
    parser.add_argument("--window", type=float, default=6.0, help="seconds measured per round")
    parser.add_argument("--baseline", metavar="BACKEND_DIR", help="alternate with another checkout's backend/")
    parser.add_argument("--profile", metavar="RAW_FILE", help="py-spy the streamer over one round (first --vehicles)")
    parser.add_argument(
        "--in-process",
        action="store_true",
        help="the streamer's code in this process on a clock it sets (--window seconds of it): CPU per message, digest",
    )
    parser.add_argument("--one-round", type=int, metavar="N", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.one_round and args.in_process:
        print(json.dumps(in_process(args.one_round, args.window)))
        return
    if args.one_round or args.profile:
        print(json.dumps(one_round(args.one_round or args.vehicles[0], args.window, args.profile)))
        return
    here = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "backend")
    setups = {"this": here} | ({"baseline": args.baseline} if args.baseline else {})
    for n in args.vehicles:
        rows: dict[str, list[dict]] = {name: [] for name in setups}
        for r in range(args.rounds):
            order = list(setups) if r % 2 == 0 else list(reversed(setups))
            for name in order:
                rows[name].append(_round_in_child(n, args.window, setups[name], args.in_process))
        report: dict = {"vehicles": n, "rounds": args.rounds, "window_s": args.window}
        key_cpu = "us_per_message" if args.in_process else "cpu_s_per_s"
        for name, got in rows.items():
            keys = (
                ("messages", "datagrams", "us_per_message", "us_per_datagram")
                if args.in_process
                else (
                    "cpu_s_per_s",
                    "cpu_s_per_s_per_100_nodes",
                    "messages_per_s",
                    "datagrams_per_s",
                    "us_per_message",
                    "us_per_datagram",
                    "io_thread_cpu_s_per_s",
                )
            )
            report[name] = {key: round(statistics.median(g[key] for g in got), 4) for key in keys}
            report[name][f"{key_cpu}_rounds"] = [round(g[key_cpu], 4) for g in got]
            report[name]["load_average"] = [g["load_average"][0] for g in got]
            if args.in_process:
                report[name]["sha256"] = sorted({g["sha256"] for g in got})
        if "baseline" in rows:
            ratios = [b[key_cpu] / t[key_cpu] for b, t in zip(rows["baseline"], rows["this"])]
            report[f"baseline_{key_cpu}_over_this_round_median"] = round(statistics.median(ratios), 3)
            report[f"baseline_{key_cpu}_over_this_rounds"] = [round(x, 3) for x in ratios]
        print(json.dumps(report), flush=True)


if __name__ == "__main__":
    main()
