"""Mission files (QGC WPL 110, .plan), scenario missions, and the default scenario's missions."""

import json
import re
import textwrap

import pytest

from autopilot_helpers import node
from imflysim.autopilot.mission_files import MissionFileError, format_wpl, parse_plan, parse_wpl
from imflysim.errors import ScenarioError
from imflysim.sim.scenarios import load_scenario, validate_scenario
from imflysim.sim.simulation import Simulation
from scenario_factory import scenario_dict

WPL = textwrap.dedent("""\
    QGC WPL 110
    0\t1\t0\t16\t0\t0\t0\t0\t32.568\t116.785\t25\t1
    1\t0\t3\t22\t0\t0\t0\t0\t0\t0\t20\t1
    2\t0\t3\t16\t0\t5\t0\t0\t32.5685\t116.785\t20\t1
    3\t0\t3\t177\t2\t1\t0\t0\t0\t0\t0\t1
    4\t0\t3\t20\t0\t0\t0\t0\t0\t0\t0\t1
    """)


def test_wpl_parses_drops_home_and_renumbers_jumps():
    items = parse_wpl(WPL, "m.waypoints")
    assert [i.command for i in items] == [22, 16, 177, 20]
    assert [i.seq for i in items] == [0, 1, 2, 3]
    assert items[1].param2 == 5 and items[1].lat_deg == 32.5685
    assert items[2].param1 == 1  # file seq 2 → item 1
    assert parse_wpl(format_wpl(items, (32.568, 116.785, 25)), "x") == items


def test_wpl_errors_name_the_line():
    with pytest.raises(MissionFileError, match="line 1"):
        parse_wpl("hello\n", "m")
    with pytest.raises(MissionFileError, match="line 3.*12 fields"):
        parse_wpl(WPL.replace("1\t0\t3\t22\t0\t0\t0\t0\t0\t0\t20\t1", "1\t0\t3\t22"), "m")
    with pytest.raises(MissionFileError, match="line 4.*latitude 'x'"):
        parse_wpl(WPL.replace("32.5685", "x"), "m")
    with pytest.raises(MissionFileError, match="jump target"):
        parse_wpl(WPL.replace("177\t2\t1", "177\t9\t1"), "m")


def _plan(items):
    return json.dumps(
        {
            "fileType": "Plan",
            "version": 1,
            "groundStation": "QGroundControl",
            "mission": {"items": items, "plannedHomePosition": [32.568, 116.785, 25]},
        }
    )


def test_plan_parses_and_maps_do_jump_ids():
    items = [
        {
            "type": "SimpleItem",
            "command": 22,
            "frame": 3,
            "params": [0, 0, 0, None, 0, 0, 20],
            "doJumpId": 1,
            "autoContinue": True,
        },
        {
            "type": "SimpleItem",
            "command": 16,
            "frame": 3,
            "params": [0, 0, 0, None, 32.5685, 116.785, 20],
            "doJumpId": 2,
        },
        {"type": "SimpleItem", "command": 177, "frame": 2, "params": [2, 3, 0, 0, 0, 0, 0], "doJumpId": 3},
    ]
    out = parse_plan(_plan(items), "m.plan")
    assert [i.command for i in out] == [22, 16, 177] and out[2].param1 == 1 and out[2].param2 == 3


def test_plan_errors_name_the_item_and_field():
    with pytest.raises(MissionFileError, match=r"mission.items\[0\].complexItemType: survey is not supported"):
        parse_plan(_plan([{"type": "ComplexItem", "complexItemType": "survey"}]), "m")
    with pytest.raises(MissionFileError, match=r"mission.items\[0\].params\[4\]"):
        parse_plan(_plan([{"type": "SimpleItem", "command": 16, "params": [0, 0, 0, 0, "a", 1, 2]}]), "m")
    with pytest.raises(MissionFileError, match="doJumpId 9"):
        parse_plan(_plan([{"type": "SimpleItem", "command": 177, "params": [9, 1, 0, 0, 0, 0, 0]}]), "m")
    with pytest.raises(MissionFileError, match="line 1"):
        parse_plan("{oops", "m")


def _with_mission(mission, model="imfly_quad", altitude=30):
    return scenario_dict(
        groups=[
            {
                "name": "q",
                "model": model,
                "camp": "red",
                "altitude_m": altitude,
                "mission": mission,
                "estimator": "truth",
            }
        ]
    )


def test_scenario_missions_are_validated_with_clear_errors(tmp_path):
    with pytest.raises(ScenarioError, match="needs a position"):
        validate_scenario(_with_mission({"items": [{"command": "waypoint", "alt_m": 10}]}))
    with pytest.raises(ScenarioError, match="jump target 5"):
        validate_scenario(_with_mission({"items": [{"command": "takeoff", "alt_m": 10}, {"command": "jump", "to": 5}]}))
    with pytest.raises(ScenarioError, match="exactly one of items or file"):
        validate_scenario(_with_mission({"autostart": True}))
    with pytest.raises(ScenarioError, match="unknown field"):
        validate_scenario(_with_mission({"items": [{"command": "rtl"}], "speed": 3}))
    with pytest.raises(ScenarioError, match="MPC_XY_CRUISE.*maximum"):
        validate_scenario(_with_mission({"items": [{"command": "rtl"}], "params": {"MPC_XY_CRUISE": 50}}))
    with pytest.raises(ScenarioError, match="FW_AIRSPD_TRIM.*unknown"):
        validate_scenario(_with_mission({"items": [{"command": "rtl"}], "params": {"FW_AIRSPD_TRIM": 15}}))
    with pytest.raises(ScenarioError, match="cannot read file"):
        validate_scenario(_with_mission({"file": "missing.waypoints"}), base_dir=tmp_path)
    (tmp_path / "bad.waypoints").write_text("QGC WPL 110\n1 0 3 16 0 0 0\n")
    with pytest.raises(ScenarioError, match="line 2"):
        validate_scenario(_with_mission({"file": "bad.waypoints"}), base_dir=tmp_path)


def test_a_scenario_mission_file_is_flown_from_the_start(tmp_path):
    (tmp_path / "m.waypoints").write_text(WPL)
    import yaml

    (tmp_path / "s.yaml").write_text(yaml.safe_dump(_with_mission({"file": "m.waypoints"}, altitude=0)))
    sim = Simulation(load_scenario(tmp_path / "s.yaml"))
    h = node(sim, 0)
    assert h.status().armed and h.mode.value == "mission" and len(h.mission_items()) == 4
    while sim.time_s < 40:
        sim.step()
    assert h.status().mission_current >= 2
    assert sim.latest.node_autopilot(0)["mission_count"] == 4


@pytest.mark.slow
def test_default_scenario_flies_its_missions():
    from pathlib import Path

    from imflysim.autopilot.interface import MissionState

    sim = Simulation(load_scenario(Path(__file__).parents[1] / "scenarios" / "default.yaml"))
    while sim.time_s < 40:
        snap = sim.step()
    tab = snap.autopilot
    # the wing groups' leaders fly their missions, their followers hold their formation slots in Offboard
    # (the swarm layer, docs/swarm.md); the quadrotor groups fly their missions
    in_formation = {g.name for g in sim.scenario.groups if g.formation is not None}
    followers = {
        i
        for i, n in enumerate(snap.nodes)
        if n.group in in_formation and i != min(k for k, m in enumerate(snap.nodes) if m.group == n.group)
    }
    assert followers and all(tab.node(i)["armed"] for i in range(len(snap.nodes)))
    assert all(tab.node(i)["mode"] == ("offboard" if i in followers else "mission") for i in range(len(snap.nodes)))
    # the quadrotors have reached items of their patrols (a looping mission is never complete)
    assert all(
        node(sim, i).status().mission_state is MissionState.ACTIVE
        for i in range(len(snap.nodes))
        if snap.nodes[i].vehicle_type == "multicopter"
    )
    assert (snap.status == 0).all()


# -- PX4's feasibility checks (navigator FeasibilityChecker), on the vehicle the mission is for ----------------------
def _refusal(h, items) -> str:
    """Why the vehicle will not fly ``items`` ("" if it will): stored as PX4 stores it, but not started."""
    from imflysim.autopilot.interface import FlightMode, Result

    r = h.mission_upload(items)
    assert r.ok and len(h.mission_items()) == len(items)
    if not r.warning:
        return ""
    start = h.mission_start()
    assert start.result is Result.DENIED and start.reason == f"No valid mission available: {r.warning}"
    mode = h.set_mode(FlightMode.MISSION)
    assert mode.result is Result.DENIED and h.mode is not FlightMode.MISSION
    return r.warning


def test_the_first_waypoint_may_be_no_farther_from_home_than_mis_dist_1wp():
    from autopilot_helpers import node, one, wp

    h = node(one("imfly_quad"), 0)
    assert re.fullmatch(r"First waypoint too far away: 1(199|200)m, 900 max", _refusal(h, [wp(0, 1200, 0, 20)]))
    assert _refusal(h, [wp(0, 850, 0, 20), wp(1, 3000, 0, 20)]) == ""  # only the first one
    assert h.param_set("MIS_DIST_1WP", 0)[0]  # 0: no check (PX4)
    assert _refusal(h, [wp(0, 5000, 0, 20)]) == ""


def test_items_below_the_ground_are_refused_but_a_land_items_altitude_is_not_flown():
    from autopilot_helpers import ORIGIN, node, one, wp
    from imflysim.autopilot.interface import MissionItem

    h = node(one("imfly_quad"), 0)
    assert "item 1 (NAV_WAYPOINT) is below the ground (20.0 m AMSL, ground 25.0 m)" in _refusal(
        h, [wp(0, 10, 0, 10), wp(1, 20, 0, ORIGIN[2] - 5.0, frame=0)]
    )
    assert "below the ground" in _refusal(h, [wp(0, 10, 0, -3.0)])
    land_amsl_0 = MissionItem(1, 21, frame=0, lat_deg=wp(0, 20, 0, 0).lat_deg, lon_deg=wp(0, 20, 0, 0).lon_deg)
    assert _refusal(h, [wp(0, 10, 0, 10), land_amsl_0]) == ""


def test_takeoff_items_follow_px4s_rules():
    from autopilot_helpers import node, one, wp
    from imflysim.autopilot.interface import MissionItem

    h = node(one("imfly_quad"), 0)  # NAV_ACC_RAD 2 m (PX4's multicopter default)
    assert (
        _refusal(h, [MissionItem(0, 22, alt_m=2.5), wp(1, 10, 0, 10)])
        == "Takeoff altitude too low! 2.5 m, minimum 3.0 m"
    )
    assert _refusal(h, [MissionItem(0, 22, alt_m=3.5), wp(1, 10, 0, 10)]) == ""
    assert _refusal(h, [wp(0, 10, 0, 10), MissionItem(1, 22, alt_m=10)]) == "takeoff not first waypoint item"
    assert _refusal(h, [MissionItem(0, 178, frame=2, param2=3), MissionItem(1, 22, alt_m=10)]) == ""  # a DO item first


def test_a_mission_may_not_start_with_a_landing_on_the_ground_nor_for_a_fixed_wing():
    from autopilot_helpers import node, one
    from imflysim.autopilot.interface import MissionItem

    land_here = [MissionItem(0, 21)]
    assert _refusal(node(one("imfly_quad"), 0), land_here) == "starts with landing"
    assert _refusal(node(one("imfly_quad", altitude_m=30), 0), land_here) == ""  # in the air: land now
    assert _refusal(node(one("imfly_fw", altitude_m=60), 0), land_here) == "starts with landing"


def test_fixed_wing_landing_approaches_follow_px4s_rules():
    from autopilot_helpers import node, one, wp

    h = node(one("imfly_fw", altitude_m=60), 0)
    land = wp(1, 1500, 0, 0, command=21)
    assert _refusal(h, [wp(0, 500, 0, 60), land]) == ""  # 60 m over 1000 m: 3.4°, FW_LND_ANG 5°
    assert (
        _refusal(h, [wp(0, 500, 0, 100), wp(1, 800, 0, 0, command=21)])
        == "the landing glide slope is steeper than the vehicle setting of 5.0 degrees."
    )
    assert _refusal(h, [wp(0, 500, 0, 0), land]) == "the approach waypoint must be above the landing point."
    assert _refusal(h, [wp(0, 500, 0, 60, command=19, param1=10), land]).startswith(
        "unsupported landing approach entrance waypoint type"
    )


def test_mis_tko_land_req_requires_takeoff_and_landing_items():
    from autopilot_helpers import node, one, wp
    from imflysim.autopilot.interface import MissionItem

    h = node(one("imfly_quad"), 0)
    takeoff, path, land = MissionItem(0, 22, alt_m=10), [wp(1, 10, 0, 10)], wp(2, 20, 0, 0, command=21)
    assert h.param_set("MIS_TKO_LAND_REQ", 1)[0]
    assert _refusal(h, [wp(0, 10, 0, 10)]) == "Takeoff waypoint required."
    assert h.param_set("MIS_TKO_LAND_REQ", 3)[0]
    assert _refusal(h, [takeoff, *path]) == "Takeoff or Landing item missing."
    assert _refusal(h, [takeoff, *path, land]) == ""
    assert h.param_set("MIS_TKO_LAND_REQ", 4)[0]
    assert _refusal(h, [takeoff, *path]) == "Add Landing item or remove Takeoff."
    assert _refusal(h, [wp(0, 10, 0, 10)]) == ""  # neither


def test_a_scenario_mission_the_node_will_not_fly_is_an_error_when_the_simulation_is_built():
    mission = {"items": [{"command": "waypoint", "north_m": 2000, "east_m": 0, "alt_m": 20}]}
    refused = r"group 'q': mission refused: First waypoint too far away: (1999|2000)m, 900 max"
    with pytest.raises(ValueError, match=refused):
        Simulation(validate_scenario(_with_mission(mission, altitude=0)))
    mission["params"] = {"MIS_DIST_1WP": 0}  # the check off: flown
    assert node(Simulation(validate_scenario(_with_mission(mission, altitude=0))), 0).status().armed
