"""The city experiment of issue 13: HABC between random street points of a real building map.

    city_scenario(zones, *, altitude_m, margin_m) -> (Scenario, footprints)
    street_cases(scenario, footprints, count, rng) -> (Case, ...)
    enclosed_point(scenario, margin_m) -> (x, y) | None
    run_case(scenario, case, footprints, seed) -> CityRow
    summarise(rows) -> CitySummary

A street point is a point drawn uniformly in the map's bounds that lies clear of every building
inflated by the margin; a case joins two of them at least ``MIN_CASE_M`` apart, and is kept only
if the free space joins them (the exact planner's connectivity test), so every case is reachable.
Each case is planned twice, HABC (the default settings, seed = case number) and the exact
optimum; HABC's path is checked with shapely against the original footprints (the union of the
buildings as read, before any growth for a zone margin), its clearance must be at least the
margin. (A footprint over the vertex limit is checked as the simplified outline that contains it,
habc_mission.airspace.osm_zones, which is stricter than the footprint.) An enclosed point is one inside a courtyard (a hole of a footprint) that is clear of the
building: no path leaves it, and plan() must say so at once (NoPathError) instead of running
the optimiser and its restarts.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, replace

import numpy as np
import shapely

from ..errors import NoPathError
from ..geometry import points_clear
from ..planning.exact import connected
from ..planning.plan import PlannerSettings, plan
from ..scenario import Case, Scenario
from .local import zones_to_local

MIN_CASE_M = 200.0  # start and goal of a case at least this far apart
MAX_DRAWS = 200_000


@dataclass(frozen=True)
class CityRow:
    case: str
    habc_m: float
    exact_m: float
    clearance_m: float  # HABC path to the original footprints (shapely)
    restarts: int
    habc_s: float  # HABC's plan() runtime
    exact_s: float
    feasible: bool

    @property
    def ratio(self) -> float:
        return self.habc_m / self.exact_m


@dataclass(frozen=True)
class CitySummary:
    cases: int
    all_clear: bool
    mean_ratio: float
    worst_ratio: float
    restarts: int
    median_habc_s: float
    median_exact_s: float
    min_clearance_m: float


def city_scenario(zones, *, altitude_m: float, margin_m: float, source: str = "city"):
    """The Scenario of every building blocking at ``altitude_m`` and the union of their footprints."""
    local = zones_to_local(zones, source=source)
    scenario = local.scenario(altitude_m, altitude_m, margin_m=margin_m, altitude_m=altitude_m, name="city")
    footprints = shapely.union_all([z.obstacle.geometry for z in local.zones])
    shapely.prepare(footprints)
    return scenario, footprints


def street_cases(scenario: Scenario, count: int, rng: np.random.Generator) -> tuple[Case, ...]:
    """``count`` reachable cases between random street points (see the module docstring)."""
    lo, hi = np.asarray(scenario.bounds_min), np.asarray(scenario.bounds_max)
    margin = scenario.margin_m
    cases: list[Case] = []
    draws = 0
    while len(cases) < count:
        draws += 2
        if draws > MAX_DRAWS:
            raise RuntimeError(f"found only {len(cases)} reachable street cases in {MAX_DRAWS} draws")
        a, b = rng.uniform(lo, hi), rng.uniform(lo, hi)
        if np.hypot(*(a - b)) < MIN_CASE_M or not points_clear(scenario, [a, b], margin).all():
            continue
        case = Case(f"street{len(cases) + 1}", (float(a[0]), float(a[1])), (float(b[0]), float(b[1])))
        if connected(scenario, case, margin):
            cases.append(case)
    return tuple(cases)


def enclosed_point(scenario: Scenario) -> tuple[float, float] | None:
    """A clear point inside a courtyard (a hole of an obstacle), or None if the map has none."""
    for obstacle in scenario.obstacles:
        for ring in obstacle.geometry.interiors:
            courtyard = shapely.Polygon(ring).buffer(-scenario.margin_m * 1.01)
            if courtyard.is_empty:
                continue
            p = courtyard.representative_point()
            if points_clear(scenario, [(p.x, p.y)], scenario.margin_m)[0]:
                return float(p.x), float(p.y)
    return None


def run_case(scenario: Scenario, case: Case, footprints, seed: int) -> CityRow:
    world = replace(scenario, cases=(case,))
    habc = plan(world, case.id, PlannerSettings(), seed=seed)
    exact = plan(world, case.id, PlannerSettings(algorithm="exact"))
    line = shapely.LineString(habc.waypoints)
    return CityRow(case=case.id, habc_m=habc.length_m, exact_m=exact.length_m,
                   clearance_m=float(footprints.distance(line)), restarts=habc.restarts,
                   habc_s=habc.runtime_s, exact_s=exact.runtime_s, feasible=habc.feasible and exact.feasible)


def time_enclosed(scenario: Scenario, point, goal) -> tuple[float, str]:
    """(wall seconds, message) of plan() from an enclosed point: it must raise NoPathError."""
    world = replace(scenario, cases=(Case("enclosed", point, goal),))
    began = time.perf_counter()
    try:
        plan(world, "enclosed", PlannerSettings(), seed=1)
    except NoPathError as error:
        return time.perf_counter() - began, str(error)
    return time.perf_counter() - began, "planned a path out of an enclosed point"


def summarise(rows: list[CityRow], margin_m: float) -> CitySummary:
    ratios = np.array([r.ratio for r in rows])
    return CitySummary(cases=len(rows), all_clear=all(r.feasible and r.clearance_m >= margin_m * (1 - 1e-9)
                                                      for r in rows),
                       mean_ratio=float(ratios.mean()), worst_ratio=float(ratios.max()),
                       restarts=sum(r.restarts for r in rows),
                       median_habc_s=float(np.median([r.habc_s for r in rows])),
                       median_exact_s=float(np.median([r.exact_s for r in rows])),
                       min_clearance_m=float(min(r.clearance_m for r in rows)))
