"""Child processes of the simulation process, all started from one fork server.

The simulation process runs JSBSim, which holds the GIL; work that does not need the
simulation's objects runs in child processes of its own: the MAVLink telemetry
streamer (``imflysim.mavlink.streamer``), the console's ground-station service
(``imflysim.console.process``) and the cameras' renderer (``imflysim.camera.process``).
They start from a fork server that has their
modules imported already — a child starts in milliseconds, from a clean
single-threaded process, never from a fork of the threaded simulation.
"""

from __future__ import annotations

import multiprocessing as mp
import signal

PRELOAD = [
    "imflysim.mavlink.streamer",
    "imflysim.mavlink.endpoint",
    "imflysim.sim.snapshot",
    "imflysim.console.service",
    "imflysim.camera.process",
]


def context():
    """The fork-server context every child starts from (the preload only counts before
    the fork server's first start, so every child asks for the same list)."""
    ctx = mp.get_context("forkserver")
    ctx.set_forkserver_preload(PRELOAD)
    return ctx


def ignore_stop_signals() -> None:
    """In a child: ignore SIGINT and SIGTERM. A terminal's Ctrl-C, and a SIGTERM sent to the
    whole process group (``timeout``, systemd), reach every process of the group; the
    server then shuts its children down itself, in order. A child whose parent is gone
    sees its control channel close and exits."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
