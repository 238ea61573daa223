"""Plan between geodetic points on a map of zones (``habc-mission plan --zones F --from --to``).

    plan_route(local, points_deg, *, altitude_m, margin_m, settings, seed) -> Route

One scenario at the flight altitude (the zones whose band holds it), one case per leg (``--from``
to the first ``--via``, ..., the last ``--via`` to ``--to``), each planned by
habc_mission.planning.plan.plan and required feasible; the legs' paths are joined into one Plan
(case ``route``) that plan_to_mission, fly and verify take as they take any plan. Leg k is planned
with seed ``seed + k``, so the route repeats from its one reported seed.
"""
from __future__ import annotations

import secrets
from dataclasses import dataclass, replace

import numpy as np

from ..errors import InputError
from ..geometry import min_clearance_m, nearest_obstacle, path_length_m
from ..planning.plan import Plan, PlannerSettings, plan, require_feasible
from ..scenario import Case, Scenario
from .local import LocalZones

ROUTE_CASE = "route"
DEFAULT_ALTITUDE_M = 30.0  # above home, for a map of real zones
DEFAULT_MARGIN_M = 3.0
DEFAULT_SPEED_M_S = 5.0


@dataclass(frozen=True)
class Route:
    scenario: Scenario  # the obstacles that block at the flight altitude, case "route"
    plan: Plan
    legs: tuple[Plan, ...]


def check_points_clear(local: LocalZones, scenario: Scenario, points_deg, names, margin_m: float) -> None:
    """Each point inside the bounds and clear of every blocking zone inflated by the margin, or one
    InputError naming the point and the zone (and the file place it came from)."""
    for name, (lat, lon) in zip(names, points_deg):
        x, y = local.to_local(lat, lon)
        if not (scenario.bounds_min[0] <= x <= scenario.bounds_max[0]
                and scenario.bounds_min[1] <= y <= scenario.bounds_max[1]):
            raise InputError(f"{name} {lat:.7f},{lon:.7f} is outside the flyable area of the zones")
        zone, distance = nearest_obstacle(scenario, [(x, y)])
        if zone is not None and distance <= margin_m:
            where = local.names.get(zone)
            place = f" ({where.where})" if where is not None else ""
            inside = distance == 0
            raise InputError(f"{name} {lat:.7f},{lon:.7f} is {'inside' if inside else f'{distance:.1f} m from'} "
                             f"zone {zone!r}{place}" + ("" if inside else f", closer than the margin {margin_m:g} m"))


def plan_route(local: LocalZones, points_deg, names, *, altitude_m: float, margin_m: float,
               settings: PlannerSettings, seed: int | None = None,
               speed_m_s: float = DEFAULT_SPEED_M_S) -> Route:
    """Plan ``points_deg`` [(lat, lon), ...] in order (at least two) around the zones blocking at
    ``altitude_m``; raises InputError for a point in a zone, NoPathError (exit 3) for a leg with no path."""
    if len(points_deg) < 2:
        raise InputError("a route needs --from and --to")
    xy = [local.to_local(lat, lon) for lat, lon in points_deg]
    cases = tuple(Case(f"leg{k + 1}", xy[k], xy[k + 1]) for k in range(len(xy) - 1))
    scenario = local.scenario(altitude_m, altitude_m, margin_m=margin_m, altitude_m=altitude_m, cases=cases,
                              name="zones", speed_m_s=speed_m_s)
    check_points_clear(local, scenario, points_deg, names, margin_m)
    for case, a, b in zip(cases, names, names[1:]):
        if case.start == case.goal:
            raise InputError(f"{a} and {b} are the same point: nothing to plan")
    if seed is None and settings.algorithm != "exact":
        seed = secrets.randbits(32)
    settings = replace(settings, margin_m=margin_m)
    legs = tuple(require_feasible(plan(scenario, case.id, settings, seed=None if seed is None else seed + k))
                 for k, case in enumerate(cases))
    return Route(scenario=replace(scenario, cases=(Case(ROUTE_CASE, xy[0], xy[-1]),)),
                 plan=join_legs(scenario, legs, seed), legs=legs)


def join_legs(scenario: Scenario, legs: tuple[Plan, ...], seed: int | None) -> Plan:
    """One Plan through the legs in order (a via point once, not twice)."""
    points = [legs[0].waypoints[0]] + [p for leg in legs for p in leg.waypoints[1:]]
    path = np.asarray(points, float)
    first = legs[0]
    return replace(first, case=ROUTE_CASE, seed=seed, waypoints=tuple(points), length_m=path_length_m(path),
                   min_clearance_m=float(min_clearance_m(scenario, path)),
                   runtime_s=sum(leg.runtime_s for leg in legs),
                   convergence=legs[-1].convergence if len(legs) == 1 else (),
                   unshortened_length_m=sum(leg.unshortened_length_m for leg in legs),
                   evaluations=sum(leg.evaluations for leg in legs), restarts=sum(leg.restarts for leg in legs))
