"""The mission items of a QGroundControl StructureScan, which a .plan stores as its parameters only.

    structure_scan_items(fields, raw, where) -> [MissionItem]
    offset_polygon_m(vertices_en_m, distance_m) -> vertices   (each edge moved outwards)

QGroundControl (StructureScanComplexItem, version 3) flies the structure's ``polygon`` moved
outwards by the camera's ``CameraCalc.DistanceToSurface``: every edge is shifted by that distance
and each new vertex is where the shifted edges on either side of it meet. The items, from the
entry vertex (the first one):

    NAV_WAYPOINT at the entry vertex, EntranceAltitude
    DO_SET_ROI_WPNEXT_OFFSET (pitch GimbalPitch, yaw offset 90: the camera faces the structure)
    per layer (``Layers``, ``AdjustedFootprintFrontal`` apart, the first half of it above
    ScanBottomAlt, or below StructureHeight with StartFromTop):
        NAV_WAYPOINT at each vertex and back at the entry vertex, the layer's altitude,
        DO_SET_CAM_TRIGG_DIST (AdjustedFootprintSide, trigger now) after the first of them,
        DO_SET_CAM_TRIGG_DIST 0 (stop) after the last
    DO_SET_ROI_NONE
    NAV_WAYPOINT at the entry vertex, EntranceAltitude

Waypoints have no hold, pass through, and leave the yaw unchanged (param4 NaN); altitudes are
relative to home; DO_ items are in MAV_FRAME_MISSION. The offset is computed on the tangent plane
at the first vertex (pymap3d), ours and not QGroundControl's code: positions agree to well under a
centimetre for structures of a few hundred metres.
"""
from __future__ import annotations

import math

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from ..frames import geodetic_to_local, local_to_geodetic
from ..link.items import MissionItem
from ..scenario import Origin
from .common import deg_to_e7

COMPLEX_ITEM_TYPE = "StructureScan"
VERSION = 3
MAX_LAYERS = 100  # QGroundControl's own bound on Layers
ROI_YAW_OFFSET_DEG = 90.0  # the camera looks sideways at the structure
_WAYPOINT_FRAME = mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
_DO_FRAME = mavlink2.MAV_FRAME_MISSION


def offset_polygon_m(vertices_en_m, distance_m: float) -> np.ndarray:
    """A polygon (east, north metres; either winding) with every edge moved ``distance_m`` outwards."""
    p = np.asarray(vertices_en_m, float)
    nxt = np.roll(p, -1, axis=0)
    area2 = float(np.sum(p[:, 0] * nxt[:, 1] - nxt[:, 0] * p[:, 1]))
    edge = nxt - p
    length = np.hypot(edge[:, 0], edge[:, 1])
    outward = np.column_stack([edge[:, 1], -edge[:, 0]]) / length[:, None] * (1.0 if area2 > 0 else -1.0)
    starts = p + outward * distance_m  # edge i, shifted, runs from starts[i] along edge[i]
    out = []
    for i in range(len(p)):
        j = i - 1  # the edge arriving at vertex i
        d1, d2 = edge[j], edge[i]
        cross = d1[0] * d2[1] - d1[1] * d2[0]
        if abs(cross) < 1e-12 * length[i] * length[j]:
            out.append(p[i] + outward[i] * distance_m)  # straight on: no corner to meet at
            continue
        t = ((starts[i] - starts[j])[0] * d2[1] - (starts[i] - starts[j])[1] * d2[0]) / cross
        out.append(starts[j] + t * d1)
    return np.asarray(out)


def _waypoint(lat_deg: float, lon_deg: float, alt_m: float) -> MissionItem:
    return MissionItem(seq=0, frame=_WAYPOINT_FRAME, command=mavlink2.MAV_CMD_NAV_WAYPOINT, param4=math.nan,
                       x=deg_to_e7(lat_deg), y=deg_to_e7(lon_deg), z=float(alt_m))


def _do(command: int, *params: float, x: int = 0, y: int = 0, z: float = 0.0) -> MissionItem:
    p = list(params) + [0.0] * (4 - len(params))
    return MissionItem(seq=0, frame=_DO_FRAME, command=command, param1=p[0], param2=p[1], param3=p[2],
                       param4=p[3], x=x, y=y, z=z)


def _flight_polygon(vertices_deg, distance_m: float) -> list[tuple[float, float]]:
    origin = Origin(vertices_deg[0][0], vertices_deg[0][1], 0.0)
    lat, lon = np.array(vertices_deg).T
    e, n = geodetic_to_local(lat, lon, origin)
    moved = offset_polygon_m(np.column_stack([e, n]), distance_m)
    lat2, lon2, _ = local_to_geodetic(moved[:, 0], moved[:, 1], origin)
    return list(zip(np.atleast_1d(lat2).tolist(), np.atleast_1d(lon2).tolist()))


def _layers(f, raw, where: str) -> int:
    layers = f.get(raw, "Layers", where, float)
    if not layers.is_integer() or not 1 <= layers <= MAX_LAYERS:
        raise f.fail(f"{where}.Layers", f"must be a whole number from 1 to {MAX_LAYERS}, got {layers:g}")
    return int(layers)


def structure_scan_items(f, raw, where: str) -> list[MissionItem]:
    """The items of one StructureScan ComplexItem; ``f`` is the document's field checker."""
    version = f.get(raw, "version", where, int)
    if version != VERSION:
        raise f.fail(f"{where}.version", f"StructureScan version {version} is not supported (only {VERSION})")
    vertices = f.polygon(f.get(raw, "polygon", where, list), f"{where}.polygon")
    camera = f.get(raw, "CameraCalc", where, dict)
    cam_where = f"{where}.CameraCalc"
    distance_m = f.positive(camera, "DistanceToSurface", cam_where)
    layer_height_m = f.positive(camera, "AdjustedFootprintFrontal", cam_where)
    trigger_m = f.positive(camera, "AdjustedFootprintSide", cam_where, zero_ok=True)
    entrance_alt_m = f.get(raw, "EntranceAltitude", where, float)
    from_top = f.get(raw, "StartFromTop", where, bool)
    bottom_m, top_m = f.get(raw, "ScanBottomAlt", where, float), f.get(raw, "StructureHeight", where, float)
    pitch_deg = f.get(raw, "GimbalPitch", where, float)
    layers = _layers(f, raw, where)

    flight = _flight_polygon(vertices, distance_m)
    loop = flight + flight[:1]  # every vertex, then back to the entry vertex
    step_m = -layer_height_m if from_top else layer_height_m
    alt_m = (top_m if from_top else bottom_m) + step_m / 2
    items = [_waypoint(*flight[0], entrance_alt_m),
             _do(mavlink2.MAV_CMD_DO_SET_ROI_WPNEXT_OFFSET, x=int(round(pitch_deg)), z=ROI_YAW_OFFSET_DEG)]
    for _ in range(layers):
        layer = [_waypoint(lat, lon, alt_m) for lat, lon in loop]
        start = _do(mavlink2.MAV_CMD_DO_SET_CAM_TRIGG_DIST, trigger_m, 0.0, 1.0)
        items += layer[:1] + [start] + layer[1:] + [_do(mavlink2.MAV_CMD_DO_SET_CAM_TRIGG_DIST)]
        alt_m += step_m
    items += [_do(mavlink2.MAV_CMD_DO_SET_ROI_NONE), _waypoint(*flight[0], entrance_alt_m)]
    return items
