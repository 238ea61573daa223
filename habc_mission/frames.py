"""Frames: local ENU metres <-> WGS-84, and the scaling of a map (``--scale K``). The only place for both.

Local frame: x east, y north, metres, (0, 0) at the scenario origin. Conversions to WGS-84 go
through pymap3d (``enu2geodetic`` / ``geodetic2enu``) on the origin's tangent plane; lat/lon on the
wire are integers in degE7, whose rounding moves a point by at most 0.56 cm north and 0.46 cm east.

    local_to_geodetic(x_m, y_m, origin, alt_m=0) -> (lat_deg, lon_deg, alt_m AMSL)
    geodetic_to_local(lat_deg, lon_deg, origin) -> (x_m, y_m)
    deg_to_e7, e7_to_deg, local_to_e7, e7_to_local                 (the wire's degE7)

Scaling: a map K times larger about the local origin. Positions, obstacles, bounds, margins and
the acceptance radius scale; altitude and speed do not. A plan is made on the map as written and
flown on the scaled one ("the flown map"):

    scale_scenario(scenario, k), scale_plan(plan, k)
    flown_case(scenario, plan, k) -> (scenario, plan) on the flown map
    scale_point(xy, k), check_scale(k)
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pymap3d
import shapely.affinity

from . import validate
from .planning.plan import Plan
from .scenario import Case, Obstacle, Origin, Scenario

# --------------------------------------------------------------------------- geodesy


def local_to_geodetic(x_m, y_m, origin: Origin, alt_m=0.0):
    """Local east/north metres (and height above the origin) to (lat_deg, lon_deg, alt_m AMSL).
    Scalars or arrays (broadcast); WGS-84 through pymap3d.enu2geodetic."""
    lat, lon, h = pymap3d.enu2geodetic(np.asarray(x_m, float), np.asarray(y_m, float),
                                       np.asarray(alt_m, float), origin.lat_deg, origin.lon_deg,
                                       origin.alt_m)
    return lat, lon, h


def geodetic_to_local(lat_deg, lon_deg, origin: Origin):
    """(lat_deg, lon_deg) to local (x_m east, y_m north) on the origin's tangent plane.
    Scalars or arrays; WGS-84 through pymap3d.geodetic2enu at the origin's altitude."""
    lat = np.asarray(lat_deg, float)
    e, n, _ = pymap3d.geodetic2enu(lat, np.asarray(lon_deg, float), np.full_like(lat, origin.alt_m),
                                   origin.lat_deg, origin.lon_deg, origin.alt_m)
    return e, n


def deg_to_e7(deg) -> int | np.ndarray:
    """Degrees to the wire's integer degE7 (rounded to nearest)."""
    value = np.rint(np.asarray(deg, float) * 1e7).astype(np.int64)
    return int(value) if value.ndim == 0 else value


def e7_to_deg(e7):
    """Integer degE7 to degrees."""
    return np.asarray(e7, float) / 1e7


def local_to_e7(x_m, y_m, origin: Origin) -> tuple[int, int]:
    """One local point to (lat degE7, lon degE7)."""
    lat, lon, _ = local_to_geodetic(x_m, y_m, origin)
    return deg_to_e7(lat), deg_to_e7(lon)


def e7_to_local(lat_e7, lon_e7, origin: Origin):
    """(lat degE7, lon degE7), scalars or arrays, to local (x_m, y_m)."""
    return geodetic_to_local(e7_to_deg(lat_e7), e7_to_deg(lon_e7), origin)


# --------------------------------------------------------------------------- scaling


def check_scale(k) -> float:
    """``k`` as a scale factor in (0, MAX_SCALE]; InputError naming --scale otherwise."""
    return validate.number(k, "", 0.0, validate.MAX_SCALE, low_open=True, what="scale (--scale)")


def scale_point(xy, k: float) -> tuple[float, float]:
    """One local point on the K-times larger map."""
    k = check_scale(k)
    return float(xy[0]) * k, float(xy[1]) * k


def _scale_obstacle(obstacle: Obstacle, k: float) -> Obstacle:
    def pt(p):
        return None if p is None else (p[0] * k, p[1] * k)

    return replace(obstacle,
                   geometry=shapely.affinity.scale(obstacle.geometry, k, k, origin=(0.0, 0.0)),
                   vertices=tuple(pt(v) for v in obstacle.vertices), center=pt(obstacle.center),
                   radius_m=None if obstacle.radius_m is None else obstacle.radius_m * k,
                   semi_axes_m=None if obstacle.semi_axes_m is None
                   else (obstacle.semi_axes_m[0] * k, obstacle.semi_axes_m[1] * k))


def scale_scenario(scenario: Scenario, k: float) -> Scenario:
    """The map K times larger about the local origin: obstacles, bounds, cases, margin and
    acceptance radius scale; altitude and speed do not."""
    k = check_scale(k)
    if k == 1.0:
        return scenario
    bounds_min = (scenario.bounds_min[0] * k, scenario.bounds_min[1] * k)
    bounds_max = (scenario.bounds_max[0] * k, scenario.bounds_max[1] * k)
    validate.map_extent(bounds_min, bounds_max, f"{scenario.source or scenario.name} at --scale {k:g}")
    flight = replace(scenario.flight, margin_m=scenario.flight.margin_m * k,
                     acceptance_radius_m=scenario.flight.acceptance_radius_m * k)
    cases = tuple(Case(c.id, (c.start[0] * k, c.start[1] * k), (c.goal[0] * k, c.goal[1] * k))
                  for c in scenario.cases)
    return replace(scenario, bounds_min=bounds_min, bounds_max=bounds_max, flight=flight,
                   obstacles=tuple(_scale_obstacle(o, k) for o in scenario.obstacles), cases=cases)


def scale_plan(plan: Plan, k: float) -> Plan:
    """The plan on the K-times larger map (waypoints, lengths, clearance and margin times K)."""
    k = check_scale(k)
    if k == 1.0:
        return plan
    return replace(plan, waypoints=tuple((x * k, y * k) for x, y in plan.waypoints),
                   length_m=plan.length_m * k, min_clearance_m=plan.min_clearance_m * k,
                   margin_m=plan.margin_m * k, unshortened_length_m=plan.unshortened_length_m * k)


def flown_case(scenario: Scenario, plan: Plan, k: float) -> tuple[Scenario, Plan]:
    """The scenario and the plan on the flown map, K times larger."""
    return scale_scenario(scenario, k), scale_plan(plan, k)
