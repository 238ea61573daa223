"""QGroundControl .plan: both SimpleItem forms, null params, DO_JUMP, complex items, fences and
rally points of both versions, byte-stable write-back, and one-line errors for bad files."""
from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from habc_mission import formats as F
from habc_mission.errors import InputError
from habc_mission.mission.items import for_autopilot
from habc_mission.missionfiles import qgc_plan as Q
from habc_mission.missionfiles.qtjson import dumps_qt

CORPUS = Path(__file__).parents[1] / "data" / "missions"
PLANS = sorted(p.name for p in CORPUS.glob("*.plan")) + ["old_format.mission"]
C = mavlink2


def _commands(mission) -> list[int]:
    return [it.command for it in mission.items]


def test_the_corpus_has_every_format_and_version():
    assert {"section_test.plan", "simple_null_params_jump.plan", "px4_jump.plan", "survey_triggers.plan",
            "survey_no_triggers.plan", "survey_hover_capture.plan", "corridor_scan.plan", "structure_scan.plan", "fence_rally_v1.plan",
            "fence_rally_v2.plan"} <= set(PLANS)


@pytest.mark.parametrize("name", PLANS)
def test_corpus_files_write_back_byte_for_byte(tmp_path, name):
    source = CORPUS / name
    out = F.write_plan(tmp_path / name, F.read_plan(source))
    assert out.read_bytes() == source.read_bytes()


@pytest.mark.parametrize("name", PLANS)
def test_a_changed_mission_is_written_as_simple_items_and_reads_back_equal(tmp_path, name):
    mission = F.read_plan(CORPUS / name)
    other = "px4" if mission.autopilot == "ardupilot" else "ardupilot"
    changed = for_autopilot(mission, other)  # the items change: the source document no longer applies
    back = F.read_plan(F.write_plan(tmp_path / name, changed))
    assert all(i["type"] == "SimpleItem" for i in json.loads((tmp_path / name).read_text())["mission"]["items"])
    assert Q._same_items(back.items, changed.items)
    assert Q._same_items(back.fence_items, changed.fence_items)
    assert Q._same_items(back.rally_items, changed.rally_items)


def test_section_test_form_coordinate_and_four_params():
    m = F.read_plan(CORPUS / "section_test.plan")
    assert m.autopilot == "px4" and len(m.items) == 5
    assert _commands(m) == [C.MAV_CMD_NAV_TAKEOFF, C.MAV_CMD_NAV_WAYPOINT, C.MAV_CMD_NAV_WAYPOINT,
                            C.MAV_CMD_DO_MOUNT_CONTROL, C.MAV_CMD_NAV_WAYPOINT]
    assert math.isnan(m.items[1].param4) and m.items[1].z == 20.0  # null yaw; altitude from the coordinate
    assert (m.items[1].x, m.items[1].y) == (-353628000, 1491656000)
    mount = m.items[3]
    assert mount.frame == C.MAV_FRAME_MISSION and (mount.x, mount.y, mount.z) == (0, 0, 2.0)
    assert not m.fence_items and not m.rally_items


def test_null_params_become_nan_and_do_jump_targets_become_seqs():
    m = F.read_plan(CORPUS / "simple_null_params_jump.plan")
    assert m.autopilot == "ardupilot" and m.items[0].seq == 0 and m.items[0].current == 1  # the home
    jump = next(it for it in m.items if it.command == C.MAV_CMD_DO_JUMP)
    target = m.items[int(jump.param1)]
    assert target.command == C.MAV_CMD_NAV_WAYPOINT and target.seq == 3 and jump.param2 == 2
    assert math.isnan(target.param4)


def test_px4_do_jump_target_loses_the_home():
    m = F.read_plan(CORPUS / "px4_jump.plan")
    jump = next(it for it in m.items if it.command == C.MAV_CMD_DO_JUMP)
    assert m.items[0].command == C.MAV_CMD_NAV_TAKEOFF  # no home item on PX4
    assert jump.param1 == 1 and m.items[1].command == C.MAV_CMD_NAV_WAYPOINT  # doJumpId 2 is seq 1


@pytest.mark.parametrize("name, expanded, triggers", [("survey_triggers.plan", 16, 8),
                                                      ("survey_no_triggers.plan", 8, 0),
                                                      ("survey_hover_capture.plan", 20, 0),
                                                      ("corridor_scan.plan", 8, 2),
                                                      ("structure_scan.plan", 18, 4)])
def test_complex_items_expand_in_order_with_their_camera_triggers(name, expanded, triggers):
    m = F.read_plan(CORPUS / name)
    home = 1 if m.autopilot == "ardupilot" else 0
    assert len(m.items) == home + 1 + expanded + 1  # takeoff, the complex item, RTL
    assert m.items[home].command == C.MAV_CMD_NAV_TAKEOFF
    assert m.items[-1].command == C.MAV_CMD_NAV_RETURN_TO_LAUNCH
    assert _commands(m).count(C.MAV_CMD_DO_SET_CAM_TRIGG_DIST) == triggers
    assert [it.seq for it in m.items] == list(range(len(m.items)))
    assert Q.item_sources(m)[home + 1].endswith(json.loads((CORPUS / name).read_text())["mission"]["items"][1]
                                                ["complexItemType"])


def test_hover_and_capture_takes_a_photo_at_each_hold():
    m = F.read_plan(CORPUS / "survey_hover_capture.plan")
    survey = m.items[2:-1]
    assert [it.command for it in survey] == [C.MAV_CMD_NAV_WAYPOINT, C.MAV_CMD_IMAGE_START_CAPTURE] * 10
    assert all(it.param1 == 1 for it in survey[::2])  # the hold


def test_survey_items_are_the_files_items():
    doc = json.loads((CORPUS / "survey_triggers.plan").read_text())
    generated = doc["mission"]["items"][1]["TransectStyleComplexItem"]["Items"]
    m = F.read_plan(CORPUS / "survey_triggers.plan")
    for raw, item in zip(generated, m.items[2:]):
        assert item.command == raw["command"] and F.frame_to_float(item.frame) == raw["frame"]
        if raw["frame"] == 3:
            assert (item.x, item.y, item.z) == (round(raw["params"][4] * 1e7), round(raw["params"][5] * 1e7),
                                                raw["params"][6])


def test_fence_and_rally_version_1():
    m = F.read_plan(CORPUS / "fence_rally_v1.plan")
    commands = [it.command for it in m.fence_items]
    assert commands == [C.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION] * 4 + [C.MAV_CMD_NAV_FENCE_RETURN_POINT]
    assert all(it.param1 == 4 for it in m.fence_items[:4])
    assert [it.seq for it in m.fence_items] == [0, 1, 2, 3, 4]
    assert [it.command for it in m.rally_items] == [C.MAV_CMD_NAV_RALLY_POINT] * 2
    assert [it.z for it in m.rally_items] == [20.0, 25.0]


def test_fence_and_rally_version_2():
    m = F.read_plan(CORPUS / "fence_rally_v2.plan")
    assert [it.command for it in m.fence_items] == (
        [C.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION] * 4 + [C.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION] * 3
        + [C.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, C.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION,
           C.MAV_CMD_NAV_FENCE_RETURN_POINT])
    assert [it.param1 for it in m.fence_items[:7]] == [4.0] * 4 + [3.0] * 3
    assert [it.param1 for it in m.fence_items[7:9]] == [80.0, 4.5]
    assert m.fence_items[-1].z == 15.0 and len(m.rally_items) == 1


def test_planned_for_warnings_name_the_firmware_and_vehicle_type():
    m = F.read_plan(CORPUS / "simple_null_params_jump.plan")
    assert Q.planned_for_warnings(m, "ardupilot") == []
    assert "ArduPilot firmware (firmwareType 3)" in Q.planned_for_warnings(m, "px4")[0]
    plane = replace(m, source_plan={**m.source_plan, "mission": {**m.source_plan["mission"], "vehicleType": 1}})
    assert any("FIXED_WING" in w for w in Q.planned_for_warnings(plane, "ardupilot"))


def _broken(tmp_path, name: str, change) -> Path:
    doc = json.loads((CORPUS / name).read_text())
    change(doc)
    path = tmp_path / f"bad{Path(name).suffix}"
    path.write_text(dumps_qt(doc))
    return path


def _items(d):
    return d["mission"]["items"]


BAD = [
    ("survey_triggers.plan", lambda d: _items(d)[1]["TransectStyleComplexItem"].pop("Items"),
     "mission.items[1].TransectStyleComplexItem.Items: missing"),
    ("survey_triggers.plan", lambda d: _items(d)[1].pop("TransectStyleComplexItem"),
     "mission.items[1].TransectStyleComplexItem: missing: this survey (version 5) stores no generated items"),
    ("survey_triggers.plan", lambda d: _items(d)[1]["TransectStyleComplexItem"].update(Items=[]),
     "mission.items[1].TransectStyleComplexItem.Items: empty"),
    ("survey_triggers.plan", lambda d: _items(d)[1].update(complexItemType="fwLandingPattern"),
     "mission.items[1].complexItemType: unknown 'fwLandingPattern'"),
    ("fence_rally_v2.plan", lambda d: d["geoFence"]["polygons"][1]["polygon"].pop(),
     "geoFence.polygons[1].polygon: a polygon needs at least 3 vertices, got 2"),
    ("fence_rally_v1.plan", lambda d: d["geoFence"].update(polygon=d["geoFence"]["polygon"][:2]),
     "geoFence.polygon: a polygon needs at least 3 vertices, got 2"),
    ("fence_rally_v2.plan", lambda d: d["geoFence"]["circles"][0]["circle"].update(radius=0),
     "geoFence.circles[0].circle.radius: must be positive"),
    ("fence_rally_v2.plan", lambda d: d["geoFence"].update(version=3), "geoFence.version: expected one of (1, 2)"),
    ("fence_rally_v2.plan", lambda d: d["geoFence"]["polygons"][0].pop("inclusion"),
     "geoFence.polygons[0].inclusion: missing"),
    ("simple_null_params_jump.plan", lambda d: _items(d)[2]["params"].__setitem__(4, None),
     "mission.items[2].params[4]: null latitude/x of NAV_WAYPOINT"),
    ("simple_null_params_jump.plan", lambda d: _items(d)[2]["params"].__setitem__(6, None),
     "mission.items[2].params[6]: null altitude/z of NAV_WAYPOINT"),
    ("section_test.plan", lambda d: _items(d)[1]["coordinate"].__setitem__(0, None),
     "mission.items[1].coordinate[0]: null latitude/x"),
    ("simple_null_params_jump.plan", lambda d: _items(d)[5]["params"].__setitem__(0, None),
     "mission.items[5].params[0]: null, but param1 of DO_JUMP is the target"),
    ("simple_null_params_jump.plan", lambda d: _items(d)[5]["params"].__setitem__(0, 42),
     "mission.items[5].params[0]: DO_JUMP to doJumpId 42"),
    ("simple_null_params_jump.plan", lambda d: _items(d)[1]["params"].__setitem__(1, None),
     "mission.items[1].params[1]: null, but param2 of DO_CHANGE_SPEED is the speed"),
    ("section_test.plan", lambda d: _items(d)[0]["params"].append(0),
     "mission.items[0].params: with a coordinate: expected a list of 4 params, got 5"),
    ("simple_null_params_jump.plan", lambda d: _items(d)[2].pop("autoContinue"),
     "mission.items[2].autoContinue: missing"),
    ("structure_scan.plan", lambda d: _items(d)[1].update(Layers=2.5), "mission.items[1].Layers: must be a whole"),
    ("section_test.plan", lambda d: _items(d)[0].update(frame=2), "mission.items[0].coordinate[0]: -35.3633 in frame 2"),
    ("old_format.mission", lambda d: d["items"][3]["coordinate"].__setitem__(2, None),
     "items[3].coordinate[2]: null altitude/z of NAV_WAYPOINT"),
    ("old_format.mission", lambda d: d.update(version=1), "version: a .mission file of version 1"),
    ("structure_scan.plan", lambda d: _items(d)[1]["CameraCalc"].pop("DistanceToSurface"),
     "mission.items[1].CameraCalc.DistanceToSurface: missing"),
    ("structure_scan.plan", lambda d: _items(d)[1].update(version=2), "mission.items[1].version: StructureScan"),
    ("survey_triggers.plan", lambda d: d["mission"].update(firmwareType=8), "mission.firmwareType: expected one of"),
    ("survey_triggers.plan", lambda d: _items(d)[1].update(polygon=_items(d)[1]["polygon"][:2]),
     "mission.items[1].polygon: a polygon needs at least 3 vertices, got 2"),
    ("corridor_scan.plan", lambda d: _items(d)[1].update(polyline=[]),
     "mission.items[1].polyline: a corridor needs at least 2 points, got 0"),
    ("fence_rally_v2.plan", lambda d: d["rallyPoints"]["points"][0].pop(), "rallyPoints.points[0]: expected a list"),
]


@pytest.mark.parametrize("name, change, where", BAD, ids=[b[2].split(":")[0] for b in BAD])
def test_bad_plans_are_one_line_naming_file_and_field(tmp_path, name, change, where):
    path = _broken(tmp_path, name, change)
    with pytest.raises(InputError) as error:
        F.read_plan(path)
    message = str(error.value)
    assert message.startswith(f"{path}: ") and where in message and "\n" not in message


def test_nan_and_infinity_literals_are_refused_by_field(tmp_path):
    path = tmp_path / "literal.plan"
    path.write_text((CORPUS / "px4_jump.plan").read_text().replace('"cruiseSpeed": 15', '"cruiseSpeed": Infinity'))
    with pytest.raises(InputError, match=r"mission.cruiseSpeed: expected a finite number, got Infinity"):
        F.read_plan(path)


def test_structure_scan_flies_around_the_offset_polygon():
    m = F.read_plan(CORPUS / "structure_scan.plan")
    waypoints = [it for it in m.items[1:-1] if it.command == C.MAV_CMD_NAV_WAYPOINT]
    lat0, lon0 = -35.363261, 149.165230
    # the 10 m square is flown 10 m (DistanceToSurface) further out: corners 15 m from its centre
    north = {round((it.x / 1e7 - lat0) / (1e-5 / 1.11), 1) for it in waypoints}
    assert north == {-15.0, 15.0}
    assert sorted({it.z for it in waypoints}) == [8.0, 14.0, 20.0]  # two layers (5 + 6/2, + 6), entrance 20 m



def test_complex_areas_are_what_each_item_covers():
    areas = {name: Q.complex_areas(F.read_plan(CORPUS / name)) for name in
             ("survey_triggers.plan", "corridor_scan.plan", "structure_scan.plan", "px4_jump.plan")}
    assert [(k, len(v), closed) for k, v, closed in areas["survey_triggers.plan"]] == [("survey", 4, True)]
    assert [(k, len(v), closed) for k, v, closed in areas["corridor_scan.plan"]] == [("CorridorScan", 3, False)]
    assert [(k, len(v), closed) for k, v, closed in areas["structure_scan.plan"]] == [("StructureScan", 4, True)]
    assert areas["px4_jump.plan"] == []


def test_old_mission_file_is_the_mission_object_alone():
    m = F.read_mission_file(CORPUS / "old_format.mission")
    assert m.autopilot == "ardupilot" and len(m.items) == 7 and not m.fence_items
    assert [it.command for it in m.items[1:]] == [C.MAV_CMD_NAV_TAKEOFF] + [C.MAV_CMD_NAV_LOITER_TURNS] * 2 + \
        [C.MAV_CMD_NAV_WAYPOINT] * 2 + [C.MAV_CMD_NAV_LAND]
    assert Q.item_sources(m) == ["home"] + [f"items[{n}]" for n in range(6)]


def test_a_multicopter_plan_flies_at_its_hover_speed():
    assert F.read_plan(CORPUS / "px4_jump.plan").cruise_speed_m_s == 5.0  # hoverSpeed 5, cruiseSpeed 15
