"""Child processes of the simulation process, all started from one fork server.

The simulation process runs JSBSim, which holds the GIL; work that does not need the
simulation's objects runs in child processes of its own: the MAVLink telemetry
streamer (``imflysim.mavlink.streamer``) and the console's ground-station service
(``imflysim.console.process``). They start from a fork server that has their
modules imported already — a child starts in milliseconds, from a clean
single-threaded process, never from a fork of the threaded simulation.
"""

from __future__ import annotations

import multiprocessing as mp

PRELOAD = ["imflysim.mavlink.streamer", "imflysim.mavlink.endpoint", "imflysim.sim.snapshot",
           "imflysim.console.service"]


def context():
    """The fork-server context every child starts from (the preload only counts before
    the fork server's first start, so every child asks for the same list)."""
    ctx = mp.get_context("forkserver")
    ctx.set_forkserver_preload(PRELOAD)
    return ctx
