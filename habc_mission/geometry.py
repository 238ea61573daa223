"""Exact geometry over a scenario's obstacles (shapely, vectorised over segments and points).

Two different distances are used on purpose:
- *clear*: a path is clear when no segment touches any obstacle inflated by ``margin_m`` (touching
  counts as a collision) and every waypoint lies inside the bounds (a rectangle, so the segments
  do too). This is the feasibility test of every planned path.
- *clearance*: the distance from a path or point to the nearest obstacle, NOT inflated. Circles and
  ellipses are polygons circumscribing the true curve, so clearance is never optimistic.

The inflated obstacles of a (scenario, margin) pair are built and prepared once per thread and
cached, with an STRtree over them (GEOS prepared geometry is not thread-safe, libgeos/geos#825: two
threads querying one prepared union crashed the process); the distances go through an STRtree
over the obstacles (maps have thousands of buildings, and a loop over every obstacle per query
would dominate).
"""
from __future__ import annotations

import threading
import weakref
from collections import OrderedDict
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import shapely
from shapely.geometry.base import BaseGeometry

from .scenario import Scenario

BOUNDS_TOLERANCE_M = 1e-9  # a waypoint this far outside the bounds still counts as inside


@dataclass(frozen=True)
class ObstacleField:
    """The obstacles of one scenario inflated by one margin, prepared for repeated queries."""

    margin_m: float
    names: tuple[str, ...]
    inflated: tuple[BaseGeometry, ...]  # per obstacle, prepared
    blocked: BaseGeometry  # union of ``inflated``, prepared
    tree: shapely.STRtree  # over ``inflated``, same order


_MAP_KEYS: "weakref.WeakKeyDictionary[Scenario, tuple]" = weakref.WeakKeyDictionary()
_MAPS: "OrderedDict[tuple, Scenario]" = OrderedDict()
MAX_MAPS = 64


def same_map(scenario: Scenario) -> Scenario:
    """The first scenario seen with this one's map (bounds and obstacles), so that the caches of
    prepared geometry, keyed by the scenario, are shared by scenarios that differ only in their
    cases or flight settings (a caller that plans each case on a copy holding that case alone
    would otherwise rebuild a city's visibility graph for every case)."""
    key = _MAP_KEYS.get(scenario)
    if key is None:
        key = (scenario.bounds_min, scenario.bounds_max, hash(scenario.obstacles))
        _MAP_KEYS[scenario] = key
    found = _MAPS.get(key)
    if found is not None and found.obstacles == scenario.obstacles:
        _MAPS.move_to_end(key)
        return found
    _MAPS[key] = scenario
    if len(_MAPS) > MAX_MAPS:
        _MAPS.popitem(last=False)
    return scenario


def obstacle_field(scenario: Scenario, margin_m: float) -> ObstacleField:
    """The scenario's obstacles inflated by ``margin_m`` (cached per map, margin and thread: a
    prepared geometry queried from two threads at once crashes GEOS, e.g. a Dask worker flying two
    cases of a campaign in its two threads)."""
    return _obstacle_field(same_map(scenario), float(margin_m), threading.get_ident())


@lru_cache(maxsize=64)
def _obstacle_field(scenario: Scenario, margin_m: float, _thread: int) -> ObstacleField:
    inflated = tuple(o.inflated(margin_m) for o in scenario.obstacles)
    blocked = shapely.union_all(inflated) if inflated else shapely.GeometryCollection()
    for geometry in inflated + (blocked,):
        shapely.prepare(geometry)
    return ObstacleField(margin_m=float(margin_m), names=tuple(o.name for o in scenario.obstacles),
                         inflated=inflated, blocked=blocked, tree=shapely.STRtree(inflated))


def obstacle_tree(scenario: Scenario) -> shapely.STRtree:
    """An STRtree over the scenario's obstacles (not inflated), in their order (cached per map)."""
    return _obstacle_tree(same_map(scenario))


@lru_cache(maxsize=64)
def _obstacle_tree(scenario: Scenario) -> shapely.STRtree:
    return shapely.STRtree([o.geometry for o in scenario.obstacles])


def as_points(points) -> np.ndarray:
    """Coerce a point or a sequence of points into an (n, 2) float array."""
    array = np.asarray(points, dtype=float)
    if array.ndim == 1:
        array = array.reshape(1, -1)
    if array.ndim != 2 or array.shape[1] != 2:
        raise ValueError(f"expected points of shape (n, 2), got {array.shape}")
    return array


def points_in_bounds(scenario: Scenario, points) -> np.ndarray:
    """(n,) bool: each point inside the scenario's bounds (edges included)."""
    p = as_points(points)
    lo = np.asarray(scenario.bounds_min) - BOUNDS_TOLERANCE_M
    hi = np.asarray(scenario.bounds_max) + BOUNDS_TOLERANCE_M
    return np.all((p >= lo) & (p <= hi), axis=1)


def points_clear(scenario: Scenario, points, margin_m: float) -> np.ndarray:
    """(n,) bool: each point inside the bounds and outside every obstacle inflated by margin_m."""
    p = as_points(points)
    field = obstacle_field(scenario, margin_m)
    hit = shapely.intersects(field.blocked, shapely.points(p))
    return points_in_bounds(scenario, p) & ~hit


def segments_clear(scenario: Scenario, starts, ends, margin_m: float) -> np.ndarray:
    """(n,) bool: each segment starts[i] -> ends[i] is clear (see module docstring)."""
    a, b = as_points(starts), as_points(ends)
    field = obstacle_field(scenario, margin_m)
    lines = shapely.linestrings(np.stack([a, b], axis=1))
    hit = shapely.intersects(field.blocked, lines)
    return points_in_bounds(scenario, a) & points_in_bounds(scenario, b) & ~hit


def path_is_clear(scenario: Scenario, waypoints, margin_m: float) -> bool:
    """True when every segment of the polyline is clear of the obstacles inflated by margin_m."""
    p = as_points(waypoints)
    if len(p) == 1:
        return bool(points_clear(scenario, p, margin_m)[0])
    return bool(np.all(segments_clear(scenario, p[:-1], p[1:], margin_m)))


def first_conflict(scenario: Scenario, waypoints, margin_m: float) -> str | None:
    """Why the path is not clear, in words (the first offending waypoint or segment), or None."""
    p = as_points(waypoints)
    inside = points_in_bounds(scenario, p)
    if not inside.all():
        i = int(np.argmin(inside))
        return (f"waypoint {i} ({p[i, 0]:.3f}, {p[i, 1]:.3f}) is outside the bounds "
                f"{list(scenario.bounds_min)}..{list(scenario.bounds_max)}")
    field = obstacle_field(scenario, margin_m)
    segments = [p[i:i + 2] for i in range(max(len(p) - 1, 1))]
    for i, segment in enumerate(segments):
        geometry = shapely.linestrings(segment) if len(segment) == 2 else shapely.points(segment[0])
        touched = field.tree.query(geometry, predicate="intersects")
        if len(touched):
            what = f"segment {i}" if len(segment) == 2 else "waypoint 0"
            name = field.names[int(touched.min())]  # the first in the file's order
            return f"{what} touches obstacle {name!r} inflated by the margin {margin_m:g} m"
    return None


def clearances_m(scenario: Scenario, points) -> np.ndarray:
    """(n,) distance of each point to the nearest obstacle, not inflated (0 inside); inf if none."""
    p = shapely.points(as_points(points))
    best = np.full(len(p), np.inf)
    if scenario.obstacles:
        (which, _), distance = obstacle_tree(scenario).query_nearest(p, return_distance=True, all_matches=False)
        best[which] = distance
    return best


def nearest_obstacle(scenario: Scenario, path) -> tuple[str | None, float]:
    """(name, distance) of the obstacle nearest to a polyline (or a single point), not inflated."""
    p = as_points(path)
    geometry = shapely.points(p[0]) if len(p) == 1 else shapely.linestrings(p)
    if not scenario.obstacles:
        return None, float("inf")
    (_, which), distance = obstacle_tree(scenario).query_nearest([geometry], return_distance=True)
    first = int(which.min())  # of equally near obstacles, the first in the file's order
    return scenario.obstacles[first].name, float(distance.min())


def min_clearance_m(scenario: Scenario, points_or_path) -> float:
    """Distance from a polyline (n >= 2 points, taken as segments) or a single point to the
    nearest obstacle, not inflated; 0 when it touches one, inf in a scenario without obstacles."""
    return nearest_obstacle(scenario, points_or_path)[1]


def path_length_m(waypoints) -> float:
    """Sum of the segment lengths of a polyline."""
    p = as_points(waypoints)
    return float(np.sum(np.hypot(*np.diff(p, axis=0).T))) if len(p) > 1 else 0.0


def cumulative_length_m(waypoints) -> np.ndarray:
    """The arc length at each vertex of a polyline (metres, 0 at the first; one per point)."""
    p = np.asarray(waypoints, float)
    return np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(p, axis=0).T))]) if len(p) else np.zeros(0)
