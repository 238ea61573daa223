"""Zones from a GeoJSON file (RFC 7946: longitude, latitude in WGS-84 degrees).

    read_geojson(path) -> [Zone]

Parsing and the structural checks of RFC 7946 (types, rings of at least four positions, closed
rings) are the ``geojson`` package's (``geojson.loads`` and ``is_valid`` / ``errors()``); shapely
builds the shapes (``shapely.geometry.shape``) from the numbers as written: geojson's objects round
every coordinate to 6 decimals (its DEFAULT_PRECISION, up to 11 cm), so the shapes are built from
the standard library's parse of the same text, not from them. Accepted: a FeatureCollection, a Feature or a bare
geometry; Polygon and MultiPolygon (holes are free space), and Point with a ``radius_m`` property
(a circle). Feature properties read: ``name``, ``radius_m``, ``margin_m``, ``floor_m``,
``ceiling_m`` (metres; floor and ceiling above home), each number through habc_mission.validate.
"""
from __future__ import annotations

import json
from pathlib import Path

from shapely.geometry import shape

from .. import validate
from ..errors import InputError
from ..missionfiles.common import read_text
from .zones import Zone, check_band, check_polygon, polygons_of

AREA_TYPES = ("Polygon", "MultiPolygon")


def _geojson():
    try:
        import geojson
    except ImportError:  # pragma: no cover - a dependency of the package
        raise InputError("GeoJSON zones need the geojson package: pip install 'geojson>=3.1'") from None
    return geojson


def read_geojson(path: str | Path) -> list[Zone]:
    """Every Polygon, MultiPolygon and Point-with-radius of a GeoJSON file as zones, in file order."""
    geojson = _geojson()
    source = str(path)
    text = read_text(Path(path))
    try:
        checked = geojson.loads(text)
        document = json.loads(text)
    except ValueError as error:  # json.JSONDecodeError, and geojson's refusal of NaN / Infinity
        raise InputError(f"{source}: not valid JSON: {str(error).splitlines()[0]}") from None
    except RecursionError:
        raise InputError(f"{source}: JSON nested too deeply to be GeoJSON") from None
    if not isinstance(checked, geojson.base.GeoJSON):
        raise InputError(f"{source}: not GeoJSON: expected an object with a GeoJSON \"type\"")
    if not checked.is_valid:
        raise InputError(f"{source}: invalid GeoJSON: {_first_error(checked.errors())}")
    features = _features(document, source)
    if not features:
        raise InputError(f"{source}: no features: an empty FeatureCollection has no zones")
    zones = []
    for where, geometry, properties in features:
        zones += _zones(where, geometry, properties)
    return zones


def _first_error(errors) -> str:
    """geojson's errors() is a string, a list or a dict of them, nested as the document is."""
    while isinstance(errors, (list, dict)):
        errors = next((e for e in (errors.values() if isinstance(errors, dict) else errors) if e), "")
    return str(errors) or "not RFC 7946"


def _features(document: dict, source: str) -> list[tuple[str, dict, dict]]:
    """(where, geometry, properties) of each feature (or of a bare geometry) of a checked document."""
    if document["type"] == "FeatureCollection":
        return [(f"{source}: features[{n}]", f.get("geometry"), f.get("properties") or {})
                for n, f in enumerate(validate.sized(document["features"], f"{source}: features",
                                                     validate.MAX_ITEMS, what="features"))]
    if document["type"] == "Feature":
        return [(source, document.get("geometry"), document.get("properties") or {})]
    return [(source, document, {})]


def _zones(where: str, geometry, properties: dict) -> list[Zone]:
    if geometry is None:
        raise InputError(f"{where}: a feature without a geometry")
    kind = geometry.get("type")
    name = properties.get("name")
    name = str(name) if name not in (None, "") else where.rsplit(": ", 1)[-1]
    margin = properties.get("margin_m")
    common = dict(
        margin_m=None if margin is None else validate.length(margin, f"{where}: margin_m", low=0.0),
        **dict(zip(("floor_m", "ceiling_m"),
                   check_band(properties.get("floor_m"), properties.get("ceiling_m"), where))))
    if kind == "Point":
        lon, lat = geometry["coordinates"][:2]
        radius = properties.get("radius_m")
        if radius is None:
            raise InputError(f"{where}: a Point zone needs a radius_m property (metres)")
        radius = validate.length(radius, f"{where}: radius_m", high=validate.MAX_FENCE_RADIUS_M)
        center = (validate.latitude(lat, f"{where}: coordinates[1]"), validate.longitude(lon, f"{where}: coordinates[0]"))
        return [Zone(name=name, where=where, center_deg=center, radius_m=radius, **common)]
    if kind not in AREA_TYPES:
        raise InputError(f"{where}: a {kind} is not a zone (expected {', '.join(AREA_TYPES)} or a Point with radius_m)")
    parts = polygons_of(shape(geometry))
    zones = []
    for n, part in enumerate(parts):
        label = where if len(parts) == 1 else f"{where} part {n + 1}"
        zones.append(Zone(name=name if len(parts) == 1 else f"{name} part {n + 1}", where=label,
                          shape_deg=check_polygon(part, label), **common))
    return zones
