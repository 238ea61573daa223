"""Replan from where the vehicle is when a no-fly zone appears (issue 14): pure, no I/O.

    replan(scenario, zones, vehicle, remaining_m, settings=ReplanSettings(), seed=0) -> Replan
    progress_along(path, position_m) -> (fraction flown, the waypoints still ahead)
    zone_verdict(track_t_s, track_xy, zone, known_at_s=..., avoidable_from_s=..., ...) -> ZoneVerdict
    stopping_distance_m(speed_m_s, decel_m_s2) -> float
    first_leg_clearance_m(scenario, path, velocity_m_s, margin_m) -> float

The map is the scenario's obstacles plus the zones known at that moment. The result is a path from
the vehicle's position to the goal that

- keeps the planning margin from every obstacle and zone (``geometry.path_is_clear``, exact
  shapely geometry, as every planned path: the flown track must keep half of it, the verify margin);
- has a first leg the vehicle can fly from its current velocity without cutting into any zone
  (:func:`first_leg_clearance_m`, the mission's corner-cut model); and
- is found by HABC warm-started from the remaining path (below), in a few tens of milliseconds.

Warm start. The colony is seeded the way plan()'s guided start seeds it (planning/roadmap.py):
decision vectors handed to ``PathProblem(guides=...)``, which ABC places first in its initial
colony (``ABCParameters.guided_share``), the cheapest kept by ``keep_best``. Here the guides are
the remaining path itself and, for every known zone it crosses, the same path with the crossed
stretch taken around the zone on the left and on the right (the zone's outline grown past the
margin), each resampled by ``roadmap.resample``. The rest of the colony is random, as in plan().
Only when the warm-started run finds no clear path does this fall back to plan() itself (its
guided start from the visibility graph's routes, and its restarts), which costs 0.1-0.5 s.

First leg. A vehicle moving at speed v cannot turn onto a new leg on the spot: first the new
mission has to reach it and take effect (``ReplanSettings.swap_latency_s``, default 1 s), during
which it flies on along the path it has (:func:`flown_on`); so the new path is planned from where
it will be then, q, heading u. Then it blends onto the new leg: the mission's corner-cut model
(mission/corner_cut.py ``predicted_track``) blends a corner over L(v) before and after it, so the
vehicle, starting its blend at q, flies the blend of a corner L(v) further ahead
(:func:`turn_point`): the predicted track is that of [q - L u, q + L u, w1] from q on, and it must
keep the margin (less ``FLOWN_TOLERANCE_M``), as the mission's predicted flown track must
(:func:`first_leg_clearance_m`). As a check of the figures against docs/swap-measurements.md
(real ArduPilot 4.5.7, 6.1 m/s north, new waypoint 40 m west): 1 s after the upload it was still
heading 359 at 6.1 m/s at N28.0, at 2 s at N31.4 and slowing, at 3 s heading 278, so it went on
some 11 m past the half-way point N20 where the swap began; 1 s of latency and the blend predict
10.3 m (4.7 m without the latency, which is why the latency is in it). When the shortest new
path's first leg fails the check, a path through the turn point (a lead-in waypoint) is tried;
when that fails too, the vehicle must brake.

Brake. The caller brakes first (BRAKE/LOITER), then replans from where the vehicle stopped, when
the vehicle is inside a known zone's margin, or cannot stop before it: its stopping segment, from
p along u for v^2 / (2 a), reaches into a zone inflated by the margin. ``a`` is
``ReplanSettings.decel_m_s2``, by default 2.5 m/s^2: ArduPilot Copter's WPNAV_ACCEL default (250
cm/s^2, AC_WPNav.cpp; the emulator's sitl/personality.py reads the same parameter and
sitl/vehicle.py ``stopping_point`` uses it), the smallest of the limits in play: PX4's MPC_ACC_HOR
defaults to 3 m/s^2 and ArduCopter's BRAKE mode decelerates at 7.5 m/s^2 (ArduCopter/config.h
BRAKE_MODE_DECEL_RATE 750 cm/s^2, mode_brake.cpp), so the stopping distance is never optimistic.
Only zones count here: a flown track may use part of a map obstacle's margin (tracking error and
GPS noise: the margin budget of mission/corner_cut.py), and the straight line ahead of a vehicle on its planned path often runs
into the obstacle the path turns before. A vehicle at rest (speed below ``STOPPED_M_S``) inside a
zone's margin, or one anywhere inside a map obstacle's margin, gets a path whose first leg leaves
the margin the shortest way (to the nearest point ``ESCAPE_OFFSET_M`` outside it); and the first
leg may bring it no nearer an obstacle than it already is (:func:`first_leg_clearance_m`).

A zone that swallows the goal (the goal inside the zone inflated by the margin), or zones that
cut the vehicle off from it, raise NoPathError (exit 3) naming the zone.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, fields, replace

import numpy as np
import shapely
import shapely.ops
from shapely.geometry import LineString, Point

from . import validate
from .errors import InputError, NoPathError
from .geometry import (cumulative_length_m, min_clearance_m, obstacle_field, path_is_clear, path_length_m,
                       segments_clear)
from .mission.corner_cut import ARDUPILOT_TRACK, TrackModel, blend_half_length_m, predicted_track
from .mission.px4_track import PX4_ACCEL_M_S2, PX4_JERK_M_S3, px4_track
from .planning import abc, habc, lahc, roadmap
from .planning.exact import connected
from .planning.optimizer import run
from .planning.registry import warm_up
from .planning.plan import PlannerSettings, plan, shortcut_path
from .planning.problem import (FINE_ELLIPSE_EDGES, MAX_PROBLEM_WAYPOINTS, RASTER_CELL_M, PathProblem,
                               combine_obstacles, prepare_obstacles)
from .scenario import Case, Obstacle, Scenario, inflation_reach_m

Point2 = tuple[float, float]

DEFAULT_DECEL_M_S2 = 2.5  # ArduCopter WPNAV_ACCEL default, 250 cm/s^2 (see the module docstring)
DEFAULT_SWAP_LATENCY_S = 1.0  # event to the vehicle acting on the new mission (module docstring)
STOPPED_M_S = 0.1  # slower than this, the vehicle counts as at rest (no blend, may escape a margin)
ESCAPE_OFFSET_M = 0.01  # an escape leg ends this far outside the margin
DETOUR_QUAD_SEGS = 4  # the outline a detour seed follows: the zone grown with 4 segments a quarter
DETOUR_OFFSET_M = 0.02  # ... and this much past the margin, so its chords stay outside it
DETOUR_SIMPLIFY_FRACTION = 0.1  # ... simplified within this share of its distance from the zone
EXTRA_WAYPOINTS = 4  # decision-vector waypoints beyond the remaining path's interior vertices
MIN_WAYPOINTS = 6
ALONG_DEG = 45.0  # a velocity this close to the path's next leg counts as flying along the path
LEG_TOLERANCE_M = 1e-9  # a first leg that starts at its closest point is not "closer" by rounding
# The predicted flown track keeps the margin less this, as every mission's does (mission/items.py:
# WIRE_TOLERANCE_M, the degE7 rounding of the waypoints; not imported, as items.py pulls in link/).
FLOWN_TOLERANCE_M = 0.01
REPLAN_RASTER_CELLS = 40_000  # cells of the sampled-penalty raster per replan (replan_problem)


@dataclass(frozen=True)
class VehicleState:
    """Where the vehicle is and how it moves, local metres (x east, y north)."""

    position_m: Point2
    velocity_m_s: Point2 = (0.0, 0.0)
    # PX4's velocity integrator, estimated from the telemetry (mission.px4_track.px4_integrator_estimate):
    # the rejoin after a swap starts with it
    integrator_m_s2: Point2 = (0.0, 0.0)

    def __post_init__(self):
        for field, value in (("position_m", self.position_m), ("velocity_m_s", self.velocity_m_s)):
            if len(value) != 2:
                raise InputError(f"vehicle {field} must be a point (x, y), got {value!r}")
            for v in value:
                validate.number(v, "vehicle", -validate.MAX_MAP_EXTENT_M, validate.MAX_MAP_EXTENT_M, what=field)

    @property
    def speed_m_s(self) -> float:
        return float(math.hypot(*self.velocity_m_s))

    @property
    def heading(self) -> np.ndarray:
        """Unit vector of the velocity ((0, 0) at rest)."""
        v = np.asarray(self.velocity_m_s, float)
        speed = float(np.hypot(*v))
        return v / speed if speed >= STOPPED_M_S else np.zeros(2)


@dataclass(frozen=True)
class ReplanSettings:
    """The warm-started HABC run and the brake model; checked on construction."""

    bees: int = 20
    cycles: int = 40
    lp: float = 0.03
    lahc_patience: int = 60  # as plan()'s guided start (plan.GUIDED_LAHC_PATIENCE)
    margin_m: float | None = None  # None = the scenario's margin
    decel_m_s2: float = DEFAULT_DECEL_M_S2
    swap_latency_s: float = DEFAULT_SWAP_LATENCY_S  # the vehicle flies on this long before it turns
    warm_start: bool = True  # False: a random colony (for the benchmark's comparison only)
    fallback: bool = True  # plan() when the warm-started run finds no clear path
    # ArduPilot: a swapped leg restarts at the stopping point (restart_fly_on_m): plan from there
    restart_at_stopping_point: bool = False
    # PX4: a swapped mission's first leg is the line from where it takes effect; the vehicle stops
    # its old motion first and comes back to that line (px4_stop_m, first_leg_track)
    rejoin_line: bool = False
    # PX4: the new mission takes effect within this many seconds before the latency allowed for
    # (the upload's: the caller holds a mission back until then, inflight.InFlight), so its line
    # starts on that last stretch of the way flown on; None: anywhere from the vehicle on
    landing_window_s: float | None = None
    # whose corner rule the first leg's flown track follows (PX4: mission.px4_track's, from the
    # vehicle's velocity, through the stop and back to the line; its acceptance radius the items')
    track_model: TrackModel = ARDUPILOT_TRACK

    def __post_init__(self):
        validate.integer(self.bees, "", 2, 100_000, what="bees")
        validate.integer(self.cycles, "", 1, 1_000_000, what="cycles")
        validate.number(self.lp, "", 0.0, 1.0, what="lp")
        validate.integer(self.lahc_patience, "", 1, 1_000_000_000, what="lahc_patience")
        if self.margin_m is not None:
            validate.number(self.margin_m, "", 0.0, validate.MAX_MAP_EXTENT_M, what="margin_m")
        validate.number(self.decel_m_s2, "", 0.0, 100.0, what="decel_m_s2", low_open=True)
        validate.number(self.swap_latency_s, "", 0.0, 60.0, what="swap_latency_s")
        if self.landing_window_s is not None:
            validate.number(self.landing_window_s, "", 0.0, 60.0, what="landing_window_s")
        if not isinstance(self.track_model, TrackModel):
            raise InputError(f"track_model must be a TrackModel, got {self.track_model!r}")


@dataclass(frozen=True)
class Replan:
    """A new path from the vehicle's position (first point) to the goal (last), and what to do first."""

    path: tuple[Point2, ...]
    brake: bool  # brake (BRAKE/LOITER) before flying it, then replan from where the vehicle stopped
    reason: str  # why it brakes, or how the path was found
    length_m: float
    min_clearance_m: float  # of the path to every obstacle and zone, not inflated
    first_leg_clearance_m: float  # of the predicted flown first leg (first_leg_clearance_m)
    stopping_distance_m: float
    runtime_s: float
    margin_m: float
    warm_started: bool  # the HABC colony was seeded with the remaining path
    lead_in: bool = False  # a lead-in point along the velocity was needed for the first leg
    escape: bool = False  # the new path first leaves a margin the vehicle is in, the shortest way
    takes_effect_index: int = 0  # path[:i + 1] is flown before the new mission takes effect
    fallback: bool = False  # plan() found it after the warm-started run did not
    evaluations: int = 0
    swap_latency_s: float = DEFAULT_SWAP_LATENCY_S  # what it was planned for (ReplanSettings.swap_latency_s)


def stopping_distance_m(speed_m_s: float, decel_m_s2: float = DEFAULT_DECEL_M_S2) -> float:
    """Distance to stop from ``speed_m_s`` at a constant deceleration: v^2 / (2 a)."""
    return float(speed_m_s) ** 2 / (2.0 * float(decel_m_s2))


# ArduCopter's PSC_POSXY_P default (AC_PosControl.h POSCONTROL_POS_XY_P 1.0)
ARDUPILOT_POS_XY_P = 1.0
# The stop after a mission swap uses PX4 1.15's MPC_ACC_HOR and MPC_JERK_AUTO (mission.px4_track's
# PX4_ACCEL_M_S2, PX4_JERK_M_S3); the upload's ack to the setpoint turning, measured 0.1-0.2 s
# on PX4 1.15.4 SIH (tools/measure_swap.py, docs/swap-measurements.md): on at the old velocity meanwhile
PX4_SWITCH_S = 0.2


def restart_fly_on_m(speed_m_s: float, accel_m_s2: float = DEFAULT_DECEL_M_S2, pos_p: float = ARDUPILOT_POS_XY_P) -> float:
    """How far ArduPilot flies on along its velocity after a mission swap before it turns: the
    restarted leg starts at the stopping point (AC_WPNav::set_wp_destination -> wp_and_spline_init,
    AC_WPNav.cpp:193-195, 294; AC_PosControl.cpp:470-476), inv_sqrt_controller(v, PSC_POSXY_P,
    WPNAV_ACCEL) ahead (AP_Math/control.cpp): v / p below the linear speed accel / p, else
    accel / (2 p^2) + v^2 / (2 accel). Real 4.5.7 flew on ~7-11 m at ~6 m/s (docs/swap-measurements.md)."""
    if speed_m_s <= 0.0 or accel_m_s2 <= 0.0:
        return 0.0
    if speed_m_s < accel_m_s2 / pos_p:
        return speed_m_s / pos_p
    return accel_m_s2 / (2.0 * pos_p * pos_p) + speed_m_s * speed_m_s / (2.0 * accel_m_s2)


def px4_stop_m(speed_m_s: float, accel_m_s2: float = PX4_ACCEL_M_S2, jerk_m_s3: float = PX4_JERK_M_S3,
               switch_s: float = PX4_SWITCH_S) -> float:
    """How far PX4 goes on along its velocity after a mission swap before it turns back for the
    new first leg's line: ``switch_s`` at the old speed, then its trajectory's jerk-limited stop
    (PositionSmoothing / VelocitySmoothing, the jerk stepped): v sqrt(v / j) while v <= a^2 / j,
    else v (a / j + v / a) / 2. Measured: 0.50 m from 0.88 m/s past where the upload was acked
    (this gives 0.60 m; docs/swap-measurements.md)."""
    v = max(float(speed_m_s), 0.0)
    if v <= 0.0:
        return 0.0
    stop = v * math.sqrt(v / jerk_m_s3) if v <= accel_m_s2 ** 2 / jerk_m_s3 else \
        0.5 * v * (accel_m_s2 / jerk_m_s3 + v / accel_m_s2)
    return v * switch_s + stop


def with_fly_on(flown: np.ndarray, end: np.ndarray, u: np.ndarray, fly_on_m: float):
    """(flown, end) extended straight along ``u`` by ``fly_on_m`` (ArduPilot's stopping point)."""
    if fly_on_m <= 0.0 or not np.any(u):
        return flown, end
    stop = end + fly_on_m * u
    return np.vstack([flown, stop]), stop


def flown_on(position_m, velocity_m_s, latency_s: float = DEFAULT_SWAP_LATENCY_S, old_path=None):
    """What the vehicle flies before a new mission takes effect: speed x ``latency_s`` metres along
    ``old_path`` (the path it is flying, from its position), or straight along its velocity when
    there is none or the velocity is more than ALONG_DEG off its next leg, as (the points flown,
    where it is then, its unit direction there: (0, 0) when it stopped at the old path's goal)."""
    p = np.asarray(position_m, float)
    velocity = np.asarray(velocity_m_s, float)
    speed = float(np.hypot(*velocity))
    if speed < STOPPED_M_S:
        return p[None, :], p.copy(), np.zeros(2)
    distance = speed * latency_s
    old = None if old_path is None else np.vstack([p, np.asarray(old_path, float)[1:]])
    if old is None or len(old) < 2 or not _along(velocity / speed, old[1] - old[0]):
        u = velocity / speed  # no path, or the vehicle is not flying along it: straight on
        return np.vstack([p, p + distance * u]), p + distance * u, u
    along = cumulative_length_m(old)
    if distance >= along[-1]:
        # the old path ends sooner: the vehicle stops at its goal (direction (0, 0): at rest), it does
        # not fly on past it (a latency of several seconds under load had put it off the map)
        return old, old[-1].copy(), np.zeros(2)
    j = int(np.searchsorted(along, distance, side="right"))
    u = (old[j] - old[j - 1]) / max(float(along[j] - along[j - 1]), 1e-300)
    end = old[j - 1] + (distance - along[j - 1]) * u
    return np.vstack([old[:j], end]), end, u


def _along(u: np.ndarray, leg: np.ndarray) -> bool:
    """The unit direction ``u`` is within ALONG_DEG of ``leg``."""
    length = float(np.hypot(*leg))
    return length > 0 and float(u @ leg) / length >= math.cos(math.radians(ALONG_DEG))


def turn_point(position_m, velocity_m_s, latency_s: float = DEFAULT_SWAP_LATENCY_S, old_path=None) -> np.ndarray:
    """Where the modelled vehicle turns onto a new first leg: where it is when the new mission takes
    effect (:func:`flown_on`) plus the blend's half-window L(v) along its direction there."""
    _, end, u = flown_on(position_m, velocity_m_s, latency_s, old_path)
    speed = float(np.hypot(*velocity_m_s))
    return end + u * (blend_half_length_m(speed) if speed >= STOPPED_M_S else 0.0)


def first_leg_track(path, velocity_m_s, latency_s: float = DEFAULT_SWAP_LATENCY_S, old_path=None,
                    corner_ahead_m: float | None = None, line_stop_m: float | None = None,
                    model: TrackModel = ARDUPILOT_TRACK, cruise_m_s: float | None = None,
                    integrator_m_s2=(0.0, 0.0)) -> np.ndarray:
    """The modelled flown track from the vehicle (path[0]) to the first waypoint (path[1]): on along
    ``old_path`` (or straight) for speed x ``latency_s`` (:func:`flown_on`), then the corner-cut
    model's blend of a corner at :func:`turn_point` onto the leg from there to path[1] (module
    docstring). The model stops at path[1]: the corner there is the new mission's own, which the
    mission's corner checks (and their holds) look after as for every mission. At rest: the
    first leg itself. ``corner_ahead_m`` (ArduPilot's restart, :func:`restart_fly_on_m`): the
    vehicle flies on that far past where the mission takes effect and turns there, the corner at
    that point blended by the model at the vehicle's speed. ``line_stop_m`` (PX4's rejoin,
    :func:`px4_stop_m`): the first leg is the line from where the mission takes effect to path[1];
    the vehicle goes on ``line_stop_m`` along its direction there, then back to the nearest point
    of that line (of the segment: FlightTaskAuto's previous-in-front and target-behind cases head
    for its ends) and along it. With a PX4 ``model`` that way is flown by mission.px4_track from the
    vehicle's velocity (the stop, the turn back and the way along the line at PX4's gains: the
    vehicle swings past the line's nearest point before it settles on it), not as straight lines,
    and on through path[1] to path[2] (PX4 takes path[1] within its acceptance radius and turns for
    path[2] from wherever it came: the new mission's own corner checks fly that corner from the
    mission's start, not from the vehicle; a vehicle still climbing over its start took path[1]
    early and cut its corner 0.07 m from 'ellipse', PX4 pop-up campaign paper case10 seed 9 at
    30 %), from rest too (at ``cruise_m_s``, the mission's speed); the rejoin from the vehicle's
    velocity integrator ``integrator_m_s2`` (VehicleState: from zero the model kept the rejoin
    0.14-0.15 m off the leg the vehicle flew 0.25-0.27 m off, test_inflight's lifted zone on PX4)."""
    p = np.asarray(path, float)
    speed = float(np.hypot(*velocity_m_s))
    half = blend_half_length_m(speed) if speed >= STOPPED_M_S else 0.0
    if line_stop_m is not None and model.px4 and half <= 0.0 and len(p) >= 2 and cruise_m_s:
        return px4_track(p[:3], cruise_m_s, radius_m=model.acceptance_radius_m, radii=_first_radii(model, p, 1),
                         climb_m=model.takeoff_m).points
    if half <= 0.0 or len(p) < 2:
        return p[:2].copy()
    flown, end, u = flown_on(p[0], velocity_m_s, latency_s, old_path)
    if not np.any(u):  # stopped at the old path's goal: from rest there to the first waypoint
        return np.vstack([flown, p[1]])
    if line_stop_m is not None:
        stop = end + line_stop_m * u
        rejoin = np.vstack([end, stop, _nearest_on_segment(end, p[1], stop), p[1]])
        if not model.px4:
            return np.vstack([flown, rejoin[1:]])
        rejoin = np.vstack([rejoin, p[2:3]])
        flown_px4 = px4_track(rejoin, speed, radius_m=model.acceptance_radius_m, rests=(1,),
                              start_velocity_m_s=u * speed, radii=_first_radii(model, p, 3),
                              start_integrator_m_s2=integrator_m_s2)
        return np.vstack([flown[:-1], flown_px4.points])
    if corner_ahead_m is None:
        virtual = np.vstack([end - half * u, end + half * u, p[1]])  # the window whole where it turns
        s, track = predicted_track(virtual, speed, moving_start=True)
        return np.vstack([flown[:-1], track[s >= half - 1e-9]])
    # ArduPilot's restart: on to its stopping point, the corner there cut as one flown at speed
    # (the corner-cut model; the vehicle arrives slower, so this errs wide); the window may begin
    # before ``end``: that stretch is on the line already flown.
    corner = end + corner_ahead_m * u
    _, track = predicted_track(np.vstack([corner - half * u, corner, p[1]]), speed, moving_start=True)
    return np.vstack([flown, track])


def _first_radii(model: TrackModel, path: np.ndarray, at: int) -> dict[int, float]:
    """{at: path[1]'s acceptance radius} where the new mission gives it another than the model's
    (TrackModel.item_radii)."""
    radius = model.item_radii(path[:3]).get(1)
    return {} if radius is None else {at: radius}


def _nearest_on_segment(a: np.ndarray, b: np.ndarray, point: np.ndarray) -> np.ndarray:
    d = b - a
    length2 = float(d @ d)
    u = 0.0 if length2 < 1e-18 else min(max(float((point - a) @ d) / length2, 0.0), 1.0)
    return a + u * d


def first_leg_clearance_m(scenario: Scenario, path, velocity_m_s, margin_m: float,
                          latency_s: float = DEFAULT_SWAP_LATENCY_S, old_path=None,
                          corner_ahead_m: float | None = None, line_stop_m: float | None = None,
                          model: TrackModel = ARDUPILOT_TRACK, integrator_m_s2=(0.0, 0.0),
                          window_s: float | None = None) -> float:
    """How far the predicted flown first leg stays outside what it must keep from the obstacles:
    ``margin_m`` less FLOWN_TOLERANCE_M (what every mission's predicted flown track keeps), or,
    from an obstacle the vehicle is already nearer than that (a flown track may use part of the
    margin), its present distance: the first leg may not bring it any closer. >= 0 passes;
    negative by how much it cuts in. With ``line_stop_m`` (PX4) the line starts wherever the
    upload lands within the latency: both ends of that stretch are checked, ``latency_s`` and
    ``window_s`` before it (None: the vehicle itself, latency 0)."""
    if not scenario.obstacles:
        return math.inf
    cruise = float(scenario.flight.speed_m_s)
    tracks = [first_leg_track(path, velocity_m_s, latency_s, old_path, corner_ahead_m, line_stop_m, model, cruise,
                              integrator_m_s2)]
    earliest_s = 0.0 if window_s is None else max(latency_s - window_s, 0.0)
    if line_stop_m is not None and latency_s > earliest_s:
        tracks.append(first_leg_track(path, velocity_m_s, earliest_s, old_path, corner_ahead_m, line_stop_m, model,
                                      cruise, integrator_m_s2))
    return min(_track_clearance_m(scenario, track, model.required_clearance_m(margin_m)) for track in tracks)


def way_on(settings: ReplanSettings, speed_m_s: float, integrator_m_s2=(0.0, 0.0), model: TrackModel | None = None) -> dict:
    """How a vehicle at ``speed_m_s`` turns onto a new mission, as :func:`first_leg_clearance_m`
    takes it (its keyword arguments): ArduPilot's restart at its stopping point
    (:func:`restart_fly_on_m`), PX4's stop and rejoin of the line (:func:`px4_stop_m`) from its
    velocity integrator, on ``model`` (default: the settings' track model), its line starting
    within ``settings.landing_window_s`` before the latency."""
    moving = speed_m_s >= STOPPED_M_S
    fly_on = restart_fly_on_m(speed_m_s, settings.decel_m_s2) if settings.restart_at_stopping_point and moving else None
    return {"corner_ahead_m": fly_on, "line_stop_m": px4_stop_m(speed_m_s) if settings.rejoin_line else None,
            "model": settings.track_model if model is None else model,
            "integrator_m_s2": tuple(integrator_m_s2), "window_s": settings.landing_window_s}


def headings_at(path, here, reach_m: float) -> list[np.ndarray]:
    """The unit headings of the legs of ``path`` within ``reach_m`` (arc length) of the point of it
    nearest ``here``, in path order (at a waypoint with ``reach_m`` 0: the leg into it and the leg
    out); none without a path or a position."""
    if path is None or len(path) < 2 or here is None:
        return []
    line = np.asarray(path, float)
    along = cumulative_length_m(line)
    s_here = LineString(line).project(Point(float(here[0]), float(here[1])))
    legs = [j for j in range(len(line) - 1)
            if along[j + 1] > along[j] + 1e-9 and along[j] <= s_here + reach_m and along[j + 1] >= s_here - reach_m]
    return [(line[j + 1] - line[j]) / (along[j + 1] - along[j]) for j in legs]


def headings_near(path, here, reach_m: float) -> list[np.ndarray]:
    """:func:`headings_at`, and where there are several (a vehicle rounding a waypoint within
    ``reach_m``, heading between its two legs) the mean of the first and the last too."""
    headings = headings_at(path, here, reach_m)
    if len(headings) > 1:
        mean = headings[0] + headings[-1]
        if float(np.hypot(*mean)) > 1e-9:
            headings.append(mean / float(np.hypot(*mean)))
    return headings


def way_on_clearance_m(scenario: Scenario, position_m, velocity_m_s, ahead, margin_m: float, settings: ReplanSettings,
                       *, latency_s: float, old_path=None, integrator_m_s2=(0.0, 0.0),
                       model: TrackModel | None = None) -> float:
    """:func:`first_leg_clearance_m` of the way from a vehicle at ``position_m`` moving at
    ``velocity_m_s`` onto ``ahead`` (the new mission's waypoints from the one it flies first),
    flying ``old_path`` on for ``latency_s`` first, turning as :func:`way_on` says. The one
    way-on model: the replan's first-leg check (``replan``) and the mission builder's
    (inflight.InFlight) both ask it. The replan had checked the line from where the mission takes
    effect only, the builder both ends of the stretch it may land on (PX4's line starts where the
    upload lands): a first leg the replan passed, the builder refused ("its way on unchecked") and
    the late checks braked (PX4 pop-up campaign, 5 avoidable brakes of session 13)."""
    onto = np.vstack([np.asarray(position_m, float), np.asarray(ahead, float)])
    speed = float(np.hypot(*velocity_m_s))
    join = way_on(settings, speed, integrator_m_s2, model)
    # a vehicle rounding a bend of its old path may head along either leg (or between) when the
    # mission lands; PX4's stop goes on along that heading (the late swap's check had asked this
    # of the missions the replan and the builder had passed: "from here would cut", then a brake)
    velocities = [tuple(velocity_m_s)]
    if settings.rejoin_line and speed >= STOPPED_M_S and old_path is not None:
        velocities += [tuple(h * speed) for h in headings_near(old_path, position_m, join["model"].acceptance_radius_m)]
    return min(first_leg_clearance_m(scenario, onto, v, margin_m, latency_s=latency_s, old_path=old_path, **join)
               for v in velocities)


def _track_clearance_m(scenario: Scenario, track: np.ndarray, keep_m: float) -> float:
    required = max(keep_m - FLOWN_TOLERANCE_M, 0.0)
    here = shapely.points(track[0])
    geometry = here if len(track) == 1 else shapely.linestrings(track)
    worst = math.inf
    for obstacle in scenario.obstacles:
        need = min(required, float(shapely.distance(obstacle.geometry, here)))
        worst = min(worst, float(shapely.distance(obstacle.geometry, geometry)) - need)
    return 0.0 if -LEG_TOLERANCE_M < worst < 0.0 else worst


def replan(scenario: Scenario, zones, vehicle: VehicleState, remaining_m, settings: ReplanSettings = ReplanSettings(),
           seed: int = 0) -> Replan:
    """A path from ``vehicle`` to the goal (the last point of ``remaining_m``, the waypoints still
    ahead of the vehicle) clear of the map's obstacles and the known ``zones`` (Obstacles). Raises
    NoPathError when a zone covers the goal or the zones cut the vehicle off from it.

    ``Replan.path`` starts at the vehicle; up to ``Replan.takes_effect_index`` it is what the
    vehicle flies of its old path before a new mission can take effect (the swap latency); the new
    mission is ``path[takes_effect_index + 1:]``."""
    warm_up()  # the optimisers' compiled kernels, loaded once per process before the timer starts
    began = time.perf_counter()
    zones = tuple(zones)
    world = replace(scenario, obstacles=tuple(scenario.obstacles) + zones)
    margin = scenario.margin_m if settings.margin_m is None else float(settings.margin_m)
    remaining = _remaining(remaining_m)
    p = np.asarray(vehicle.position_m, float)
    _require_goal_free(world, zones, remaining[-1], margin)
    stop_m = stopping_distance_m(vehicle.speed_m_s, settings.decel_m_s2)
    moving = vehicle.speed_m_s >= STOPPED_M_S
    old = np.vstack([p, remaining])
    flown, q, u = flown_on(p, vehicle.velocity_m_s, settings.swap_latency_s, old)
    fly_on = restart_fly_on_m(vehicle.speed_m_s, settings.decel_m_s2) \
        if settings.restart_at_stopping_point and moving else 0.0
    taking_effect = q  # ArduPilot then flies on to its stopping point before it turns: plan from there
    flown, q = with_fly_on(flown, q, u, fly_on)

    def result(path, **kw) -> Replan:
        path = np.asarray(path, float)
        return Replan(path=tuple((float(x), float(y)) for x, y in path), length_m=path_length_m(path),
                      min_clearance_m=float(min_clearance_m(world, path)), stopping_distance_m=stop_m,
                      runtime_s=time.perf_counter() - began, margin_m=margin,
                      swap_latency_s=float(settings.swap_latency_s), **kw)

    why = _brake_reason(scenario, zones, vehicle, stop_m, flown, margin, settings) if moving and zones else ""
    if not why and fly_on > 0:
        why = _fly_on_reason(world, taking_effect, q, fly_on, margin)
    if why:
        return result(p[None, :], brake=True, reason=why, first_leg_clearance_m=-math.inf, warm_started=False)
    if moving and not np.any(u):  # it stops at the goal before a new mission could take effect (flown_on)
        return result(flown, brake=False, reason="the goal is reached before a new mission can take effect",
                      first_leg_clearance_m=math.inf, warm_started=False, takes_effect_index=len(flown) - 1)
    # Plan from where the new mission takes effect: q, heading u (the vehicle itself at rest).
    blocked = obstacle_field(world, margin).blocked
    inside = blocked.intersects(Point(q))  # a zone's margin at rest, or a map obstacle's margin
    start = _escape_point(blocked, Point(q)) if inside else q
    committed = np.vstack([flown[:-1], q]) if inside else flown[:-1]
    ahead = np.vstack([start, progress_along(old, q)[1]])
    _require_connected(world, zones, start, ahead[-1], margin)
    velocity = u * vehicle.speed_m_s if moving and not inside else np.zeros(2)
    search = _Search(world, zones, margin, settings, seed)
    path, how = search.best(start, ahead)
    # the first leg checked as the mission builder checks it: from the vehicle, its old path flown
    # on for the latency (an escape, or a vehicle at rest: from the start, at rest)
    flies_on = moving and not inside
    join = _Join(world, margin, settings, p if flies_on else start,
                 np.asarray(vehicle.velocity_m_s, float) if flies_on else np.zeros(2),
                 settings.swap_latency_s if flies_on else 0.0, old if flies_on else None,
                 vehicle.integrator_m_s2 if flies_on else (0.0, 0.0))
    leg = join.clearance_m(path)
    lead_in = False
    if leg < 0 and moving and not inside:
        candidate = _with_lead_in(search, world, start, ahead, velocity, margin, join)
        if candidate is not None:
            path, leg, how, lead_in = candidate
    brake = leg < 0 and moving
    reason = (f"the first leg would cut {-leg:.3f} m into the margin from {vehicle.speed_m_s:.2f} m/s: "
              "brake, then replan" if brake else how)
    full = np.vstack([committed, path]) if len(committed) else path
    return result(full, brake=brake, reason=reason, first_leg_clearance_m=leg, warm_started=search.warm_started,
                  lead_in=lead_in, escape=inside, fallback=search.fell_back, evaluations=search.evaluations,
                  takes_effect_index=len(flown) - 1)


def _brake_reason(scenario: Scenario, zones: tuple[Obstacle, ...], vehicle: VehicleState, stop_m: float,
                  flown: np.ndarray, margin: float, settings: ReplanSettings) -> str:
    """Why a moving vehicle must brake for a zone before anything else ("" if it need not). Zones
    only: a flown track may use part of a map obstacle's margin (the margin budget of
    mission/corner_cut.py) and heads past the obstacles its planned path turns before."""
    field = obstacle_field(replace(scenario, obstacles=zones), margin).blocked
    p = np.asarray(vehicle.position_m, float)
    if field.intersects(Point(p)):
        return f"inside the margin of {_zone_at(zones, Point(p), margin)!r}: brake, then replan"
    stop = LineString([p, p + vehicle.heading * max(stop_m, 1e-9)])
    if field.intersects(stop):
        return (f"cannot stop before {_zone_at(zones, stop, margin)!r} ({stop_m:.2f} m to stop at "
                f"{settings.decel_m_s2:g} m/s^2): brake, then replan")
    line = LineString(flown) if len(flown) > 1 else Point(p)
    if field.intersects(line):
        on = (f" and ArduPilot's {restart_fly_on_m(vehicle.speed_m_s, settings.decel_m_s2):.2f} m on to its "
              "stopping point") if settings.restart_at_stopping_point else ""
        return (f"reaches the margin of {_zone_at(zones, line, margin)!r} before a new mission can take "
                f"effect ({settings.swap_latency_s:.2f} s{on}): brake, then replan")
    return ""


def _fly_on_reason(world: Scenario, taking_effect: np.ndarray, stop: np.ndarray, fly_on_m: float, margin: float) -> str:
    """Why a moving ArduPilot vehicle must brake for its fly-on ("" if it need not): a swapped leg
    restarts at its stopping point (restart_fly_on_m), and one inside an obstacle's margin where the
    vehicle is outside it when the mission takes effect is where no mission can start (its first leg
    from there would cut into the margin; the mission builder refuses it): the upload failed, and it
    braked later (pop-up campaign, paper case6 seeds 5 and 16 at 60 %: 1.07 m straight on past a bend
    of the old path, into the margin of 'ellipse')."""
    blocked = obstacle_field(world, margin).blocked
    if blocked.intersects(Point(taking_effect)) or not blocked.intersects(Point(stop)):
        return ""
    return (f"ArduPilot's {fly_on_m:.2f} m on to its stopping point, where a new mission restarts, ends inside "
            f"the margin of {_zone_at(tuple(world.obstacles), Point(stop), margin)!r}: brake, then replan")


def _require_connected(world: Scenario, zones: tuple[Obstacle, ...], start, goal, margin: float) -> None:
    if not connected(world, Case("replan", tuple(start), tuple(goal)), margin):
        names = ", ".join(repr(z.name) for z in zones) or "none"
        raise NoPathError(f"{world.name}: no collision-free path from ({start[0]:.2f}, {start[1]:.2f}) to the "
                          f"goal ({goal[0]:.2f}, {goal[1]:.2f}) with margin {margin:g} m: the obstacles and the "
                          f"zones ({names}) inflated by the margin separate them")


@dataclass(frozen=True)
class _Join:
    """The first-leg check of a new path (its start, then the new mission): :func:`way_on_clearance_m`
    from the vehicle at ``position`` moving at ``velocity``, its ``old_path`` flown on for
    ``latency_s`` first, as the mission builder checks the way onto the mission made of it."""

    world: Scenario
    margin: float
    settings: ReplanSettings
    position: np.ndarray
    velocity: np.ndarray
    latency_s: float = 0.0
    old_path: np.ndarray | None = None
    integrator_m_s2: tuple[float, float] = (0.0, 0.0)  # PX4's, for its rejoin (VehicleState)

    def clearance_m(self, path) -> float:
        return way_on_clearance_m(self.world, self.position, self.velocity, np.asarray(path, float)[1:], self.margin,
                                  self.settings, latency_s=self.latency_s, old_path=self.old_path,
                                  integrator_m_s2=self.integrator_m_s2)


def _with_lead_in(search, world: Scenario, start, ahead, velocity, margin: float, join: _Join):
    """(path, first-leg clearance, how, True) through the turn point, when that one passes; else None."""
    lead = turn_point(start, velocity, latency_s=0.0)
    if not segments_clear(world, start[None, :], lead[None, :], margin)[0]:
        return None
    tail, how = search.best(lead, np.vstack([lead, ahead[1:]]))
    candidate = np.vstack([start, tail])
    leg = join.clearance_m(candidate)
    if leg >= 0 and path_is_clear(world, candidate, margin):
        return candidate, leg, how + ", with a lead-in point", True
    return None


def _remaining(remaining_m) -> np.ndarray:
    points = np.asarray(remaining_m, dtype=float)
    if points.ndim != 2 or points.shape[1] != 2 or len(points) < 1:
        raise InputError(f"remaining_m must be the waypoints ahead as (n, 2) points, goal last, "
                         f"got shape {points.shape}")
    if not np.isfinite(points).all():
        raise InputError("remaining_m: every coordinate must be a finite number")
    return points


def _require_goal_free(world: Scenario, zones: tuple[Obstacle, ...], goal: np.ndarray, margin: float) -> None:
    point = Point(goal)
    for zone in zones:
        if zone.inflated(margin).intersects(point):
            d = zone.geometry.distance(point)
            where = "inside it" if d == 0 else f"{d:.3f} m from it, closer than the margin {margin:g} m"
            raise NoPathError(f"{world.name}: zone {zone.name!r} covers the goal ({goal[0]:.2f}, {goal[1]:.2f}), "
                              f"{where}: no path; loiter or return along a clear path")


def _zone_at(zones: tuple[Obstacle, ...], geometry, margin: float) -> str:
    """The first zone whose margin ``geometry`` touches."""
    return next((z.name for z in zones if z.inflated(margin).intersects(geometry)), "?")


def _escape_point(blocked, here: Point) -> np.ndarray:
    """The nearest point ESCAPE_OFFSET_M outside the blocked region (the inflated obstacles)."""
    grown = blocked.buffer(ESCAPE_OFFSET_M, quad_segs=8)
    outline = grown.boundary
    nearest = shapely.ops.nearest_points(outline, here)[0]
    return np.array([nearest.x, nearest.y])


class _Search:
    """The warm-started HABC run (and plan() as the fallback) on one map and margin."""

    def __init__(self, world: Scenario, zones: tuple[Obstacle, ...], margin: float, settings: ReplanSettings,
                 seed: int):
        self.world, self.zones, self.margin, self.settings, self.seed = world, zones, margin, settings, seed
        self.warm_started = False
        self.fell_back = False
        self.evaluations = 0

    def best(self, start: np.ndarray, remaining: np.ndarray) -> tuple[np.ndarray, str]:
        """The shortest clear path found from ``start`` (remaining[0]) to the goal, and how."""
        path = self._habc(start, remaining)
        if path is not None:
            return path, "warm-started HABC" if self.settings.warm_start else "HABC, random colony"
        if not self.settings.fallback:
            raise NoPathError(f"{self.world.name}: the warm-started HABC run found no clear path")
        self.fell_back = True
        case = Case("replan", tuple(start), tuple(remaining[-1]))
        found = plan(replace(self.world, cases=(case,)), "replan",
                     PlannerSettings(margin_m=self.margin), seed=self.seed)
        self.evaluations += found.evaluations
        if not found.feasible:
            raise NoPathError(f"{self.world.name}: no collision-free path from ({start[0]:.2f}, {start[1]:.2f}) "
                              f"with margin {self.margin:g} m: {found.reason}")
        return np.asarray(found.waypoints, float), "plan() (the warm-started run found no clear path)"

    def _habc(self, start: np.ndarray, remaining: np.ndarray) -> np.ndarray | None:
        s = self.settings
        seeds = warm_start_polylines(self.world, self.zones, remaining, self.margin) if s.warm_start else []
        waypoints = int(np.clip(max((len(q) for q in seeds), default=len(remaining)) - 2 + EXTRA_WAYPOINTS,
                                MIN_WAYPOINTS, MAX_PROBLEM_WAYPOINTS))
        guides = np.array([roadmap.resample(q, waypoints) for q in seeds]) if seeds else None
        problem = replan_problem(self.world, start, remaining[-1], waypoints, self.margin, guides,
                                 static_count=len(self.world.obstacles) - len(self.zones))
        self.warm_started = self.warm_started or guides is not None
        parameters = habc.HABCParameters(
            abc=abc.ABCParameters(bees=s.bees, keep_best=True,
                                  guided_share=min(1.0, (len(seeds) + 0.5) / s.bees) if seeds else 0.0),
            lahc=lahc.LAHCParameters(patience=s.lahc_patience), lp=s.lp)
        result = run(habc.HABC(parameters), problem, cycles=s.cycles,
                     rng=np.random.default_rng(self.seed))
        self.evaluations += result.evaluations
        raw = problem.path(result.best)
        if not path_is_clear(self.world, raw, self.margin):
            return None
        return shortcut_path(self.world, raw, self.margin)


def replan_problem(world: Scenario, start, goal, waypoints: int, margin: float, guides,
                   static_count: int | None = None) -> PathProblem:
    """The PathProblem from ``start`` to ``goal`` on the map with the zones, its cost model as
    plan()'s guided start builds it (FINE_ELLIPSE_EDGES), seeded with ``guides``. Its raster of
    the sampled penalty has at most REPLAN_RASTER_CELLS cells: a new zone means a new raster, and
    at plan()'s 2 cm cells that alone takes 0.1-0.7 s on the bundled maps; the exact capsule term,
    not the raster, is what keeps a path clear (planning/problem.py), and shapely checks it after.
    The first ``static_count`` obstacles (the map's; default all) are prepared once and cached,
    the rest (the zones) added to them (problem.combine_obstacles)."""
    static_count = len(world.obstacles) if static_count is None else static_count
    lower = (float(world.bounds_min[0]), float(world.bounds_min[1]))
    upper = (float(world.bounds_max[0]), float(world.bounds_max[1]))
    area = (upper[0] - lower[0]) * (upper[1] - lower[1])
    cell_m = max(RASTER_CELL_M, math.sqrt(area / REPLAN_RASTER_CELLS))
    static, zones = tuple(world.obstacles[:static_count]), tuple(world.obstacles[static_count:])
    arrays = prepare_obstacles(static, float(margin), lower, upper, cell_m=cell_m, ellipse_edges=FINE_ELLIPSE_EDGES)
    if zones:  # the map's arrays stay cached (lru_cache): only the zones are prepared anew
        arrays = combine_obstacles(arrays, prepare_obstacles(zones, float(margin), lower, upper, cell_m=cell_m,
                                                             ellipse_edges=FINE_ELLIPSE_EDGES),
                                   lower, upper)
    return PathProblem(start, goal, lower, upper, waypoints, arrays, guides=guides)


def warm_start_polylines(world: Scenario, zones: tuple[Obstacle, ...], remaining: np.ndarray,
                         margin: float) -> list[np.ndarray]:
    """The colony's seeds: the remaining path (vehicle first, goal last), then for each zone it
    crosses the same path taken around that zone on either side (:func:`detours`)."""
    seeds = [remaining]
    for zone in zones:
        seeds.extend(detours(remaining, zone, margin))
    return seeds


def detours(path: np.ndarray, zone: Obstacle, margin: float) -> list[np.ndarray]:
    """``path`` with the stretch from where it first enters ``zone`` grown past the margin to where
    it last leaves it replaced by that outline's arc, once each way round ([] when it does not
    cross). The outline is the zone grown by the margin's reach plus DETOUR_OFFSET_M, divided by
    cos(pi / (4 DETOUR_QUAD_SEGS)) so that its chords stay outside that, plus a tolerance by which
    it is then simplified (Douglas-Peucker keeps the simplified outline within it of the grown one),
    so a seed turns at a few corners rather than at every vertex of a polygonised circle."""
    keep = inflation_reach_m(margin) + DETOUR_OFFSET_M
    tolerance = DETOUR_SIMPLIFY_FRACTION * keep
    grow = keep / math.cos(math.pi / (4 * DETOUR_QUAD_SEGS)) + tolerance
    outline = zone.geometry.buffer(grow, quad_segs=DETOUR_QUAD_SEGS).simplify(tolerance)
    line = LineString(path)
    if not line.intersects(outline) or outline.contains(Point(path[0])) or outline.contains(Point(path[-1])):
        return []
    crossing = line.intersection(outline)
    parts = list(getattr(crossing, "geoms", [crossing]))
    s_in = min(line.project(Point(g.coords[0])) for g in parts)
    s_out = max(line.project(Point(g.coords[-1])) for g in parts)
    along = cumulative_length_m(path)
    before, after = path[along < s_in], path[along > s_out]
    entry = np.asarray(line.interpolate(s_in).coords[0])
    leave = np.asarray(line.interpolate(s_out).coords[0])
    ring = outline.exterior
    a, b = ring.project(Point(entry)), ring.project(Point(leave))
    out = []
    for arc in (_ring_arc(ring, a, b), _ring_arc(ring, b, a)[::-1]):
        out.append(np.vstack([before, entry, arc, leave, after]))
    return out


def _ring_arc(ring, a: float, b: float) -> np.ndarray:
    """The vertices of ``ring`` strictly between arc lengths a and b going forwards (wrapping)."""
    coords = np.asarray(ring.coords)[:-1]
    along = cumulative_length_m(ring.coords)[:-1]
    if a <= b:
        pick = (along > a) & (along < b)
        return coords[pick]
    return np.vstack([coords[along > a], coords[along < b]])


def progress_along(path, position_m) -> tuple[float, np.ndarray]:
    """Where a vehicle at ``position_m`` is along a planned ``path`` (start first, goal last): the
    fraction of its length flown (the position projected onto it) and the waypoints still ahead,
    the goal last (the input of :func:`replan` and of events' ``at_fraction``)."""
    p = np.asarray(path, float)
    line = LineString(p)
    s = line.project(Point(position_m))
    along = cumulative_length_m(p)
    ahead = p[along > s + 1e-9]
    return (float(s / along[-1]) if along[-1] > 0 else 1.0), (ahead if len(ahead) else p[-1:])


@dataclass(frozen=True)
class ZoneVerdict:
    """How the flown track kept away from one zone once the vehicle could have avoided it."""

    zone: str
    known_at_s: float  # vehicle time the zone became known
    avoidable_from_s: float  # from then on the track must keep the verify margin (after the swap)
    lifted_at_s: float  # the zone's remove event (inf if never lifted)
    clearance_m: float  # smallest distance of the track to the zone over that time (inf: no samples)
    verify_margin_m: float
    passed: bool

    def to_json(self) -> dict:
        return {f.name: getattr(self, f.name) for f in fields(self)}


def zone_verdict(track_t_s, track_xy, zone: Obstacle, *, known_at_s: float, avoidable_from_s: float,
                 verify_margin_m: float, lifted_at_s: float = math.inf) -> ZoneVerdict:
    """The track's clearance from ``zone`` between ``avoidable_from_s`` (when the zone became
    known, plus the time the vehicle needed to turn away or brake: the caller's measured swap
    time) and ``lifted_at_s``; passed when it is at least ``verify_margin_m``. The track is taken
    as segments between samples (so a pass between two samples through the zone is seen), cut
    where those times fall between samples."""
    t = np.asarray(track_t_s, float)
    xy = np.asarray(track_xy, float).reshape(-1, 2)
    piece = _track_between(t, xy, avoidable_from_s, lifted_at_s)
    if not len(piece):
        clearance = math.inf
    else:
        geometry = shapely.points(piece[0]) if len(piece) == 1 else shapely.linestrings(piece)
        clearance = float(shapely.distance(zone.geometry, geometry))
    return ZoneVerdict(zone=zone.name, known_at_s=float(known_at_s), avoidable_from_s=float(avoidable_from_s),
                       lifted_at_s=float(lifted_at_s), clearance_m=clearance, verify_margin_m=float(verify_margin_m),
                       passed=clearance >= verify_margin_m)


def _track_between(t: np.ndarray, xy: np.ndarray, start_s: float, end_s: float) -> np.ndarray:
    """The track's points from ``start_s`` to ``end_s``, interpolated at both ends."""
    if not len(t) or start_s > t[-1] or end_s < t[0] or start_s > end_s:
        return np.zeros((0, 2))
    ends = [max(start_s, t[0]), min(end_s, t[-1])]
    at = [np.array([np.interp(e, t, xy[:, 0]), np.interp(e, t, xy[:, 1])]) for e in ends]
    inside = xy[(t > ends[0]) & (t < ends[1])]
    return np.vstack([at[0], inside, at[1]])
