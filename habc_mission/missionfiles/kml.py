"""Polygons from KML and KMZ files (Google Earth, QGroundControl's and Mission Planner's exports).

    read_kml(path) -> Mission    every Polygon placemark's outer boundary as an inclusion fence
    kml_polygons(path) -> [(label, polygon)]   every polygon as fastkml reads it, holes included

QGroundControl imports a KML polygon as a fence or survey polygon: the outer boundary of the
Polygon, its closing vertex (KML repeats the first) dropped, altitudes ignored; it takes the first
polygon of the file, we take every one (folders included, MultiGeometry parts too), in the order
fastkml lists them (a container's sub-folders may come before its own placemarks; the order of
fence polygons means nothing to the vehicle). A .kmz is a zip archive; the KML read is
``doc.kml`` or else its first ``.kml`` member.
Parsing is fastkml's; holes (inner boundaries) are refused, since a fence polygon has none.
"""
from __future__ import annotations

import zipfile
from pathlib import Path

from ..errors import InputError
from ..mission.items import Mission
from .zones import MIN_POLYGON_VERTICES, numbered, polygon_items


def _fastkml():
    try:
        from fastkml import kml
    except ImportError:  # pragma: no cover - a dependency of the package
        raise InputError("KML files need fastkml: pip install 'fastkml>=1.0'") from None
    return kml


def _kml_bytes(path: Path) -> bytes:
    try:
        if path.suffix.lower() != ".kmz":
            return path.read_bytes()
        with zipfile.ZipFile(path) as archive:
            names = [n for n in archive.namelist() if n.lower().endswith(".kml")]
            if not names:
                raise InputError(f"{path}: a KMZ without a .kml file inside")
            return archive.read("doc.kml" if "doc.kml" in names else names[0])
    except OSError as error:
        raise InputError(f"{path}: cannot read: {error.strerror or error}") from None
    except zipfile.BadZipFile:
        raise InputError(f"{path}: not a KMZ (zip) archive") from None


def _placemarks(feature):
    for child in getattr(feature, "features", None) or []:
        if getattr(child, "geometry", None) is not None:
            yield child
        yield from _placemarks(child)


def _polygons(geometry):
    if geometry.geom_type == "Polygon":
        yield geometry
    for part in getattr(geometry, "geoms", ()):
        yield from _polygons(part)


def _vertices(path: Path, name: str, polygon) -> list[tuple[float, float]]:
    if list(polygon.interiors):
        raise InputError(f"{path}: placemark {name}: a polygon with holes cannot be a fence")
    coords = [(c[1], c[0]) for c in polygon.exterior.coords]  # KML is lon,lat[,alt]
    if len(coords) > 1 and coords[0] == coords[-1]:
        coords = coords[:-1]
    if len(coords) < MIN_POLYGON_VERTICES:
        raise InputError(f"{path}: placemark {name}: a polygon needs at least {MIN_POLYGON_VERTICES} vertices, "
                         f"got {len(coords)}")
    bad = next(((lat, lon) for lat, lon in coords if abs(lat) > 90 or abs(lon) > 180), None)
    if bad is not None:
        raise InputError(f"{path}: placemark {name}: latitude/longitude {bad[0]}, {bad[1]} out of range")
    return coords


def kml_polygons(path: str | Path) -> list[tuple[str, object]]:
    """(label, polygon) of every polygon of a KML / KMZ file, holes kept (habc_mission.airspace
    reads zones from them): the label is the placemark's name in quotes or ``#n``; the polygon is
    fastkml's (lon, lat[, alt]), which shapely.geometry.shape takes."""
    path = Path(path)
    kml = _fastkml()
    try:
        document = kml.KML.from_string(_kml_bytes(path))
    except (SyntaxError, AssertionError, ValueError, TypeError) as error:  # XML syntax (lxml and ElementTree), fastkml
        first = str(error).splitlines()[0] if str(error) else type(error).__name__
        raise InputError(f"{path}: not a readable KML document: {first}") from None
    found = []
    for n, placemark in enumerate(_placemarks(document)):
        name = repr(placemark.name) if placemark.name else f"#{n + 1}"
        found += [(name, polygon) for polygon in _polygons(placemark.geometry)]
    if not found:
        raise InputError(f"{path}: no Polygon placemark")
    return found


def read_kml(path: str | Path) -> Mission:
    """Every polygon of a KML / KMZ file as an inclusion fence polygon."""
    items = []
    for name, polygon in kml_polygons(path):
        items += polygon_items(_vertices(Path(path), name, polygon), inclusion=True)
    return Mission(items=[], fence_items=numbered(items))
