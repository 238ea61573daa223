"""Geofence built from FENCE mission items, and the breach test the vehicle runs every tick.

Item encoding as https://mavlink.io/en/services/geofence.html and the MAV_CMD definitions say:

- MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION / _EXCLUSION (5001 / 5002): one item per vertex,
  param1 = vertex count of the polygon (the same on every vertex of one polygon), param2 =
  inclusion group (inclusion only), x / y = latitude / longitude in degE7.
- MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION / _EXCLUSION (5003 / 5004): param1 = radius in metres,
  param2 = inclusion group (inclusion only), x / y = centre.
- MAV_CMD_NAV_FENCE_RETURN_POINT (5000): where to go on a breach (at most one).

Semantics (MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, param2): the vehicle must be inside all
inclusion zones of at least one group, and outside every exclusion zone.

Geometry is a local flat-earth (equirectangular) projection around the first fence point, exact
enough for fences of a few kilometres; shapely does the point-in-polygon test.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Protocol, Sequence

import shapely
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

POLYGON_INCLUSION = mavlink2.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
POLYGON_EXCLUSION = mavlink2.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION
CIRCLE_INCLUSION = mavlink2.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION
CIRCLE_EXCLUSION = mavlink2.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION
RETURN_POINT = mavlink2.MAV_CMD_NAV_FENCE_RETURN_POINT
FENCE_COMMANDS = frozenset(
    {POLYGON_INCLUSION, POLYGON_EXCLUSION, CIRCLE_INCLUSION, CIRCLE_EXCLUSION, RETURN_POINT}
)

EARTH_RADIUS_M = 6_378_137.0
MAX_POLYGON_VERTICES = 1000


class FenceError(ValueError):
    """A FENCE item list that does not describe a valid fence; ``result`` is a MAV_MISSION_RESULT."""

    def __init__(self, result: int, seq: int, reason: str) -> None:
        super().__init__(f"fence item {seq}: {reason}")
        self.result = result
        self.seq = seq


class FenceItemLike(Protocol):
    seq: int
    command: int
    param1: float
    param2: float
    x: int
    y: int


@dataclass(frozen=True)
class Polygon:
    inclusion: bool
    group: int
    vertices_deg: tuple[tuple[float, float], ...]  # (lat_deg, lon_deg)
    first_seq: int


@dataclass(frozen=True)
class Circle:
    inclusion: bool
    group: int
    centre_deg: tuple[float, float]
    radius_m: float
    seq: int


@dataclass(frozen=True)
class Fence:
    """A set of inclusion/exclusion polygons and circles, optional return point and altitude cap."""

    polygons: tuple[Polygon, ...] = ()
    circles: tuple[Circle, ...] = ()
    return_point_deg: tuple[float, float] | None = None
    alt_max_m: float | None = None
    _origin_deg: tuple[float, float] = (0.0, 0.0)
    _shapes: tuple = field(default=(), repr=False, compare=False)

    @classmethod
    def from_items(cls, items: Sequence[FenceItemLike], *, alt_max_m: float | None = None) -> "Fence":
        """Parse FENCE items; raises FenceError naming the first bad item and its MAV_MISSION_RESULT."""
        polygons: list[Polygon] = []
        circles: list[Circle] = []
        return_point: tuple[float, float] | None = None
        i = 0
        while i < len(items):
            item = items[i]
            if item.command not in FENCE_COMMANDS:
                raise FenceError(mavlink2.MAV_MISSION_UNSUPPORTED, item.seq,
                                 f"command {item.command} is not a fence command")
            lat_deg, lon_deg = _item_lat_lon_deg(item)
            if item.command in (POLYGON_INCLUSION, POLYGON_EXCLUSION):
                count = _vertex_count(item)
                if i + count > len(items):
                    raise FenceError(mavlink2.MAV_MISSION_INVALID_PARAM1, item.seq,
                                     f"polygon of {count} vertices but only {len(items) - i} items left")
                vertices = []
                for vertex in items[i:i + count]:
                    if vertex.command != item.command or not _same_count(vertex.param1, count):
                        raise FenceError(mavlink2.MAV_MISSION_INVALID_PARAM1, vertex.seq,
                                         f"vertex does not continue the {count}-vertex polygon "
                                         f"started at item {item.seq}")
                    vertices.append(_item_lat_lon_deg(vertex))
                inclusion = item.command == POLYGON_INCLUSION
                polygons.append(Polygon(inclusion, _group(item) if inclusion else 0,
                                        tuple(vertices), item.seq))
                i += count
                continue
            if item.command in (CIRCLE_INCLUSION, CIRCLE_EXCLUSION):
                radius_m = float(item.param1)
                if not math.isfinite(radius_m) or radius_m <= 0.0:
                    raise FenceError(mavlink2.MAV_MISSION_INVALID_PARAM1, item.seq,
                                     f"circle radius {item.param1} m must be positive")
                inclusion = item.command == CIRCLE_INCLUSION
                circles.append(Circle(inclusion, _group(item) if inclusion else 0,
                                      (lat_deg, lon_deg), radius_m, item.seq))
            else:  # RETURN_POINT
                if return_point is not None:
                    raise FenceError(mavlink2.MAV_MISSION_INVALID, item.seq, "second return point")
                return_point = (lat_deg, lon_deg)
            i += 1
        return cls.build(polygons=polygons, circles=circles, return_point_deg=return_point,
                         alt_max_m=alt_max_m)

    @classmethod
    def build(cls, *, polygons: Sequence[Polygon] = (), circles: Sequence[Circle] = (),
              return_point_deg: tuple[float, float] | None = None,
              alt_max_m: float | None = None) -> "Fence":
        points = [v for p in polygons for v in p.vertices_deg] + [c.centre_deg for c in circles]
        origin = points[0] if points else (return_point_deg or (0.0, 0.0))
        shapes = []
        for polygon in polygons:
            xy = [lat_lon_to_local_m(lat, lon, origin) for lat, lon in polygon.vertices_deg]
            shape = shapely.Polygon(xy)
            if not shape.is_valid:
                shape = shape.buffer(0)  # self-intersecting input: use its area, like a GCS would draw it
            shapely.prepare(shape)
            shapes.append(shape)
        return cls(tuple(polygons), tuple(circles), return_point_deg, alt_max_m, origin, tuple(shapes))

    @property
    def empty(self) -> bool:
        return not self.polygons and not self.circles and self.alt_max_m is None

    def breach(self, lat_deg: float, lon_deg: float, alt_m: float) -> str | None:
        """Why the position breaches the fence (None when inside it). ``alt_m`` is above home."""
        if self.alt_max_m is not None and alt_m > self.alt_max_m:
            return f"altitude {alt_m:.1f} m above fence maximum {self.alt_max_m:.1f} m"
        x_m, y_m = lat_lon_to_local_m(lat_deg, lon_deg, self._origin_deg)
        point = shapely.Point(x_m, y_m)
        for polygon, shape in zip(self.polygons, self._shapes):
            if not polygon.inclusion and shape.contains(point):
                return f"inside exclusion polygon at item {polygon.first_seq}"
        for circle in self.circles:
            if not circle.inclusion and _distance_m(lat_deg, lon_deg, circle.centre_deg) < circle.radius_m:
                return f"inside exclusion circle at item {circle.seq}"
        groups: dict[int, list[str]] = {}
        for polygon, shape in zip(self.polygons, self._shapes):
            if polygon.inclusion:
                outside = not shape.covers(point)
                groups.setdefault(polygon.group, []).append(
                    f"outside inclusion polygon at item {polygon.first_seq}" if outside else "")
        for circle in self.circles:
            if circle.inclusion:
                outside = _distance_m(lat_deg, lon_deg, circle.centre_deg) > circle.radius_m
                groups.setdefault(circle.group, []).append(
                    f"outside inclusion circle at item {circle.seq}" if outside else "")
        if not groups:
            return None
        reasons = {group: [r for r in results if r] for group, results in groups.items()}
        if any(not r for r in reasons.values()):
            return None  # inside every zone of at least one group
        first = min(reasons)
        return reasons[first][0] if len(reasons) == 1 else f"{reasons[first][0]} (and every other group)"


def lat_lon_to_local_m(lat_deg: float, lon_deg: float, origin_deg: tuple[float, float]) -> tuple[float, float]:
    """Equirectangular projection: (east_m, north_m) of a point relative to ``origin_deg``."""
    lat0, lon0 = origin_deg
    d_lon = (lon_deg - lon0 + 180.0) % 360.0 - 180.0
    east_m = math.radians(d_lon) * EARTH_RADIUS_M * math.cos(math.radians(lat0))
    north_m = math.radians(lat_deg - lat0) * EARTH_RADIUS_M
    return east_m, north_m


def _distance_m(lat_deg: float, lon_deg: float, centre_deg: tuple[float, float]) -> float:
    """Haversine great-circle distance."""
    lat1, lon1 = map(math.radians, centre_deg)
    lat2, lon2 = math.radians(lat_deg), math.radians(lon_deg)
    h = math.sin((lat2 - lat1) / 2) ** 2 + math.cos(lat1) * math.cos(lat2) * math.sin((lon2 - lon1) / 2) ** 2
    return 2 * EARTH_RADIUS_M * math.asin(min(1.0, math.sqrt(h)))


def _item_lat_lon_deg(item: FenceItemLike) -> tuple[float, float]:
    lat_deg, lon_deg = item.x / 1e7, item.y / 1e7
    if not -90.0 <= lat_deg <= 90.0:
        raise FenceError(mavlink2.MAV_MISSION_INVALID_PARAM5_X, item.seq, f"latitude {lat_deg} out of range")
    if not -180.0 <= lon_deg <= 180.0:
        raise FenceError(mavlink2.MAV_MISSION_INVALID_PARAM6_Y, item.seq, f"longitude {lon_deg} out of range")
    return lat_deg, lon_deg


def _vertex_count(item: FenceItemLike) -> int:
    count = float(item.param1)
    if not math.isfinite(count) or count != int(count) or not 3 <= count <= MAX_POLYGON_VERTICES:
        raise FenceError(mavlink2.MAV_MISSION_INVALID_PARAM1, item.seq,
                         f"polygon vertex count {item.param1} must be an integer in 3..{MAX_POLYGON_VERTICES}")
    return int(count)


def _same_count(param1: float, count: int) -> bool:
    return math.isfinite(param1) and int(param1) == count and param1 == int(param1)


def _group(item: FenceItemLike) -> int:
    group = float(item.param2)
    if not math.isfinite(group) or group < 0 or group != int(group):
        raise FenceError(mavlink2.MAV_MISSION_INVALID_PARAM2, item.seq,
                         f"inclusion group {item.param2} must be a non-negative integer")
    return int(group)
