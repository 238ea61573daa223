"""Zones from KML / KMZ polygons (Google Earth, ground stations' exports).

    read_kml_zones(path) -> [Zone]

Reading is habc_mission.missionfiles.kml's (fastkml): every Polygon placemark, folders and
MultiGeometry parts included; unlike a fence, a zone keeps its inner boundaries as holes.
Altitudes in the coordinates are ignored (KML has no altitude band of its own).
"""
from __future__ import annotations

from pathlib import Path

from shapely.geometry import shape

from ..missionfiles.kml import kml_polygons
from .zones import Zone, check_polygon


def read_kml_zones(path: str | Path) -> list[Zone]:
    """Every polygon of a KML / KMZ file as a zone named after its placemark."""
    zones = []
    for label, polygon in kml_polygons(path):
        where = f"{path}: placemark {label}"
        flat = shape(polygon)  # fastkml's geometry (pygeoif) to shapely
        if flat.has_z:
            flat = shape({"type": "Polygon", "coordinates": [[c[:2] for c in ring] for ring in
                                                             flat.__geo_interface__["coordinates"]]})
        zones.append(Zone(name=label.strip("'"), where=where,
                          shape_deg=check_polygon(flat, where)))
    return zones
