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

from pathlib import Path

from . import validate
from .errors import ScenarioError
from .planning.plan import Plan, PlannerSettings
from .scenario import Scenario, bundled_scenarios, load_scenario

DEFAULT_SEED = 1
POSITION_TIMEOUT_S = 90.0  # wall seconds for a steady position (PX4 SIH: ~45 s after boot)
# Map colours (RGB) and line widths for ground-station drawings (map_shapes).
OBSTACLE_STYLE = ((255, 64, 64), 3)
MARGIN_STYLE = ((255, 160, 0), 1)
PATH_STYLE = ((0, 200, 255), 2)
TRACK_STYLE = ((0, 255, 0), 2)


def load(scenario: str | Path | Scenario) -> Scenario:
    """A Scenario from a bundled name (``"paper"``), a .toml path, or a Scenario (returned as is)."""
    if isinstance(scenario, Scenario):
        return scenario
    text = str(scenario)
    bundled = bundled_scenarios()
    if text in bundled:
        return load_scenario(bundled[text])
    path = Path(text).expanduser()
    if path.suffix == ".toml" or validate.is_file(path):
        if not validate.is_file(path):
            raise ScenarioError(f"scenario {text!r}: no such file")
        return load_scenario(path)
    raise ScenarioError(f"scenario {text!r}: not a bundled scenario ({', '.join(bundled)}) "
                        "or a .toml file")


def planner_settings(*, algorithm: str = "habc", bees: int | None = None, cycles: int | None = None,
                     waypoints: int | None = None, margin_m: float | None = None,
                     shortcut: bool = True) -> PlannerSettings:
    """PlannerSettings with the given fields, the defaults for the rest."""
    fields = {"algorithm": algorithm, "waypoints": waypoints, "margin_m": margin_m, "shortcut": shortcut}
    if bees is not None:
        fields["bees"] = bees
    if cycles is not None:
        fields["cycles"] = cycles
    return PlannerSettings(**fields)


def plan_case(scenario: str | Path | Scenario, case_id: str, *, seed: int | None = DEFAULT_SEED,
              settings: PlannerSettings | None = None, **setting_fields) -> Plan:
    """Plan one case and insist it is feasible (NoPathError otherwise).

    ``settings`` or the keyword fields of :func:`planner_settings` (``algorithm="abc"``,
    ``cycles=200``, ...) choose the planner."""
    from .planning.plan import plan, require_feasible

    scenario = load(scenario)
    scenario.case(case_id)  # ScenarioError naming the valid cases
    chosen = settings if settings is not None else planner_settings(**setting_fields)
    return require_feasible(plan(scenario, case_id, chosen, seed=seed))


def fly_case(scenario: str | Path | Scenario, case_id: str, **options):
    """Plan (unless ``plan=`` is given), upload, fly and verify one case; a CaseResult.

    Options as :class:`habc_mission.campaign.CampaignSettings` (``connect=None`` flies on the
    bundled emulator with home at the case's start, ``speedup=20``, ``fence=False`` ...)."""
    from .campaign import fly_case as _fly_case

    return _fly_case(load(scenario), case_id, **options)


# ---------------------------------------------------------------------------- map helpers

def geodetic_to_local_xy(scenario: Scenario, lat_deg: float, lon_deg: float) -> tuple[float, float]:
    """A position to the scenario's local (x_m east, y_m north)."""
    from .frames import geodetic_to_local

    x, y = geodetic_to_local(lat_deg, lon_deg, scenario.origin)
    return float(x), float(y)


def clearance_at(scenario: Scenario, x_m: float, y_m: float) -> float:
    """Distance from a point to the nearest obstacle (not inflated)."""
    from .geometry import min_clearance_m

    return float(min_clearance_m(scenario, [(x_m, y_m)]))


def home_at(scenario: Scenario, point) -> tuple[float, float, float, float]:
    """A vehicle home (lat, lon, alt AMSL, heading) on the ground at local ``point`` of the map."""
    from .frames import local_to_geodetic

    lat, lon, _ = local_to_geodetic(point[0], point[1], scenario.origin)
    return float(lat), float(lon), float(scenario.origin.alt_m), 0.0


def anchor_at(scenario: Scenario, point: tuple[float, float], lat_deg: float, lon_deg: float,
              alt_m: float) -> Scenario:
    """The scenario moved so that local ``point`` lies at (lat_deg, lon_deg, alt_m AMSL).

    Used on a real autopilot, which cannot be moved: the case's start goes where the vehicle is."""
    from dataclasses import replace

    from .frames import local_to_geodetic
    from .scenario import Origin

    here = Origin(lat_deg=validate.latitude(lat_deg, "anchor_at"), lon_deg=validate.longitude(lon_deg, "anchor_at"),
                  alt_m=validate.altitude(alt_m, "anchor_at"))
    lat, lon, _ = local_to_geodetic(-point[0], -point[1], here)
    return replace(scenario, origin=Origin(lat_deg=float(lat), lon_deg=float(lon), alt_m=alt_m))


def vehicle_position(client, *, timeout_s: float = POSITION_TIMEOUT_S):
    """The vehicle's GLOBAL_POSITION_INT once its position is steady (link.flight.wait_steady_position:
    PX4 SIH sends none for ~35 s after boot, then fixes up to 3.5 m off, and refuses to be asked for
    one meanwhile with MAV_RESULT_DENIED); the stream is asked for if none is coming."""
    from .link import commands
    from .link.connection import mavlink2
    from .link.flight import POSITION_RATE_HZ, wait_steady_position

    if client.latest.get("GLOBAL_POSITION_INT") is None:  # real ArduPilot streams nothing unasked
        commands.set_message_interval(client, mavlink2.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, POSITION_RATE_HZ)
    wait_steady_position(client, timeout_s=timeout_s)
    return client.latest["GLOBAL_POSITION_INT"]


def distance_from_start_m(scenario: Scenario, case, client) -> float:
    """Horizontal distance of the vehicle from ``case``'s start on ``scenario``'s map."""
    import math

    msg = vehicle_position(client)
    x, y = geodetic_to_local_xy(scenario, msg.lat / 1e7, msg.lon / 1e7)
    return math.hypot(x - case.start[0], y - case.start[1])


def anchor_at_vehicle(scenario: Scenario, case, client, *, timeout_s: float = POSITION_TIMEOUT_S) -> Scenario:
    """anchor_at the vehicle's current GLOBAL_POSITION_INT (ground altitude = alt - relative_alt)."""
    msg = vehicle_position(client, timeout_s=timeout_s)
    ground_m = (msg.alt - msg.relative_alt) / 1000.0
    return anchor_at(scenario, case.start, msg.lat / 1e7, msg.lon / 1e7, ground_m)


def map_shapes(scenario: Scenario, plan: Plan | None, track=()):
    """(key, [(lat, lon), ...], rgb colour, line width) for each obstacle, its margin, the planned
    path and the flown track: what a ground-station map draws."""
    from .frames import local_to_geodetic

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


# ---------------------------------------------------------------------------- flight reports

def verify_margin(plan: Plan, margin_m: float | None = None) -> float:
    """The clearance a flown track must keep: ``margin_m``, or habc_mission.verify's default
    (half the plan's margin)."""
    if margin_m is not None:
        return float(margin_m)
    from .verify import default_verify_margin_m

    return float(default_verify_margin_m(plan.margin_m))


def report_value(report, name: str) -> float:
    value = getattr(report, name, None)
    return float("nan") if value is None else float(value)


def report_passed(report) -> bool:
    return bool(report.passed)


def report_reason(report) -> str:
    """Why a FlightReport failed, in one line."""
    if report.passed:
        return "pass"
    names = ", ".join(repr(v) for v in report.violations)
    return f"track entered the verify margin ({report.verify_margin_m:.3f} m) of {names}"


def report_line(report) -> str:
    """One line for a console: verdict, clearance, cross-track, lengths, duration."""
    verdict = "PASS" if report.passed else f"FAIL ({report_reason(report)})"
    return (f"{verdict}: min clearance {report.min_clearance_m:.2f} m to {report.nearest_obstacle}, "
            f"max cross-track {report.max_cross_track_m:.2f} m, "
            f"flown {report.flown_length_m:.2f} m of {report.planned_length_m:.2f} m planned "
            f"in {report.flown_duration_s:.1f} s")


def __getattr__(name: str):
    # Campaign, CampaignSettings, CaseResult, CampaignReport live in campaign.py (imports the link).
    if name in ("Campaign", "CampaignSettings", "CaseResult", "CampaignReport"):
        from . import campaign

        return getattr(campaign, name)
    raise AttributeError(name)
