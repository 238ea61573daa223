"""Buildings from an OpenStreetMap extract (.osm.pbf) as zones.

    read_osm_buildings(path, bbox_deg=None) -> [Zone]

Reading is pyrosm's (``OSM(path, bounding_box=...).get_buildings()``, an optional dependency:
``pip install 'habc-mission[osm]'``). A footprint is a zone named after the building (its
``name`` tag, else ``building <osm id>``); a multipolygon building is one zone per part, its
inner rings (courtyards) as holes. OpenStreetMap data is surveyed, not drawn as a zone: a
footprint whose rings cross themselves is repaired with shapely's ``make_valid`` and one with more
vertices than validate.MAX_POLYGON_VERTICES is replaced by a simplified polygon that contains it
(``outline_within_limit``); both are counted in ``OsmBuildings`` and said by the caller.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import shapely
from shapely.geometry import Polygon

from .. import validate
from ..errors import InputError
from .zones import Zone, check_polygon, polygons_of

SIMPLIFY_STEPS_M = (0.05, 0.1, 0.2, 0.5, 1.0, 2.0, 5.0)  # outline growth tried, in metres
METRES_PER_DEGREE = 111_320.0  # of latitude; enough to size a simplification tolerance


@dataclass(frozen=True)
class OsmBuildings:
    zones: tuple[Zone, ...]
    repaired: int  # footprints made valid by make_valid
    simplified: int  # footprints replaced by a containing polygon within the vertex limit


def _pyrosm():
    try:
        import pyrosm
        import pyrosm.exceptions
    except ImportError:
        raise InputError("OpenStreetMap extracts need pyrosm: pip install 'habc-mission[osm]'") from None
    return pyrosm


def check_bbox(bbox_deg, where: str) -> tuple[float, float, float, float]:
    """[min_lon, min_lat, max_lon, max_lat] (GeoJSON's bbox order), each through validate."""
    values = validate.sized(list(bbox_deg), where, 4, what="numbers")
    if len(values) != 4:
        raise InputError(f"{where}: expected min_lon,min_lat,max_lon,max_lat, got {len(values)} numbers")
    west, east = (validate.longitude(v, where) for v in (values[0], values[2]))
    south, north = (validate.latitude(v, where) for v in (values[1], values[3]))
    if not (west < east and south < north):
        raise InputError(f"{where}: min_lon,min_lat must be below max_lon,max_lat, got {values}")
    return west, south, east, north


def read_osm_buildings(path: str | Path, bbox_deg=None) -> OsmBuildings:
    """The building footprints of an .osm.pbf (within ``bbox_deg`` if given) as zones."""
    source = str(path)
    if not validate.is_file(path):
        raise InputError(f"{source}: no such file")
    pyrosm = _pyrosm()
    box = None if bbox_deg is None else list(check_bbox(bbox_deg, f"{source}: bbox"))
    try:
        # With a box, a multipolygon building half outside it would come back cut along the box
        # (pyrosm warns): complete_relations keeps its whole outline, so no building is made smaller.
        frame = pyrosm.OSM(source, bounding_box=box, complete_relations=box is not None).get_buildings()
    except (OSError, ValueError, RuntimeError, pyrosm.exceptions.PBFException) as error:  # not a PBF, truncated
        raise InputError(f"{source}: not a readable OpenStreetMap extract: {str(error).splitlines()[0]}") from None
    if frame is None or len(frame) == 0:
        raise InputError(f"{source}: no buildings" + (" in the bbox" if box else ""))
    zones, repaired, simplified = [], 0, 0
    names = frame["name"] if "name" in frame else [None] * len(frame)
    for osm_id, name, geometry in zip(frame["id"], names, frame.geometry):
        label = str(name) if isinstance(name, str) and name else f"building {osm_id}"
        if not geometry.is_valid:
            geometry = shapely.make_valid(geometry)
            repaired += 1
        parts = [p for p in _polygon_parts(geometry) if p.area > 0]
        for n, part in enumerate(parts):
            outline = outline_within_limit(part)
            simplified += outline is not part
            zone_name = label if len(parts) == 1 else f"{label} part {n + 1}"
            where = f"{source}: {zone_name}"
            zones.append(Zone(name=zone_name, where=where, shape_deg=check_polygon(outline, where)))
    return OsmBuildings(zones=tuple(zones), repaired=repaired, simplified=simplified)


def _polygon_parts(geometry) -> list[Polygon]:
    """The polygons of what make_valid returns (it may add lines or points where a ring folded)."""
    if isinstance(geometry, Polygon):
        return [geometry]
    return [p for g in getattr(geometry, "geoms", []) for p in _polygon_parts(g)] \
        if geometry.geom_type != "MultiPolygon" else polygons_of(geometry)


def _vertex_count(polygon: Polygon) -> int:
    return sum(len(r.coords) - 1 for r in [polygon.exterior, *polygon.interiors])


def outline_within_limit(polygon: Polygon) -> Polygon:
    """``polygon`` itself if within validate.MAX_POLYGON_VERTICES, else the first outline grown by
    one of SIMPLIFY_STEPS_M (mitred) and simplified by the same tolerance that still contains it
    and is within the limit (so clearance from it is never optimistic); the convex hull last."""
    if _vertex_count(polygon) <= validate.MAX_POLYGON_VERTICES:
        return polygon
    for step_m in SIMPLIFY_STEPS_M:
        tolerance = step_m / METRES_PER_DEGREE
        candidate = polygon.buffer(tolerance, join_style="mitre", mitre_limit=2.0).simplify(tolerance)
        if (isinstance(candidate, Polygon) and _vertex_count(candidate) <= validate.MAX_POLYGON_VERTICES
                and candidate.is_valid and candidate.contains(polygon)):
            return candidate
    return polygon.convex_hull.simplify(0.0)
