"""``imflysim bench --api-load``: the API server under load, the simulation flying in the same run (issue 12).

The server is the one ``imflysim serve`` runs — the :class:`~imflysim.runtime.Runtime` (its MAVLink endpoints,
console process and referee) and the FastAPI app in uvicorn with the same options
(:func:`imflysim.api.app.server_config`) — in this process, flying 100 quadrotors (two camps, a patrol box each)
at 1× real time. The load comes from other processes, so their CPU is not the server's:

- **load**: ``ws_clients`` WebSocket clients on ``/api/stream`` at the full rate (``settings.stream_hz``), each
  reading and counting every frame, and ``rest_rps`` ``GET /api/nodes`` a second, open loop over keep-alive
  connections: a request's latency runs from the moment it was *due*, so one that waits for a free connection counts
  its wait. With tokens (the default) the clients use the admin's and the two camp operators' tokens in turn, so
  the per-camp filters are exercised. Reported: the simulation's real-time factor over the window (simulated over
  wall seconds), REST p50/p99/max, every client's frame rate against ``stream_hz``;
- **slow**: the same load plus one client that completes the handshake and then reads nothing: the others' frame
  rates, the frames the server dropped for the slow one (latest value wins), what it holds for it (bytes buffered
  at the transport, sampled every second: they must level off) and the server's resident memory;
- **churn**: ``churn_clients`` clients connect (each reads its node table and a frame) and leave, ``churn_rounds``
  times; after each round the server's open file descriptors, resident memory, asyncio tasks and the stream
  hub's connection count — they must come back to where they started.

``workers`` (and ``in_process_shards``) host the shards as ``imflysim serve --workers N`` does (the same
settings fields, :class:`~imflysim.settings.Settings`): with ``workers`` > 1 JSBSim and the autopilots fly in
worker processes and the server process keeps the API, the referee, the MAVLink I/O and the lockstep
coordination. The workers' CPU is read from ``/proc`` with the server's threads' (``worker <id>``).

Figures and their targets are in docs/benchmarks.md; ``bench/api_load.py`` prints them as a table.
"""

from __future__ import annotations

import asyncio
import contextlib
import gc
import multiprocessing as mp
import os
import random
import resource
import socket
import statistics
import threading
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import uvicorn
    from fastapi import FastAPI

    from imflysim.runtime import Runtime

ADMIN_TOKEN = "bench-admin-token"
OPERATOR_TOKENS = {"red": "bench-red-token", "blue": "bench-blue-token"}


def bench_scenario(vehicles: int) -> dict:
    """``vehicles`` imfly_quad in two camps, each camp flying a patrol box for ever at 30 m."""
    half = vehicles // 2

    def group(name: str, count: int, camp: str, north_m: float) -> dict:
        box = [(north_m, -60.0), (north_m + 80.0, -60.0), (north_m + 80.0, 60.0), (north_m, 60.0)]
        items = [{"command": "waypoint", "north_m": n, "east_m": e, "alt_m": 30.0} for n, e in box]
        return {
            "name": name,
            "count": count,
            "model": "imfly_quad",
            "camp": camp,
            "altitude_m": 30.0,
            "layout": {"type": "grid", "spacing_m": 12.0, "center": {"north_m": north_m}},
            "mission": {"items": [*items, {"command": "jump", "to": 0, "repeat": -1}]},
        }

    groups = [group("red-q", half, "red", -150.0)]
    if vehicles - half:
        groups.append(group("blue-q", vehicles - half, "blue", 150.0))
    return {
        "name": f"api-load-{vehicles}",
        "seed": 7,
        "origin": {"lat_deg": 32.568, "lon_deg": 116.785, "alt_m": 25.0},
        "camps": [{"name": "red", "color": "#e03c31"}, {"name": "blue", "color": "#2f6fdf"}],
        "groups": groups,
    }


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _rss_bytes() -> int:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")


def _referee_past_bytes(srv: _Server) -> int:
    """What the referee's recent past holds (it fills to its budget over its window, by design: docs/referee.md)."""
    referee = srv.runtime.referee
    return referee.past.held_bytes() if referee is not None else 0


def _open_fds() -> int:
    return len(os.listdir("/proc/self/fd"))


def _fd_kinds() -> dict[str, int]:
    """Open file descriptors by kind (socket, pipe, anon_inode:[eventpoll], a file …)."""
    kinds: dict[str, int] = {}
    for fd in os.listdir("/proc/self/fd"):
        with contextlib.suppress(OSError):
            target = os.readlink(f"/proc/self/fd/{fd}")
            kind = target.split(":[")[0] if ":[" in target else ("file" if target.startswith("/") else target)
            kinds[kind] = kinds.get(kind, 0) + 1
    return kinds


def _process_cpu_s(pid: int | str) -> float:
    """CPU seconds (user + system) so far of process ``pid`` (``self``: this one)."""
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _thread_cpu_s(workers: dict[str, int] | None = None) -> dict[str, float]:
    """CPU seconds (user + system) so far of each thread of this process, by thread name, and of each worker
    process in ``workers`` (name → pid)."""
    tick = os.sysconf("SC_CLK_TCK")
    out: dict[str, float] = {}
    for thread in threading.enumerate():
        tid = thread.native_id
        with contextlib.suppress(OSError):
            with open(f"/proc/self/task/{tid}/stat") as f:
                fields = f.read().rsplit(")", 1)[1].split()
            name = thread.name if not thread.name.startswith("AnyIO worker") else "AnyIO workers"
            out[name] = out.get(name, 0.0) + (int(fields[11]) + int(fields[12])) / tick
    out["(process)"] = _process_cpu_s("self")
    for name, pid in (workers or {}).items():
        with contextlib.suppress(OSError):  # a worker that died is not counted
            out[name] = _process_cpu_s(pid)
    return out


def _worker_pids(srv: _Server) -> dict[str, int]:
    """The shard hosts that are processes of their own (``GET /api/sim/workers``): name → pid."""
    own = os.getpid()
    return {f"worker {w['id']}": w["pid"] for w in srv.runtime.workers()["workers"] if w["pid"] not in (0, own)}


def _cpu_per_s(before: dict[str, float], after: dict[str, float], wall_s: float) -> dict[str, float]:
    return {
        name: round((after[name] - before.get(name, 0.0)) / wall_s, 3)
        for name in after
        if after[name] - before.get(name, 0.0) > 0.005 * wall_s
    }


def _raise_fd_limit() -> None:
    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    resource.setrlimit(resource.RLIMIT_NOFILE, (hard, hard))


def _pct(values: list[float], q: float) -> float:
    if not values:
        return float("nan")
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(round(q / 100.0 * (len(ordered) - 1))))]


def _headers(k: int, auth: bool) -> dict[str, str]:
    if not auth:
        return {}
    tokens = [ADMIN_TOKEN, *OPERATOR_TOKENS.values()]
    return {"Authorization": f"Bearer {tokens[k % len(tokens)]}"}


# -- the client processes ------------------------------------------------------------------------
def _ws_clients(url: str, n: int, auth: bool, windows: list[tuple[float, float]], out, deflate: bool = True) -> None:
    """``n`` stream clients; frames each received per window (by arrival time)."""
    import websockets.asyncio.client

    _raise_fd_limit()

    async def main() -> None:
        counts = [[0] * len(windows) for _ in range(n)]
        tables = [0] * n
        end = windows[-1][1]

        async def one(k: int) -> None:
            async with websockets.asyncio.client.connect(
                url,
                additional_headers=_headers(k, auth),
                max_size=None,
                compression="deflate" if deflate else None,
                ping_interval=None,
                open_timeout=30,
            ) as ws:
                while True:
                    remaining = end - time.time()
                    if remaining <= 0:
                        return
                    try:
                        message = await asyncio.wait_for(ws.recv(), remaining)
                    except TimeoutError:
                        return
                    if isinstance(message, str):
                        tables[k] += 1
                        continue
                    now = time.time()
                    for w, (t0, t1) in enumerate(windows):
                        if t0 <= now < t1:
                            counts[k][w] += 1

        results = await asyncio.gather(*(one(k) for k in range(n)), return_exceptions=True)
        errors = [repr(r) for r in results if isinstance(r, BaseException)]
        out.put({"counts": counts, "tables": tables, "errors": errors[:5], "error_count": len(errors)})

    asyncio.run(main())


async def _read_response(reader: asyncio.StreamReader) -> tuple[int, int]:
    head = await reader.readuntil(b"\r\n\r\n")
    lines = head.decode("latin-1").split("\r\n")
    status = int(lines[0].split()[1])
    length = 0
    for line in lines[1:]:
        name, _, value = line.partition(":")
        if name.strip().lower() == "content-length":
            length = int(value.strip())
    body = await reader.readexactly(length)
    return status, len(body)


def _rest_client(
    host: str, port: int, path: str, rps: float, connections: int, auth: bool, windows: list[tuple[float, float]], out
) -> None:
    """Open-loop GETs at ``rps``: latency from each request's due time, per window."""

    async def main() -> None:
        queue: asyncio.Queue[float | None] = asyncio.Queue()
        latencies: list[list[float]] = [[] for _ in windows]
        statuses: dict[int, int] = {}
        sizes: list[int] = []

        async def worker(k: int) -> None:
            reader, writer = await asyncio.open_connection(host, port)
            extra = "".join(f"{name}: {value}\r\n" for name, value in _headers(k, auth).items())
            request = f"GET {path} HTTP/1.1\r\nHost: {host}:{port}\r\n{extra}\r\n".encode()
            try:
                while (due := await queue.get()) is not None:
                    writer.write(request)
                    status, size = await _read_response(reader)
                    done = time.time()
                    statuses[status] = statuses.get(status, 0) + 1
                    sizes.append(size)
                    for w, (t0, t1) in enumerate(windows):
                        if t0 <= due < t1:
                            latencies[w].append(done - due)
            finally:
                writer.close()

        workers = [asyncio.create_task(worker(k)) for k in range(connections)]
        start = windows[0][0] - 1.0  # a second of warm-up
        end = windows[-1][1]
        k = 0
        while (due := start + k / rps) < end:
            delay = due - time.time()
            if delay > 0:
                await asyncio.sleep(delay)
            queue.put_nowait(due)
            k += 1
        for _ in workers:
            queue.put_nowait(None)
        results = await asyncio.gather(*workers, return_exceptions=True)
        errors = [repr(r) for r in results if isinstance(r, BaseException)]
        out.put(
            {
                "latencies": latencies,
                "statuses": statuses,
                "sent": k,
                "errors": errors,
                "mean_bytes": statistics.fmean(sizes) if sizes else 0,
            }
        )

    asyncio.run(main())


def _slow_client(host: str, port: int, path: str, auth: bool, ready, stop) -> None:
    """Completes the WebSocket handshake, then reads nothing until told to stop."""
    import base64

    s = socket.socket()
    s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    s.connect((host, port))
    key = base64.b64encode(os.urandom(16)).decode()
    extra = "".join(f"{name}: {value}\r\n" for name, value in _headers(0, auth).items())
    s.sendall(
        (
            f"GET {path} HTTP/1.1\r\nHost: {host}:{port}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
            f"Sec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n{extra}\r\n"
        ).encode()
    )
    head = b""
    while b"\r\n\r\n" not in head:
        head += s.recv(1)
    ready.put(head.split(b"\r\n", 1)[0].decode())
    stop.wait()
    s.close()


def _churn_clients(url: str, n: int, rounds: int, auth: bool, go, done) -> None:
    """``rounds`` times: ``n`` clients connect, each reads its node table and one frame, and all leave."""
    import websockets.asyncio.client

    _raise_fd_limit()

    async def main() -> None:
        for r in range(rounds):
            go.get()
            failures: list[str] = []

            async def one(k: int) -> None:
                try:
                    async with websockets.asyncio.client.connect(
                        url,
                        additional_headers=_headers(k, auth),
                        max_size=None,
                        compression=None,
                        ping_interval=None,
                        open_timeout=60,
                    ) as ws:
                        await ws.recv()  # the node table
                        await ws.recv()  # a frame
                except Exception as exc:  # noqa: BLE001 - counted and reported
                    failures.append(repr(exc))  # noqa: B023 - awaited within this round

            await asyncio.gather(*(one(k) for k in range(n)))
            done.put({"round": r, "failures": len(failures), "first_failure": failures[0] if failures else None})

    asyncio.run(main())


# -- the server --------------------------------------------------------------------------------
@dataclass
class _Server:
    runtime: Runtime
    app: FastAPI
    server: uvicorn.Server
    thread: threading.Thread
    port: int


def _start_server(
    vehicles: int,
    auth: bool,
    referee: bool,
    mavlink: bool,
    streams_per_client: int,
    workers: int = 1,
    in_process_shards: int = 0,
) -> _Server:
    import uvicorn

    from imflysim.api.app import create_app, server_config
    from imflysim.runtime import Runtime
    from imflysim.settings import Settings
    from imflysim.sim.scenarios import validate_scenario

    scenario = validate_scenario(bench_scenario(vehicles))
    for _ in range(8):  # other runs may hold a MAVLink port block: take another
        settings = Settings(
            port=_free_port(),
            referee_port=_free_port() if referee else 0,
            mavlink=mavlink,
            mavlink_port_offset=random.Random().randrange(3000, 30000, 500),
            max_streams_per_client=streams_per_client,
            admin_token=ADMIN_TOKEN if auth else None,
            operator_tokens=OPERATOR_TOKENS if auth else {},
            workers=workers,  # as `imflysim serve --workers N --in-process-shards K` sets them (cli._hosting)
            in_process_shards=in_process_shards,
        )
        runtime = Runtime(settings, scenario, speed=1.0)
        if not mavlink or runtime.mavlink is not None:
            break
        runtime.close()
    else:
        raise RuntimeError("no free MAVLink port block")
    app = create_app(settings, runtime)
    server = uvicorn.Server(server_config(app, settings, log_level="warning"))
    thread = threading.Thread(target=server.run, name="bench-uvicorn", daemon=True)
    thread.start()
    deadline = time.monotonic() + 120
    while not (server.started and server.servers):
        if time.monotonic() > deadline or not thread.is_alive():
            raise RuntimeError("uvicorn did not start")
        time.sleep(0.05)
    return _Server(runtime, app, server, thread, settings.port)


def _loop_tasks(srv: _Server) -> int:
    loop = srv.server.servers[0].get_loop()

    async def count() -> int:
        return len(asyncio.all_tasks())

    return asyncio.run_coroutine_threadsafe(count(), loop).result(timeout=30)


def _sample_rtf(srv: _Server, t0: float, t1: float) -> tuple[float, dict[str, float]]:
    """Simulated seconds per wall second between the wall times ``t0`` and ``t1`` (waits for them), and the
    CPU seconds per wall second of each of the server's threads meanwhile."""
    workers = _worker_pids(srv)
    while time.time() < t0:
        time.sleep(0.005)
    s0, w0, c0 = srv.runtime.runner.latest.time_s, time.time(), _thread_cpu_s(workers)
    while time.time() < t1:
        time.sleep(0.05)
    s1, w1, c1 = srv.runtime.runner.latest.time_s, time.time(), _thread_cpu_s(workers)
    return (s1 - s0) / (w1 - w0), _cpu_per_s(c0, c1, w1 - w0)


def _rates(counts: list[list[int]], window: int, seconds: float, hz: float) -> dict:
    rates = [c[window] / seconds for c in counts]
    return {
        "min": min(rates),
        "median": statistics.median(rates),
        "max": max(rates),
        "clients_at_95pct": sum(r >= 0.95 * hz for r in rates),
        "clients": len(rates),
        "target_hz": hz,
    }


def _latency(values: list[float]) -> dict:
    return {
        "requests": len(values),
        "p50_ms": 1e3 * _pct(values, 50),
        "p99_ms": 1e3 * _pct(values, 99),
        "max_ms": 1e3 * max(values) if values else float("nan"),
    }


def run_load_bench(
    vehicles: int = 100,
    ws_clients: int = 100,
    rest_rps: float = 200.0,
    seconds: float = 20.0,
    slow_seconds: float = 30.0,
    churn_clients: int = 1000,
    churn_rounds: int = 3,
    auth: bool = True,
    referee: bool = True,
    mavlink: bool = True,
    rest_connections: int = 16,
    workers: int = 1,
    in_process_shards: int = 0,
) -> dict:
    """The three phases (module docstring) against one server; returns the figures as a dict. ``churn_rounds``
    0 skips the churn phase (its baseline is still taken)."""
    _raise_fd_limit()
    gc.collect()
    srv = _start_server(
        vehicles,
        auth,
        referee,
        mavlink,
        streams_per_client=churn_clients + ws_clients + 50,
        workers=workers,
        in_process_shards=in_process_shards,
    )
    ctx = mp.get_context("spawn")
    report: dict = {
        "vehicles": vehicles,
        "ws_clients": ws_clients,
        "rest_rps_offered": rest_rps,
        "auth": auth,
        "referee": referee,
        "mavlink": mavlink and srv.runtime.mavlink is not None,
        "stream_hz": srv.app.state.settings.stream_hz,
        "workers": workers,
        "in_process_shards": in_process_shards,
        "cpu_count": os.cpu_count(),
        "loadavg_before": os.getloadavg(),
    }
    hz = srv.app.state.settings.stream_hz
    host, port = "127.0.0.1", srv.port
    url = f"ws://{host}:{port}/api/stream"
    hub = srv.app.state.stream_hub
    try:
        srv.runtime.start()
        time.sleep(3.0)  # the swarm takes off, the console links settle
        # -- load, then slow: one set of client processes over two windows -----------------------
        t_load = time.time() + 8.0  # time to spawn and connect
        windows = [(t_load, t_load + seconds), (t_load + seconds + 2.0, t_load + seconds + 2.0 + slow_seconds)]
        ws_out, rest_out = ctx.Queue(), ctx.Queue()
        ws_proc = ctx.Process(target=_ws_clients, args=(url, ws_clients, auth, windows, ws_out, True))
        rest_proc = ctx.Process(
            target=_rest_client, args=(host, port, "/api/nodes", rest_rps, rest_connections, auth, windows, rest_out)
        )
        ws_proc.start()
        rest_proc.start()
        rss_start = _rss_bytes()
        rtf_load, cpu_load = _sample_rtf(srv, *windows[0])
        rss_load = _rss_bytes()
        # the slow client joins between the windows and reads nothing
        slow_ready, slow_stop = ctx.Queue(), ctx.Event()
        slow_proc = ctx.Process(target=_slow_client, args=(host, port, "/api/stream", auth, slow_ready, slow_stop))
        known = set(hub.subscribers())
        slow_proc.start()
        slow_status = slow_ready.get(timeout=180)  # a loaded machine takes its time
        slow_sub = None
        while time.time() < windows[1][0]:
            slow_sub = slow_sub or next((s for s in list(hub.subscribers()) if s not in known), None)
            time.sleep(0.05)
        rss_slow_start, past_slow_start = _rss_bytes(), _referee_past_bytes(srv)
        slow_samples = []
        t0, t1 = windows[1]
        s0 = srv.runtime.runner.latest.time_s
        while time.time() < t1:
            time.sleep(1.0)
            if slow_sub is not None:
                slow_samples.append(
                    {"dropped": slow_sub.dropped, "sent": slow_sub.sent, "rss_mb": _rss_bytes() / 2**20}
                )
        rtf_slow = (srv.runtime.runner.latest.time_s - s0) / (time.time() - t0)
        rss_slow_end, past_slow_end = _rss_bytes(), _referee_past_bytes(srv)
        ws_result = ws_out.get(timeout=120)
        rest_result = rest_out.get(timeout=120)
        ws_proc.join(30)
        rest_proc.join(30)
        slow_stop.set()
        slow_proc.join(30)
        report["load"] = {
            "seconds": seconds,
            "rtf": rtf_load,
            "server_cpu_s_per_s": cpu_load,
            "rest": {
                **_latency(rest_result["latencies"][0]),
                "statuses": rest_result["statuses"],
                "bytes_per_response": rest_result["mean_bytes"],
                "errors": rest_result["errors"],
            },
            "ws_frames_per_s": _rates(ws_result["counts"], 0, seconds, hz),
            "ws_errors": ws_result["error_count"],
            "ws_first_errors": ws_result["errors"],
            "rss_mb": {"start": rss_start / 2**20, "end": rss_load / 2**20},
        }
        report["slow"] = {
            "seconds": slow_seconds,
            "handshake": slow_status,
            "rtf": rtf_slow,
            "others_frames_per_s": _rates(ws_result["counts"], 1, slow_seconds, hz),
            "rest": _latency(rest_result["latencies"][1]),
            "slow_client": slow_samples,
            "rss_mb": {"start": rss_slow_start / 2**20, "end": rss_slow_end / 2**20},
            "referee_past_mb": {"start": past_slow_start / 2**20, "end": past_slow_end / 2**20},
        }
        # -- churn ----------------------------------------------------------------------------------
        deadline = time.monotonic() + 60
        while hub.subscriber_count and time.monotonic() < deadline:
            time.sleep(0.1)
        go, done = ctx.Queue(), ctx.Queue()
        churn_proc = ctx.Process(target=_churn_clients, args=(url, churn_clients, churn_rounds, auth, go, done))
        churn_proc.start()  # before the baseline: its pipes to this process are the bench's, not the server's
        gc.collect()
        baseline = {
            "fds": _open_fds(),
            "fd_kinds": _fd_kinds(),
            "rss_mb": _rss_bytes() / 2**20,
            "tasks": _loop_tasks(srv),
            "subscribers": hub.subscriber_count,
        }
        rounds = []
        for _ in range(churn_rounds):
            go.put(True)
            outcome = done.get(timeout=600)
            deadline = time.monotonic() + 60
            while (hub.subscriber_count or hub.slots.held()) and time.monotonic() < deadline:
                time.sleep(0.1)
            gc.collect()
            rounds.append(
                {
                    **outcome,
                    "fds": _open_fds(),
                    "fd_kinds": _fd_kinds(),
                    "rss_mb": _rss_bytes() / 2**20,
                    "tasks": _loop_tasks(srv),
                    "subscribers": hub.subscriber_count,
                }
            )
        churn_proc.join(60)
        report["churn"] = {"clients_per_round": churn_clients, "baseline": baseline, "rounds": rounds}
        report["loadavg_after"] = os.getloadavg()
        return report
    finally:
        srv.server.should_exit = True
        srv.thread.join(30)
        srv.runtime.close()


def targets(report: dict) -> dict:
    """Each target of issue 12 against the figures: ``{name: (value, met)}``."""
    load = report["load"]
    churn = report["churn"]
    last = churn["rounds"][-1] if churn["rounds"] else churn["baseline"]
    frames = load["ws_frames_per_s"]
    return {
        "rtf >= 0.98": (round(load["rtf"], 3), load["rtf"] >= 0.98),
        "REST p99 < 50 ms": (round(load["rest"]["p99_ms"], 1), load["rest"]["p99_ms"] < 50.0),
        "every client >= 95 % of the frame rate": (
            f"{frames['clients_at_95pct']}/{frames['clients']}",
            frames["clients_at_95pct"] == frames["clients"],
        ),
        "slow client: others >= 95 %": (
            f"{report['slow']['others_frames_per_s']['clients_at_95pct']}/"
            f"{report['slow']['others_frames_per_s']['clients']}",
            report["slow"]["others_frames_per_s"]["clients_at_95pct"]
            == report["slow"]["others_frames_per_s"]["clients"],
        ),
        "churn: fds back": (f"{churn['baseline']['fds']} → {last['fds']}", last["fds"] <= churn["baseline"]["fds"]),
        "churn: no subscriber left": (last["subscribers"], last["subscribers"] == 0),
    }
