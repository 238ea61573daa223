"""Zones in the local frame: converted once to east/north metres, then a Scenario per altitude.

    zones_to_local(zones, *, points_deg=(), origin=None) -> LocalZones
    LocalZones.scenario(low_m, high_m, margin_m=..., cases=...) -> Scenario
    choose_origin(points_deg, alt_m) -> Origin

The origin is the centre of the latitude/longitude box of every zone vertex and every point of
the flight (unless one is given, e.g. a scenario's): the tangent plane (pymap3d's ENU, through
habc_mission.frames.geodetic_to_local) is then as close to the map as it can be. The conversion
error reported is the largest difference, over every vertex and point, between its distance from
the origin on the plane and on the WGS-84 ellipsoid (Vincenty, pymap3d.vincenty.vdist): about
d^3 / (6 R^2), 6 mm at 11 km. A map more than validate.MAX_MAP_EXTENT_M across (20 km) is
refused (exit 2), naming the zone or point farthest from the rest, with a hint when its latitude
and longitude look swapped.

Obstacles: an exclusion zone becomes one Obstacle (a polygon keeps its holes: the planners'
collision model, the exact visibility graph and shapely's checks all take the rings of a polygon
with holes, so a courtyard is free space for them). A circle is the 64-gon that circumscribes it.
A zone asking for more clearance than the flight's margin (``margin_m``) is grown by the
difference (mitred, so never less). Inclusion zones bound the flyable area: the bounds become
the box around them and the outside of each is one obstacle, a frame whose hole is the zone (a
circle's inscribed 64-gon), so the vehicle is kept inside every inclusion zone.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
import pymap3d.vincenty
import shapely
from shapely.geometry import Polygon
from shapely.geometry.polygon import orient

from .. import validate
from ..errors import InputError
from ..frames import geodetic_to_local
from ..scenario import CURVE_VERTICES, Case, Flight, Obstacle, Origin, Scenario, circle_to_polygon
from ..scenario import load_scenario as scenario_file
from .sources import read_zones
from .zones import Zone, blocks_at

MAP_PAD_M = 50.0  # free space around the zones and points when no inclusion zone bounds the map
FRAME_PAD_M = 1.0  # how far an inclusion zone's outside frame reaches past the bounds
MITRE_LIMIT = 2.0


@dataclass(frozen=True)
class LocalZone:
    zone: Zone
    obstacle: Obstacle  # in local metres, not grown by any margin


@dataclass(frozen=True)
class LocalZones:
    """Every zone of a map in one local frame, with the points that must fit in it."""

    origin: Origin
    zones: tuple[LocalZone, ...]  # exclusion zones
    inclusions: tuple[LocalZone, ...]  # inclusion zones (obstacle = the zone itself)
    bounds_min: tuple[float, float]
    bounds_max: tuple[float, float]
    conversion_error_m: float
    source: str = ""
    names: dict = field(default_factory=dict, compare=False, hash=False)  # obstacle name -> Zone

    def to_local(self, lat_deg, lon_deg) -> tuple[float, float]:
        x, y = geodetic_to_local(lat_deg, lon_deg, self.origin)
        return float(x), float(y)

    def blocking(self, low_m: float | None, high_m: float | None, margin_m: float) -> list[LocalZone]:
        return [z for z in self.zones if blocks_at(z.zone, low_m, high_m, margin_m)]

    def scenario(self, low_m: float | None, high_m: float | None, *, margin_m: float, altitude_m: float,
                 cases: tuple[Case, ...] = (), name: str = "zones", speed_m_s: float = Flight.speed_m_s,
                 acceptance_radius_m: float = Flight.acceptance_radius_m) -> Scenario:
        """The Scenario of flight between ``low_m`` and ``high_m`` above home: the zones that block
        there (each grown by its own margin beyond ``margin_m``) and the outside of each inclusion zone."""
        obstacles = [_grown(z, margin_m) for z in self.blocking(low_m, high_m, margin_m)]
        obstacles += [self._outside(z) for z in self.inclusions]
        flight = Flight(altitude_m=altitude_m, speed_m_s=speed_m_s, margin_m=margin_m,
                        acceptance_radius_m=acceptance_radius_m)
        return Scenario(name=name, description=f"zones from {self.source}", origin=self.origin,
                        bounds_min=self.bounds_min, bounds_max=self.bounds_max, flight=flight,
                        obstacles=tuple(obstacles), cases=cases, source=self.source)

    def _outside(self, inclusion: LocalZone) -> Obstacle:
        (x0, y0), (x1, y1) = self.bounds_min, self.bounds_max
        frame = shapely.box(x0 - FRAME_PAD_M, y0 - FRAME_PAD_M, x1 + FRAME_PAD_M, y1 + FRAME_PAD_M)
        hole = inclusion.obstacle.geometry
        outside = orient(Polygon(frame.exterior.coords, [hole.exterior.coords]), sign=1.0)
        return Obstacle(name=f"outside {inclusion.obstacle.name}", kind="polygon", geometry=outside,
                        vertices=tuple(outside.exterior.coords[:-1]))


def _grown(local: LocalZone, margin_m: float) -> Obstacle:
    """The zone's obstacle grown by how much its own margin exceeds the flight's."""
    extra = (local.zone.margin_m or 0.0) - margin_m
    obstacle = local.obstacle
    if extra <= 0:
        return obstacle
    if obstacle.kind == "circle":
        radius = obstacle.radius_m + extra
        return Obstacle(name=obstacle.name, kind="circle", geometry=circle_to_polygon(obstacle.center, radius),
                        center=obstacle.center, radius_m=radius)
    grown = orient(obstacle.geometry.buffer(extra, join_style="mitre", mitre_limit=MITRE_LIMIT), sign=1.0)
    return Obstacle(name=obstacle.name, kind="polygon", geometry=grown, vertices=tuple(grown.exterior.coords[:-1]))


def choose_origin(points_deg, alt_m: float = 0.0) -> Origin:
    """The centre of the latitude/longitude box of ``points_deg`` [(lat, lon), ...]."""
    p = np.asarray(points_deg, float)
    return Origin(lat_deg=float((p[:, 0].min() + p[:, 0].max()) / 2),
                  lon_deg=float((p[:, 1].min() + p[:, 1].max()) / 2), alt_m=float(alt_m))


def zones_to_local(zones, *, points_deg=(), point_names=(), origin: Origin | None = None,
                   alt_m: float = 0.0, source: str = "") -> LocalZones:
    """Convert ``zones`` (and check ``points_deg`` [(lat, lon)] fit on the same map) once.
    ``point_names`` name the points in a refusal (``--from``, ``item 4``)."""
    zones = list(zones)
    if not zones:
        raise InputError(f"{source or 'zones'}: no zones")
    labelled = [(z.where, p) for z in zones for p in z.points_deg()]
    labelled += [(name, p) for name, p in zip(list(point_names) + [f"point {n}" for n in range(len(points_deg))],
                                               points_deg)]
    _check_spread(labelled)
    origin = origin or choose_origin([p for _, p in labelled], alt_m)
    names: dict[str, Zone] = {}
    exclusion, inclusion = [], []
    for zone in zones:
        obstacle = _obstacle(zone, origin, _unique(zone.name, names))
        names[obstacle.name] = zone
        (inclusion if zone.inclusion else exclusion).append(LocalZone(zone, obstacle))
    lat = np.array([p[0] for _, p in labelled])
    lon = np.array([p[1] for _, p in labelled])
    x, y = geodetic_to_local(lat, lon, origin)
    error_m = conversion_error_m(lat, lon, origin)
    bounds_min, bounds_max = _bounds(exclusion, inclusion, np.column_stack([x, y])[len(labelled) - len(points_deg):])
    validate.map_extent(bounds_min, bounds_max, f"{source or 'zones'}: the map")
    return LocalZones(origin=origin, zones=tuple(exclusion), inclusions=tuple(inclusion), bounds_min=bounds_min,
                      bounds_max=bounds_max, conversion_error_m=error_m, source=source, names=names)


def conversion_error_m(lat_deg, lon_deg, origin: Origin) -> float:
    """The largest difference between a point's distance from the origin on the tangent plane and
    on the ellipsoid (both at height 0: converting at the origin's height scales every distance
    alike, which keeps the map consistent and is not an error of the projection)."""
    ground = Origin(origin.lat_deg, origin.lon_deg, 0.0)
    x, y = geodetic_to_local(lat_deg, lon_deg, ground)
    ellipsoidal, _ = pymap3d.vincenty.vdist(origin.lat_deg, origin.lon_deg, lat_deg, lon_deg)
    return float(np.max(np.abs(np.hypot(x, y) - np.asarray(ellipsoidal, float))))


def _unique(name: str, taken) -> str:
    if name not in taken:
        return name
    n = 2
    while f"{name} #{n}" in taken:
        n += 1
    return f"{name} #{n}"


def _obstacle(zone: Zone, origin: Origin, name: str) -> Obstacle:
    if zone.is_circle:
        x, y = geodetic_to_local(*zone.center_deg, origin)
        center = (float(x), float(y))
        if zone.inclusion:  # the inscribed 64-gon: inside it is inside the circle
            polygon = circle_to_polygon(center, zone.radius_m * math.cos(math.pi / CURVE_VERTICES))
            return Obstacle(name=name, kind="polygon", geometry=polygon, vertices=tuple(polygon.exterior.coords[:-1]))
        return Obstacle(name=name, kind="circle", geometry=circle_to_polygon(center, zone.radius_m),
                        center=center, radius_m=zone.radius_m)
    rings = [_ring_to_local(ring, origin) for ring in [zone.shape_deg.exterior, *zone.shape_deg.interiors]]
    polygon = orient(Polygon(rings[0], rings[1:]), sign=1.0)
    if not polygon.is_valid:  # a sliver that was valid in degrees and folds at a centimetre
        polygon = orient(shapely.make_valid(polygon).buffer(0), sign=1.0)
    return Obstacle(name=name, kind="polygon", geometry=polygon, vertices=tuple(polygon.exterior.coords[:-1]))


def _ring_to_local(ring, origin: Origin) -> np.ndarray:
    coords = np.asarray(ring.coords)[:-1]
    x, y = geodetic_to_local(coords[:, 1], coords[:, 0], origin)
    return np.column_stack([x, y])


def _bounds(exclusion, inclusion, points_xy: np.ndarray):
    """The flyable box: around the inclusion zones if any (their intersection), else around every
    zone and point, padded by MAP_PAD_M."""
    if inclusion:
        shapes = [z.obstacle.geometry for z in inclusion]
        inside = shapely.intersection_all(shapes)
        if inside.is_empty:
            raise InputError("the inclusion zones do not overlap: no flyable area")
        x0, y0, x1, y1 = inside.bounds
        return (x0, y0), (x1, y1)
    shapes = [z.obstacle.geometry for z in exclusion]
    boxes = np.array([s.bounds for s in shapes]).reshape(-1, 4)
    if len(points_xy):
        boxes = np.vstack([boxes, np.column_stack([points_xy, points_xy])])
    x0, y0 = boxes[:, 0].min() - MAP_PAD_M, boxes[:, 1].min() - MAP_PAD_M
    x1, y1 = boxes[:, 2].max() + MAP_PAD_M, boxes[:, 3].max() + MAP_PAD_M
    return (float(x0), float(y0)), (float(x1), float(y1))


def _check_spread(labelled) -> None:
    """Refuse a map wider than the local-frame limit, naming what lies farthest from the rest."""
    lat = np.array([p[0] for _, p in labelled])
    lon = np.array([p[1] for _, p in labelled])
    centre = (float(np.median(lat)), float(np.median(lon)))
    origin = choose_origin(np.column_stack([lat, lon]))
    x, y = geodetic_to_local(lat, lon, origin)
    width, height = float(np.ptp(x)), float(np.ptp(y))
    limit = validate.MAX_MAP_EXTENT_M
    if max(width, height) <= limit:
        return
    far, _ = pymap3d.vincenty.vdist(centre[0], centre[1], lat, lon)
    k = int(np.nanargmax(np.where(np.isfinite(far), far, np.inf)))
    where, (la, lo) = labelled[k]
    hint = ""
    if abs(lo) <= 90:
        swapped, _ = pymap3d.vincenty.vdist(centre[0], centre[1], lo, la)
        if float(swapped) <= limit:
            hint = " (are its latitude and longitude swapped?" + (
                " GeoJSON writes [longitude, latitude])" if ".geojson" in where or ".json" in where else ")")
    raise InputError(f"{where}: {la:.6f}, {lo:.6f} is {float(far[k]) / 1000:.1f} km from the rest of the map{hint}; "
                     f"the map spans {width / 1000:.1f} x {height / 1000:.1f} km, more than the "
                     f"{limit / 1000:g} km a local frame may span")


def add_zone_obstacles(scenario: Scenario, local: LocalZones, *, altitude_m: float, margin_m: float) -> Scenario:
    """``scenario`` with the zones of ``local`` (converted at its origin) that block at
    ``altitude_m`` added to its obstacles; inclusion zones bound the scenario's own box."""
    if local.origin != scenario.origin:
        raise InputError(f"{local.source}: zones converted at another origin than {scenario.source or scenario.name}'s")
    inside = replace(local, bounds_min=scenario.bounds_min, bounds_max=scenario.bounds_max)
    added = inside.scenario(altitude_m, altitude_m, margin_m=margin_m, altitude_m=altitude_m).obstacles
    taken = {o.name for o in scenario.obstacles}
    clash = next((o.name for o in added if o.name in taken), None)
    if clash is not None:
        raise InputError(f"{local.source}: zone {clash!r} has the name of an obstacle of "
                         f"{scenario.source or scenario.name}")
    return replace(scenario, obstacles=scenario.obstacles + added)


def zone_source_obstacles(sources, origin: Origin, bounds_min, bounds_max, *, altitude_m: float,
                          margin_m: float, source: str) -> tuple[Obstacle, ...]:
    """The obstacles of a scenario file's ``[[zones]]`` sources [(path, bbox or None)], converted at
    its origin, that block at its altitude (what scenario.py's reader adds to ``[[obstacles]]``)."""
    zones = []
    for path, bbox in sources:
        zones += read_zones(path, bbox).zones
    local = replace(zones_to_local(zones, origin=origin, source=source), bounds_min=bounds_min, bounds_max=bounds_max)
    return local.scenario(altitude_m, altitude_m, margin_m=margin_m, altitude_m=altitude_m).obstacles


def load_scenario(path) -> Scenario:
    """A scenario TOML file whose ``[[zones]]`` are read (scenario.load_scenario with this module's reader)."""
    return scenario_file(path, zone_obstacles=zone_source_obstacles)
