"""Console file formats: our own and real third-party files (tests/data/README.md) of each format round trip;
what is not flown is said in ``ignored``; invalid files are refused with line and field."""

from __future__ import annotations

import copy
import json
import math
from pathlib import Path

import pytest

from imflysim.console import mission_files, param_files
from imflysim.errors import FileFormatError

DATA = Path(__file__).parent / "data"
OURS = DATA / "console"
HOME = (47.397742, 8.545594, 488.0)


def _read(name: str) -> str:
    return (OURS / name).read_text()


def _real(path: str) -> str:
    return (DATA / path).read_text()


def _num(v: float):
    return "nan" if math.isnan(v) else round(v, 6)


def _key(items):
    return [
        (
            it.command,
            it.frame,
            round(it.lat_deg * 1e7),
            round(it.lon_deg * 1e7),
            _num(it.alt_m),
            _num(it.param1),
            _num(it.param2),
            _num(it.param3),
            _num(it.param4),
            it.autocontinue,
        )
        for it in items
    ]


def _refused(fmt: str, text: str) -> tuple[str, str]:
    with pytest.raises(FileFormatError) as err:
        mission_files.parse(fmt, text)
    (problem,) = err.value.problems
    return problem


@pytest.mark.parametrize(
    "name, fmt, count", [("square.waypoints", "wpl", 6), ("survey.plan", "plan", 5), ("route.csv", "csv", 6)]
)
def test_mission_files_round_trip(name, fmt, count):
    items, _ = mission_files.parse(fmt, _read(name))
    assert len(items) == count
    again, ignored = mission_files.parse(fmt, mission_files.write(fmt, items, HOME))
    assert _key(again) == _key(items)
    assert ignored == []  # our own .plan carries no fence or rally


REAL_MISSIONS = [
    ("mavsdk/qgroundcontrol_sample.plan", "plan", 6),
    ("mavsdk/qgroundcontrol_sample_with_survey.plan", "plan", 13),
    ("mavsdk/qgroundcontrol_sample_with_digicam_control.plan", "plan", 1),
    ("mavsdk/mission_planner_sample.txt", "wpl", 3),
    ("px4/MC_mission_box.plan", "plan", 6),
    ("qgroundcontrol/SectionTest.plan", "plan", 5),
    ("mavproxy/cmac-foamy-mission-ccw.txt", "wpl", 11),
    ("ardupilot/CMAC-copter-circuit.txt", "wpl", 6),
]


@pytest.mark.parametrize("path, fmt, count", REAL_MISSIONS)
def test_real_mission_files_round_trip_with_their_home(path, fmt, count):
    items, _ = mission_files.parse(fmt, _real(path), path)
    assert len(items) == count
    got = mission_files.read(fmt, _real(path), path)
    home = got.home or HOME
    for out in ("wpl", "plan"):
        again = mission_files.read(out, mission_files.write(out, got.items, home))
        assert _key(again.items) == _key(got.items), out
        assert again.home[:2] == pytest.approx(home[:2], abs=1e-8) and again.home[2] == pytest.approx(home[2], abs=1e-3)


def test_null_and_nan_params_stay_nan_and_an_unused_position_is_not_refused():
    items, _ = mission_files.parse("plan", _real("mavsdk/qgroundcontrol_sample.plan"))
    waypoint = items[1]
    assert waypoint.command == 16 and math.isnan(waypoint.param4)  # QGC's null yaw: "keep heading", not north
    assert waypoint.alt_m == 50 and waypoint.lat_deg == pytest.approx(47.39777106)
    survey, _ = mission_files.parse("plan", _real("mavsdk/qgroundcontrol_sample_with_survey.plan"))
    camera_mode = survey[0]  # SET_CAMERA_MODE with null p3..p7: no position to fly to
    assert camera_mode.command == 530 and math.isnan(camera_mode.param3) and math.isnan(camera_mode.alt_m)
    assert camera_mode.lat_deg == 0 and camera_mode.lon_deg == 0
    wpl, _ = mission_files.parse("wpl", _read("square.waypoints"))
    assert math.isnan(wpl[0].param4)  # "nan" in a WPL file stays NaN too
    assert math.isnan(mission_files.parse("wpl", mission_files.write("wpl", wpl, HOME))[0][0].param4)


@pytest.mark.parametrize("index, field", [(6, "altitude"), (5, "longitude"), (4, "latitude")])
def test_a_null_position_of_a_waypoint_is_refused_never_zero(index, field):
    plan = json.loads(_real("mavsdk/qgroundcontrol_sample.plan"))
    plan["mission"]["items"][3]["params"][index] = None  # QGC: "could not compute" (a terrain altitude without data)
    where, message = _refused("plan", json.dumps(plan))
    assert where == f"mission.items[3].params[{index}]"
    assert f"{field} is null" in message and "NAV_WAYPOINT (16)" in message


def test_a_nan_altitude_in_a_wpl_waypoint_is_refused():
    text = _read("square.waypoints").replace("47.398500\t8.546200\t30.000000", "47.398500\t8.546200\tnan")
    where, message = _refused("wpl", text)
    assert where == "line 4, field altitude" and "altitude is nan" in message


def test_qgc_older_item_form_coordinate_and_four_params_is_read_as_qgc_converts_it():
    plan = json.loads(_real("qgroundcontrol/SectionTest.plan"))
    items, ignored = mission_files.parse("plan", _real("qgroundcontrol/SectionTest.plan"))
    for item, raw in zip(items, plan["mission"]["items"], strict=True):
        params = raw["params"] + raw["coordinate"]  # QGC's _convertJsonV2ToV3: p1..p4, then lat, lon, alt
        assert item.command == raw["command"] and item.frame == raw["frame"]
        assert [item.param1, item.param2, item.param3] == params[:3]
        assert math.isnan(item.param4) if params[3] is None else item.param4 == params[3]
        if item.command != 205:  # the mount control has no position: its 0, 0, 2 is not flown
            assert (item.lat_deg, item.lon_deg, item.alt_m) == tuple(params[4:])
    assert any("DO_MOUNT_CONTROL (205) at item 3" in s for s in ignored)
    assert mission_files.read("plan", _real("qgroundcontrol/SectionTest.plan")).home == (
        47.633389756176875,
        -122.09076300000001,
        20,
    )
    bad = copy.deepcopy(plan)
    bad["mission"]["items"][1]["params"].append(0)
    where, message = _refused("plan", json.dumps(bad))
    assert where == "mission.items[1].params" and "4 numbers" in message


def test_a_pre_plan_mission_file_is_read_and_judged_like_any_mission():
    where, message = _refused("plan", _real("qgroundcontrol/OldFileFormat.mission"))
    assert message == "item 0 (NAV_TAKEOFF): unsupported frame 2"  # read whole; its takeoff's frame is refused


def test_a_wpl_seq_0_that_is_not_a_waypoint_is_said_in_ignored_and_read_as_home():
    items, ignored = mission_files.parse("wpl", _real("mavsdk/mission_planner_sample.txt"))
    assert [it.command for it in items] == [16, 16, 20]
    (note,) = ignored
    assert note.startswith("line 2 (seq 0, NAV_TAKEOFF (22)) is read as the planned home position")
    assert mission_files.read("wpl", _real("mavsdk/mission_planner_sample.txt")).home == (47.3978101, 8.5455380, 15)


@pytest.mark.parametrize(
    "path, fmt, said",
    [
        ("mavsdk/qgroundcontrol_sample.plan", "plan", "IMAGE_START_CAPTURE (2000) at item 2"),
        ("mavsdk/qgroundcontrol_sample_with_digicam_control.plan", "plan", "DO_DIGICAM_CONTROL (203) at item 0"),
        ("mavproxy/cmac-foamy-mission-ccw.txt", "wpl", "DO_LAND_START (189) at item 6"),
        ("mavsdk/qgroundcontrol_sample_with_survey.plan", "plan", "DO_SET_CAM_TRIGG_DIST (206) at items 2, 4"),
    ],
)
def test_items_the_nodes_step_over_are_listed_in_ignored(path, fmt, said):
    ignored = mission_files.parse(fmt, _real(path))[1]
    assert any(s.startswith(said) and "step over" in s for s in ignored), ignored


def test_a_survey_is_flown_as_its_saved_items_and_scans_without_items_are_refused():
    plan = json.loads(_real("mavsdk/qgroundcontrol_sample_with_survey.plan"))
    saved = plan["mission"]["items"][1]["TransectStyleComplexItem"]["Items"]
    items, ignored = mission_files.parse("plan", _real("mavsdk/qgroundcontrol_sample_with_survey.plan"))
    assert [it.command for it in items[1:]] == [it["command"] for it in saved]
    assert [(it.lat_deg, it.alt_m) for it in items[1:] if it.command == 16] == [
        (it["params"][4], it["params"][6]) for it in saved if it["command"] == 16
    ]
    assert any(s.startswith("mission.items[1] (survey): flown as the 12 items") for s in ignored)
    where, message = _refused("plan", _real("mavsdk/qgroundcontrol_sample_with_survey_missing_items.plan"))
    assert where == "mission.items[1].TransectStyleComplexItem.Items" and "no saved items" in message
    where, message = _refused("plan", _real("mavsdk/qgroundcontrol_sample_with_structured_scan.plan"))
    assert where == "mission.items[1].complexItemType" and message.startswith("StructureScan is not supported")


def test_a_command_the_nodes_cannot_fly_is_refused_by_name():
    assert _refused("plan", _real("px4/FW_mission_1.plan")) == ("", "item 3 (command 31): unsupported command 31")


def test_export_writes_the_real_home_and_refuses_to_invent_one():
    items, _ = mission_files.parse("plan", _real("px4/MC_mission_box.plan"))
    for fmt in ("wpl", "plan"):
        with pytest.raises(FileFormatError) as err:  # never 0, 0, 0 or the first waypoint at 0 m
            mission_files.write(fmt, items)
        assert err.value.problems[0][0] == "home"
    got = mission_files.read("plan", _real("px4/MC_mission_box.plan"))
    assert got.home == (47.397742, 8.545594, 488)
    wpl = mission_files.write("wpl", got.items, got.home).splitlines()
    assert wpl[1].split("\t")[8:11] == ["47.39774200", "8.54559400", "488.000"]
    plan = json.loads(mission_files.write("plan", got.items, got.home))
    assert plan["mission"]["plannedHomePosition"] == [47.397742, 8.545594, 488]
    assert mission_files.write("csv", got.items, None).count("\n") == 6  # CSV has no home


def test_formats_convert_into_each_other():
    items, _ = mission_files.parse("wpl", _read("square.waypoints"))
    for fmt in ("plan", "wpl"):
        assert _key(mission_files.parse(fmt, mission_files.write(fmt, items, HOME))[0]) == _key(items)
    csv_text = mission_files.write("csv", items)
    assert csv_text.startswith("# skipped (not waypoints): 0:22 5:20")  # takeoff and RTL cannot be said in CSV
    waypoints = mission_files.parse("csv", csv_text)[0]
    assert [it.command for it in waypoints] == [16, 178, 16, 16]
    assert waypoints[1].param2 == 8.0


def test_wpl_reads_qgc_file():
    items, _ = mission_files.parse("wpl", _read("square.waypoints"))
    assert items[0].command == 22 and items[0].param1 == 15.0 and items[0].alt_m == 20.0  # home (seq 0) is not flown
    assert items[1].lat_deg == pytest.approx(47.3985) and items[1].lon_deg == pytest.approx(8.5462)


def test_plan_reports_geofence_and_rally_as_ignored_and_maps_jumps():
    items, ignored = mission_files.parse("plan", _read("survey.plan"))
    assert any("geoFence (1 polygons" in s for s in ignored) and any("rallyPoints (2 points)" in s for s in ignored)
    jump = items[3]
    assert jump.command == 177 and jump.param1 == 1.0  # doJumpId 2 → item index 1
    written = mission_files.write_plan(items, HOME)
    assert '"doJumpId": 2' in written and mission_files.parse("plan", written)[0][3].param1 == 1.0


def test_csv_header_optional_and_speed_items():
    items = mission_files.parse("csv", "47.1,8.1,30\n47.2,8.2,40\n")[0]
    assert [it.command for it in items] == [16, 16] and items[1].alt_m == 40
    items = mission_files.parse("csv", _read("route.csv"))[0]
    assert [(it.command, it.param2) for it in items if it.command == 178] == [(178, 5.0), (178, 8.0)]


@pytest.mark.parametrize(
    "fmt, text, where, words",
    [
        (
            "wpl",
            "QGC WPL 110\n0\t1\t0\t16\t0\t0\t0\t0\t47\t8\t400\t1\n1\t0\t3\t16\t0\t0\t0\t0\t47.1\tabc\t30\t1\n",
            "line 3",
            "longitude 'abc' is not a number",
        ),
        ("wpl", "QGC WPL 100\n", "line 1", "unsupported WPL version"),
        ("wpl", "QGC WPL 110\n1\t0\t3\t16\t0\t0\t47.1\t8.1\t30\t1\n", "line 2", "expected 12 fields"),
        ("wpl", "QGC WPL 110\nnan\t0\t3\t16\t0\t0\t0\t0\t47.1\t8.1\t30\t1\n", "line 2", "seq must be an integer"),
        (
            "plan",
            '{"fileType": "Plan", "mission": {"items": [{"command": 16, "params": [0, 0, 0, 0, 47, "x", 30]}]}}',
            "mission.items[0].params[5]",
            "is not a number",
        ),
        (
            "plan",
            '{"fileType": "Plan", "mission": {"items": [{"command": 177, "params": [null, 1, 0, 0, 0, 0, 0]}]}}',
            "mission.items[0].params[0]",
            "DO_JUMP target doJumpId nan does not exist",
        ),
        ("plan", '{"fileType": "Plan",\n "mission": ', "line 2, column 13", "JSON syntax error"),
        ("csv", "lat,lon,alt\n47.1,8.1,30\n47.2,east,30\n", "line 3, field lon", "'east' is not a number"),
        ("csv", "lat,lon,alt\n47.1,8.1,30\n95,8.1,30\n", "line 3, field lat", "outside -90..90"),
        ("csv", "latitude,height\n", "line 1", "unknown column 'height'"),
    ],
)
def test_invalid_mission_files_say_line_and_field(fmt, text, where, words):
    got_where, message = _refused(fmt, text)
    assert got_where == where and words in message


# -- parameters ------------------------------------------------------------------------------
def test_qgc_params_file_round_trips():
    values, types = param_files.parse("params", _read("quad.params"))
    assert values == {
        "MIS_TAKEOFF_ALT": 2.5,
        "MPC_XY_CRUISE": 8.0,
        "MPC_LAND_SPEED": 0.7,
        "NAV_ACC_RAD": 3.0,
        "COM_DISARM_LAND": 2.0,
    }
    assert set(types.values()) == {9}
    text = param_files.write(
        "params",
        {n: (v, types[n]) for n, v in values.items()} | {"COM_RC_IN_MODE": (1, 6)},
        system_id=3,
        component_id=1,
    )
    again, again_types = param_files.parse("params", text)
    assert again == values | {"COM_RC_IN_MODE": 1.0} and again_types == types | {"COM_RC_IN_MODE": 6}
    assert "3\t1\tCOM_RC_IN_MODE\t1\t6" in text and "3\t1\tMPC_XY_CRUISE\t8.0\t9" in text


def test_a_real_px4_export_keeps_every_type_through_write_and_read():
    text = _real("px4/SITL_RC_MANUAL_SYSID_BASELINE.params")
    values, types = param_files.parse("params", text)
    rows = [line.split("\t") for line in text.splitlines() if line and not line.startswith("#")]
    assert len(values) == len(rows) == 710
    assert types == {r[2]: int(r[4]) for r in rows}
    whole_floats = [n for n, t in types.items() if t == 9 and values[n] == int(values[n])]
    assert len(whole_floats) == 365  # e.g. ASPD_FS_INTEG 5.0, REAL32: not an INT32 because it is whole
    written = param_files.write("params", {n: (values[n], types[n]) for n in values})
    again, again_types = param_files.parse("params", written)
    assert again == values and again_types == types


def test_every_integer_type_code_stays_as_written():
    text = (
        "1\t1\tSR0_PARAMS\t10\t1\n1\t1\tACRO_TRAINER\t2\t2\n1\t1\tBATT_CAPACITY\t3300\t3\n"
        "1\t1\tANGLE_MAX\t4500\t4\n1\t1\tLOG_BITMASK\t176126\t5\n1\t1\tSYS_AUTOSTART\t1030\t6\n"
        "1\t1\tWPNAV_SPEED\t500\t9\n"
    )
    values, types = param_files.parse("params", text)
    assert types == {
        "SR0_PARAMS": 1,
        "ACRO_TRAINER": 2,
        "BATT_CAPACITY": 3,
        "ANGLE_MAX": 4,
        "LOG_BITMASK": 5,
        "SYS_AUTOSTART": 6,
        "WPNAV_SPEED": 9,
    }
    written = param_files.write("params", {n: (values[n], types[n]) for n in values})
    assert param_files.parse("params", written) == (values, types)
    assert "\tSR0_PARAMS\t10\t1\n" in written and "\tBATT_CAPACITY\t3300\t3\n" in written


@pytest.mark.parametrize(
    "path, count, some",
    [
        (
            "ardupilot/copter.parm",
            78,
            {"EK2_ENABLE": 1, "FRAME_TYPE": 0, "FLTMODE6": 0, "RC1_MAX": 2000, "MOT_THST_EXPO": 0.5},
        ),
        ("ardupilot/Holybro-S500.param", 33, {"ATC_ACCEL_P_MAX": 70000, "ATC_ANG_YAW_P": 7.2, "MOT_THST_HOVER": 0.25}),
    ],
)
def test_ardupilot_parameter_files_are_read(path, count, some):
    values, types = param_files.parse("parm", _real(path), path)
    assert len(values) == count and types == {}
    assert {n: values[n] for n in some} == some
    assert param_files.parse("parm", param_files.write("parm", {n: (v, 9) for n, v in values.items()}))[0] == values


def test_ardupilot_lines_in_a_params_file_and_mavproxy_comments_and_hex():
    values, types = param_files.parse("params", "ACRO_BAL_PITCH,1.0\nACRO_EXPO,0.30000001192092896\nANGLE_MAX,4500\n")
    assert values == {"ACRO_BAL_PITCH": 1.0, "ACRO_EXPO": 0.30000001192092896, "ANGLE_MAX": 4500} and types == {}
    values, _ = param_files.parse("parm", "# MAVProxy\nSERIAL1_BAUD\t57  # telemetry\nLOG_BITMASK   0x10\n\n")
    assert values == {"SERIAL1_BAUD": 57, "LOG_BITMASK": 16}


@pytest.mark.parametrize("fmt", ["txt", "yaml"])
def test_plain_and_yaml_sets_round_trip(fmt):
    values, _ = param_files.parse(fmt, _read(f"tuning.{fmt}"))
    assert values == {"MPC_XY_CRUISE": 7.5, "NAV_ACC_RAD": 4.0, "MPC_TKO_SPEED": 2.0}
    text = param_files.write(fmt, {n: (v, 9) for n, v in values.items()})
    assert param_files.parse(fmt, text)[0] == values


@pytest.mark.parametrize(
    "fmt, text, where, words",
    [
        ("params", "1\t1\tMPC_XY_CRUISE\tfast\t9\n", "line 1, field value", "'fast' is not a number"),
        ("params", "# c\n1\t1\tMPC_XY_CRUISE\t5\n", "line 2", "expected 5 tab-separated fields"),
        ("params", "1\t1\tCOM_RC_IN_MODE\t1.5\t6\n", "line 1, field value", "not whole, but the type is INT32"),
        ("params", "1\t1\tSR0_PARAMS\t300\t1\n", "line 1, field value", "outside UINT8's range 0..255"),
        ("params", "1\t1\tX\t1\t42\n", "line 1, field type", "42 is not a MAV_PARAM_TYPE"),
        ("params", "1\t1\tX\t1\t10\n", "line 1, field type", "1 UINT8, 2 INT8"),
        ("parm", "FRAME_CLASS 1\nFRAME_TYPE\n", "line 2", "expected NAME VALUE or NAME,VALUE"),
        ("parm", "FRAME_CLASS 1 2\n", "line 1", "expected NAME VALUE or NAME,VALUE"),
        ("parm", "FRAME_CLASS,1\nFRAME_CLASS,2\n", "line 2, field name", "appears twice"),
        ("parm", "FRAME_CLASS,one\n", "line 1, field value", "'one' is not a number"),
        ("txt", "MPC_XY_CRUISE=7\nNAV ACC=3\n", "line 2, field name", "is not a parameter name"),
        ("txt", "MPC_XY_CRUISE 7\n", "line 1", "expected NAME=value"),
        ("yaml", "MPC_XY_CRUISE: 7\nNAV_ACC_RAD: far\n", "line 2, field value", "'far' is not a number"),
        ("yaml", "MPC_XY_CRUISE: [7\n", "line 2, column 1", "YAML syntax error"),
        ("yaml", "- 1\n- 2\n", "line 1", "expected a mapping"),
        ("txt", "# only a comment\n", "", "no parameters"),
    ],
)
def test_invalid_param_files_say_line_and_field(fmt, text, where, words):
    with pytest.raises(FileFormatError) as err:
        param_files.parse(fmt, text)
    ((got_where, message),) = err.value.problems
    assert got_where == where and words in message
