"""The onboard inbox as columns: a shard's deliveries reach the runners' algorithms without one object each.

The data link hands each shard a columnar ``Deliveries`` table per boundary; the shard splits it among
its runners with one sort (``Deliveries.by_receiver``) and each runner keeps its share as tables, so an
algorithm's ``obs.messages`` is a ``ReceivedMessages``: it reads as the tuple of ``Delivery`` it was
(length, order, indexing, equality) and makes an object only for what is read; ``obs.messages_from``
makes them for some senders only (the formation follower listens to its leader among a hundred members).
The flight is the same, bit for bit, as with a ``Delivery`` per reception.
"""

from __future__ import annotations

import hashlib
import pickle

import numpy as np
import pytest

from imflysim.autopilot.interface import FlightMode
from imflysim.datalink.messages import Deliveries, Delivery, ReceivedMessages
from imflysim.sim.scenarios import validate_scenario
from imflysim.sim.simulation import Simulation
from imflysim.swarm import OnboardContext, OwnState, VehicleKind
from imflysim.swarm.algorithm import load_algorithm, validate_config
from imflysim.swarm.observation import Observation
from imflysim.swarm.runner import INBOX_LIMIT, OnboardRunner

NODES = tuple(f"n-{k}" for k in range(1, 9))
OWN = OwnState(0.0, (0.0, 0.0, -30.0), (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0), mode=FlightMode.OFFBOARD)


def runner(name: str, config=None) -> OnboardRunner:
    """A runner of ``swarm_algorithms.<name>`` for node n-1 at 10 Hz (a generous CPU budget)."""
    cls = load_algorithm(f"swarm_algorithms:{name}")
    ctx = OnboardContext("n-1", "g", "red", VehicleKind.MULTIROTOR, NODES, 10.0, 7, validate_config(cls, config))
    return OnboardRunner(cls, ctx, timeout_s=1.0)


def table(rows: int, seed: int = 0, first_s: float = 0.0) -> Deliveries:
    """``rows`` deliveries among :data:`NODES` (receivers in no order), each with its own payload."""
    rng = np.random.default_rng(seed)
    sender = rng.integers(0, len(NODES), rows)
    receiver = rng.integers(0, len(NODES), rows)
    send = first_s + np.sort(rng.uniform(0, 0.1, rows))
    payloads = tuple(f"{seed}:{k}".encode() for k in range(rows))
    return Deliveries(
        NODES,
        sender,
        receiver,
        np.arange(rows),
        send,
        send + 0.002,
        rng.uniform(-90, -40, rows),
        rng.uniform(0, 30, rows),
        payloads,
    )


def test_by_receiver_gives_each_receiver_its_rows_in_order_as_for_receiver_does():
    d = table(300, seed=1)
    split = d.by_receiver()
    assert [i for i, _ in split] == sorted(set(d.receiver.tolist()))
    assert sum(len(rows) for _, rows in split) == len(d)
    for index, rows in split:
        assert list(rows) == list(d.for_receiver(index))


def test_received_messages_read_as_the_tuple_of_deliveries_they_were():
    parts = [table(40, seed=2), table(0, seed=3), table(25, seed=4, first_s=0.1)]
    as_tuple = tuple(d for p in parts for d in p)
    got = ReceivedMessages(parts)
    assert len(got) == len(as_tuple) == 65
    assert got == as_tuple and as_tuple == got and list(got) == list(as_tuple)
    assert got[0] == as_tuple[0] and got[-1] == as_tuple[-1] and got[41] == as_tuple[41]
    assert got[10:50:7] == as_tuple[10:50:7]
    with pytest.raises(IndexError):
        got[65]
    assert all(isinstance(d, Delivery) for d in got)
    assert list(got.columns) == list(as_tuple)  # the array form holds the same rows
    assert got.columns.payloads[got.columns.payload[50]] == as_tuple[50].payload
    wanted = {"n-2", "n-5"}
    assert got.from_senders(wanted) == tuple(d for d in as_tuple if d.sender in wanted)
    assert pickle.loads(pickle.dumps(got)) == as_tuple
    obs = Observation(0.0, "n-1", OWN, got)
    assert obs.messages_from(wanted) == Observation(0.0, "n-1", OWN, as_tuple).messages_from(wanted)


def test_an_algorithm_that_reads_one_sender_makes_objects_for_that_sender_only(monkeypatch):
    made = []
    original = Deliveries.__getitem__

    def counting(self, i):
        made.append(i)
        return original(self, i)

    monkeypatch.setattr(Deliveries, "__getitem__", counting)
    r = runner("Echo", {"greeting": "hi"})
    inbox = table(400, seed=5)
    for _, rows in inbox.by_receiver():
        r.deliver(rows)  # all of them to this runner: 400 deliveries from 8 senders
    seen = []
    monkeypatch.setattr(r.instance, "step", lambda obs: seen.append(obs.messages_from({"n-3"})))
    made.clear()
    r.step(0.0, OWN)
    objects_made = len(made)
    expected = [d for d in sorted(inbox, key=lambda d: d.receiver) if d.sender == "n-3"]
    assert list(seen[0]) == expected and 0 < len(expected) < 100
    assert objects_made == len(expected)  # not one object per reception (400)


def test_the_inbox_keeps_the_newest_deliveries_and_counts_the_others_whatever_their_form():
    for columnar in (True, False):
        r = runner("Echo", {"greeting": "hi"})
        parts = [table(INBOX_LIMIT // 2, seed=s, first_s=0.1 * s) for s in range(3)]  # 1.5 × the limit
        for p in parts:
            r.deliver(p if columnar else list(p))
        everything = [d for p in parts for d in p]
        seen: list = []
        r.instance.step = seen.append  # type: ignore[method-assign]  # keeps the observation
        r.step(0.0, OWN)
        seen[:] = [obs.messages for obs in seen]
        assert isinstance(seen[0], ReceivedMessages) is columnar
        assert list(seen[0]) == everything[-INBOX_LIMIT:]
        assert r.stats().inbox_dropped == len(everything) - INBOX_LIMIT


def _formation(nodes: int = 10) -> dict:
    """Two diamonds of followers on the radio model (per-camp Wi-Fi), the leaders on a box mission, truth."""
    groups = []
    for g in range(2):
        east = 60.0 * g
        groups.append(
            {
                "name": f"g{g}",
                "count": nodes // 2,
                "model": "imfly_quad",
                "camp": "red",
                "altitude_m": 20 + 5 * g,
                "estimator": "truth",
                "layout": {"type": "diamond", "spacing_m": 8, "center": {"north_m": 0, "east_m": east}},
                "formation": {"shape": "diamond", "spacing_m": 8},
                "mission": {
                    "formation": False,
                    "items": [
                        {"command": "waypoint", "north_m": 60, "east_m": east, "alt_m": 20 + 5 * g},
                        {"command": "waypoint", "north_m": 60, "east_m": east + 40, "alt_m": 20 + 5 * g},
                    ],
                },
            }
        )
    return {
        "name": "inbox-columns",
        "seed": 16,
        "origin": {"lat_deg": 32.568, "lon_deg": 116.785, "alt_m": 25.0},
        "physics": {"rate_hz": 120, "snapshot_hz": 30},
        "camps": [{"name": "red", "color": "#e03c31"}],
        "groups": groups,
        "datalink": {},
    }


def _fly(seconds: float) -> tuple[str, int, dict]:
    sim = Simulation(validate_scenario(_formation(), "<test>"))
    digest = hashlib.sha256()
    try:
        while sim.time_s < seconds - 1e-9:
            digest.update(sim.step().states.tobytes())
        received = int(sim.datalink.router.messages_received.sum())
        rms = {g: sim.swarm.formations[g].metrics.summary(0.0).rms_m for g in sim.swarm.formations}
    finally:
        sim.close()
    return digest.hexdigest(), received, rms


def test_a_formation_flies_the_same_bit_for_bit_with_a_delivery_object_per_reception(monkeypatch):
    columns = _fly(3.0)
    deliver = OnboardRunner.deliver
    monkeypatch.setattr(OnboardRunner, "deliver", lambda self, d: deliver(self, list(d)))  # the objects' path
    objects = _fly(3.0)
    assert columns[1] > 500  # the beacons flowed (5 members × 4 others × 10 Hz × 3 s, less the first period)
    assert columns == objects


@pytest.mark.slow
def test_with_worker_hosts_the_data_link_routes_while_the_workers_fly_and_the_flight_is_the_same(monkeypatch):
    from imflysim.sim.datalink import SimulationLink

    in_process = _fly(2.0)
    route = SimulationLink.route
    during_steps: list[bool] = []
    sims: list[Simulation] = []

    def watched(self, *args, **kwargs):
        # routed with every worker's step begun and not yet answered: off the barrier's path
        during_steps.append(all(h._pending is not None for h in sims[0].hosts))
        return route(self, *args, **kwargs)

    monkeypatch.setattr(SimulationLink, "route", watched)
    sim = Simulation(validate_scenario(_formation(), "<test>"), workers=2)
    sims.append(sim)
    digest = hashlib.sha256()
    try:
        assert sim.inbox_follows and [h.kind for h in sim.hosts] == ["worker", "worker"]
        while sim.time_s < 2.0 - 1e-9:
            digest.update(sim.step().states.tobytes())
        rms = {g: sim.swarm.formations[g].metrics.summary(0.0).rms_m for g in sim.swarm.formations}
    finally:
        sim.close()
    assert len(during_steps) == 59 and all(during_steps)  # every boundary but the last (routed at the next step)
    assert (digest.hexdigest(), rms) == (in_process[0], in_process[2])


def test_a_sample_carries_the_statistics_of_the_runners_that_stepped_and_the_coordinator_keeps_every_latest():
    sim = Simulation(validate_scenario(_formation(), "<test>"))
    try:
        carried = []
        for _ in range(6):  # 30 snapshots/s, the runners at 10 Hz: they step at every third boundary
            sim.step()
            carried.append(len(sim._samples[0].onboard))
        assert carried == [10, 0, 0, 10, 0, 0]
        runners = sim.shards[0].onboard.runners
        by_index = {sim.shards[0].onboard.node_index[row]: r.stats() for row, r in runners.items()}
        assert sim.swarm.onboard_state == by_index and len(by_index) == 10
    finally:
        sim.close()
