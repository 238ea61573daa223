"""Zones from the geofence of a QGroundControl .plan.

    read_plan_zones(path) -> [Zone]

Reading is habc_mission.missionfiles.qgc_plan's (every field checked there); its FENCE items go
back to shapes through missionfiles.zones.fence_zones. Exclusion polygons and circles are
obstacles; an inclusion polygon or circle bounds the flyable area (``Zone.inclusion``). The
breach return point is not a zone. Positions are as the vehicle would get them (degE7).
"""
from __future__ import annotations

from pathlib import Path

from shapely.geometry import Polygon

from ..errors import InputError
from ..missionfiles.qgc_plan import read_plan
from ..missionfiles.zones import fence_zones
from .zones import Zone, check_polygon


def read_plan_zones(path: str | Path) -> list[Zone]:
    """The geofence polygons and circles of a .plan as zones (``geoFence.polygons[n]``, ``circles[n]``)."""
    mission = read_plan(path)
    zones, polygons, circles = [], 0, 0
    for fence in fence_zones(mission.fence_items):
        if fence.kind == "polygon":
            where = f"{path}: geoFence.polygons[{polygons}]"
            polygons += 1
            shape = Polygon([(lon, lat) for lat, lon in fence.vertices_deg])
            zones.append(Zone(name=where.rsplit(": ", 1)[1], where=where, inclusion=fence.inclusion,
                              shape_deg=check_polygon(shape, where)))
        elif fence.kind == "circle":
            where = f"{path}: geoFence.circles[{circles}]"
            circles += 1
            zones.append(Zone(name=where.rsplit(": ", 1)[1], where=where, inclusion=fence.inclusion,
                              center_deg=fence.center_deg, radius_m=fence.radius_m))
    if not zones:
        raise InputError(f"{path}: the plan has no geofence polygon or circle")
    return zones
