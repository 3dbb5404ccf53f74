"""An emulated ground link for the console benchmark: a fixed one-way delay on every datagram.

On loopback a node answers a request in a fraction of a millisecond, so a ground
station working one node after the other loses little to waiting; over a real link
(a LAN to nodes on other machines, as in the paper, or a radio) every exchange costs a
round trip. :class:`GroundLink` puts a relay between the console and each node: one
UDP socket per node, in a process of its own, that holds every datagram for
``delay_s`` in either direction. The console adds the nodes as external endpoints at
the relay's ports; a node's console link latches onto the first client that talks to it, which is the relay.

The relay measures what it did (the hold time of every datagram, its CPU time) and
reports it on close, so the benchmark states the delay it actually had. It models
latency only: no loss, no bandwidth limit (the data-link server, a later issue, will
model the radio).
"""

from __future__ import annotations

import asyncio
import multiprocessing as mp
import statistics
import time


class _Hop(asyncio.DatagramProtocol):
    def __init__(self, loop, node: tuple[str, int], delay_s: float, holds: list[float]):
        self.loop, self.node, self.delay_s, self.holds = loop, node, delay_s, holds
        self.console: tuple[str, int] | None = None
        self.transport = None

    def connection_made(self, transport) -> None:
        self.transport = transport

    def datagram_received(self, data: bytes, addr) -> None:
        if addr == self.node:
            dest = self.console
        else:
            self.console = addr
            dest = self.node
        if dest is not None:
            self.loop.call_later(self.delay_s, self._deliver, data, dest, time.monotonic())

    def _deliver(self, data: bytes, dest, received: float) -> None:
        self.holds.append(time.monotonic() - received)
        self.transport.sendto(data, dest)

    def error_received(self, exc) -> None:
        pass


def _relay_main(conn, node_ports: list[int], delay_s: float) -> None:
    loop = asyncio.new_event_loop()
    holds: list[float] = []
    hops = [
        loop.run_until_complete(
            loop.create_datagram_endpoint(
                lambda p=p: _Hop(loop, ("127.0.0.1", p), delay_s, holds), local_addr=("127.0.0.1", 0)
            )
        )
        for p in node_ports
    ]
    conn.send([t.get_extra_info("sockname")[1] for t, _ in hops])
    loop.add_reader(conn.fileno(), loop.stop)  # the parent says stop (or is gone)
    t_cpu = time.process_time()
    loop.run_forever()
    recent = holds[-200_000:]
    conn.send(
        {
            "datagrams": len(holds),
            "hold_median_ms": round(1e3 * statistics.median(recent), 3) if recent else None,
            "hold_p90_ms": round(1e3 * statistics.quantiles(recent, n=10)[-1], 3) if len(recent) > 10 else None,
            "cpu_s": round(time.process_time() - t_cpu, 2),
        }
    )


class GroundLink:
    """A relay process with one port per node (see module docstring); ``ports[i]`` stands for ``node_ports[i]``."""

    def __init__(self, node_ports: list[int], delay_s: float):
        ctx = mp.get_context("spawn")
        self._conn, child = ctx.Pipe()
        self.process = ctx.Process(
            target=_relay_main, args=(child, list(node_ports), delay_s), daemon=True, name="ground-link"
        )
        self.process.start()
        child.close()
        self.ports: list[int] = self._conn.recv()
        self.report: dict = {}

    def close(self) -> dict:
        if self.process.is_alive():
            self._conn.send("stop")
            if self._conn.poll(10):
                self.report = self._conn.recv()
            self.process.join(timeout=5)
        return self.report
