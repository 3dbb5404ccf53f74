"""How the autopilot statuses reach the telemetry streamer: as rows of the snapshot's status table, built into an
``AutopilotStatus`` in the streamer when its telemetry reads one (``mavlink/streamer.py``), not built and pickled
per node in the simulation's process."""

from __future__ import annotations

import time

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mav

from conftest import TINY_YAML
from imflysim.autopilot.status import COLUMNS, AutopilotTable
from imflysim.mavlink import MavlinkService
from imflysim.mavlink.streamer import STATUS_REFRESH_S, STATUS_ROWS_PER_MESSAGE, status_rows
from imflysim.mavlink.testing import FakeAutopilot, FakeShard
from imflysim.sim.scenarios import parse_scenario
from imflysim.sim.simulation import Simulation
from mavlink_client import Client, free_offset


@pytest.fixture(scope="module")
def sim():
    simulation = Simulation(parse_scenario(TINY_YAML, "tiny"))
    yield simulation
    simulation.close()


def test_status_rows_give_every_node_the_status_of_the_whole_table(sim):
    """Rows cut from a table (a double's, whose derived columns are given) build the same statuses as the table."""
    fakes = [FakeAutopilot(n.vehicle_type) for n in sim.nodes]
    fakes[1].arm()
    table = FakeShard(sim, fakes).latest.autopilot
    # the same rows, their derived columns derived this time (as in a shard's table)
    table = AutopilotTable(**{name: getattr(table, name) for name in COLUMNS}, infeasible_reasons={2: "too far"})
    for full in (FakeShard(sim, fakes).latest.autopilot, table):
        for lo, hi in ((0, 3), (1, 3), (2, 3), (0, 1)):
            part = status_rows(full, lo, hi)
            assert len(part.mode) == hi - lo
            for i in range(lo, hi):
                assert part.status(i - lo, 12.5) == full.status(i, 12.5), (lo, hi, i)
                assert part.not_ready_reason(i - lo) == full.not_ready_reason(i)
    assert status_rows(table, 1, 3).infeasible_reasons == {1: "too far"}


def test_the_service_builds_no_status_for_the_streamer(sim, monkeypatch):
    """Before, every status refresh (each node twice a second) built each node's AutopilotStatus in the I/O thread
    and pickled it; now the rows go and the streamer builds them: the simulation's process builds none while
    nobody asks it anything, and the telemetry still says what the status says."""
    fakes = [FakeAutopilot(n.vehicle_type) for n in sim.nodes]
    built: list[int] = []
    original = AutopilotTable.status

    def counting(self, index, time_s):
        built.append(index)
        return original(self, index, time_s)

    monkeypatch.setattr(AutopilotTable, "status", counting)
    svc = MavlinkService(FakeShard(sim, fakes), port_offset=free_offset()).start()
    c = Client(svc.ports(1).gcs_local, target=2)
    try:
        c.send(mav.MAVLink_heartbeat_message(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3))
        assert c.wait("HEARTBEAT", timeout=20.0) is not None  # (a loaded machine starts a streamer slowly)
        built.clear()
        time.sleep(3 * STATUS_REFRESH_S)  # every node's status refreshed (twice at least)
        assert built == []
        fakes[1].arm()  # the next snapshot's table says armed: its row goes at once
        hb = c.wait("HEARTBEAT", timeout=20.0, cond=lambda m: m.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED)
        assert hb is not None and hb.get_srcSystem() == 2
    finally:
        c.close()
        svc.close()


def test_many_nodes_statuses_travel_in_messages_of_bounded_rows():
    from imflysim.mavlink.streamer import StreamerClient

    posted: list[tuple] = []
    client = StreamerClient.__new__(StreamerClient)  # only its chunking: no process
    client._post = lambda message, fds=None: posted.append(message)  # type: ignore[method-assign]
    n = 3 * STATUS_ROWS_PER_MESSAGE + 5
    table = AutopilotTable.empty(n)
    indices = [0, 1, 7] + list(range(STATUS_ROWS_PER_MESSAGE, n, 3))
    client.statuses(table, 1.0, indices)
    sent = [i for message in posted for i in message[4]]
    assert sent == indices
    for kind, rows, lo, time_s, part in posted:
        assert kind == "status_rows" and time_s == 1.0
        assert len(rows.mode) <= STATUS_ROWS_PER_MESSAGE and lo == part[0] and part[-1] - lo < len(rows.mode)
        assert np.all(rows.mode == -1)
