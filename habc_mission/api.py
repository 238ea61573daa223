"""The Python API for scripted planning and test flights (what the CLI, the MAVProxy module and a
user's own pytest file call).

    scenario = load("paper")                          bundled name, .toml path or a Scenario
    plan = plan_case(scenario, "case1", seed=1)       a feasible Plan (NoPathError otherwise)
    result = fly_case(scenario, "case1")              fly it on the bundled emulator (or connect=...)
    assert result.passed and result.min_clearance_m >= scenario.margin_m / 2   (the verify margin)

    report = Campaign("paper", cases=["case1", "case7"]).run()
    report.write("results/campaign")                  campaign.md / .json / .csv / .png

Everything here raises the HabcError tree (habc_mission.errors) for user-facing failures.
"""
from __future__ import annotations

from .campaign import Campaign, CampaignReport, CampaignSettings, CaseResult, fly_case
from .geometry import min_clearance_m
from .frames import local_to_geodetic
from .pipeline import (DEFAULT_SEED, anchor_at, home_at, load, plan_case, planner_settings, report_line,
                       report_reason, report_value, to_local, verify_margin)
from .planning.plan import Plan
from .scenario import Scenario

# Map colours (RGB) and line widths for ground-station drawings (map_shapes).
OBSTACLE_STYLE = ((255, 64, 64), 3)
MARGIN_STYLE = ((255, 160, 0), 1)
PATH_STYLE = ((0, 200, 255), 2)
TRACK_STYLE = ((0, 255, 0), 2)

__all__ = ["Campaign", "CampaignReport", "CampaignSettings", "CaseResult", "DEFAULT_SEED", "anchor_at",
           "clearance_at", "fly_case", "geodetic_to_local_xy", "home_at", "load", "map_shapes", "plan_case",
           "planner_settings", "report_line", "report_passed", "report_reason", "report_value", "verify_margin"]


def geodetic_to_local_xy(scenario: Scenario, lat_deg: float, lon_deg: float) -> tuple[float, float]:
    """A position to the scenario's local (x_m east, y_m north)."""
    return to_local(scenario, lat_deg, lon_deg)


def clearance_at(scenario: Scenario, x_m: float, y_m: float) -> float:
    """Distance from a point to the nearest obstacle (not inflated)."""
    return float(min_clearance_m(scenario, [(x_m, y_m)]))


def report_passed(report) -> bool:
    return bool(report.passed)


def map_shapes(scenario: Scenario, plan: Plan | None, track=()):
    """(key, [(lat, lon), ...], rgb colour, line width) for each obstacle, its margin, the planned
    path and the flown track: what a ground-station map draws."""
    def to_latlon(points):
        xs, ys = zip(*points)
        lat, lon, _ = local_to_geodetic(list(xs), list(ys), scenario.origin)
        return [(float(a), float(b)) for a, b in zip(lat, lon)]

    shapes = []
    for obstacle in scenario.obstacles:
        shapes.append((f"obstacle {obstacle.name}", to_latlon(obstacle.geometry.exterior.coords),
                       *OBSTACLE_STYLE))
        shapes.append((f"margin {obstacle.name}",
                       to_latlon(obstacle.inflated(scenario.margin_m).exterior.coords), *MARGIN_STYLE))
    if plan is not None:
        shapes.append((f"path {plan.case}", to_latlon(plan.waypoints), *PATH_STYLE))
    if len(track) > 1:
        shapes.append(("track", to_latlon([(x, y) for _, x, y in track]), *TRACK_STYLE))
    return shapes
