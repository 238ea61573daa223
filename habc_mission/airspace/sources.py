"""Which reader a zone file gets, by its name.

    read_zones(path, bbox_deg=None) -> ZoneSet
    ZONE_SUFFIXES                              (.geojson, .json, .kml, .kmz, .plan, .osm.pbf)
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from ..errors import InputError
from .geojson_zones import read_geojson
from .kml_zones import read_kml_zones
from .osm_zones import read_osm_buildings
from .plan_zones import read_plan_zones
from .zones import Zone

ZONE_SUFFIXES = (".geojson", ".json", ".kml", ".kmz", ".plan", ".osm.pbf")


@dataclass(frozen=True)
class ZoneSet:
    """The zones of one or more files, and what was done to them on the way in."""

    zones: tuple[Zone, ...]
    notes: tuple[str, ...] = ()  # e.g. "12 building footprints repaired with make_valid"

    def __add__(self, other: "ZoneSet") -> "ZoneSet":
        return ZoneSet(self.zones + other.zones, self.notes + other.notes)


def read_zones(path: str | Path, bbox_deg=None) -> ZoneSet:
    """The zones of one file; ``bbox_deg`` (min_lon, min_lat, max_lon, max_lat) only for .osm.pbf."""
    name = str(path).lower()
    if bbox_deg is not None and not name.endswith(".osm.pbf"):
        raise InputError(f"{path}: a bbox is only for an OpenStreetMap extract (.osm.pbf)")
    if name.endswith(".osm.pbf"):
        found = read_osm_buildings(path, bbox_deg)
        notes = []
        if found.repaired:
            notes.append(f"{path}: {found.repaired} building footprints with crossing rings repaired (make_valid)")
        if found.simplified:
            notes.append(f"{path}: {found.simplified} footprints over the vertex limit replaced by a "
                         "simplified outline that contains them")
        return ZoneSet(found.zones, tuple(notes))
    if name.endswith((".geojson", ".json")):
        return ZoneSet(tuple(read_geojson(path)))
    if name.endswith((".kml", ".kmz")):
        return ZoneSet(tuple(read_kml_zones(path)))
    if name.endswith(".plan"):
        return ZoneSet(tuple(read_plan_zones(path)))
    raise InputError(f"{path}: not a zone file (expected {', '.join(ZONE_SUFFIXES)})")


def read_zone_files(paths, bbox_deg=None) -> ZoneSet:
    """The zones of several files, in order (``bbox_deg`` applies to the .osm.pbf ones)."""
    total = ZoneSet(())
    for path in paths:
        is_osm = str(path).lower().endswith(".osm.pbf")
        total = total + read_zones(path, bbox_deg if is_osm else None)
    return total
