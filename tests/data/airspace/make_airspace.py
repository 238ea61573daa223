"""Writes this folder's zone files and missions (``python tests/data/airspace/make_airspace.py``).

The files are committed; tests/airspace/ reads them. The same two zones ("block", a rectangle,
and "yard", an L-shape) are written as GeoJSON, KML and a .plan geofence with coordinates rounded
to 1e-7 degrees (what a .plan's fence keeps on the wire), so the three must give the same
obstacles. ``zones.geojson`` adds the things only GeoJSON says: a courtyard (a hole), a circle
(Point + radius_m) and an altitude band. ``survey.plan`` is a survey-style QGroundControl mission
(a speed change, camera triggers on every transect, RTL) over those zones, laid out as
QGroundControl saves SimpleItems (tests/data/missions/make_corpus.py). Positions are around
ArduPilot's SITL home (-35.363261, 149.165230), where the emulator starts.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

from habc_mission.missionfiles.qtjson import dumps_qt

HERE = Path(__file__).parent
LAT0, LON0, ALT0 = -35.363261, 149.165230, 584.0
M_PER_DEG_LAT = 110_946.0  # about, here; the tests convert with pymap3d, not with these
M_PER_DEG_LON = 111_319.5 * math.cos(math.radians(LAT0))
NAN = None
TAKEOFF, WAYPOINT, RTL, JUMP, SPEED, TRIGGER = 22, 16, 20, 177, 178, 206
ALT = 30.0


def at(east_m: float, north_m: float) -> tuple[float, float]:
    """(lat, lon) rounded to 1e-7 degrees."""
    return round(LAT0 + north_m / M_PER_DEG_LAT, 7), round(LON0 + east_m / M_PER_DEG_LON, 7)


def ring(points):
    return [at(e, n) for e, n in points]


BLOCK = [(90, 60), (170, 60), (170, 100), (90, 100)]
COURTYARD = [(110, 70), (150, 70), (150, 90), (110, 90)]
YARD = [(40, 185), (80, 185), (80, 200), (55, 200), (55, 230), (40, 230)]
MAST = ((230, 120), 25.0)
LOW_ROOF = [(200, 20), (240, 20), (240, 60), (200, 60)]  # ceiling 20 m: the survey at 30 m passes over


def lonlat(points):
    return [[lon, lat] for lat, lon in ring(points)] + [[ring(points)[0][1], ring(points)[0][0]]]


def feature(name, geometry, **properties):
    return {"type": "Feature", "properties": {"name": name, **properties}, "geometry": geometry}


def write_geojson():
    same = {"type": "FeatureCollection", "features": [
        feature("block", {"type": "Polygon", "coordinates": [lonlat(BLOCK)]}),
        feature("yard", {"type": "Polygon", "coordinates": [lonlat(YARD)]})]}
    (HERE / "same.geojson").write_text(json.dumps(same, indent=1) + "\n")
    lat, lon = at(*MAST[0])
    zones = {"type": "FeatureCollection", "features": [
        feature("block", {"type": "Polygon", "coordinates": [lonlat(BLOCK), lonlat(COURTYARD)[::-1]]}),
        feature("mast", {"type": "Point", "coordinates": [lon, lat]}, radius_m=MAST[1]),
        feature("low roof", {"type": "Polygon", "coordinates": [lonlat(LOW_ROOF)]}, floor_m=0, ceiling_m=20)]}
    (HERE / "zones.geojson").write_text(json.dumps(zones, indent=1) + "\n")


def write_kml():
    def placemark(name, points):
        coords = " ".join(f"{lon},{lat},0" for lon, lat in lonlat(points))
        return (f"    <Placemark><name>{name}</name><Polygon><outerBoundaryIs><LinearRing><coordinates>"
                f"{coords}</coordinates></LinearRing></outerBoundaryIs></Polygon></Placemark>\n")
    text = ('<?xml version="1.0" encoding="UTF-8"?>\n<kml xmlns="http://www.opengis.net/kml/2.2">\n  <Document>\n'
            + placemark("block", BLOCK) + placemark("yard", YARD) + "  </Document>\n</kml>\n")
    (HERE / "same.kml").write_text(text)


def simple(command, params, jump_id, *, frame=3):
    item = {"autoContinue": True, "command": command, "doJumpId": jump_id, "frame": frame, "params": params,
            "type": "SimpleItem"}
    if frame == 3 and command in (TAKEOFF, WAYPOINT):
        item.update({"AMSLAltAboveTerrain": None, "Altitude": params[6], "AltitudeMode": 1})
    return item


def plan_document(items, fence=None):
    return {"fileType": "Plan", "geoFence": fence or {"circles": [], "polygons": [], "version": 2},
            "groundStation": "QGroundControl",
            "mission": {"cruiseSpeed": 15, "firmwareType": 3, "globalPlanAltitudeMode": 1, "hoverSpeed": 5,
                        "items": items, "plannedHomePosition": [*at(-30, -30), ALT0], "vehicleType": 2,
                        "version": 2},
            "rallyPoints": {"points": [], "version": 2}, "version": 1}


def write_fence_plan():
    polygons = [{"inclusion": False, "polygon": [list(p) for p in ring(points)], "version": 1}
                for points in (BLOCK, YARD)]
    items = [simple(TAKEOFF, [0, 0, 0, NAN, *at(-30, -30), ALT], 1)]
    (HERE / "same_fence.plan").write_text(dumps_qt(plan_document(items, {"circles": [], "polygons": polygons,
                                                                         "version": 2})))


def write_survey():
    """Takeoff, speed 5 m/s, five 300 m transects 40 m apart with the camera triggering every 20 m,
    RTL. The transect at north 80 crosses the block (and its courtyard), the one at 120 the mast,
    and the RTL leg home the block; the transect at 40 passes over the low roof."""
    items, jump = [], 1

    def add(command, params, frame=3):
        nonlocal jump
        items.append(simple(command, params, jump, frame=frame))
        jump += 1

    add(TAKEOFF, [0, 0, 0, NAN, *at(-30, -30), ALT])
    add(SPEED, [1, 5, -1, 0, 0, 0, 0], frame=2)
    for k, north in enumerate((0, 40, 80, 120, 160)):
        west, east = (0, 300) if k % 2 == 0 else (300, 0)
        add(WAYPOINT, [0, 0, 0, NAN, *at(west, north), ALT])
        add(TRIGGER, [20, 0, 1, 0, 0, 0, 0], frame=2)
        add(WAYPOINT, [0, 0, 0, NAN, *at(east, north), ALT])
        add(TRIGGER, [0, 0, 1, 0, 0, 0, 0], frame=2)
    add(RTL, [0, 0, 0, 0, 0, 0, 0], frame=2)
    (HERE / "survey.plan").write_text(dumps_qt(plan_document(items)))


def write_jump(name, loop_back_to):
    """Two waypoints east, a DO_JUMP back to item ``loop_back_to`` (doJumpId) twice, then land."""
    items = [simple(TAKEOFF, [0, 0, 0, NAN, *at(-30, -30), ALT], 1),
             simple(WAYPOINT, [0, 0, 0, NAN, *at(0, 80), ALT], 2),
             simple(WAYPOINT, [0, 0, 0, NAN, *at(300, 80), ALT], 3),
             simple(WAYPOINT, [0, 0, 0, NAN, *at(300, 140), ALT], 4),
             simple(JUMP, [loop_back_to, 2, 0, 0, 0, 0, 0], 5, frame=2),
             simple(21, [0, 0, 0, NAN, *at(300, 140), 0], 6)]
    (HERE / name).write_text(dumps_qt(plan_document(items)))


if __name__ == "__main__":
    write_geojson()
    write_kml()
    write_fence_plan()
    write_survey()
    write_jump("jump_ok.plan", 3)  # back to (300, 80): the jump's own leg (300,140)->(300,80) is clear
    write_jump("jump_across.plan", 2)  # back to (0, 80): the jump's leg crosses the block
