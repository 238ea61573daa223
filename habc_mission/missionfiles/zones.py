"""Fence and rally items built from the shapes files describe, and the shapes read back from items.

    polygon_items(vertices_deg, inclusion=) -> [FENCE items]   (param1 = vertex count)
    circle_item(center_deg, radius_m, inclusion=) -> FENCE item (param1 = radius)
    return_point_item(lat_deg, lon_deg, alt_m) -> FENCE item    (MAV_CMD_NAV_FENCE_RETURN_POINT)
    rally_item(lat_deg, lon_deg, alt_m) -> RALLY item           (MAV_CMD_NAV_RALLY_POINT)
    numbered(items) -> items with seq 0, 1, ...
    fence_zones(items) -> [Zone]                                (in item order)

Fence vertices and circles go in MAV_FRAME_GLOBAL (ArduPilot reports them so; they have no
altitude), the return point and rally points in MAV_FRAME_GLOBAL_RELATIVE_ALT_INT.
"""
from __future__ import annotations

from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from ..link.items import FENCE, RALLY, MissionItem
from .common import deg_to_e7

FRAME_FENCE = mavlink2.MAV_FRAME_GLOBAL
FRAME_RALLY = mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
MIN_POLYGON_VERTICES = 3
# A breach return point from a file without its altitude (QGroundControl's version 1 fence, Mission
# Planner's .fen): ArduPilot stores the return point as latitude/longitude only and returns at
# FENCE_RET_ALT, so 0 is what it would read back, not a stand-in for a value it uses.
RETURN_POINT_NO_ALT_M = 0.0

POLYGON_COMMANDS = {True: mavlink2.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
                    False: mavlink2.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION}
CIRCLE_COMMANDS = {True: mavlink2.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION,
                   False: mavlink2.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION}
_POLYGON_INCLUSION = {v: k for k, v in POLYGON_COMMANDS.items()}
_CIRCLE_INCLUSION = {v: k for k, v in CIRCLE_COMMANDS.items()}


@dataclass(frozen=True)
class Zone:
    """One fence region or point, in degrees: a polygon, a circle or the breach return point."""

    kind: str  # "polygon" | "circle" | "return"
    inclusion: bool
    vertices_deg: tuple[tuple[float, float], ...] = ()  # (lat, lon) of a polygon
    center_deg: tuple[float, float] | None = None  # circle centre or return point
    radius_m: float | None = None
    alt_m: float | None = None  # the return point's altitude above home


def polygon_items(vertices_deg, *, inclusion: bool) -> list[MissionItem]:
    """One FENCE vertex item per (lat, lon); the caller checks there are at least three."""
    vertices = list(vertices_deg)
    return [MissionItem(seq=0, frame=FRAME_FENCE, command=POLYGON_COMMANDS[inclusion], param1=float(len(vertices)),
                        x=deg_to_e7(lat), y=deg_to_e7(lon), mission_type=FENCE) for lat, lon in vertices]


def circle_item(center_deg, radius_m: float, *, inclusion: bool) -> MissionItem:
    lat, lon = center_deg
    return MissionItem(seq=0, frame=FRAME_FENCE, command=CIRCLE_COMMANDS[inclusion], param1=float(radius_m),
                       x=deg_to_e7(lat), y=deg_to_e7(lon), mission_type=FENCE)


def return_point_item(lat_deg: float, lon_deg: float, alt_m: float) -> MissionItem:
    return MissionItem(seq=0, frame=FRAME_RALLY, command=mavlink2.MAV_CMD_NAV_FENCE_RETURN_POINT,
                       x=deg_to_e7(lat_deg), y=deg_to_e7(lon_deg), z=float(alt_m), mission_type=FENCE)


def rally_item(lat_deg: float, lon_deg: float, alt_m: float) -> MissionItem:
    return MissionItem(seq=0, frame=FRAME_RALLY, command=mavlink2.MAV_CMD_NAV_RALLY_POINT,
                       x=deg_to_e7(lat_deg), y=deg_to_e7(lon_deg), z=float(alt_m), mission_type=RALLY)


def numbered(items) -> list[MissionItem]:
    """Fence or rally items with seq 0, 1, ... in order."""
    return [it.with_seq(s) for s, it in enumerate(items)]


def fence_zones(items) -> list[Zone]:
    """FENCE items back to their regions (a polygon is a run of param1 vertex items)."""
    zones, items, i = [], list(items), 0
    while i < len(items):
        it = items[i]
        if it.command in _POLYGON_INCLUSION:
            run = items[i:i + max(int(round(it.param1)), 1)]
            zones.append(Zone("polygon", _POLYGON_INCLUSION[it.command],
                              vertices_deg=tuple((r.x / 1e7, r.y / 1e7) for r in run)))
            i += len(run)
            continue
        if it.command in _CIRCLE_INCLUSION:
            zones.append(Zone("circle", _CIRCLE_INCLUSION[it.command], center_deg=(it.x / 1e7, it.y / 1e7),
                              radius_m=float(it.param1)))
        elif it.command == mavlink2.MAV_CMD_NAV_FENCE_RETURN_POINT:
            zones.append(Zone("return", False, center_deg=(it.x / 1e7, it.y / 1e7), alt_m=float(it.z)))
        i += 1
    return zones
