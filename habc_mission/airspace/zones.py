"""Zones: no-fly regions (and flyable bounds) in geodetic coordinates, as the readers return them.

A zone is a polygon (holes allowed: a courtyard is free space) or a circle, in WGS-84 degrees,
shapely's x = longitude and y = latitude (GeoJSON's order). Its optional altitude band
(``floor_m`` .. ``ceiling_m``, metres above home) says where it blocks; its optional ``margin_m``
asks for more clearance than the flight's margin.

    check_polygon(shape, where) -> Polygon        (valid, in range, within the vertex limit)
    blocks_at(zone, low_m, high_m, margin_m) -> bool
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import shapely
from shapely.geometry import Polygon
from shapely.geometry.polygon import orient
from shapely.ops import split
from shapely.validation import explain_validity

from .. import validate
from ..errors import InputError


@dataclass(frozen=True)
class Zone:
    """One zone from a file. ``shape_deg`` is a Polygon (lon, lat degrees) or None for a circle."""

    name: str
    where: str  # file and place in it, for messages: "zones.geojson: features[2]"
    shape_deg: Polygon | None = None
    center_deg: tuple[float, float] | None = None  # circle: (lat, lon)
    radius_m: float | None = None
    inclusion: bool = False  # True: the flyable area (a .plan inclusion fence), not an obstacle
    margin_m: float | None = None  # clearance this zone asks for, if more than the flight's margin
    floor_m: float | None = None  # altitude band above home; None = unbounded
    ceiling_m: float | None = None

    @property
    def is_circle(self) -> bool:
        return self.shape_deg is None

    def points_deg(self) -> list[tuple[float, float]]:
        """(lat, lon) of every vertex (or the centre of a circle), for choosing the map's origin."""
        if self.is_circle:
            return [self.center_deg]
        rings = [self.shape_deg.exterior, *self.shape_deg.interiors]
        return [(lat, lon) for ring in rings for lon, lat in ring.coords[:-1]]


def blocks_at(zone: Zone, low_m: float | None, high_m: float | None, margin_m: float) -> bool:
    """Whether ``zone`` blocks flight between ``low_m`` and ``high_m`` above home (None: the height
    is unknown, e.g. a terrain-relative item, so every zone blocks). The band is widened by the
    margin: flying 1 m over a zone's ceiling keeps no margin either."""
    if low_m is None or high_m is None:
        return True
    floor = -math.inf if zone.floor_m is None else zone.floor_m - margin_m
    ceiling = math.inf if zone.ceiling_m is None else zone.ceiling_m + margin_m
    return floor <= high_m and low_m <= ceiling


def check_polygon(shape, where: str) -> Polygon:
    """A zone polygon (lon, lat) as the readers accept it: every ring of at least 3 distinct vertices,
    latitudes and longitudes in range, simple rings (no self-intersection), a positive area, at most
    validate.MAX_POLYGON_VERTICES vertices over all its rings; exterior counter-clockwise."""
    if not isinstance(shape, Polygon) or shape.is_empty:
        raise InputError(f"{where}: expected a polygon, got {getattr(shape, 'geom_type', type(shape).__name__)}")
    rings = [shape.exterior, *shape.interiors]
    count = sum(len(ring.coords) - 1 for ring in rings)
    if count > validate.MAX_POLYGON_VERTICES:
        raise InputError(f"{where}: {count} vertices, at most {validate.MAX_POLYGON_VERTICES} per zone are supported")
    for n, ring in enumerate(rings):
        name = "outer ring" if n == 0 else f"hole {n}"
        if len(set(ring.coords)) < 3:
            raise InputError(f"{where}: {name}: a ring needs at least 3 distinct vertices")
        for lon, lat in ring.coords:
            validate.latitude(lat, f"{where}: {name}")
            validate.longitude(lon, f"{where}: {name}")
    if not shape.is_valid:
        raise InputError(f"{where}: invalid polygon: {explain_validity(shape)}")
    if shape.area <= 0:
        raise InputError(f"{where}: invalid polygon: zero area")
    return orient(shape, sign=1.0)


def check_band(floor_m, ceiling_m, where: str) -> tuple[float | None, float | None]:
    """The optional altitude band, each end checked by validate.altitude, floor below ceiling."""
    floor = None if floor_m is None else validate.altitude(floor_m, f"{where}: floor_m", what="floor")
    ceiling = None if ceiling_m is None else validate.altitude(ceiling_m, f"{where}: ceiling_m", what="ceiling")
    if floor is not None and ceiling is not None and floor >= ceiling:
        raise InputError(f"{where}: floor_m {floor:g} must be below ceiling_m {ceiling:g}")
    return floor, ceiling


def polygons_of(geometry) -> list[Polygon]:
    """The polygons of a Polygon or MultiPolygon (a MultiPolygon zone is one zone per part)."""
    return list(getattr(geometry, "geoms", [geometry]))


def hole_free_parts(polygon: Polygon) -> list[Polygon]:
    """``polygon`` cut into pieces without holes (whose union is the polygon), for a ground
    station's geofence, whose polygons have none: each hole is split by a north-south line through
    a point inside it, until no piece has one."""
    pending, done = [polygon], []
    while pending:
        piece = pending.pop()
        if not piece.interiors:
            done.append(orient(piece, sign=1.0))
            continue
        x = Polygon(piece.interiors[0]).representative_point().x
        _, y0, _, y1 = piece.bounds
        cut = shapely.LineString([(x, y0 - 1.0), (x, y1 + 1.0)])
        parts = split(piece, cut).geoms
        pending.extend(p for p in parts if isinstance(p, Polygon) and p.area > 0)
    return done
