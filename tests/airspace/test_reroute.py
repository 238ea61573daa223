import json
import shutil

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2
from shapely.geometry import Point

from habc_mission.airspace.geojson_zones import read_geojson
from habc_mission.airspace.plan_document import reroute_plan_document
from habc_mission.airspace.reroute import mission_nodes, reroute_mission
from habc_mission.errors import InputError
from habc_mission.formats import read_mission_file, write_waypoints
from habc_mission.geometry import segments_clear
from habc_mission.frames import local_to_geodetic
from habc_mission.mission.items import WIRE_TOLERANCE_M
from habc_mission.missionfiles.qgc_plan import mission_table, plan_json_to_mission
from habc_mission.missionfiles.qtjson import INDENT, dumps_qt
from habc_mission.planning.plan import PlannerSettings
from habc_mission.scenario import Origin

MARGIN_M = 3.0
SITL_HOME = Origin(-35.363261, 149.165230, 0.0)  # the frame tests/data/airspace/make_airspace.py draws in
ITEMS_DEPTH = 3  # document -> mission -> items -> one item


def reroute(data, mission_file="survey.plan", **options):
    mission = read_mission_file(data / mission_file)
    zones = read_geojson(data / "zones.geojson")
    result = reroute_mission(mission, zones, margin_m=MARGIN_M, settings=PlannerSettings(), seed=1, **options)
    return mission, zones, result


def item_text(item: dict) -> str:
    """An item's text as it stands in a .plan's mission.items (Qt's layout at that depth)."""
    lines = dumps_qt(item).rstrip("\n").splitlines()
    return "\n".join([lines[0]] + [INDENT * ITEMS_DEPTH + line for line in lines[1:]])


def test_only_the_crossing_legs_change(data):
    mission, _, result = reroute(data)
    # items 11 -> 13 cross the block (and its courtyard), 15 -> 17 the mast, the RTL leg home the block
    assert [(leg.start_seq, leg.end_seq) for leg in result.legs] == [(11, 13), (15, 17), (21, None)]
    assert result.kept == 8  # the other transects and turns; the transect at 40 m north passes over the low roof
    for leg in result.legs:
        assert leg.new_length_m >= leg.optimum_m - 1e-6 and leg.new_length_m <= 1.02 * leg.optimum_m
        assert leg.new_length_m > leg.old_length_m
    originals = [it for it in result.mission.items if it.seq in set(result.seq_map.values())]
    assert len(originals) == len(mission.items)
    for old, new in zip(mission.items, originals):
        assert (old.command, old.frame, old.param1, old.param2, old.param3, old.x, old.y, old.z) == \
               (new.command, new.frame, new.param1, new.param2, new.param3, new.x, new.y, new.z)
    added = [it for it in result.mission.items if it.seq not in set(result.seq_map.values())]
    assert added and all(it.command == mavlink2.MAV_CMD_NAV_WAYPOINT and it.z == 30.0 for it in added)


def test_every_other_item_is_byte_for_byte_the_same(data):
    mission, _, result = reroute(data)
    document = reroute_plan_document(mission.source_plan, mission, result)
    text = dumps_qt(document)
    before = mission_table(json.loads((data / "survey.plan").read_text()))[0]["items"]
    after = mission_table(document)[0]["items"]
    kept = [item for item in after if item in before]
    assert kept == before  # in the same order
    position = 0
    for item in before:  # each one's text, in order, in the written file
        found = text.find(item_text(item), position)
        assert found >= position, item
        position = found
    assert item_text(before[0]) in (data / "survey.plan").read_text()  # the check reads real layout
    assert len(after) == len(before) + sum(len(v) for v in result.inserted.values())


def test_the_rerouted_mission_is_clear_of_the_zones(data):
    _, _, result = reroute(data)
    nodes = mission_nodes(result.mission, result.local)
    scenario = result.local.scenario(30, 30, margin_m=MARGIN_M, altitude_m=30)
    a = np.array([n.xy for n in nodes[:-1]])
    b = np.array([n.xy for n in nodes[1:]])
    assert segments_clear(scenario, a, b, MARGIN_M - WIRE_TOLERANCE_M).all()
    home = np.array(nodes[0].xy)
    assert np.hypot(*(np.array(nodes[-1].xy) - home)) < 0.02  # the path home ends at home, before the RTL


def test_the_written_plan_carries_the_zones_as_its_geofence(data):
    mission, _, result = reroute(data)
    document = reroute_plan_document(mission.source_plan, mission, result)
    fence = document["geoFence"]
    assert [c["circle"]["radius"] for c in fence["circles"]] == [25.0]
    assert len(fence["polygons"]) >= 3  # the block cut around its courtyard (>= 2 pieces) and the low roof
    assert not any(p["inclusion"] for p in fence["polygons"])
    again = plan_json_to_mission(document)
    assert len(again.items) == len(result.mission.items)
    assert [it.command for it in again.items] == [it.command for it in result.mission.items]


def test_a_waypoint_inside_a_zone_is_refused_or_moved(data, tmp_path):
    document = json.loads((data / "survey.plan").read_text())
    items = mission_table(document)[0]["items"]
    lat, lon, _ = local_to_geodetic(130.0, 62.0, SITL_HOME)  # in the block's ring (its south side)
    items[10]["params"][4:6] = [round(float(lat), 7), round(float(lon), 7)]  # item 11: the transect's west end
    path = tmp_path / "inside.plan"
    path.write_text(dumps_qt(document))
    with pytest.raises(InputError, match=r"item 11 \(NAV_WAYPOINT\) at .* is inside zone 'block' "
                                         r"\(.*zones.geojson: features\[0\]\).*--move-inside") as error:
        reroute_mission(read_mission_file(path), read_geojson(data / "zones.geojson"), margin_m=MARGIN_M,
                        settings=PlannerSettings(), seed=1)
    assert "\n" not in str(error.value)
    shutil.copy(data / "zones.geojson", tmp_path / "zones.geojson")
    mission, _, result = reroute(tmp_path, "inside.plan", move_inside=True)
    assert len(result.moved) == 1 and result.moved[0].startswith("moved item 11 (NAV_WAYPOINT)")
    moved = result.mission.items[result.seq_map[11]]
    scenario = result.local.scenario(30, 30, margin_m=MARGIN_M, altitude_m=30)
    xy = result.local.to_local(moved.x / 1e7, moved.y / 1e7)
    assert scenario.obstacles[0].geometry.distance(Point(xy)) >= MARGIN_M - WIRE_TOLERANCE_M
    document = reroute_plan_document(mission.source_plan, mission, result)
    assert mission_table(document)[0]["items"][10]["params"][4:6] == [moved.x / 1e7, moved.y / 1e7]


def test_a_do_jump_is_renumbered_or_refused(data):
    mission, _, result = reroute(data, "jump_ok.plan")
    jump = next(it for it in result.mission.items if it.command == mavlink2.MAV_CMD_DO_JUMP)
    assert [(leg.start_seq, leg.end_seq) for leg in result.legs] == [(2, 3)]
    assert jump.param1 == result.seq_map[3] != 3  # still the waypoint at (300, 80), now further on
    target = result.mission.items[int(jump.param1)]
    assert (target.x, target.y) == (mission.items[3].x, mission.items[3].y)
    with pytest.raises(InputError, match=r"item 5 DO_JUMP to item 2: the jump flies item 4 -> item 2 "
                                         r"straight across zones 'block', 'mast'"):
        reroute(data, "jump_across.plan")


def test_a_waypoints_file_is_rerouted_the_same_way(data, tmp_path):
    write_waypoints(tmp_path / "survey.waypoints", read_mission_file(data / "survey.plan"))
    shutil.copy(data / "zones.geojson", tmp_path / "zones.geojson")
    _, _, from_plan = reroute(data)
    _, _, from_wpl = reroute(tmp_path, "survey.waypoints")
    assert [(leg.start_seq, leg.end_seq) for leg in from_wpl.legs] == [(leg.start_seq, leg.end_seq)
                                                                       for leg in from_plan.legs]
    assert len(from_wpl.mission.items) == len(from_plan.mission.items)
