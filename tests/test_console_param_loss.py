"""The console's PARAM_SET under loss: resent until the node's PARAM_VALUE echo, as QGroundControl does.

A PARAM_SET lost on the way leaves the node's value as it was; the console's read-back then
sees the old value. That is not a refusal (a node that refuses echoes the value it kept): the
console sets the parameter again, a bounded number of times, and says ``no_answer`` only after
them. On cue with the relay of ``faulty_link.py`` (a stub node, deterministic), and over the real
ground link of a scenario with a jammer that loses a few per cent of the datagrams.
"""

from __future__ import annotations

import pytest

from console_stub import real_swarm
from faulty_link import TO_NODE, console_through_relay
from imflysim.console import ConsoleService, NodeSpec
from imflysim.console.params import SET_ROUNDS
from scenario_factory import make_scenario


def _param_set(name: str):
    """A ``when`` for :meth:`FaultyLink.drop`: the datagram carries a PARAM_SET of ``name``."""

    def when(msgs) -> bool:
        return any(m.get_type() == "PARAM_SET" and m.param_id.rstrip("\x00") == name for m in msgs)

    return when


@pytest.fixture
def linked():
    """One stub node, the console reaching it through a faulty link: (console, relay, autopilot)."""
    with console_through_relay() as parts:
        yield parts


def test_a_param_set_lost_on_every_try_of_a_round_is_sent_again_not_called_refused(linked):
    """Every PARAM_SET of MPC_XY_VEL_MAX in the first round (1 + retries sends) is lost. Before: the read-back
    found the old value and the console said "refused (node kept 12)"."""
    console, relay, autopilot = linked
    retries = 2
    relay.drop(TO_NODE, retries + 1, _param_set("MPC_XY_VEL_MAX"))
    res = console.push_params(["n0"], {"MPC_XY_VEL_MAX": 9.0, "MPC_XY_CRUISE": 4.0}, timeout_s=0.2, retries=retries)
    outcome = {p.name: p for p in res.results[0].params}
    assert relay.dropped[TO_NODE] == retries + 1
    assert outcome["MPC_XY_VEL_MAX"].status == "ok", outcome
    assert outcome["MPC_XY_CRUISE"].status == "ok"
    assert autopilot.params["MPC_XY_VEL_MAX"] == 9.0


def test_a_param_set_that_never_arrives_is_no_answer_after_the_bounded_tries(linked):
    console, relay, autopilot = linked
    retries = 1
    before = autopilot.params["MPC_XY_VEL_MAX"]
    relay.drop(TO_NODE, 1000, _param_set("MPC_XY_VEL_MAX"))
    res = console.push_params(["n0"], {"MPC_XY_VEL_MAX": 9.0}, timeout_s=0.2, retries=retries)
    out = res.results[0].params[0]
    tries = SET_ROUNDS * (retries + 1)
    assert out.status == "no_answer", out
    assert out.message == f"no echo to {tries} PARAM_SETs; the node still has {before:g}"
    assert relay.dropped[TO_NODE] == tries  # bounded: no more sends than that
    assert autopilot.params["MPC_XY_VEL_MAX"] == before


def test_a_refusal_is_still_a_refusal(linked):
    console, _, _ = linked
    res = console.push_params(["n0"], {"MPC_XY_VEL_MAX": 1e6}, timeout_s=0.2, retries=1)
    assert res.results[0].params[0].status == "refused"


JAM_DB = 26.5
"""The jammer's noise rise about the station: a few per cent of the datagrams lost (1–2 % of 40 bytes, more of the
longer ones: the model's figures) between the station and a quadrotor on the ground 100 m away (log-distance,
n = 2)."""
NAMES = ("MPC_XY_VEL_MAX", "MPC_Z_VEL_MAX_UP", "MPC_XY_CRUISE", "NAV_ACC_RAD", "COM_OF_LOSS_T", "RTL_RETURN_ALT")


def test_pushes_over_a_lossy_ground_link_are_never_reported_refused():
    scenario = make_scenario(
        groups=[
            {
                "name": "q",
                "count": 1,
                "model": "imfly_quad",
                "camp": "red",
                "altitude_m": 0,
                "estimator": "truth",
                "layout": {"type": "line", "spacing_m": 10, "center": {"north_m": 100}},
            }
        ],
        datalink={
            "ground_link": {
                "radio": {"preset": "wifi_mesh_2g4"},
                "propagation": {"model": "log_distance", "exponent": 2.0},
            },
            "ground_stations": [{"name": "gcs", "position": {"north_m": 0, "east_m": 0}}],
            "jammers": [
                {"name": "noise", "position": {"north_m": 0, "east_m": 0}, "radius_m": 3000, "noise_rise_db": JAM_DB}
            ],
        },
    )
    runner, service, offset = real_swarm(scenario)
    console = ConsoleService(port_offset=offset)
    try:
        console.sync_nodes([NodeSpec("q", 0, "red", "q")])
        assert console.wait_connected(timeout_s=15) == []
        statuses = []
        last_ok: dict[str, float] = {}
        for k in range(12):
            values = {n: 5.0 + 0.5 * (k % 3) for n in NAMES}
            result = console.push_params(["q"], values).results[0]
            for p in result.params:
                statuses.append(p.status)
                assert p.status in ("ok", "no_answer"), (k, p)  # the node refuses none of these values
                if p.status == "ok":
                    last_ok[p.name] = values[p.name]
        rows = {(r["src"], r["dst"]): r for r in service.ground_link_rows()}
        lost = sum(r["dropped"].get("jamming", 0) for r in rows.values())
        assert lost > 0, ("the link lost nothing: the test tests nothing", rows)
        assert statuses.count("ok") >= 0.8 * len(statuses)
        read = console.read_params(["q"], list(last_ok)).results[0]
        for name, value in last_ok.items():
            if name in read.values:
                assert read.values[name].value == value, name
    finally:
        console.close()
        service.close()
        runner.close()
