"""Geofence items: the bounds as an inclusion polygon, each obstacle inflated by the fence margin as an
exclusion polygon or circle; and FENCE items read back into local shapes.

    fence_items(scenario, margin_m=...) -> [MissionItem]      (the scenario already scaled)
    fence_polygon(obstacle, margin_m) -> Polygon               (<= FENCE_MAX_VERTICES vertices)
    fence_items_to_shapes(items, origin) -> [FenceShape]       (read-back comparison)
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink2
from shapely.geometry import Point, Polygon
from shapely.geometry.polygon import orient

from ..errors import InputError
from ..frames import deg_to_e7, e7_to_local, local_to_e7, local_to_geodetic
from ..link.items import FENCE, MissionItem
from ..scenario import Obstacle, Origin, Scenario, inflation_reach_m

FRAME_FENCE = mavlink2.MAV_FRAME_GLOBAL  # 0, fence vertices and circles (as ArduPilot reports them)
FENCE_MAX_VERTICES = 24  # per exclusion polygon
_FENCE_MITRE_LIMIT = 1.5  # mitre corners reach at most 1.5 x the fence margin from the obstacle


def _vertex_count(polygon: Polygon) -> int:
    return len(polygon.exterior.coords) - 1


def _circumscribed_ngon(shape, n: int) -> Polygon:
    """An n-gon containing the convex ``shape``: n support lines at equal angles, intersected."""
    hull = np.asarray(shape.convex_hull.exterior.coords)
    angles = 2.0 * math.pi * (np.arange(n) + 0.5) / n
    normals = np.column_stack([np.cos(angles), np.sin(angles)])
    support = np.max(hull @ normals.T, axis=0)
    corners = []
    for i in range(n):
        j = (i + 1) % n
        a = np.array([normals[i], normals[j]])
        corners.append(np.linalg.solve(a, [support[i], support[j]]))
    return Polygon(corners)


def fence_polygon(obstacle: Obstacle, margin_m: float, max_vertices: int = FENCE_MAX_VERTICES) -> Polygon:
    """A polygon of at most ``max_vertices`` vertices that contains the obstacle inflated by
    ``margin_m`` (round joins): mitred offset when that is small enough, else a circumscribed
    n-gon of a convex obstacle, else a simplified-and-regrown offset."""
    inflated = obstacle.inflated(margin_m)
    target = inflated.buffer(-1e-9) if margin_m > 0 else inflated
    # Offset by the inflation's own reach (Obstacle.inflated buffers slightly more than margin_m).
    reach = inflation_reach_m(margin_m)
    candidate = obstacle.geometry.buffer(reach, join_style="mitre", mitre_limit=_FENCE_MITRE_LIMIT) \
        if margin_m > 0 else obstacle.geometry
    if _vertex_count(candidate) <= max_vertices and candidate.contains(target):
        return orient(candidate)
    hull = inflated.convex_hull
    if hull.area - inflated.area <= 1e-9 * max(hull.area, 1.0) + 1e-12:
        return orient(_circumscribed_ngon(inflated, max_vertices))
    tolerance = max(reach, 1e-3) * 0.25
    for _ in range(40):
        simplified = inflated.simplify(tolerance, preserve_topology=True)
        grown = simplified.buffer(tolerance, join_style="mitre", mitre_limit=_FENCE_MITRE_LIMIT)
        grown = grown.simplify(0.0)
        if isinstance(grown, Polygon) and _vertex_count(grown) <= max_vertices and grown.contains(target):
            return orient(grown)
        tolerance *= 1.5
    return orient(_circumscribed_ngon(inflated, max_vertices))


def fence_items(scenario: Scenario, *, margin_m: float) -> list[MissionItem]:
    """FENCE items for ``scenario`` (already scaled): the bounds as an inclusion polygon, then one
    exclusion polygon per non-circle obstacle inflated by ``margin_m`` (<= FENCE_MAX_VERTICES
    vertices, a superset of the round inflation), then one exclusion circle per circle obstacle
    (radius: the farthest vertex of its inflated circumscribing polygon). Frame MAV_FRAME_GLOBAL.

    The default margin (plan_to_mission) is the flight margin, half the planning margin: a path
    the planner keeps ``margin`` away is then never inside the fence, even with the polygon's
    superset slack (the mitre corners reach 1.5 x the fence margin), and a breach means the same
    as a failed verification.
    """
    origin = scenario.origin
    polygons: list[tuple[int, Polygon]] = [
        (mavlink2.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, orient(scenario.bounds))]
    circles: list[tuple[Point, float]] = []
    for obstacle in scenario.obstacles:
        if obstacle.kind == "circle" and obstacle.center is not None and obstacle.radius_m is not None:
            # the farthest vertex of the inflated circumscribing polygon: contains it entirely
            outline = np.asarray(obstacle.inflated(margin_m).exterior.coords)
            circles.append((obstacle.center, float(np.max(np.hypot(*(outline - obstacle.center).T)))))
        else:
            polygons.append((mavlink2.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION, fence_polygon(obstacle, margin_m)))
    items = []
    for command, polygon in polygons:
        coords = np.asarray(polygon.exterior.coords)[:-1]
        lat, lon, _ = local_to_geodetic(coords[:, 0], coords[:, 1], origin)
        for la, lo in zip(deg_to_e7(lat), deg_to_e7(lon)):
            items.append(MissionItem(seq=0, frame=FRAME_FENCE, command=command, param1=float(len(coords)),
                                     x=int(la), y=int(lo), mission_type=FENCE))
    for center, radius in circles:
        la, lo = local_to_e7(center[0], center[1], origin)
        items.append(MissionItem(seq=0, frame=FRAME_FENCE, command=mavlink2.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION,
                                 param1=float(radius), x=la, y=lo, mission_type=FENCE))
    return [it.with_seq(s) for s, it in enumerate(items)]


@dataclass(frozen=True)
class FenceShape:
    """One fence region in the local frame, rebuilt from FENCE items."""

    inclusion: bool
    kind: str  # "polygon" | "circle"
    geometry: Polygon  # the polygon, or the circle as a 64-gon circumscribing it
    center: tuple[float, float] | None = None
    radius_m: float | None = None


_POLYGON_COMMANDS = {mavlink2.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION: True,
                     mavlink2.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION: False}
_CIRCLE_COMMANDS = {mavlink2.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION: True,
                    mavlink2.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION: False}


def fence_items_to_shapes(items, origin: Origin) -> list[FenceShape]:
    """FENCE items (as uploaded or read back) to local shapes, in item order. Raises InputError on
    a polygon whose vertex count (param1) does not match its run of vertex items."""
    shapes = []
    items = list(items)
    i = 0
    while i < len(items):
        it = items[i]
        if it.command in _POLYGON_COMMANDS:
            count = int(round(it.param1))
            run = items[i:i + count]
            if count < 3 or len(run) < count or any(r.command != it.command for r in run):
                raise InputError(f"fence item {it.seq}: polygon of {count} vertices is incomplete")
            x, y = e7_to_local([r.x for r in run], [r.y for r in run], origin)
            shapes.append(FenceShape(inclusion=_POLYGON_COMMANDS[it.command], kind="polygon",
                                     geometry=Polygon(np.column_stack([x, y]))))
            i += count
        elif it.command in _CIRCLE_COMMANDS:
            x, y = e7_to_local(it.x, it.y, origin)
            center = (float(x), float(y))
            shapes.append(FenceShape(inclusion=_CIRCLE_COMMANDS[it.command], kind="circle",
                                     geometry=Point(center).buffer(it.param1 / math.cos(math.pi / 64), quad_segs=16),
                                     center=center, radius_m=float(it.param1)))
            i += 1
        else:
            i += 1  # return point and anything else: not a region
    return shapes
