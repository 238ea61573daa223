"""Writes the .plan files of this corpus in QGroundControl's layout (keys, versions, Qt's JSON text).

Run it only to change the corpus (``python tests/data/missions/make_corpus.py``); the files are
committed, and tests/missionfiles/ reads, uploads and writes them back byte for byte. They are our
own files, made from the structure QGroundControl's MissionController, TransectStyleComplexItem,
SurveyComplexItem, CorridorScanComplexItem, StructureScanComplexItem, GeoFenceController and
RallyPointController save; no QGroundControl file is copied. Positions are around ArduPilot's SITL
home (-35.363261, 149.165230), where the emulator starts.
"""
from __future__ import annotations

from pathlib import Path

from habc_mission.missionfiles.qtjson import dumps_qt

HERE = Path(__file__).parent
LAT0, LON0 = -35.363261, 149.165230
DLAT, DLON = 1e-5 / 1.11, 1e-5 / 0.907  # about 1 m north / east here
NAN = None  # how QGroundControl writes NaN
ARDUPILOT, PX4 = 3, 12
TAKEOFF, WAYPOINT, RTL, LOITER_TIME, JUMP, SPEED, TRIGGER, MOUNT, CAPTURE = 22, 16, 20, 19, 177, 178, 206, 205, 2000


def at(east_m: float, north_m: float) -> tuple[float, float]:
    return round(LAT0 + north_m * DLAT, 8), round(LON0 + east_m * DLON, 8)


def simple(command, params, jump_id, *, frame=3, top=True):
    """A SimpleItem as SimpleMissionItem::save (top level) or MissionItem::save (inside Items) writes it."""
    item = {"autoContinue": True, "command": command, "doJumpId": jump_id, "frame": frame, "params": params,
            "type": "SimpleItem"}
    if top and frame == 3 and command in (TAKEOFF, WAYPOINT, LOITER_TIME):
        item.update({"AMSLAltAboveTerrain": None, "Altitude": params[6], "AltitudeMode": 1})
    return item


def waypoint(east, north, alt, jump_id, *, top=True, hold_s=0):
    return simple(WAYPOINT, [hold_s, 0, 0, NAN, *at(east, north), alt], jump_id, top=top)


def do(command, p, jump_id, *, top=True):
    return simple(command, list(p) + [0] * (7 - len(p)), jump_id, frame=2, top=top)


def plan(items, *, firmware=ARDUPILOT, fence=None, rally=None, vehicle=2, speeds=(15, 5)):
    return {"fileType": "Plan", "geoFence": fence or {"circles": [], "polygons": [], "version": 2},
            "groundStation": "QGroundControl",
            "mission": {"cruiseSpeed": speeds[0], "firmwareType": firmware, "globalPlanAltitudeMode": 1,
                        "hoverSpeed": speeds[1], "items": items, "plannedHomePosition": [LAT0, LON0, 584],
                        "vehicleType": vehicle, "version": 2},
            "rallyPoints": rally or {"points": [], "version": 2}, "version": 1}


def manual_camera(distance_m, frontal_m, side_m):
    return {"AdjustedFootprintFrontal": frontal_m, "AdjustedFootprintSide": side_m,
            "CameraName": "Manual (no camera specs)", "DistanceToSurface": distance_m,
            "DistanceToSurfaceRelative": True, "version": 1}


def transect_style(items, points, *, camera, turnaround, shots):
    return {"CameraCalc": camera, "CameraShots": shots, "CameraTriggerInTurnAround": turnaround,
            "HoverAndCapture": False, "Items": items, "Refly90Degrees": False, "TurnAroundDistance": 1,
            "VisualTransectPoints": [list(at(*p)) for p in points], "version": 2}


def survey_items(first_seq, rows, *, triggers: bool, alt=30.0):
    """Lawnmower transects over rows (north offsets), west->east then back; triggers on/off per transect."""
    items, seq = [], first_seq
    points = []
    for k, north in enumerate(rows):
        west, east = (-20, 20) if k % 2 == 0 else (20, -20)
        points += [(west, north), (east, north)]
        items.append(waypoint(west, north, alt, seq, top=False))
        seq += 1
        if triggers:
            items.append(do(TRIGGER, [5, 0, 1], seq, top=False))
            seq += 1
        items.append(waypoint(east, north, alt, seq, top=False))
        seq += 1
        if triggers:
            items.append(do(TRIGGER, [0, 0, 1], seq, top=False))
            seq += 1
    return items, points


def hover_and_capture_items(first_seq, rows, alt=30.0):
    """HoverAndCapture: a photo point every 10 m, each a waypoint with a hold and IMAGE_START_CAPTURE."""
    items, points, seq = [], [], first_seq
    for k, north in enumerate(rows):
        easts = (-20, -10, 0, 10, 20) if k % 2 == 0 else (20, 10, 0, -10, -20)
        for east in easts:
            points.append((east, north))
            items.append(waypoint(east, north, alt, seq, top=False, hold_s=1))
            items.append(do(CAPTURE, [0, 0, 1, 0], seq + 1, top=False))
            seq += 2
    return items, points[::5] + points[4::5]


def hover_survey(first_seq):
    items, points = hover_and_capture_items(first_seq, (-10, 10))
    style = transect_style(items, points, camera=manual_camera(30, 10, 10), turnaround=False, shots=10)
    style["HoverAndCapture"] = True
    return {"TransectStyleComplexItem": style, "angle": 90, "complexItemType": "survey", "entryLocation": 0,
            "flyAlternateTransects": False,
            "polygon": [list(at(-20, -10)), list(at(20, -10)), list(at(20, 10)), list(at(-20, 10))],
            "splitConcavePolygons": False, "type": "ComplexItem", "version": 5}


def survey(first_seq, *, triggers: bool):
    rows = (-15, -5, 5, 15)
    items, points = survey_items(first_seq, rows, triggers=triggers)
    camera = manual_camera(30, 10, 10) if triggers else {"CameraName": "Manual (no camera specs)",
                                                         "DistanceToSurface": 30,
                                                         "DistanceToSurfaceRelative": True, "version": 1}
    return {"TransectStyleComplexItem": transect_style(items, points, camera=camera, turnaround=False,
                                                       shots=16 if triggers else 0),
            "angle": 90, "complexItemType": "survey", "entryLocation": 0, "flyAlternateTransects": False,
            "polygon": [list(at(-20, -20)), list(at(20, -20)), list(at(20, 20)), list(at(-20, 20))],
            "splitConcavePolygons": False, "type": "ComplexItem", "version": 5}


def corridor(first_seq):
    path = [(-30, 0), (0, 10), (30, 0)]
    items, seq, points = [], first_seq, []
    for k, offset in enumerate((-5, 5)):
        leg = path if k % 2 == 0 else path[::-1]
        for n, (e, north) in enumerate(leg):
            points.append((e, north + offset))
            items.append(waypoint(e, north + offset, 25, seq, top=False))
            seq += 1
            if k == 0 and n == 0:  # CameraTriggerInTurnAround: one start, one stop
                items.append(do(TRIGGER, [4, 0, 1], seq, top=False))
                seq += 1
    items.append(do(TRIGGER, [0, 0, 1], seq, top=False))
    return {"CorridorWidth": 10, "EntryPoint": 0,
            "TransectStyleComplexItem": transect_style(items, points, camera=manual_camera(25, 8, 4),
                                                       turnaround=True, shots=30),
            "complexItemType": "CorridorScan", "polyline": [list(at(*p)) for p in path], "type": "ComplexItem",
            "version": 3}


def structure_scan():
    return {"CameraCalc": manual_camera(10, 6, 3), "EntranceAltitude": 20, "GimbalPitch": 0, "Layers": 2,
            "ScanBottomAlt": 5, "StartFromTop": False, "StructureHeight": 17, "complexItemType": "StructureScan",
            "polygon": [list(at(-5, -5)), list(at(5, -5)), list(at(5, 5)), list(at(-5, 5))],
            "type": "ComplexItem", "version": 3}


def takeoff(jump_id, alt=10):
    return simple(TAKEOFF, [0, 0, 0, NAN, LAT0, LON0, alt], jump_id)


CORPUS = {
    # QGroundControl's SectionTest.plan structure (recreated): PX4, the older `coordinate` + 4 params
    # form, null yaw, a MOUNT_CONTROL in MAV_FRAME_MISSION, fence and rally of version 1 (empty).
    "section_test.plan": None,  # written by hand, see section_test.plan
    "simple_null_params_jump.plan": plan([
        takeoff(1),
        do(SPEED, [1, 5, -1, 0], 2),
        waypoint(10, 0, 10, 3),
        # ArduPilot refuses NaN in LOITER_TIME's param4 (INVALID_PARAM4, recorded on 4.5.7 SITL)
        simple(LOITER_TIME, [5, 0, 0, 0, *at(10, 10), 12], 4),
        waypoint(0, 10, 10, 5, hold_s=2),
        do(JUMP, [3, 2], 6),  # back to doJumpId 3 (the first waypoint), twice
        simple(RTL, [0, 0, 0, 0, 0, 0, 0], 7, frame=2),
    ]),
    "px4_jump.plan": plan([
        takeoff(1),
        waypoint(10, 0, 10, 2),
        waypoint(10, 10, 10, 3),
        do(JUMP, [2, 1], 4),
        simple(RTL, [0, 0, 0, 0, 0, 0, 0], 5, frame=2),
    ], firmware=PX4),
    "survey_triggers.plan": plan([takeoff(1), survey(2, triggers=True), simple(RTL, [0] * 7, 18, frame=2)]),
    "survey_no_triggers.plan": plan([takeoff(1), survey(2, triggers=False), simple(RTL, [0] * 7, 10, frame=2)],
                                    firmware=PX4),
    "survey_hover_capture.plan": plan([takeoff(1), hover_survey(2), simple(RTL, [0] * 7, 22, frame=2)]),
    "corridor_scan.plan": plan([takeoff(1), corridor(2), simple(RTL, [0] * 7, 10, frame=2)]),
    "structure_scan.plan": plan([takeoff(1), structure_scan(), simple(RTL, [0] * 7, 20, frame=2)], firmware=PX4),
    "fence_rally_v1.plan": plan([takeoff(1), waypoint(10, 0, 10, 2)],
                                fence={"breachReturn": list(at(0, -10)),
                                       "polygon": [list(at(*p)) for p in ((-40, -40), (40, -40), (40, 40), (-40, 40))],
                                       "version": 1},
                                rally={"points": [[*at(-30, 30), 20], [*at(30, -30), 25]], "version": 1}),
    # QGroundControl's .mission file before .plan (its OldFileFormat.mission structure, recreated):
    # the mission object alone, version 2, SimpleItems with a coordinate and 4 params, no fence.
    # (Theirs has its takeoff in MAV_FRAME_MISSION with a latitude: refused, see qgc_plan._position.)
    "old_format.mission": {"firmwareType": ARDUPILOT, "groundStation": "QGroundControl", "items": [
        simple(TAKEOFF, [0, 0, 0, 0], 1, top=False) | {"coordinate": [LAT0, LON0, 50]},
        simple(18, [1, 0, 0, 0], 2, top=False) | {"coordinate": [*at(5, 20), 10]},  # LOITER_TURNS, 1 turn
        simple(18, [3, 0, 0, 0], 3, top=False) | {"coordinate": [*at(25, 18), 20]},
        simple(WAYPOINT, [0, 0, 0, 0], 4, top=False) | {"coordinate": [*at(40, 11), 5]},
        simple(WAYPOINT, [0, 0, 0, 0], 5, top=False) | {"coordinate": [*at(-9, 25), 5]},
        simple(21, [0, 0, 0, 0], 6, top=False) | {"coordinate": [*at(1, 2), 3]},  # LAND
    ], "plannedHomePosition": [LAT0, LON0, 0], "version": 2},
    "fence_rally_v2.plan": plan([takeoff(1), waypoint(10, 0, 10, 2), waypoint(0, 20, 10, 3)],
                                fence={"breachReturn": [*at(0, -10), 15],
                                       "circles": [{"circle": {"center": list(at(0, 0)), "radius": 80},
                                                    "inclusion": True, "version": 1},
                                                   {"circle": {"center": list(at(20, 20)), "radius": 4.5},
                                                    "inclusion": False, "version": 1}],
                                       "polygons": [{"inclusion": True, "polygon": [list(at(*p)) for p in (
                                                         (-50, -50), (50, -50), (50, 50), (-50, 50))], "version": 1},
                                                    {"inclusion": False, "polygon": [list(at(*p)) for p in (
                                                         (5, 5), (9, 5), (7, 9))], "version": 1}],
                                       "version": 2},
                                rally={"points": [[*at(-30, 30), 20]], "version": 2}),
}


def main() -> None:
    for name, document in CORPUS.items():
        if document is not None:
            (HERE / name).write_text(dumps_qt(document), encoding="utf-8")
            print(f"wrote {name}")


if __name__ == "__main__":
    main()
