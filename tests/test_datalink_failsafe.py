"""PX4's data-link-loss failsafe (``NAV_DLL_ACT`` after ``COM_DL_LOSS_T``), through the shard boundary.

The autopilot counts from the latest ground-station HEARTBEAT its MAVLink endpoint hands it
(``GcsHeartbeat``); PX4's defaults (``commander_params.yaml``): COM_DL_LOSS_T 10 s, NAV_DLL_ACT 0
(disabled). A vehicle that never heard a ground station takes no action (PX4 reports a loss
only after a first heartbeat). The end-to-end case (a node flown out of ground range) is
tests/test_ground_link_mavlink.py's.
"""

from __future__ import annotations

from autopilot_helpers import fly, node, one
from imflysim.autopilot.commands import GcsHeartbeat
from imflysim.autopilot.interface import FlightMode


def _texts(flight) -> list[str]:
    return [e.text for e in flight.events if e.kind == "statustext"]


def _hovering():
    sim = one("imfly_quad", altitude_m=25)
    h = node(sim, 0)
    assert h.set_mode(FlightMode.HOLD).ok
    return sim, h


def test_px4_defaults():
    _, h = _hovering()
    assert h.param_get("COM_DL_LOSS_T").value == 10 and h.param_get("NAV_DLL_ACT").value == 0
    assert h.param_get("NAV_DLL_ACT").type == "int32"


def test_no_heartbeat_for_com_dl_loss_t_takes_nav_dll_act_and_a_heartbeat_regains_it():
    sim, h = _hovering()
    assert h.param_set("NAV_DLL_ACT", 2)[0] and h.param_set("COM_DL_LOSS_T", 5)[0]
    sim.command(0, GcsHeartbeat())
    heard_at = sim.time_s
    f = fly(sim, heard_at + 4.5)
    assert h.mode is FlightMode.HOLD and "Connection to ground station lost" not in _texts(f)
    f = fly(sim, heard_at + 6.0)
    assert "Connection to ground station lost" in _texts(f)
    assert h.mode is FlightMode.RTL
    sim.command(0, GcsHeartbeat())  # applied at once: its events are in that boundary's snapshot
    assert "Data link regained" in [e.event.text for e in sim.latest.events]
    assert h.mode is FlightMode.RTL  # PX4 does not go back by itself: the operator takes over


def test_heartbeats_keep_the_link_and_nothing_happens_before_the_first():
    sim, h = _hovering()
    assert h.param_set("NAV_DLL_ACT", 3)[0] and h.param_set("COM_DL_LOSS_T", 5)[0]
    f = fly(sim, 12.0)  # never heard a ground station: no loss
    assert h.mode is FlightMode.HOLD and not any("ground station" in t for t in _texts(f))
    texts = []
    for _ in range(12):
        sim.command(0, GcsHeartbeat())
        texts += _texts(fly(sim, sim.time_s + 1.0))
    assert h.mode is FlightMode.HOLD and not any("ground station" in t for t in texts)
    f = fly(sim, sim.time_s + 5.5)
    assert h.mode is FlightMode.LAND and "Connection to ground station lost" in _texts(f)


def test_disabled_by_default_it_only_warns():
    sim, h = _hovering()
    assert h.param_set("COM_DL_LOSS_T", 5)[0]
    sim.command(0, GcsHeartbeat())
    f = fly(sim, sim.time_s + 6.0)
    assert "Connection to ground station lost" in _texts(f) and h.mode is FlightMode.HOLD
