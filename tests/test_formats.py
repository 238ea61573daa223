"""QGroundControl .plan and QGC WPL 110: write, read back equal, load in pymavlink, refuse malformed files."""
from __future__ import annotations

import copy
import json
import math
from dataclasses import replace

import hostile
import pytest
from hypothesis import given
from hypothesis import strategies as st
from pymavlink import mavutil, mavwp
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from habc_mission import formats as F
from habc_mission import validate
from habc_mission.errors import InputError
from habc_mission.frames import local_to_e7
from habc_mission.link.items import RALLY, MissionItem
from habc_mission.mission.items import for_autopilot, plan_to_mission
from habc_mission.planning.exact import shortest_path
from habc_mission.planning.plan import Plan
from habc_mission.scenario import bundled_scenarios, load_scenario


@pytest.fixture(scope="module")
def paper():
    return load_scenario(bundled_scenarios()["paper"])


def _plan(paper, case_id: str) -> Plan:
    path = shortest_path(paper, paper.case(case_id), paper.margin_m)
    return Plan(scenario="paper", case=case_id, algorithm="exact", seed=None,
                waypoints=tuple(map(tuple, path)), length_m=0.0, min_clearance_m=0.0, feasible=True,
                runtime_s=0.0, convergence=(), margin_m=paper.margin_m, shortcut=True, unshortened_length_m=0.0)


@pytest.fixture(scope="module", params=[("ardupilot", "land"), ("px4", "land"), ("ardupilot", "rtl"),
                                        ("px4", "rtl")], ids=lambda p: "-".join(p))
def mission(request, paper):
    autopilot, end = request.param
    m = plan_to_mission(_plan(paper, "case3"), paper, autopilot=autopilot, end=end, fence=True)
    lat, lon = local_to_e7(-2.0, 7.0, paper.origin)
    rally = MissionItem(seq=0, frame=mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                        command=mavlink2.MAV_CMD_NAV_RALLY_POINT, x=lat, y=lon, z=5.0, mission_type=RALLY)
    return replace(m, rally_items=[rally])


def test_plan_file_round_trip(tmp_path, mission):
    path = F.write_plan(tmp_path / "mission.plan", mission)
    back = F.read_plan(path)
    assert back.items == mission.items
    assert back.fence_items == mission.fence_items and back.fence_items
    assert back.rally_items == mission.rally_items
    assert back.autopilot == mission.autopilot
    assert back.home == pytest.approx(mission.home)
    assert back.waypoint_seqs == mission.waypoint_seqs
    assert back.return_seqs == mission.return_seqs  # --end rtl: the way back is told from the way out
    assert back.cruise_speed_m_s == pytest.approx(mission.cruise_speed_m_s)


def test_plan_file_has_qgroundcontrols_structure(tmp_path, mission):
    doc = json.loads(F.write_plan(tmp_path / "m.plan", mission).read_text())
    assert doc["fileType"] == "Plan" and doc["version"] == 1 and doc["groundStation"]
    m = doc["mission"]
    assert m["version"] == 2 and m["vehicleType"] == 2
    assert m["firmwareType"] == {"ardupilot": 3, "px4": 12}[mission.autopilot]
    assert len(m["plannedHomePosition"]) == 3 and m["cruiseSpeed"] == m["hoverSpeed"] == mission.cruise_speed_m_s
    home_items = 1 if mission.autopilot == "ardupilot" else 0
    assert len(m["items"]) == len(mission.items) - home_items
    for n, item in enumerate(m["items"], start=1):
        assert item["type"] == "SimpleItem" and item["doJumpId"] == n and len(item["params"]) == 7
        assert isinstance(item["autoContinue"], bool)
        # 3 in files, 6 on the wire; commands without a position (DO_CHANGE_SPEED, RTL) in MAV_FRAME_MISSION
        positional = item["command"] not in (mavlink2.MAV_CMD_DO_CHANGE_SPEED, mavlink2.MAV_CMD_NAV_RETURN_TO_LAUNCH)
        assert item["frame"] == (mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT if positional else mavlink2.MAV_FRAME_MISSION)
    waypoints = [i for i in m["items"] if i["command"] == mavlink2.MAV_CMD_NAV_WAYPOINT]
    assert all(i["AltitudeMode"] == 1 and i["AMSLAltAboveTerrain"] is None and i["Altitude"] == 2.0
               for i in waypoints)
    fence = doc["geoFence"]
    assert fence["version"] == 2
    assert [p["inclusion"] for p in fence["polygons"]] == [True, False, False, False]
    assert len(fence["circles"]) == 1 and fence["circles"][0]["inclusion"] is False
    assert fence["circles"][0]["circle"]["radius"] > 1.2
    assert doc["rallyPoints"]["version"] == 2 and len(doc["rallyPoints"]["points"]) == 1


def test_waypoints_file_round_trip_in_the_ardupilot_layout(tmp_path, mission):
    path = F.write_waypoints(tmp_path / "mission.waypoints", mission)
    lines = path.read_text().splitlines()
    assert lines[0] == "QGC WPL 110"
    assert all(len(line.split("\t")) == 12 for line in lines[1:])
    back = F.read_waypoints(path)
    expected = for_autopilot(mission, "ardupilot")
    assert back.items == expected.items
    assert back.waypoint_seqs == expected.waypoint_seqs and back.return_seqs == expected.return_seqs
    assert for_autopilot(back, mission.autopilot).items == mission.items


def test_waypoints_file_loads_in_pymavlink_mavwp(tmp_path, mission):
    # habc_mission.link sets MAVLINK20=1 on import; mavwp then builds MAVLink 2 items, which needs
    # mavutil's dialect module to be the v2.0 one (as link.connection sets it too).
    mavutil.set_dialect("ardupilotmega")
    path = F.write_waypoints(tmp_path / "mission.waypoints", mission)
    loader = mavwp.MAVWPLoader()
    expected = for_autopilot(mission, "ardupilot").items
    assert loader.load(str(path)) == len(expected)
    for item in expected:
        w = loader.wp(item.seq)
        assert (w.seq, w.current, F.frame_to_int(w.frame), w.command, w.autocontinue) == \
               (item.seq, item.current, item.frame, item.command, item.autocontinue)
        assert (w.param1, w.param2, w.param3, w.param4, w.z) == \
               pytest.approx((item.param1, item.param2, item.param3, item.param4, item.z))
        assert (round(w.x * 1e7), round(w.y * 1e7)) == (item.x, item.y)


def test_read_mission_file_tells_the_formats_apart(tmp_path, mission):
    plan_path, wpl_path = F.write_mission_files(tmp_path / "out", mission)
    assert plan_path.name == "mission.plan" and wpl_path.name == "mission.waypoints"
    assert F.read_mission_file(plan_path).items == mission.items
    assert F.read_mission_file(wpl_path).items == for_autopilot(mission, "ardupilot").items
    other = tmp_path / "notes.txt"
    other.write_text("hello\n")
    with pytest.raises(InputError, match="notes.txt"):
        F.read_mission_file(other)


def test_frames_map_between_files_and_the_wire():
    for wire, file in ((6, 3), (5, 0), (11, 10), (2, 2)):
        assert F.frame_to_float(wire) == file and F.frame_to_int(file) == wire


GOOD_LINE = "1\t0\t3\t16\t0.0\t0.2\t0.0\t0.0\t-35.3632159\t149.1652300\t2.0\t1"


@pytest.mark.parametrize("text, where", [
    ("QGC WPL 100\n" + GOOD_LINE, ":1: expected the header"),
    ("", ":1: expected the header"),
    ("QGC WPL 110\n0\t1\t0\t16\t0\t0\t0\t0\t-35.36\t149.16\t584\t1\n1\t0\t3\t16\t0\t0\t0\t-35.36\t149.16\t2\t1",
     ":3: expected 12 tab-separated fields, got 11"),
    ("QGC WPL 110\n0\t1\t0\tsixteen\t0\t0\t0\t0\t-35.36\t149.16\t584\t1", ":2: field command must be an integer"),
    ("QGC WPL 110\n0\t1\t0\t16\t0\tx\t0\t0\t-35.36\t149.16\t584\t1", ":2: field param2 must be a number"),
    ("QGC WPL 110\n0\t1\t0\t16\t0\t0\t0\t0\t-95.36\t149.16\t584\t1", ":2: field lat/x: latitude must be a finite number in -90..90"),
    ("QGC WPL 110\n" + GOOD_LINE, ":2: seq 1 out of order"),
    ("QGC WPL 110\n", ": no mission items"),
])
def test_malformed_waypoints_files_are_one_line_input_errors(tmp_path, text, where):
    path = tmp_path / "bad.waypoints"
    path.write_text(text)
    with pytest.raises(InputError) as error:
        F.read_waypoints(path)
    message = str(error.value)
    assert message.startswith(str(path)) and where in message and "\n" not in message


def _doc(tmp_path, mission):
    return json.loads(F.write_plan(tmp_path / "good.plan", mission).read_text())


@pytest.mark.parametrize("breakage, where", [
    (lambda d: d.update(fileType="Mission"), "fileType"),
    (lambda d: d.pop("mission"), "mission: missing"),
    (lambda d: d["mission"]["items"][0].update(type="Waypoint"), "mission.items[0].type"),
    (lambda d: d["mission"]["items"][0].update(type="ComplexItem"), "mission.items[0].complexItemType: missing"),
    (lambda d: d["mission"]["items"][1]["params"].pop(), "mission.items[1].params"),
    (lambda d: d["mission"]["items"][1].update(command="16"), "mission.items[1].command"),
    (lambda d: d["mission"].update(plannedHomePosition=[1, 2]), "mission.plannedHomePosition"),
    (lambda d: d["geoFence"]["polygons"][1]["polygon"].pop(0) and d["geoFence"]["polygons"][1].update(polygon=[[1, 2]]),
     "geoFence.polygons[1].polygon"),
    (lambda d: d["geoFence"]["circles"][0]["circle"].update(radius=-1), "geoFence.circles[0].circle.radius"),
    (lambda d: d["rallyPoints"]["points"][0].__setitem__(0, 123.0), "rallyPoints.points[0]"),
])
def test_malformed_plan_files_name_the_field(tmp_path, mission, breakage, where):
    doc = _doc(tmp_path, mission)
    breakage(doc)
    path = tmp_path / "bad.plan"
    path.write_text(json.dumps(doc))
    with pytest.raises(InputError) as error:
        F.read_plan(path)
    assert str(error.value).startswith(str(path)) and where in str(error.value)


def test_plan_file_with_broken_json_names_the_line(tmp_path):
    path = tmp_path / "broken.plan"
    path.write_text('{\n  "fileType": "Plan",\n  "version": 1,,\n}\n')
    with pytest.raises(InputError, match=r"broken\.plan:3: invalid JSON"):
        F.read_plan(path)


def test_missing_file_is_an_input_error(tmp_path):
    with pytest.raises(InputError, match="cannot read"):
        F.read_mission_file(tmp_path / "nope.plan")


# ------------------------------------------------------------------ hostile files (issue 12)

@pytest.fixture(scope="module")
def plan_document(paper):
    m = plan_to_mission(_plan(paper, "case3"), paper, autopilot="ardupilot", end="rtl", fence=True)
    return F.mission_to_plan_json(m)


def _paths(node, path=()):
    if isinstance(node, dict):
        for key, value in node.items():
            yield from _paths(value, path + (key,))
    elif isinstance(node, list):
        yield path
        for i, value in enumerate(node):
            yield from _paths(value, path + (i,))
    else:
        yield path


def _accepted_is_sound(mission) -> None:
    """What a reader accepts fits MAVLink: validated, packs, positions finite (no NaN became 0)."""
    mav = mavlink2.MAVLink(None)
    for items in (mission.items, mission.fence_items, mission.rally_items):
        validate.mission_items(items)
        for it in items:
            mav.mission_item_int_encode(1, 1, it.seq, it.frame, it.command, it.current, it.autocontinue, it.param1,
                                        it.param2, it.param3, it.param4, it.x, it.y, it.z, it.mission_type).pack(mav)


@hostile.SURFACE
@given(data=st.data())
def test_hostile_plan_values_are_refused_with_the_field_or_sound(plan_document, data):
    document = copy.deepcopy(plan_document)
    paths = [p for p in _paths(document) if p]
    for _ in range(data.draw(st.integers(1, 3))):
        path = data.draw(st.sampled_from(paths))
        target = document
        try:
            for key in path[:-1]:
                target = target[key]
            target[path[-1]] = data.draw(hostile.values)
        except (KeyError, IndexError, TypeError):
            pass
    try:
        mission = F.plan_text_to_mission(json.dumps(document), "mission.plan")
    except InputError as error:
        message = str(error)
        assert message.startswith("mission.plan") and "\n" not in message
        return
    _accepted_is_sound(mission)


def test_null_latitude_is_refused_with_its_field(plan_document):
    # The example: QGroundControl writes NaN as null; it used to become latitude 0 on the vehicle.
    document = copy.deepcopy(plan_document)
    document["mission"]["items"][3]["params"][4] = None
    with pytest.raises(InputError) as error:
        F.plan_text_to_mission(json.dumps(document), "mission.plan")
    assert str(error.value) == ("mission.plan: mission.items[3].params[4]: null latitude/x of NAV_WAYPOINT: "
                                "a position cannot be missing")


def test_null_yaw_stays_nan_as_mavlink_allows(plan_document):
    document = copy.deepcopy(plan_document)
    waypoint = next(i for i, it in enumerate(document["mission"]["items"]) if it["command"] == 16)
    document["mission"]["items"][waypoint]["params"][3] = None
    mission = F.plan_text_to_mission(json.dumps(document), "mission.plan")
    assert math.isnan(mission.items[waypoint + 1].param4)  # + 1: the home item at seq 0


@pytest.fixture(scope="module")
def waypoints_text(paper):
    return F.mission_to_waypoints_text(plan_to_mission(_plan(paper, "case3"), paper, autopilot="ardupilot"))


@hostile.SURFACE
@given(data=st.data())
def test_hostile_waypoints_lines_are_refused_with_the_line_or_sound(waypoints_text, data):
    lines = waypoints_text.splitlines()
    for _ in range(data.draw(st.integers(1, 3))):
        row = data.draw(st.integers(1, len(lines) - 1))
        fields = lines[row].split("\t")
        fields[data.draw(st.integers(0, len(fields) - 1))] = data.draw(hostile.option_text)
        lines[row] = "\t".join(fields)
    try:
        items = F.waypoint_items_from_text("\n".join(lines) + "\n", "mission.waypoints")
    except InputError as error:
        assert str(error).startswith("mission.waypoints:") and "\n" not in str(error)
        return
    _accepted_is_sound(F.waypoint_items_to_mission(items))


# Documents valid for the reader but for the one value under test (a PX4 plan: no home item).
_PLAN = ('{"fileType": "Plan", "version": 1, "mission": {"version": 2, "firmwareType": 12, "vehicleType": 2, '
         '"cruiseSpeed": 5, "hoverSpeed": 5, "plannedHomePosition": %s, "items": [%s]}}')
_WAYPOINT = ('{"type": "SimpleItem", "autoContinue": true, "command": %d, "doJumpId": 1, "frame": 3, '
             '"params": [0, 0, 0, null, -35.36, 149.16, 10]}')


def test_the_hostile_plan_documents_are_otherwise_valid():
    mission = F.plan_text_to_mission(_PLAN % ("[-35.36, 149.16, 584]", ", ".join([_WAYPOINT % 16] * 65_535)),
                                     "big.plan")
    assert len(mission.items) == 65_535 and mission.home == pytest.approx((-35.36, 149.16, 584))


@pytest.mark.parametrize("text, expected", [
    ("[" * 100_000 + "]" * 100_000, "nested too deeply"),
    (_PLAN % ("[-35.36, 149.16, 584]", ", ".join([_WAYPOINT % 16] * 65_536)), "65536 items, at most 65535"),
    (_PLAN % ("[-35.36, 149.16, 584]", _WAYPOINT % 70_000),
     "mission.items[0].command: command must be an integer in 0..65535, got 70000"),
    (_PLAN % ("[-35.36, 149.16, 1e9]", _WAYPOINT % 16),
     "plannedHomePosition[2]: altitude must be a finite number in -1000..10000, got 1000000000.0"),
])
def test_enormous_and_out_of_range_plans_are_one_line(text, expected):
    with pytest.raises(InputError) as error:
        F.plan_text_to_mission(text, "big.plan")
    assert expected in str(error.value) and "\n" not in str(error.value)
