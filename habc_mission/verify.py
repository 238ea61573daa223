"""Track vs obstacles: the clearance proof of a flight, from the vehicle's own telemetry.

    Track(t_s, x_m, y_m, alt_m)                  local frame, metres, simulated or boot time
    Track.from_global_position_int(messages, origin) / Track.from_geodetic(...)
    verify_track(scenario, plan, track, *, margin_m=None, scale=1.0, mission_path_m=None) -> FlightReport
    legs_duration_s(track, waypoints, radius_m)  seconds from leaving the start to the goal
    require_clear(report)                         raises ClearanceViolation (exit 4)

The track is taken as the polyline through its samples (shapely LineString), so a pass between
two samples is measured too. Obstacles are the scenario's shapes (circles and ellipses as
circumscribing polygons, so clearance is never optimistic), on the map scaled by ``scale``.
Cross-track error and the waypoint legs' time are measured against the mission's path when it is
given (``mission_path_m``: the start and the waypoints the vehicle was told to fly, which the
flown-track placement of habc_mission.mission moves up to a few tenths of a metre off the plan's
path), else against the plan's; clearance is always to the obstacles themselves.

The verify margin (default ``DEFAULT_VERIFY_MARGIN_FRACTION`` = 0.5 of the plan's margin, times the
scale): the planning margin is what the planner guarantees for the path; the flight cannot keep all
of it. The margin budget of habc_mission.mission.corner_cut: the mission places its waypoints (and,
where it must, holds) so that the modelled flown track keeps the whole margin, tracking error and
position noise (the emulator's seeded GPS noise, wind) may use half of it, so the flown track must
keep the other half: it passes only if it never enters any obstacle inflated by margin / 2. With
the paper's 0.2 m margin that is 0.1 m, about the horizontal noise of an RTK fix; a flight on plain
GPS (1-2 m noise) needs ``--scale`` so that the margin dwarfs the noise. A plan with margin 0 is
verified against the bare obstacles.
"""
from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field, replace

import numpy as np
import shapely
from shapely.geometry import LineString, Point

from .errors import ClearanceViolation, InputError
from .frames import flown_case, geodetic_to_local
from .geometry import clearances_m, path_length_m
from .mission.corner_cut import FLIGHT_MARGIN_FRACTION
from .planning.plan import Plan
from .scenario import Origin, Scenario

DEFAULT_VERIFY_MARGIN_FRACTION = FLIGHT_MARGIN_FRACTION  # of the plan's margin
# Legs flown faster than this times the mission's speed get a note (_overspeed_note): a vehicle that
# took the mission's speed flies its legs at most at it (corners and holds slow it), plus overshoot.
OVERSPEED_FACTOR = 1.5


def default_verify_margin_m(plan_margin_m: float) -> float:
    """The verify margin for a plan margin (already scaled): half of it."""
    return DEFAULT_VERIFY_MARGIN_FRACTION * float(plan_margin_m)


@dataclass(frozen=True)
class Track:
    """A flown track in the local frame: time, east, north (metres), height above home."""

    t_s: np.ndarray
    x_m: np.ndarray
    y_m: np.ndarray
    alt_m: np.ndarray

    def __post_init__(self):
        arrays = [np.asarray(a, float).ravel() for a in (self.t_s, self.x_m, self.y_m, self.alt_m)]
        if len({len(a) for a in arrays}) != 1:
            raise InputError(f"track arrays differ in length: {[len(a) for a in arrays]}")
        for name, a in zip(("t_s", "x_m", "y_m", "alt_m"), arrays):
            object.__setattr__(self, name, a)

    def __len__(self) -> int:
        return len(self.t_s)

    @property
    def xy(self) -> np.ndarray:
        return np.column_stack([self.x_m, self.y_m])

    @classmethod
    def from_geodetic(cls, t_s, lat_deg, lon_deg, alt_m, origin: Origin) -> "Track":
        """From latitude/longitude in degrees (and height above home) around ``origin``."""
        x, y = geodetic_to_local(lat_deg, lon_deg, origin)
        return cls(t_s=np.asarray(t_s, float), x_m=np.atleast_1d(x), y_m=np.atleast_1d(y),
                   alt_m=np.asarray(alt_m, float))

    @classmethod
    def from_global_position_int(cls, messages, origin: Origin) -> "Track":
        """From GLOBAL_POSITION_INT messages (time_boot_ms, lat/lon degE7, relative_alt mm) or
        objects with those attributes, in the order received. Messages at lat = lon = 0 (sent
        before a position fix) are left out."""
        messages = [m for m in messages if m.lat != 0 or m.lon != 0]
        t = np.array([m.time_boot_ms for m in messages], float) / 1e3
        lat = np.array([m.lat for m in messages], float) / 1e7
        lon = np.array([m.lon for m in messages], float) / 1e7
        alt = np.array([m.relative_alt for m in messages], float) / 1e3
        return cls.from_geodetic(t, lat, lon, alt, origin)

    def between(self, start_s: float = -math.inf, end_s: float = math.inf) -> "Track":
        """The samples with start_s <= t_s <= end_s (e.g. up to reaching the goal, before an RTL leg
        that the planner never planned)."""
        keep = (self.t_s >= start_s) & (self.t_s <= end_s)
        return Track(t_s=self.t_s[keep], x_m=self.x_m[keep], y_m=self.y_m[keep], alt_m=self.alt_m[keep])

    def geometry(self):
        """The track as a LineString (a Point for a single sample)."""
        xy = self.xy
        if len(xy) == 0:
            raise InputError("the track has no samples")
        if len(xy) == 1 or np.all(xy == xy[0]):
            return Point(xy[0])
        return LineString(xy)


@dataclass
class FlightReport:
    """The verdict on one flight; ``to_json()`` is what ``--report`` writes."""

    scenario: str
    case: str
    passed: bool
    verify_margin_m: float
    plan_margin_m: float
    scale: float
    min_clearance_m: float
    nearest_obstacle: str | None
    clearance_by_obstacle_m: dict[str, float]
    violations: list[str]  # obstacles whose inflation by the verify margin the track entered
    max_cross_track_m: float
    planned_length_m: float
    flown_length_m: float
    planned_duration_s: float  # planned length at the cruise speed (no takeoff, holds, landing)
    flown_duration_s: float  # first to last track sample
    samples: int
    # The waypoint legs: from leaving the start to reaching the goal (see legs_duration_s); nan
    # if the track never came within the acceptance radius of the goal.
    legs_duration_s: float = math.nan
    notes: list[str] = field(default_factory=list)
    cross_track_to: str = "plan"  # the path cross-track and legs are measured on: "mission" or "plan"
    # Zone events replanned in flight (habc_mission.swap.SwapMonitor.report): per zone when it became
    # known, the replan, upload and swap times, its clearance once avoidable, pass/fail.
    events: list[dict] = field(default_factory=list)

    def to_json(self) -> dict:
        data = asdict(self)
        for key, value in list(data.items()):
            if isinstance(value, float) and not math.isfinite(value):
                data[key] = None
        data["clearance_by_obstacle_m"] = {k: (v if math.isfinite(v) else None)
                                           for k, v in self.clearance_by_obstacle_m.items()}
        data["events"] = [{k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in e.items()}
                          for e in self.events]
        return data

    def to_json_text(self) -> str:
        return json.dumps(self.to_json(), indent=2)

    def summary(self) -> str:
        """A few printable lines."""
        verdict = "PASS" if self.passed else "FAIL"
        lines = [f"{verdict}: {self.scenario} {self.case}, {self.samples} samples, "
                 f"track kept >= {self.verify_margin_m:.3f} m (verify margin) from every obstacle"
                 if self.passed else
                 f"{verdict}: {self.scenario} {self.case}: the track entered the verify margin "
                 f"({self.verify_margin_m:.3f} m) of {', '.join(repr(v) for v in self.violations)}"]
        lines.append(f"  min clearance {self.min_clearance_m:.3f} m to {self.nearest_obstacle!r}; "
                     + ", ".join(f"{k} {v:.3f} m" for k, v in self.clearance_by_obstacle_m.items()))
        lines.append(f"  max cross-track deviation {self.max_cross_track_m:.3f} m "
                     f"(from the {self.cross_track_to}'s path)")
        lines.append(f"  length planned {self.planned_length_m:.2f} m, flown {self.flown_length_m:.2f} m; "
                     f"duration planned {self.planned_duration_s:.1f} s, flown {self.flown_duration_s:.1f} s "
                     f"({self.legs_duration_s:.1f} s from the start to the goal)")
        lines.extend(f"  note: {n}" for n in self.notes)
        lines.extend(f"  zone {e['zone']!r}: {event_line(e)}" for e in self.events)
        return "\n".join(lines)


def with_events(report: FlightReport, events: list[dict]) -> FlightReport:
    """``report`` with the zone events' entries; it passes only if every zone's does too."""
    failed = any(e.get("passed") is False for e in events)
    return replace(report, events=list(events), passed=report.passed and not failed)


def event_line(e: dict) -> str:
    """One zone event for the summary: what, when, the times, the clearance once avoidable."""
    def s(key):
        return "-" if e.get(key) is None else f"{e[key]:.2f} s"
    text = f"{e['action']} at t={e['known_at_s']:.1f} s"
    if e["action"] != "add":
        return text
    clearance = e.get("clearance_after_m")
    shown = "-" if clearance is None or not math.isfinite(clearance) else f"{clearance:.3f} m"
    verdict = "PASS" if e.get("passed") else "FAIL"
    return (f"{text}, replan {s('replan_s')}, new mission on the vehicle {s('upload_s')}, on the new leg "
            f"{s('swap_s')} after it appeared{', braked' if e.get('braked') else ''}; clearance after {shown}: "
            f"{verdict}")


def clearance_series_m(scenario: Scenario, track: Track) -> np.ndarray:
    """(n,) distance of each track sample to the nearest obstacle (not inflated); inf if none."""
    return clearances_m(scenario, track.xy)


def cross_track_m(waypoints, track: Track) -> np.ndarray:
    """(n,) distance of each track sample to the path through ``waypoints`` (a polyline)."""
    p = np.asarray(waypoints, float)
    path = Point(p[0]) if len(p) == 1 else LineString(p)
    return shapely.distance(path, shapely.points(track.xy))


def verify_track(scenario: Scenario, plan: Plan, track: Track, *, margin_m: float | None = None,
                 scale: float = 1.0, mission_path_m=None) -> FlightReport:
    """Measure ``track`` (local metres, on the map ``scale`` times larger) against the plan.

    ``margin_m`` is the verify margin in flown metres (default: half the plan's margin times the
    scale, see the module docstring). The flight passes when the track, as a polyline, keeps at
    least that distance from every obstacle. ``mission_path_m``: (n, 2) flown-map metres, the
    start and the mission's waypoints (mission.items.mission_path_m); cross-track and the legs'
    time are measured on it (default: on the plan's path).
    """
    world, flown_plan = flown_case(scenario, plan, scale)
    margin = default_verify_margin_m(flown_plan.margin_m) if margin_m is None else float(margin_m)
    if not math.isfinite(margin) or margin < 0:
        raise InputError(f"verify margin must be a non-negative number of metres, got {margin_m!r}")
    line = track.geometry()
    by_obstacle = {o.name: float(o.geometry.distance(line)) for o in world.obstacles}
    # Inside an obstacle the distance is 0, as when touching it: with a zero margin, entering is
    # told from touching by the interiors meeting.
    entered = {o.name for o in world.obstacles if shapely.relate_pattern(o.geometry, line, "T********")}
    violations = [name for name, d in by_obstacle.items() if d < margin or name in entered]
    nearest = min(by_obstacle, key=by_obstacle.get) if by_obstacle else None
    path = np.asarray(flown_plan.waypoints, float)
    planned_length = path_length_m(path)
    flown_to = _mission_path(mission_path_m, path)
    flown_length = float(line.length)
    notes = []
    if len(track) and (track.t_s.size > 1) and np.any(np.diff(track.t_s) < 0):
        notes.append("track timestamps go backwards (a reboot or a mixed log?)")
    speed = world.flight.speed_m_s
    legs_s = legs_duration_s(track, flown_to, world.flight.acceptance_radius_m)
    notes.extend(_overspeed_note(flown_to, legs_s, speed, world.flight.acceptance_radius_m))
    return FlightReport(
        scenario=plan.scenario, case=plan.case, passed=not violations, verify_margin_m=margin,
        plan_margin_m=flown_plan.margin_m, scale=float(scale),
        min_clearance_m=by_obstacle[nearest] if nearest else math.inf, nearest_obstacle=nearest,
        clearance_by_obstacle_m=by_obstacle, violations=violations,
        max_cross_track_m=float(np.max(cross_track_m(flown_to, track))),
        planned_length_m=planned_length, flown_length_m=flown_length,
        planned_duration_s=planned_length / speed if speed > 0 else math.inf,
        flown_duration_s=float(track.t_s[-1] - track.t_s[0]) if len(track) else 0.0,
        samples=len(track), notes=notes,
        legs_duration_s=legs_s,
        cross_track_to="plan" if mission_path_m is None else "mission")


def _mission_path(mission_path_m, plan_path: np.ndarray) -> np.ndarray:
    """The path cross-track is measured on: the mission's if given (checked), else the plan's."""
    if mission_path_m is None:
        return plan_path
    p = np.asarray(mission_path_m, float)
    if p.ndim != 2 or p.shape[1] != 2 or len(p) < 1 or not np.all(np.isfinite(p)):
        raise InputError(f"mission path must be (n, 2) finite metres, got shape {p.shape}")
    return p


def _overspeed_note(waypoints, legs_s: float, speed_m_s: float, radius_m: float) -> list[str]:
    """A note when the legs were flown well above the mission's speed: corners and holds only slow
    a vehicle down, so this means it did not take the mission's DO_CHANGE_SPEED (as real ArduPilot
    resuming a second mission past its item 1 did: link/steps.py ARDUPILOT_FIRST_ITEM)."""
    if not (math.isfinite(legs_s) and legs_s > 0 and speed_m_s > 0):
        return []
    # legs_duration_s runs from the start's acceptance radius to the goal's
    length_m = path_length_m(waypoints) - 2 * radius_m
    flown_m_s = length_m / legs_s
    if flown_m_s <= OVERSPEED_FACTOR * speed_m_s:
        return []
    return [f"the legs were flown at {flown_m_s:.1f} m/s on average, the mission's speed is {speed_m_s:g} m/s: "
            "the vehicle did not take the mission's speed"]


def legs_duration_s(track: Track, waypoints, radius_m: float) -> float:
    """Vehicle seconds over the waypoint legs: from the last sample within ``radius_m``
    (horizontally) of the start, before the goal is reached, to the first sample within
    ``radius_m`` of the goal. Takeoff, landing and a way back after the goal are left out, so the
    figure compares with the planned length at the cruise speed. nan if the goal is never reached."""
    p = np.asarray(waypoints, float)
    if len(track) == 0 or len(p) == 0:
        return math.nan
    xy = track.xy
    at_goal = np.flatnonzero(np.hypot(*(xy - p[-1]).T) <= radius_m)
    if not len(at_goal):
        return math.nan
    arrival = int(at_goal[0])
    at_start = np.flatnonzero(np.hypot(*(xy[:arrival + 1] - p[0]).T) <= radius_m)
    departure = int(at_start[-1]) if len(at_start) else 0
    return float(track.t_s[arrival] - track.t_s[departure])


def require_clear(report: FlightReport) -> FlightReport:
    """Raise ClearanceViolation (exit 4) naming the obstacles when the report did not pass."""
    if not report.passed and not report.violations:  # only a zone, after it appeared
        zones = [e for e in report.events if e.get("passed") is False]
        raise ClearanceViolation(
            f"{report.scenario} {report.case}: once it could have avoided zone {zones[0]['zone']!r} the flown "
            f"track came within {zones[0]['clearance_after_m']:.3f} m of it (verify margin "
            f"{report.verify_margin_m:.3f} m)")
    if not report.passed:
        names = ", ".join(repr(v) for v in report.violations)
        raise ClearanceViolation(
            f"{report.scenario} {report.case}: the flown track came within {report.min_clearance_m:.3f} m "
            f"of {report.nearest_obstacle!r} (verify margin {report.verify_margin_m:.3f} m; entered: {names})")
    return report
