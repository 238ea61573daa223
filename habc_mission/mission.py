"""Plan -> mission items: geodesy, home at seq 0, corner-cut mitigation and geofence items.

Local frame: x east, y north, metres, (0, 0) at the scenario origin. Conversions to WGS-84 go
through pymap3d (``enu2geodetic`` / ``geodetic2enu``) on the origin's tangent plane; lat/lon on the
wire are integers in degE7, whose rounding moves a point by at most 0.56 cm north and 0.46 cm east.

    local_to_geodetic(x_m, y_m, origin, alt_m=0) -> (lat_deg, lon_deg, alt_m AMSL)
    geodetic_to_local(lat_deg, lon_deg, origin) -> (x_m, y_m)
    scale_scenario(scenario, k), scale_plan(plan, k)             (--scale K)
    check_corners(scenario, waypoints, speed_m_s=..., required_clearance_m=...) -> CornerChecks
    predicted_track(waypoints, speed_m_s, stops=()) -> (s, track)   (the corner-cut model)
    plan_to_mission(plan, scenario, *, autopilot, end, scale, fence) -> Mission
    fence_items_to_shapes(items, origin) -> [FenceShape]         (read-back comparison)

Mission layout (frame MAV_FRAME_GLOBAL_RELATIVE_ALT_INT for every MISSION item with a position
but home, MAV_FRAME_MISSION for DO_CHANGE_SPEED and RTL):
    ArduPilot: 0 home placeholder at the start (MAV_FRAME_GLOBAL_INT, altitude AMSL, as Mission
               Planner writes it; the autopilot replaces it with its own home), 1 DO_CHANGE_SPEED,
               2 NAV_TAKEOFF, one NAV_WAYPOINT per planned point after the start (the goal
               included), then the ending: NAV_LAND at the goal | the way back, see below, then
               NAV_RETURN_TO_LAUNCH | NAV_LOITER_UNLIM at the goal.
    PX4:       the same without the home item (the first item is seq 0).
Exactly one item has current=1: seq 0 (the home item on ArduPilot, as Mission Planner, MAVProxy
and QGroundControl write it; the first item on PX4). MAVSDK's MissionRaw needs exactly one.

The ``rtl`` ending flies the planned path back before it returns to launch
--------------------------------------------------------------------------
NAV_RETURN_TO_LAUNCH alone is unsafe on a cluttered map: ArduPilot's and PX4's RTL fly a straight
line home from wherever they are, and from the goal of the paper's cases that line crosses
obstacles (case1, case5, case9 failed verification). So with ``end="rtl"`` the goal waypoint gets a
hold (the vehicle stops before it turns back), then one NAV_WAYPOINT per planned point in reverse
order down to the start (``Mission.return_seqs``), with their own corner checks and holds
(``Mission.return_corners``: the same ``check_corners`` on the reversed path), and only then
NAV_RETURN_TO_LAUNCH, which starts at the start, i.e. at home: what is left of RTL is the climb to
its return altitude, the descent and the landing, straight up and down. ``predicted_clearance_m``
covers the whole modelled track, out and back. (If the vehicle's real home is not exactly at the
start, the last straight leg start -> home is checked by ``commands/fly.py``.)

Corner cutting
--------------
A multicopter in AUTO does not pass through a waypoint it flies by: ArduCopter 4.7's S-curves
blend the two legs. Measured on ArduPilot 4.7 SITL (default WPNAV) at a 90-degree corner the
flown track passed the corner waypoint at 0.17 m (1 m/s), 1.05 m (3 m/s) and 1.57 m (8 m/s).
The 90-degree cut fits those figures as

    cut90(v) = 1.57 m * (1 - exp(-(v / 2.86 m/s) ** 2.06))     (0.170, 1.050, 1.570 m: within 0.2 %)

roughly v^2 at low speed (a lateral-acceleration-limited turn), saturating at high speed.
Model of the flown track (``predicted_track``): the planned path box-filtered over arc length
with a half-window L(v) = 2 sqrt(2) cut90(v) (the window shrinks to zero where the vehicle stops:
the start, the goal, and every waypoint with a hold). At an isolated corner of turn angle theta
(0 = straight on) this is a parabolic blend from L before to L after the corner whose apex lies
(L / 2) sin(theta / 2) from the waypoint towards the inside of the turn, i.e.
``corner_cut_m`` = cut90(v) sin(theta / 2) / sin(45 deg): none straight on, sqrt(2) cut90 for a
U-turn, and towards the obstacle at a bend around one. Unlike a per-corner formula it also
handles a run of small turns (the planner's polygonised round margins are arcs of 3-degree turns)
as the arc it is. The blend is widened by ``CUT_SAFETY_FACTOR`` = 1.25 (the emulator reproduces
ArduPilot to about 25 %).

Margin budget: the planner keeps the path ``margin`` from every obstacle. Of that margin the
corner cut may use a quarter (the predicted flown curve must keep ``CORNER_KEEP_FRACTION`` = 0.75 of
the margin), tracking error and GPS noise another quarter, and the flown track must keep the last
half (``FLIGHT_MARGIN_FRACTION``, the default verify margin of habc_mission.verify).

Mitigation, where the predicted track comes closer than that: a hold of ``HOLD_S`` = 1 s at the
waypoint (param1), placed greedily by ``check_corners`` (a pure function: which waypoints, why).
With a hold time ArduCopter (and PX4) decelerates to a stop at the waypoint instead of blending, so the cut is zero whatever the speed or the angle. Not chosen: a lower
speed (DO_CHANGE_SPEED runs when the preceding NAV item starts on ArduPilot but in sequence on PX4,
and the cut depends on the speed on both legs, so the same items slow different stretches on the
two autopilots) and an extra waypoint (it adds a corner of its own, next to the same obstacle).
ArduCopter stores the hold of a NAV_WAYPOINT as whole seconds, so a fractional hold would read back
(and fly) as 0: hence 1 s, not less.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
import pymap3d
import shapely
import shapely.affinity
from pymavlink.dialects.v20 import ardupilotmega as mavlink2
from shapely.geometry import Point, Polygon
from shapely.geometry.polygon import orient

from . import validate
from .errors import InputError, NoPathError
from .geometry import first_conflict, path_is_clear
from .link.items import FENCE, MissionItem
from .planning.plan import Plan
from .scenario import Case, Obstacle, Origin, Scenario, inflation_reach_m

AUTOPILOTS = ("ardupilot", "px4")
ENDINGS = ("land", "rtl", "loiter")

FRAME_POSITION = mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT  # 6, every MISSION item with a position
# DO_CHANGE_SPEED and RTL carry no position: MAV_FRAME_MISSION, as QGroundControl sends them. PX4
# refuses them in a global frame with MAV_MISSION_UNSUPPORTED (mavlink_mission.cpp,
# parse_mavlink_mission_item: its global-frame switch has no DO_ commands); ArduPilot ignores the
# frame of a command without a location and reports it as 0 (AP_Mission::mission_cmd_to_mavlink_int).
FRAME_COMMAND = mavlink2.MAV_FRAME_MISSION  # 2
FRAME_FENCE = mavlink2.MAV_FRAME_GLOBAL  # 0, fence vertices and circles (as ArduPilot reports them)
FRAME_RALLY = mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT

SPEED_TYPE_GROUND = 1  # DO_CHANGE_SPEED param1
HOLD_S = 1.0  # hold at a waypoint whose corner would cut too close (whole seconds, see above)

# Corner-cut model, fitted to ArduPilot 4.7 SITL at a 90-degree corner (see the module docstring).
CUT_MAX_M = 1.57
CUT_SPEED_M_S = 2.86
CUT_EXPONENT = 2.06
CUT_SAFETY_FACTOR = 1.25
CORNER_KEEP_FRACTION = 0.75  # the predicted flown curve keeps this share of the planning margin
FLIGHT_MARGIN_FRACTION = 0.5  # the flown track must keep this share of it (default verify margin)

FENCE_MAX_VERTICES = 24  # per exclusion polygon
_FENCE_MITRE_LIMIT = 1.5  # mitre corners reach at most 1.5 x the fence margin from the obstacle
WIRE_TOLERANCE_M = 0.01  # the re-check forgives the degE7 rounding (<= 0.72 cm) of the waypoints
_MAX_SAMPLES = 20_000  # per stretch between stops, for the corner-cut model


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
    k = _check_scale(k)
    if k == 1.0:
        return scenario
    bounds_min = (scenario.bounds_min[0] * k, scenario.bounds_min[1] * k)
    bounds_max = (scenario.bounds_max[0] * k, scenario.bounds_max[1] * k)
    validate.map_extent(bounds_min, bounds_max, f"{scenario.source or scenario.name} at --scale {k:g}")
    flight = replace(scenario.flight, margin_m=scenario.flight.margin_m * k,
                     acceptance_radius_m=scenario.flight.acceptance_radius_m * k)
    return replace(scenario, bounds_min=bounds_min, bounds_max=bounds_max, flight=flight, obstacles=tuple(_scale_obstacle(o, k) for o in scenario.obstacles),
                   cases=tuple(Case(c.id, (c.start[0] * k, c.start[1] * k), (c.goal[0] * k, c.goal[1] * k))
                               for c in scenario.cases))


def scale_plan(plan: Plan, k: float) -> Plan:
    """The plan on the K-times larger map (waypoints, lengths, clearance and margin times K)."""
    k = _check_scale(k)
    if k == 1.0:
        return plan
    return replace(plan, waypoints=tuple((x * k, y * k) for x, y in plan.waypoints),
                   length_m=plan.length_m * k, min_clearance_m=plan.min_clearance_m * k,
                   margin_m=plan.margin_m * k, unshortened_length_m=plan.unshortened_length_m * k)


def _check_scale(k) -> float:
    return validate.number(k, "", 0.0, validate.MAX_SCALE, low_open=True, what="scale (--scale)")


# --------------------------------------------------------------------------- corner cutting

def corner_cut_90_m(speed_m_s):
    """Predicted closest approach of the flown track to a 90-degree corner waypoint at this speed
    (the fit to ArduPilot 4.7 SITL; see the module docstring). Scalars or arrays."""
    v = np.maximum(np.asarray(speed_m_s, float), 0.0)
    return CUT_MAX_M * (1.0 - np.exp(-(v / CUT_SPEED_M_S) ** CUT_EXPONENT))


def corner_cut_m(speed_m_s, turn_rad):
    """Predicted distance of the flown track from an isolated corner waypoint (legs longer than
    the blend) for a turn of ``turn_rad`` (0 = straight on, pi = U-turn). Scalars or arrays."""
    return corner_cut_90_m(speed_m_s) * np.sin(np.asarray(turn_rad, float) / 2.0) / math.sin(math.pi / 4)


def blend_half_length_m(speed_m_s, safety_factor: float = CUT_SAFETY_FACTOR) -> float:
    """Half the window of the smoothing model: 2 sqrt(2) cut90(v), times the safety factor."""
    return float(2.0 * math.sqrt(2.0) * corner_cut_90_m(speed_m_s) * safety_factor)


def turn_angle_rad(before, corner, after) -> float:
    """The heading change at ``corner`` between the legs before->corner and corner->after."""
    a = np.asarray(corner, float) - np.asarray(before, float)
    b = np.asarray(after, float) - np.asarray(corner, float)
    na, nb = np.hypot(*a), np.hypot(*b)
    if na == 0 or nb == 0:
        return 0.0
    return float(np.arccos(np.clip(a @ b / (na * nb), -1.0, 1.0)))


def _smooth(points: np.ndarray, half_m: float, samples_m: float):
    """Box filter of the polyline over arc length, window shrunk to the ends: (s, track) arrays."""
    seg = np.diff(points, axis=0)
    length = np.hypot(*seg.T)
    keep = length > 0
    if not keep.any():
        return np.zeros(1), points[:1].copy()
    points = np.vstack([points[:1], points[1:][keep]])
    seg, length = seg[keep], length[keep]
    direction = seg / length[:, None]
    c = np.concatenate([[0.0], np.cumsum(length)])
    total = c[-1]
    # F(s) = integral of P from 0 to s, exact for a piecewise-linear P.
    f_vertex = np.vstack([[0.0, 0.0], np.cumsum(points[:-1] * length[:, None]
                                                 + direction * (length ** 2 / 2)[:, None], axis=0)])

    def integral(s):
        j = np.clip(np.searchsorted(c, s, side="right") - 1, 0, len(length) - 1)
        u = (s - c[j])[:, None]
        return f_vertex[j] + points[j] * u + direction[j] * u ** 2 / 2

    def position(s):
        j = np.clip(np.searchsorted(c, s, side="right") - 1, 0, len(length) - 1)
        return points[j] + direction[j] * (s - c[j])[:, None]

    n = min(max(int(math.ceil(total / samples_m)), 1), _MAX_SAMPLES)
    s = np.unique(np.concatenate([np.linspace(0.0, total, n + 1), c]))
    h = np.minimum(np.minimum(s, total - s), half_m)
    track = position(s)
    wide = h > 1e-12
    track[wide] = (integral(s[wide] + h[wide]) - integral(s[wide] - h[wide])) / (2 * h[wide][:, None])
    return s, track


def predicted_track(waypoints, speed_m_s: float, *, stops=(), safety_factor: float = CUT_SAFETY_FACTOR):
    """The modelled flown track of a path (start first, goal last) flown at ``speed_m_s``, as
    (arc length s of the planned path, (m, 2) points): the path box-filtered over arc length with
    half-window L = 2 sqrt(2) cut90(v) x safety_factor, the window shrunk to zero at the start, the
    goal and every waypoint in ``stops`` (indices where the vehicle stops: a hold)."""
    p = np.asarray(waypoints, float)
    half = blend_half_length_m(speed_m_s, safety_factor)
    if half <= 0 or len(p) < 3:
        c = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(p, axis=0).T))])
        return c, p.copy()
    cuts = sorted({0, len(p) - 1, *[int(i) for i in stops]})
    offsets = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(p, axis=0).T))])
    all_s, all_track = [], []
    for a, b in zip(cuts[:-1], cuts[1:]):
        s, track = _smooth(p[a:b + 1], half, samples_m=max(half / 8.0, 1e-3))
        all_s.append(s + offsets[a])
        all_track.append(track)
    return np.concatenate(all_s), np.vstack(all_track)


def _clearances(scenario: Scenario, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per point: the signed distance to the nearest obstacle (not inflated; negative inside, by
    the depth) and that obstacle's index."""
    geoms = shapely.points(points)
    if not scenario.obstacles:
        return np.full(len(points), np.inf), np.full(len(points), -1)
    rows = []
    for o in scenario.obstacles:
        d = shapely.distance(o.geometry, geoms)
        inside = shapely.contains_xy(o.geometry, points[:, 0], points[:, 1])
        if inside.any():
            d[inside] = -shapely.distance(o.geometry.boundary, geoms[inside])
        rows.append(d)
    d = np.stack(rows)
    return d.min(axis=0), d.argmin(axis=0)


@dataclass(frozen=True)
class CornerCheck:
    """The predicted corner cut at one interior waypoint (without any hold) and whether it gets one."""

    index: int  # into the plan's waypoints (0 = start)
    turn_deg: float
    speed_m_s: float
    cut_m: float  # predicted distance of the flown track from the waypoint
    clearance_m: float  # predicted flown clearance near this waypoint (nearest obstacle, not inflated)
    obstacle: str | None  # that obstacle
    required_m: float  # the clearance the flown track must keep
    mitigate: bool  # a hold is placed here
    reason: str


def check_corners(scenario: Scenario, waypoints, *, speed_m_s: float, required_clearance_m: float,
                  safety_factor: float = CUT_SAFETY_FACTOR) -> tuple[CornerCheck, ...]:
    """One CornerCheck per interior waypoint of ``waypoints`` (start first, goal last) on
    ``scenario``'s map (already scaled). Pure: no items, no side effects.

    Holds are placed greedily: predict the flown track, find its point closest to an obstacle; if
    that is nearer than ``required_clearance_m``, put a hold at the un-held waypoint nearest (in arc
    length, within the blend window) to that point, predict again with the vehicle stopping there,
    and repeat until the predicted track keeps the clearance. A sharp bend next to an obstacle gets
    one hold; a straight line or a gentle bend gets none; an arc of many small turns (the planner's
    polygonised round margins) gets a hold only where the blend reaches across it too far.
    """
    p = np.asarray(waypoints, float)
    half = blend_half_length_m(speed_m_s, safety_factor)
    offsets = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(p, axis=0).T))]) if len(p) else np.zeros(0)
    names = [o.name for o in scenario.obstacles]
    interior = list(range(1, len(p) - 1))

    s0, track0 = predicted_track(p, speed_m_s, safety_factor=safety_factor)
    clear0, which0 = _clearances(scenario, track0)
    holds: set[int] = set()
    s, clear, track = s0, clear0, track0
    while interior:
        worst = int(np.argmin(clear))
        if clear[worst] >= required_clearance_m:
            break
        free = [i for i in interior if i not in holds and abs(offsets[i] - s[worst]) <= half + 1e-9]
        if not free:
            break
        holds.add(min(free, key=lambda i: abs(offsets[i] - s[worst])))
        s, track = predicted_track(p, speed_m_s, stops=holds, safety_factor=safety_factor)
        clear, _ = _clearances(scenario, track)

    checks = []
    for i in interior:
        window = np.abs(s0 - offsets[i]) <= half + 1e-12
        if window.any():
            cut = float(np.min(np.hypot(*(track0[window] - p[i]).T)))
            j = int(np.flatnonzero(window)[np.argmin(clear0[window])])
            clearance, name = float(clear0[j]), names[which0[j]] if which0[j] >= 0 else None
        else:
            cut, (clearance, name) = 0.0, (math.inf, None)
        turn_deg = math.degrees(turn_angle_rad(p[i - 1], p[i], p[i + 1]))
        held = i in holds
        what = (f"waypoint {i}: turn {turn_deg:.0f} deg at {speed_m_s:g} m/s, predicted cut {cut:.3f} m, "
                f"flown clearance {clearance:.3f} m to {name!r}")
        if held:
            reason = f"{what} < {required_clearance_m:.3f} m required: hold {HOLD_S:g} s"
        elif clearance < required_clearance_m:
            reason = f"{what} < {required_clearance_m:.3f} m required: covered by a neighbouring hold"
        else:
            reason = f"{what} >= {required_clearance_m:.3f} m required"
        checks.append(CornerCheck(index=i, turn_deg=turn_deg, speed_m_s=float(speed_m_s), cut_m=cut,
                                  clearance_m=clearance, obstacle=name,
                                  required_m=float(required_clearance_m), mitigate=held, reason=reason))
    return tuple(checks)


def predicted_clearance_m(scenario: Scenario, waypoints, *, speed_m_s: float, stops=(),
                          safety_factor: float = CUT_SAFETY_FACTOR) -> float:
    """The smallest predicted clearance of the modelled flown track (see predicted_track)."""
    _, track = predicted_track(waypoints, speed_m_s, stops=stops, safety_factor=safety_factor)
    return float(_clearances(scenario, track)[0].min())


# --------------------------------------------------------------------------- the mission

@dataclass
class Mission:
    """What goes to the vehicle: MISSION, FENCE and RALLY items (MissionItem, seq from 0 each)."""

    items: list[MissionItem]
    fence_items: list[MissionItem] = field(default_factory=list)
    rally_items: list[MissionItem] = field(default_factory=list)
    autopilot: str = "ardupilot"
    home: tuple[float, float, float] = (0.0, 0.0, 0.0)  # lat_deg, lon_deg, alt_m AMSL (the start)
    cruise_speed_m_s: float = 1.0
    corners: tuple[CornerCheck, ...] = ()
    waypoint_seqs: tuple[int, ...] = ()  # seq of each outbound NAV_WAYPOINT, in order (the goal last)
    waypoint_indices: tuple[int, ...] = ()  # the plan waypoint each NAV_WAYPOINT flies to
    scale: float = 1.0
    predicted_clearance_m: float = math.inf  # of the modelled flown track (out and back), holds included
    return_seqs: tuple[int, ...] = ()  # end="rtl": seq of each NAV_WAYPOINT of the way back (the start last)
    return_corners: tuple[CornerCheck, ...] = ()  # end="rtl": corner checks of the way back (plan indices)
    # The .plan document the mission was read from (missionfiles.qgc_plan writes it back while the
    # items are unchanged, complex items included); None for a planned mission.
    source_plan: dict | None = field(default=None, compare=False, repr=False)

    @property
    def holds(self) -> tuple[int, ...]:
        """Plan waypoint indices that got a hold against the corner cut."""
        return tuple(c.index for c in self.corners if c.mitigate)


def plan_to_mission(plan: Plan, scenario: Scenario, *, autopilot: str = "ardupilot",
                    end: str = "land", scale: float = 1.0, fence: bool = False,
                    fence_margin_m: float | None = None) -> Mission:
    """The mission items that fly ``plan`` on ``scenario``'s map, ``scale`` times larger.

    Refuses (NoPathError) a plan that is not feasible, or whose scaled path, as the vehicle gets it
    (degE7), is not clear of every obstacle inflated by the scaled planning margin less
    ``WIRE_TOLERANCE_M`` (the degE7 rounding). Corner waypoints whose predicted cut would
    come too close to an obstacle get a hold (module docstring). Consecutive waypoints that round
    to the same degE7 position are flown as one. ``end="rtl"`` flies the path back to the start
    before NAV_RETURN_TO_LAUNCH (module docstring). With ``fence``: the bounds as an inclusion
    polygon, the obstacles inflated by ``fence_margin_m`` (map metres, scaled like the margin;
    default: the flight margin, half the planning margin; see ``fence_items``) as exclusion
    polygons and circles.
    """
    if autopilot not in AUTOPILOTS:
        raise InputError(f"autopilot must be one of {', '.join(AUTOPILOTS)}, got {autopilot!r}")
    if end not in ENDINGS:
        raise InputError(f"end (--end) must be one of {', '.join(ENDINGS)}, got {end!r}")
    if not plan.feasible:
        raise NoPathError(f"plan for {plan.scenario} {plan.case} is not feasible: no mission made")
    k = _check_scale(scale)
    world = scale_scenario(scenario, k)
    flown = scale_plan(plan, k)
    path = np.asarray(flown.waypoints, float)
    if len(path) < 2:
        raise NoPathError(f"plan for {plan.scenario} {plan.case} has {len(path)} waypoint(s), needs 2")

    flight, origin = world.flight, world.origin
    lat, lon, _ = local_to_geodetic(path[:, 0], path[:, 1], origin)
    lat_e7, lon_e7 = deg_to_e7(lat), deg_to_e7(lon)
    # Waypoints that land on the same degE7 position as the one before (the exact planner's dense
    # arcs) would be zero-length legs: keep the first of each run (the goal is always kept).
    keep = [0]
    for i in range(1, len(path)):
        same = (lat_e7[i], lon_e7[i]) == (lat_e7[keep[-1]], lon_e7[keep[-1]])
        if not same:
            keep.append(i)
        elif i == len(path) - 1 and len(keep) > 1:
            keep[-1] = i
    if len(keep) < 2:
        raise NoPathError(f"plan for {plan.scenario} {plan.case}: start and goal are the same point")
    kept = path[keep]
    lat, lon, lat_e7, lon_e7 = lat[keep], lon[keep], lat_e7[keep], lon_e7[keep]
    # Re-check the path as the vehicle will get it: scaled, and rounded to degE7.
    wire = np.column_stack(e7_to_local(lat_e7, lon_e7, origin))
    recheck_margin = max(flown.margin_m - WIRE_TOLERANCE_M, 0.0)
    if not path_is_clear(world, wire, recheck_margin):
        why = first_conflict(world, wire, recheck_margin) or "not clear"
        raise NoPathError(f"plan for {plan.scenario} {plan.case} at scale {k:g}: {why}")

    corners = check_corners(world, kept, speed_m_s=flight.speed_m_s,
                            required_clearance_m=CORNER_KEEP_FRACTION * flown.margin_m)
    holds = {c.index for c in corners if c.mitigate}  # indices into ``kept``
    predicted = predicted_clearance_m(world, kept, speed_m_s=flight.speed_m_s, stops=holds)
    corners = tuple(replace(c, index=keep[c.index]) for c in corners)  # plan waypoint indices

    def item(command, *, x=0, y=0, z=0.0, p1=0.0, p2=0.0, p3=0.0, p4=0.0, frame=FRAME_POSITION):
        return MissionItem(seq=0, frame=frame, command=command, param1=float(p1),
                           param2=float(p2), param3=float(p3), param4=float(p4), x=int(x), y=int(y),
                           z=float(z))

    items: list[MissionItem] = []
    if autopilot == "ardupilot":
        items.append(home_item(float(lat[0]), float(lon[0]), origin.alt_m))
    items.append(item(mavlink2.MAV_CMD_DO_CHANGE_SPEED, p1=SPEED_TYPE_GROUND, p2=flight.speed_m_s, p3=-1,
                      frame=FRAME_COMMAND))
    items.append(item(mavlink2.MAV_CMD_NAV_TAKEOFF, x=lat_e7[0], y=lon_e7[0], z=flight.altitude_m))
    goal = len(kept) - 1
    if end == "rtl":
        holds_out = holds | {goal}  # stop at the goal before turning back (the model's stop there)
    else:
        holds_out = holds
    waypoint_index = []
    for i in range(1, len(kept)):
        waypoint_index.append(len(items))
        items.append(item(mavlink2.MAV_CMD_NAV_WAYPOINT, x=lat_e7[i], y=lon_e7[i], z=flight.altitude_m,
                          p1=HOLD_S if i in holds_out else 0.0, p2=flight.acceptance_radius_m))
    return_index: list[int] = []
    return_corners: tuple[CornerCheck, ...] = ()
    if end == "land":
        items.append(item(mavlink2.MAV_CMD_NAV_LAND, x=lat_e7[-1], y=lon_e7[-1]))
    elif end == "rtl":
        # The way back: the planned path reversed, with its own corner checks, then RTL from home.
        back = kept[::-1]
        return_corners = check_corners(world, back, speed_m_s=flight.speed_m_s,
                                       required_clearance_m=CORNER_KEEP_FRACTION * flown.margin_m)
        back_holds = {c.index for c in return_corners if c.mitigate}  # indices into ``back``
        predicted = min(predicted, predicted_clearance_m(world, back, speed_m_s=flight.speed_m_s,
                                                         stops=back_holds))
        for j in range(1, len(back)):
            i = goal - j  # back[j] is kept[i]
            return_index.append(len(items))
            items.append(item(mavlink2.MAV_CMD_NAV_WAYPOINT, x=lat_e7[i], y=lon_e7[i], z=flight.altitude_m,
                              p1=HOLD_S if j in back_holds else 0.0, p2=flight.acceptance_radius_m))
        return_corners = tuple(replace(c, index=keep[goal - c.index]) for c in return_corners)
        items.append(item(mavlink2.MAV_CMD_NAV_RETURN_TO_LAUNCH, frame=FRAME_COMMAND))
    else:
        items.append(item(mavlink2.MAV_CMD_NAV_LOITER_UNLIM, x=lat_e7[-1], y=lon_e7[-1], z=flight.altitude_m))
    items = renumber(items)

    fence_list = []
    if fence:
        margin = FLIGHT_MARGIN_FRACTION * flown.margin_m if fence_margin_m is None else float(fence_margin_m) * k
        fence_list = fence_items(world, margin_m=margin)
    return Mission(items=items, fence_items=fence_list, rally_items=[], autopilot=autopilot,
                   home=(float(lat[0]), float(lon[0]), float(origin.alt_m)),
                   cruise_speed_m_s=float(flight.speed_m_s), corners=corners,
                   waypoint_seqs=tuple(waypoint_index), waypoint_indices=tuple(keep[1:]), scale=k,
                   predicted_clearance_m=predicted, return_seqs=tuple(return_index),
                   return_corners=return_corners)


def home_item(lat_deg: float, lon_deg: float, alt_m: float) -> MissionItem:
    """ArduPilot's item 0: home, NAV_WAYPOINT in MAV_FRAME_GLOBAL_INT at an AMSL altitude, current=1
    (what Mission Planner and MAVProxy write there; the autopilot replaces it with its home)."""
    return MissionItem(seq=0, frame=mavlink2.MAV_FRAME_GLOBAL_INT, command=mavlink2.MAV_CMD_NAV_WAYPOINT,
                       current=1, x=deg_to_e7(lat_deg), y=deg_to_e7(lon_deg), z=float(alt_m))


def renumber(items) -> list[MissionItem]:
    """Items with seq 0, 1, ... in order and current=1 on seq 0 only."""
    return [replace(it, seq=s, current=1 if s == 0 else 0) for s, it in enumerate(items)]


def for_autopilot(mission: Mission, autopilot: str) -> Mission:
    """The same mission laid out for the other autopilot: ArduPilot gets the home item at seq 0
    (from ``mission.home``), PX4 loses it, and DO_JUMP targets (seqs) move with their items.
    Fence and rally items are unchanged."""
    if autopilot not in AUTOPILOTS:
        raise InputError(f"autopilot must be one of {', '.join(AUTOPILOTS)}, got {autopilot!r}")
    if autopilot == mission.autopilot:
        return mission
    if autopilot == "ardupilot":
        items = renumber([home_item(*mission.home)] + list(mission.items))
        shift = 1
    else:
        items = renumber(list(mission.items)[1:])
        shift = -1
    items = [replace(it, param1=it.param1 + shift) if it.command == mavlink2.MAV_CMD_DO_JUMP else it
             for it in items]
    return replace(mission, items=items, autopilot=autopilot,
                   waypoint_seqs=tuple(s + shift for s in mission.waypoint_seqs),
                   return_seqs=tuple(s + shift for s in mission.return_seqs))


# --------------------------------------------------------------------------- geofence

def _vertex_count(polygon: Polygon) -> int:
    return len(polygon.exterior.coords) - 1


def _circumscribed_ngon(shape, n: int) -> Polygon:
    """An n-gon containing the convex ``shape``: n support lines at equal angles, intersected."""
    hull = np.asarray(shape.convex_hull.exterior.coords)
    angles = 2.0 * math.pi * (np.arange(n) + 0.5) / n
    normals = np.column_stack([np.cos(angles), np.sin(angles)])
    support = np.max(hull @ normals.T, axis=0)
    corners = []
    for i in range(n):
        j = (i + 1) % n
        a = np.array([normals[i], normals[j]])
        corners.append(np.linalg.solve(a, [support[i], support[j]]))
    return Polygon(corners)


def fence_polygon(obstacle: Obstacle, margin_m: float, max_vertices: int = FENCE_MAX_VERTICES) -> Polygon:
    """A polygon of at most ``max_vertices`` vertices that contains the obstacle inflated by
    ``margin_m`` (round joins): mitred offset when that is small enough, else a circumscribed
    n-gon of a convex obstacle, else a simplified-and-regrown offset."""
    inflated = obstacle.inflated(margin_m)
    target = inflated.buffer(-1e-9) if margin_m > 0 else inflated
    # Offset by the inflation's own reach (Obstacle.inflated buffers slightly more than margin_m).
    reach = inflation_reach_m(margin_m)
    candidate = obstacle.geometry.buffer(reach, join_style="mitre", mitre_limit=_FENCE_MITRE_LIMIT) \
        if margin_m > 0 else obstacle.geometry
    if _vertex_count(candidate) <= max_vertices and candidate.contains(target):
        return orient(candidate)
    hull = inflated.convex_hull
    if hull.area - inflated.area <= 1e-9 * max(hull.area, 1.0) + 1e-12:
        return orient(_circumscribed_ngon(inflated, max_vertices))
    tolerance = max(reach, 1e-3) * 0.25
    for _ in range(40):
        simplified = inflated.simplify(tolerance, preserve_topology=True)
        grown = simplified.buffer(tolerance, join_style="mitre", mitre_limit=_FENCE_MITRE_LIMIT)
        grown = grown.simplify(0.0)
        if isinstance(grown, Polygon) and _vertex_count(grown) <= max_vertices and grown.contains(target):
            return orient(grown)
        tolerance *= 1.5
    return orient(_circumscribed_ngon(inflated, max_vertices))


def fence_items(scenario: Scenario, *, margin_m: float) -> list[MissionItem]:
    """FENCE items for ``scenario`` (already scaled): the bounds as an inclusion polygon, then one
    exclusion polygon per non-circle obstacle inflated by ``margin_m`` (<= FENCE_MAX_VERTICES
    vertices, a superset of the round inflation), then one exclusion circle per circle obstacle
    (radius: the farthest vertex of its inflated circumscribing polygon). Frame MAV_FRAME_GLOBAL.

    The default margin (plan_to_mission) is the flight margin, half the planning margin: a path
    the planner keeps ``margin`` away is then never inside the fence, even with the polygon's
    superset slack (the mitre corners reach 1.5 x the fence margin), and a breach means the same
    as a failed verification.
    """
    origin = scenario.origin
    polygons: list[tuple[int, Polygon]] = [
        (mavlink2.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, orient(scenario.bounds))]
    circles: list[tuple[Point, float]] = []
    for obstacle in scenario.obstacles:
        if obstacle.kind == "circle" and obstacle.center is not None and obstacle.radius_m is not None:
            # the farthest vertex of the inflated circumscribing polygon: contains it entirely
            outline = np.asarray(obstacle.inflated(margin_m).exterior.coords)
            circles.append((obstacle.center, float(np.max(np.hypot(*(outline - obstacle.center).T)))))
        else:
            polygons.append((mavlink2.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION, fence_polygon(obstacle, margin_m)))
    items = []
    for command, polygon in polygons:
        coords = np.asarray(polygon.exterior.coords)[:-1]
        lat, lon, _ = local_to_geodetic(coords[:, 0], coords[:, 1], origin)
        for la, lo in zip(deg_to_e7(lat), deg_to_e7(lon)):
            items.append(MissionItem(seq=0, frame=FRAME_FENCE, command=command, param1=float(len(coords)),
                                     x=int(la), y=int(lo), mission_type=FENCE))
    for center, radius in circles:
        la, lo = local_to_e7(center[0], center[1], origin)
        items.append(MissionItem(seq=0, frame=FRAME_FENCE, command=mavlink2.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION,
                                 param1=float(radius), x=la, y=lo, mission_type=FENCE))
    return [it.with_seq(s) for s, it in enumerate(items)]


@dataclass(frozen=True)
class FenceShape:
    """One fence region in the local frame, rebuilt from FENCE items."""

    inclusion: bool
    kind: str  # "polygon" | "circle"
    geometry: Polygon  # the polygon, or the circle as a 64-gon circumscribing it
    center: tuple[float, float] | None = None
    radius_m: float | None = None


_POLYGON_COMMANDS = {mavlink2.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION: True,
                     mavlink2.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION: False}
_CIRCLE_COMMANDS = {mavlink2.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION: True,
                    mavlink2.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION: False}


def fence_items_to_shapes(items, origin: Origin) -> list[FenceShape]:
    """FENCE items (as uploaded or read back) to local shapes, in item order. Raises InputError on
    a polygon whose vertex count (param1) does not match its run of vertex items."""
    shapes = []
    items = list(items)
    i = 0
    while i < len(items):
        it = items[i]
        if it.command in _POLYGON_COMMANDS:
            count = int(round(it.param1))
            run = items[i:i + count]
            if count < 3 or len(run) < count or any(r.command != it.command for r in run):
                raise InputError(f"fence item {it.seq}: polygon of {count} vertices is incomplete")
            x, y = e7_to_local([r.x for r in run], [r.y for r in run], origin)
            shapes.append(FenceShape(inclusion=_POLYGON_COMMANDS[it.command], kind="polygon",
                                     geometry=Polygon(np.column_stack([x, y]))))
            i += count
        elif it.command in _CIRCLE_COMMANDS:
            x, y = e7_to_local(it.x, it.y, origin)
            center = (float(x), float(y))
            shapes.append(FenceShape(inclusion=_CIRCLE_COMMANDS[it.command], kind="circle",
                                     geometry=Point(center).buffer(it.param1 / math.cos(math.pi / 64), quad_segs=16),
                                     center=center, radius_m=float(it.param1)))
            i += 1
        else:
            i += 1  # return point and anything else: not a region
    return shapes
