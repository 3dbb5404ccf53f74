"""Waiting on a live API: a condition within a timeout, simulated time advancing."""

from __future__ import annotations

import time

TIMEOUT_S = 60.0


def wait_for(predicate, timeout_s: float = TIMEOUT_S, what: str = "condition"):
    """Poll ``predicate`` until it returns something truthy (generous timeout, no timing asserts)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(0.01)
    raise AssertionError(f"timed out waiting for {what}")


def sim(client) -> dict:
    """``GET /api/sim`` through a test client (200 asserted)."""
    r = client.get("/api/sim")
    assert r.status_code == 200
    return r.json()


def time_advances(client, after_s: float | None = None) -> float:
    t0 = sim(client)["time_s"] if after_s is None else after_s
    return wait_for(lambda: sim(client)["time_s"] > t0 and sim(client)["time_s"], what="sim time to advance")
