"""The corner-cut model: the track a multicopter flies through a planned path, and where it holds.

    corner_cut_90_m(speed_m_s), corner_cut_m(speed_m_s, turn_rad)   (closest approach to a corner)
    predicted_track(waypoints, speed_m_s, stops=()) -> (s, track)     (the modelled flown track)
    check_corners(scenario, waypoints, speed_m_s=..., required_clearance_m=...) -> CornerChecks
    predicted_clearance_m(scenario, waypoints, speed_m_s=..., stops=()) -> metres
    TrackModel(autopilot="ardupilot" | "px4", acceptance_radius_m=0.2)   (whose corner rule)

A multicopter in AUTO does not pass through a waypoint it flies by: ArduCopter's S-curves blend
the two legs. The model follows how (ArduPilot Copter 4.5.7, libraries/AP_Math/SCurve.cpp,
SCurve::advance_target_along_track, lines 489-520): while the vehicle decelerates into a corner,
the next leg's acceleration starts and the two motions add. The overlap is the longest for which,
at its midpoint, the blended target is within WPNAV_RADIUS of the corner and its horizontal speed
below the slower leg's speed. With mirrored profiles the midpoint is tau before the end of one
leg and tau into the other, both at speed w(tau) having covered D(tau): the target passes the
corner at 2 D sin(theta / 2) (theta the turn, 0 = straight on) at speed 2 w cos(theta / 2). So the
speed condition allows w / v up to r(theta) = min(1, 1 / (2 cos(theta / 2))): 0.71 at 90 degrees,
the whole stop from 120 degrees on (below 90 degrees the model holds r at 0.71: the real flights'
gentler bends cut as much as that says, not the 0.5-0.7 of the condition alone). For a jerk-limited stop from v (jerk J,
WPNAV_JERK 1 m/s^3, the acceleration limit not reached below 6 m/s) D = v sqrt(v / J) G(r), G the
share of the stop distance left at speed r v (``stop_share``). Hence

    cut(v, theta) = min(K 2 sin(theta / 2) v^1.5 G(r(theta)), CUT_CAP_M)

with one gain K and the cap fitted to ArduPilot 4.5.7 SITL at a 90-degree corner with long legs
(copter.parm defaults, WPNAV_RADIUS 2 m; tests/sitl/test_corner_cut.py): 0.376 m at 1 m/s gives
K = 0.86 (the airframe follows the target a little inside its ideal 0.44 m); at 3 and 8 m/s the
radius condition caps the cut (1.793 and 1.429 m measured): the cap is the larger, so 8 m/s is
over-predicted by 25 %. ArduCopter 4.5.7 ignores a waypoint's acceptance radius (param2;
AP_Mission.cpp:1012-1031 keeps only the hold time on Copter): WPNAV_RADIUS is what it flies.
Against the 32 bends of 11 real flights of the paper's missions (4-82 degrees, legs 1.0-7.3 m,
/root/autopilots/flights-issue15; tools/corner_cut_fit.py, docs/corner-cut-fit.md) the model comes
out under the real track's distance from the waypoint at 2, bends of 4 and 14 degrees, by at most
6 mm (the track's lateral scatter there, not a cut); the 4.7 fit did at 11, by up to 55 mm.

Bends between short legs (``time_capped_reach_m``): the speed condition is not what limits them.
SCurve starts the next leg only past half the current one and while the time left is under half
the next leg's (SCurve.cpp:500 and 507; mission.flown_time.short_leg_time_cap_s), so between two
legs too short to cruise the overlap starts at the middle of the shorter one and the blend meets
the corner at half the peak speed: 1/6 of the stop left, not the 0.37 the speed condition alone
allows at 99 degrees. The model takes the smaller of the two reaches. (The third time condition,
the overlap within the stop and the next leg's turn-in, SCurve.cpp:499, also shortens the blends
of turns over about 120 degrees between long legs; the model leaves it out, on the safe side.)
Where the time cap binds it uses the target's own blend (gain 1, not K). The real target
(dataflash PSCN/PSCE TPN/TPE of 11 flights of the paper's missions on 4.5.7 SITL,
/root/autopilots/shortleg-before) passes 29 of the 32 bends within 0.013 m of what the emulator's
SCurve gives (the other three turn under 6 degrees), and the vehicle stays at most 0.022 m outside
of it at the gentle ones (it follows 2-4 cm to one side); at the sharp ones it passes closer to
the waypoint than its target (99 degrees between legs of 2.1 m: target 0.237 m, vehicle 0.143 m;
87 degrees before a 1.44 m leg: 0.149 and 0.038 m). Against those flights the model is now below
the real track at 9 of 32 bends, by at most 0.029 m, 0.015 m at the bends over 20 degrees
(docs/corner-cut-fit.md); before, at 3, by at most 0.029 m, but it put the 99-degree bend at
0.486 m.
PX4 1.15 flies a bend otherwise: it switches to the next waypoint within the item's acceptance
radius (0.2 m here) and sizes its turn speed to it (FlightTaskAuto.cpp, TrajMath.hpp
computeMaxSpeedInWaypoint), so it cuts far less inside than ArduPilot does and swings 0.1-0.2 m
outside the bend instead. ``TrackModel(autopilot="px4")`` selects that model (mission.px4_track)
for every function below that predicts a track; the ArduPilot model is the default.

Model of the flown track (``predicted_track``): the planned path box-filtered over arc length,
each interior waypoint with its own half-window L = 2 cut(v, theta) / sin(theta / 2) (= 4 K D:
the blend's reach), a sample taking the largest window of the waypoints whose window reaches it;
the window shrinks to zero where the vehicle stops: the start, the goal, and every waypoint with a
hold. A corner between legs too short to reach the cruise speed (2 ``stop_distance_m``, 2.3 m at
1 m/s) blends at the speed the shorter one reaches (``leg_peak_speed_m_s``: SCurve's vel_max, which
the speed condition takes and the blend decelerates from). At an isolated corner this is a
parabolic blend from L before to L after the corner whose
apex lies (L / 2) sin(theta / 2) = cut(v, theta) from the waypoint towards the inside of the turn.
Unlike a per-corner formula it also handles a run of small turns (the planner's polygonised round
margins are arcs of 3-degree turns) as the arc it is. The windows are widened by
``CUT_SAFETY_FACTOR`` = 1.1: the emulator the campaigns fly cuts a 90-degree corner at 1 m/s
0.41 m, 9 % more than the real vehicle (0.45 m, 19 %, before its acceleration lag of session 6;
tests/sitl/test_corner_cut.py). A corner between legs of
a few centimetres is flown as a stop (the blend cannot start into a leg whose vel_max is about 0):
the model predicts no cut there, and the vehicle stops without a hold.

Margin budget: the planner keeps the path ``margin`` from every obstacle. The mission keeps the
modelled flown track ``margin`` away too (less the degE7 rounding), tracking error and GPS noise
may use half of it, and the flown track must keep the other half (``FLIGHT_MARGIN_FRACTION``,
the default verify margin of habc_mission.verify). PX4's model is the exception
(``TrackModel.required_clearance_m``): it flies the swing outside a bend that PX4 itself flies (fitted
to the emulator's PX4, which flies PX4's PositionSmoothing as noise-free PX4 SIH does), so the
tracking error it leaves is that fit's, not half the margin: its predicted track must keep the
verify margin plus ``PX4_TRACK_ALLOWANCE_M`` (at most the margin). On the paper map (margin 0.2 m)
that is 0.15 m; keeping 0.2 m there left the 0.2-0.3 m swing no room (README, PX4 in-flight,
session 8).

Mitigation, where the predicted track comes closer than that: first the corner waypoint moves
outward until the predicted track keeps the margin (mission.flown_track, a clear move only); where
no such move exists, a hold of ``HOLD_S`` = 1 s at the waypoint (param1), placed greedily by
``check_corners`` (a pure function: which waypoints, why). With a hold time ArduCopter (and PX4)
decelerates to a stop at the waypoint instead of blending, so the cut is zero whatever the speed or
the angle. Not chosen: a lower speed (DO_CHANGE_SPEED runs when the preceding NAV item starts on
ArduPilot but in sequence on PX4, and the cut depends on the speed on both legs, so the same items
slow different stretches on the two autopilots) and an extra waypoint (it adds a corner of its own,
next to the same obstacle). ArduCopter stores the hold of a NAV_WAYPOINT as whole seconds, so a
fractional hold would read back (and fly) as 0: hence 1 s, not less.
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
import shapely

from .. import validate
from ..errors import InputError
from ..planning.kernel import kernel
from ..scenario import Scenario
from .flown_time import JERK_M_S3, JERK_RAMP_S, leg_profile, share_at_time_left, short_leg_time_cap_s
from .px4_track import px4_track

HOLD_S = 1.0  # hold at a waypoint whose corner would cut too close (whole seconds, see above)

# Corner-cut model, fitted to ArduPilot 4.5.7 SITL at a 90-degree corner (see the module docstring).
CUT90_AT_1_M_S = 0.376  # m, measured at 1 m/s (the gain K follows from it)
CUT_CAP_M = 1.793  # m, the radius condition's cap (the larger of the 3 and 8 m/s figures)
CUT_SAFETY_FACTOR = 1.1
FLIGHT_MARGIN_FRACTION = 0.5  # the flown track must keep this share of it (default verify margin)
# PX4's predicted track keeps the verify margin plus this (module docstring): the model's fit against
# the emulator's PX4 (swing under-predicted by at most 0.012-0.015 m, tools/px4_corner_fit.py at radius
# 0.5 / 0.2 m) and the emulator against noise-free PX4 SIH (clearance within 0.03 m, tools/fidelity.py)
PX4_TRACK_ALLOWANCE_M = 0.05
# A PX4 hold's waypoint takes this acceptance radius (at most the mission's): PX4 counts a hold from
# entering the item's radius (mission_block.cpp:443-448), so at the 0.5 m of PX4 missions it left a
# held waypoint 1 s later still short of it, on the line cutting inside the bend (an arc of the
# exact planner's short legs: 0.128 m from 'pentagon', paper case4); real PX4 SIH flew 0.2 m
# (docs/px4-sih.md), which only slows it near the waypoint, where a hold stops it anyway
PX4_HELD_RADIUS_M = 0.2
# ... and so does a waypoint whose leg in or out is shorter than this many of the mission's radius:
# between such legs real PX4 1.15.4 SIH (noise-free) took two waypoints in a row early and cut
# inside both, 0.032 m from 'ellipse' (legs of 0.69 and 0.64 m at 0.5 m, paper case6 seed 1), where
# the emulator and the model kept 0.20 m (README, PX4 on the paper map)
PX4_SHORT_LEG_RADII = 1.5
_MAX_SAMPLES = 20_000  # per stretch between stops, for the corner-cut model
TRACK_AUTOPILOTS = ("ardupilot", "px4")


@dataclass(frozen=True)
class TrackModel:
    """Whose corner rule the predicted flown track follows: ArduPilot's S-curve blend (inside the
    bend, this module) or PX4's corner speed and switch at the items' acceptance radius (outside
    it, mission.px4_track). ``acceptance_radius_m`` is the items' param2 (PX4 only)."""

    autopilot: str = "ardupilot"
    acceptance_radius_m: float = 0.2
    # PX4: the mission starts on the ground, with a takeoff to this altitude (0: in flight, at it);
    # the end of the climb holds the first leg's speed back (mission.px4_track, ``climb_m``)
    takeoff_m: float = 0.0
    # PX4: waypoints between short legs take the held radius (item_radii, PX4_SHORT_LEG_RADII)
    short_legs: bool = True
    # PX4: its velocity integrator at the mission's start (swapped in flight: replan.VehicleState.
    # integrator_m_s2); PX4 keeps it through a swap, and from zero the model flew the new mission
    # 0.05-0.1 m north of where the vehicle, pushed on south, came within 0.08-0.10 m of 'ellipse'
    # (test_inflight's lifted zone on PX4)
    start_integrator_m_s2: tuple[float, float] = (0.0, 0.0)

    def __post_init__(self):
        if self.autopilot not in TRACK_AUTOPILOTS:
            raise InputError(f"track model: autopilot must be one of {', '.join(TRACK_AUTOPILOTS)}, "
                                      f"got {self.autopilot!r}")
        validate.number(self.acceptance_radius_m, "track model", 0.0, validate.MAX_MAP_EXTENT_M,
                        what="acceptance_radius_m", low_open=True)
        validate.number(self.takeoff_m, "track model", 0.0, validate.MAX_MAP_EXTENT_M, what="takeoff_m")

    @property
    def px4(self) -> bool:
        return self.autopilot == "px4"

    def required_clearance_m(self, margin_m: float) -> float:
        """What this model's predicted flown track must keep from the obstacles of a path planned
        ``margin_m`` from them (the margin budget, module docstring): the margin for ArduPilot's
        model; for PX4's, whose swing is modelled, the verify margin plus PX4_TRACK_ALLOWANCE_M."""
        if not self.px4:
            return float(margin_m)
        return min(float(margin_m), FLIGHT_MARGIN_FRACTION * float(margin_m) + PX4_TRACK_ALLOWANCE_M)

    def item_radii(self, waypoints, stops=()) -> dict[int, float]:
        """{waypoint index: acceptance radius} where a waypoint of ``waypoints`` takes another
        radius than the mission's: on PX4 ``held_radius_m`` at the holds (``stops``) and between
        short legs (PX4_SHORT_LEG_RADII); {} on ArduPilot (it ignores param2)."""
        held = self.held_radius_m
        if not self.px4 or held >= self.acceptance_radius_m:
            return {}
        p = np.asarray(waypoints, float)
        legs = np.hypot(*np.diff(p, axis=0).T) if len(p) > 1 else np.zeros(0)
        short = PX4_SHORT_LEG_RADII * self.acceptance_radius_m
        radii = {int(i): held for i in range(1, len(p) - 1) if min(legs[i - 1], legs[i]) < short} \
            if self.short_legs else {}
        return radii | {int(i): held for i in stops}

    @property
    def held_radius_m(self) -> float:
        """The acceptance radius of a waypoint with a hold (PX4: PX4_HELD_RADIUS_M, at most the
        mission's; ArduCopter ignores param2)."""
        return min(self.acceptance_radius_m, PX4_HELD_RADIUS_M) if self.px4 else self.acceptance_radius_m


ARDUPILOT_TRACK = TrackModel()
# signed_clearances_m's box bound is lowered by this, so that rounding never makes it exceed the
# distance shapely measures
BOX_SLACK_M = 1e-9
NEAREST_CHUNK = 256  # points nearest_clearance_m measures at a time
# The compiled clearances leave a point this close to an outline to shapely (inside or out is its
# robust predicate's to say; the crossing count may round the other way there)
NEAR_OUTLINE_M = 1e-9
_OUTLINES: dict = {}  # _outlines' cache
_OUTLINES_KEPT = 64
_SMOOTHED: dict = {}  # _smoothed's stretches: (shape, points, speed, safety factor, moving start) -> (s, track)
_SMOOTHED_KEPT = 256


def stop_share(speed_ratio):
    """G(r): of a jerk-limited stop (two jerk phases of equal length, from 1 to 0 in normalised units),
    the distance left when the speed has come down to ``speed_ratio`` (0..1) of the start, as a
    share of v sqrt(v / J). G(1) = 1 (the whole stop), G(0.5) = 1/6."""
    r = np.clip(np.asarray(speed_ratio, float), 0.0, 1.0)
    x = np.where(r <= 0.5, np.sqrt(2.0 * r), 2.0 - np.sqrt(2.0 * (1.0 - r)))  # time before the end
    return np.where(x <= 1.0, x ** 3 / 6.0, 1.0 / 6.0 + (x - 1.0) - (1.0 - (2.0 - x) ** 3) / 6.0)


def _blend_speed_ratio(turn_rad):
    """r(theta): the largest w / v the speed condition allows at a turn of ``turn_rad``, held at
    its 90-degree value below 90 degrees (the real flights' gentler bends cut as much as that says,
    module docstring)."""
    c = 2.0 * np.cos(np.clip(np.asarray(turn_rad, float), 0.0, math.pi) / 2.0)
    ratio = np.where(c > 1.0, 1.0 / np.maximum(c, 1e-12), 1.0)
    return np.maximum(ratio, 1.0 / math.sqrt(2.0))


# K: the gain that puts the model's 90-degree cut at 1 m/s on the measured one
CUT_GAIN = CUT90_AT_1_M_S / (2.0 * math.sin(math.pi / 4) * float(stop_share(_blend_speed_ratio(math.pi / 2))))


def _blend_reach_m(speed_m_s, turn_rad):
    """4 K D(v, theta): the half-window of a corner before the cap (see the module docstring)."""
    v = np.maximum(np.asarray(speed_m_s, float), 0.0)
    return 4.0 * CUT_GAIN * v ** 1.5 * stop_share(_blend_speed_ratio(turn_rad))


def corner_cut_m(speed_m_s, turn_rad):
    """Predicted distance of the flown track from an isolated corner waypoint (legs longer than
    the blend) for a turn of ``turn_rad`` (0 = straight on, pi = U-turn) at ``speed_m_s``: the
    SCurve blend's fit (module docstring). Scalars or arrays."""
    half_sin = np.sin(np.clip(np.asarray(turn_rad, float), 0.0, math.pi) / 2.0)
    return np.minimum(0.5 * _blend_reach_m(speed_m_s, turn_rad) * half_sin, CUT_CAP_M)


def corner_cut_90_m(speed_m_s):
    """Predicted closest approach of the flown track to a 90-degree corner waypoint at this speed
    (the fit to ArduPilot 4.5.7 SITL; see the module docstring). Scalars or arrays."""
    return corner_cut_m(speed_m_s, math.pi / 2)


def blend_half_length_m(speed_m_s, turn_rad: float = math.pi / 2,
                        safety_factor: float = CUT_SAFETY_FACTOR) -> float:
    """The smoothing model's half-window at a corner of ``turn_rad`` (default 90 degrees):
    2 cut(v, theta) / sin(theta / 2), times the safety factor."""
    return float(corner_half_windows_m(speed_m_s, np.array([turn_rad]), safety_factor)[0])


def corner_half_windows_m(speed_m_s, turns_rad, safety_factor: float = CUT_SAFETY_FACTOR) -> np.ndarray:
    """Per corner of turn ``turns_rad``: the half-window of the smoothing model (see
    blend_half_length_m), where the cap binds 2 CUT_CAP_M / sin(theta / 2)."""
    turns = np.asarray(turns_rad, float)
    reach = _blend_reach_m(speed_m_s, turns)
    half_sin = np.sin(np.clip(turns, 0.0, math.pi) / 2.0)
    with np.errstate(divide="ignore"):
        capped = np.where(half_sin > 1e-12, 2.0 * CUT_CAP_M / np.maximum(half_sin, 1e-12), np.inf)
    return np.minimum(reach, capped) * safety_factor


def stop_distance_m(speed_m_s):
    """Distance of an S-curve stop from ``speed_m_s``: v (sqrt(v / J) + tj / 2), J = WPNAV_JERK,
    tj = 2 ATC_INPUT_TC the snap ramp (AC_WPNav::calc_scurve_jerk_and_snap; 1.15 m at 1 m/s, the
    2.32 s stop the emulator's ArduPilot takes). Scalars or arrays."""
    v = np.maximum(np.asarray(speed_m_s, float), 0.0)
    return v * (np.sqrt(v / JERK_M_S3) + JERK_RAMP_S / 2.0)


def leg_peak_speed_m_s(length_m, speed_m_s):
    """The highest speed a leg of ``length_m`` reaches from a stop to a stop (``stop_distance_m``
    each way), at most ``speed_m_s``: SCurve's vel_max for a short leg. Arrays."""
    length = np.asarray(length_m, float)
    speed = float(speed_m_s)
    return np.array([_leg_peak_speed_m_s(float(v), speed) for v in length.ravel()]).reshape(length.shape)


@functools.lru_cache(maxsize=65536)
def _leg_peak_speed_m_s(length_m: float, speed_m_s: float) -> float:
    """leg_peak_speed_m_s of one leg, by bisection (the same float operations as stop_distance_m's);
    cached: the mission builder's placement tries moves of one to three waypoints, the other legs
    unchanged (it was a fifth of a swap's mission on the paper map)."""
    if 2.0 * _stop_distance_m(speed_m_s) <= length_m:
        return speed_m_s
    lo, hi = 0.0, speed_m_s
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        if 2.0 * _stop_distance_m(mid) <= length_m:
            lo = mid
        else:
            hi = mid
    return lo


def _stop_distance_m(v: float) -> float:
    v = max(v, 0.0)
    return v * (math.sqrt(v / JERK_M_S3) + JERK_RAMP_S / 2.0)


@functools.lru_cache(maxsize=65536)  # pure, and called again for the legs a placement move leaves unchanged
def time_capped_reach_m(before_m: float, after_m: float, speed_m_s: float) -> float:
    """4 D of a corner between legs of ``before_m`` and ``after_m`` when the blend lasts only as
    long as two of SCurve's time conditions allow (flown_time.short_leg_time_cap_s: past half the
    leg, under a quarter of the next leg's time), whatever the turn: D the mean of the distance the current
    leg has left and the next one has covered tau from the corner (the next leg's start mirrors a
    stop). Between two legs too short to cruise the blend so starts at the middle of the shorter
    and meets the corner at half its peak speed: D = 1/6 of the stop, not the 0.37 the speed
    condition alone allows at 99 degrees (module docstring)."""
    before, after = leg_profile(float(before_m), float(speed_m_s)), leg_profile(float(after_m), float(speed_m_s))
    tau = short_leg_time_cap_s(before, after)
    left = [peak * math.sqrt(max(peak, 0.0) / JERK_M_S3) * float(stop_share(share_at_time_left(stop_s, tau)))
            for peak, _, stop_s in (before, after)]
    return 2.0 * (left[0] + left[1])  # gain 1: the target's own blend (module docstring)


def path_half_windows_m(points, speed_m_s, safety_factor: float = CUT_SAFETY_FACTOR, *,
                        moving_start: bool = False) -> np.ndarray:
    """(n,) half-window per waypoint of a path (0 at its ends). A corner between short legs blends
    at the speed the shorter leg reaches (SCurve's speed condition takes the slower leg's vel_max,
    and the blend decelerates from it), so its window is that speed's; and no longer than SCurve's
    time conditions let it (``time_capped_reach_m``), which is what limits it between short legs.
    ``moving_start``: the vehicle passes the first point at the speed already (a path that models
    the turn of a vehicle in flight, habc_mission.replan): its first leg is no rest-to-rest leg, so
    the first corner is not time-capped."""
    p = np.asarray(points, float)
    windows = np.zeros(len(p))
    if len(p) < 3:
        return windows
    turns = np.array([turn_angle_rad(p[i - 1], p[i], p[i + 1]) for i in range(1, len(p) - 1)])
    legs = np.hypot(*np.diff(p, axis=0).T)
    speeds = leg_peak_speed_m_s(np.minimum(legs[:-1], legs[1:]), speed_m_s)
    capped = np.array([time_capped_reach_m(a, b, speed_m_s) for a, b in zip(legs[:-1].tolist(), legs[1:].tolist())])
    if moving_start:
        capped[0] = np.inf
    windows[1:-1] = np.minimum(corner_half_windows_m(speeds, turns, safety_factor), capped * safety_factor)
    return windows


def turn_angle_rad(before, corner, after) -> float:
    """The heading change at ``corner`` between the legs before->corner and corner->after."""
    a = np.asarray(corner, float) - np.asarray(before, float)
    b = np.asarray(after, float) - np.asarray(corner, float)
    na, nb = np.hypot(*a), np.hypot(*b)
    if na == 0 or nb == 0:
        return 0.0
    return float(np.arccos(np.clip(a @ b / (na * nb), -1.0, 1.0)))


def _smooth(points: np.ndarray, speed_m_s: float, safety_factor: float, moving_start: bool = False):
    """Box filter of the polyline over arc length, each sample with the largest half-window of the
    corners whose window reaches it, shrunk to the ends: (s, track) arrays."""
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
    windows = path_half_windows_m(points, speed_m_s, safety_factor, moving_start=moving_start)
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

    positive = windows[windows > 0]
    samples_m = max(float(positive.min()) / 8.0, 1e-3) if len(positive) else total
    n = min(max(int(math.ceil(total / samples_m)), 1), _MAX_SAMPLES)
    s = np.unique(np.concatenate([np.linspace(0.0, total, n + 1), c]))
    h = _largest_windows(s, c[1:-1], windows[1:-1])
    h = np.minimum(np.minimum(s, total - s), h)
    track = position(s)
    wide = h > 1e-12
    track[wide] = (integral(s[wide] + h[wide]) - integral(s[wide] - h[wide])) / (2 * h[wide][:, None])
    return s, track


def _smoothed(points: np.ndarray, speed_m_s: float, safety_factor: float, moving_start: bool):
    """_smooth of one stretch between stops, remembered (_SMOOTHED_KEPT stretches, read-only
    arrays): the placement moves a waypoint or two per try, and every stretch it did not move is
    the one before, to the bit. Why: an exact path of 108 waypoints round a pop-up zone (paper
    case8), placed for ArduPilot with its holds, smoothed ~29 stretches per try, 4000 tries."""
    points = np.ascontiguousarray(points, float)
    key = (points.shape, points.tobytes(), float(speed_m_s), float(safety_factor), bool(moving_start))
    hit = _SMOOTHED.get(key)
    if hit is None:
        hit = _smooth(points, speed_m_s, safety_factor, moving_start)
        for array in hit:
            array.setflags(write=False)
        if len(_SMOOTHED) >= _SMOOTHED_KEPT:
            _SMOOTHED.clear()
        _SMOOTHED[key] = hit
    return hit


def _largest_windows(s: np.ndarray, corners_s: np.ndarray, windows: np.ndarray) -> np.ndarray:
    """Per sample of the sorted arc lengths ``s``: the largest of the half-windows ``windows`` of the
    corners at ``corners_s`` within whose window (|s - corner| < window) it lies, 0 if none. Each
    corner looks only at the samples near it (a searchsorted slice a little wider than its window,
    in which the same comparison decides: fl(|s - corner|) grows with s on either side, so the slice
    holds all of them): the same figures as comparing every sample with every corner, which made a
    dense path's track cost corners x samples (an exact path of 108 waypoints: 71 s to place)."""
    h = np.zeros(len(s))
    slack = 1e-9 * (1.0 + float(np.abs(s).max(initial=0.0)))
    lows = np.searchsorted(s, corners_s - windows - slack, side="left")
    highs = np.searchsorted(s, corners_s + windows + slack, side="right")
    for corner_s, window, low, high in zip(corners_s.tolist(), windows.tolist(), lows.tolist(), highs.tolist()):
        if high > low:
            part = h[low:high]
            h[low:high] = np.where(np.abs(s[low:high] - corner_s) < window, np.maximum(part, window), part)
    return h


def predicted_track(waypoints, speed_m_s: float, *, stops=(), safety_factor: float = CUT_SAFETY_FACTOR,
                    moving_start: bool = False, model: TrackModel = ARDUPILOT_TRACK):
    """The modelled flown track of a path (start first, goal last) flown at ``speed_m_s``, as
    (arc length s of the planned path, (m, 2) points): the path box-filtered over arc length with
    each corner's half-window (``path_half_windows_m``, times safety_factor), the window shrunk to
    zero at the start, the goal and every waypoint in ``stops`` (indices where the vehicle stops: a
    hold). ``moving_start``: the vehicle passes the start at the speed already (path_half_windows_m).
    A PX4 ``model``: mission.px4_track's track instead (from rest; safety_factor not used)."""
    p = np.asarray(waypoints, float)
    if model.px4:
        if speed_m_s <= 0 or len(p) < 2:
            return np.zeros(len(p)), p.copy()
        track = px4_track(p, speed_m_s, radius_m=model.acceptance_radius_m, stops=stops, hold_s=HOLD_S,
                          radii=model.item_radii(p, stops), climb_m=model.takeoff_m,
                          start_integrator_m_s2=model.start_integrator_m_s2)
        return track.s, track.points
    if speed_m_s <= 0 or len(p) < 3:
        c = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(p, axis=0).T))])
        return c, p.copy()
    cuts = sorted({0, len(p) - 1, *[int(i) for i in stops]})
    offsets = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(p, axis=0).T))])
    all_s, all_track = [], []
    for a, b in zip(cuts[:-1], cuts[1:]):
        s, track = _smoothed(p[a:b + 1], speed_m_s, safety_factor, moving_start and a == 0)
        all_s.append(s + offsets[a])
        all_track.append(track)
    return np.concatenate(all_s), np.vstack(all_track)


def signed_clearances_m(scenario: Scenario, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per point: the signed distance to the nearest obstacle (not inflated; negative inside, by
    the depth) and that obstacle's index.

    Exact, as measuring every point against every obstacle with shapely is: compiled
    (:func:`_outline_kernel_all`, the same arithmetic as GEOS's point-to-segment distance, so the same
    figures to the bit), where a point lies within NEAR_OUTLINE_M of an outline (inside or out
    is then shapely's robust predicate's to say) or an obstacle is not one simple polygon, with
    shapely, measuring each point first against the obstacle with the smallest lower bound of
    the distance (:func:`_distance_bounds_m`), then against the others only where their bound does
    not exceed the nearest distance found (inside an obstacle's box: always, it may contain the
    point); where one is skipped its row holds the bound, more than the minimum."""
    points = np.asarray(points, float)
    if not scenario.obstacles:
        return np.full(len(points), np.inf), np.full(len(points), -1)
    compiled = _compiled(_outline_kernel_all, scenario, points)
    if compiled is not None:
        return compiled
    return _signed(scenario, points, _distance_bounds_m(scenario.obstacles, points))


def nearest_clearance_m(scenario: Scenario, points: np.ndarray) -> tuple[float, int]:
    """(the smallest of signed_clearances_m's distances, the first point that has it), exactly:
    what the placement's and the holds' searches ask of each candidate track (a few thousand
    points, most of them far from every obstacle). Compiled (:func:`_outline_kernel_nearest`: a
    point is measured against an obstacle only where its bounding box may hold something nearer
    than the nearest found so far), else as signed_clearances_m falls back, measuring only the
    points whose lower bound does not exceed the smallest found so far (nearest bound first,
    NEAREST_CHUNK at a time)."""
    points = np.asarray(points, float)
    if not scenario.obstacles:
        return math.inf, 0
    compiled = _compiled(_outline_kernel_nearest, scenario, points)
    if compiled is not None:
        return compiled
    lower = _box_bound_m(scenario.obstacles, points)
    order = np.argsort(lower, kind="stable")
    best = math.inf
    seen, values = [], []
    for start in range(0, len(order), NEAREST_CHUNK):
        chunk = order[start:start + NEAREST_CHUNK]
        chunk = chunk[lower[chunk] <= best]
        if not len(chunk):
            break  # sorted by the bound: every later point lies further
        clear, _ = _signed(scenario, points[chunk], _distance_bounds_m(scenario.obstacles, points[chunk]))
        seen.append(chunk)
        values.append(clear)
        best = min(best, float(clear.min()))
    seen_all, values_all = np.concatenate(seen), np.concatenate(values)
    return best, int(seen_all[values_all == best].min())


def _compiled(outline_kernel, scenario: Scenario, points: np.ndarray):
    """What ``outline_kernel`` answers for ``points`` on ``scenario``'s obstacles, but for its last
    value (whether a point lay within NEAR_OUTLINE_M of an outline); None when it did, or when an
    obstacle is not one simple polygon (shapely then measures)."""
    outlines = _outlines(scenario.obstacles)
    if outlines is None or not len(points):
        return None
    *answer, unsure = outline_kernel(np.ascontiguousarray(points[:, 0]), np.ascontiguousarray(points[:, 1]),
                                     *outlines, NEAR_OUTLINE_M)
    return None if unsure else tuple(answer)


def _outlines(obstacles):
    """(vertices (m, 2), each obstacle's first vertex index (n + 1,), bounding boxes (n, 4)) of the
    obstacles' outlines for the compiled clearances, or None when one is not a simple polygon
    (a hole, a multipart shape: shapely measures those). Cached per obstacle tuple (the builder asks
    thousands of times of one map)."""
    key = tuple(id(o.geometry) for o in obstacles)
    hit = _OUTLINES.get(key)
    if hit is not None and all(a is b.geometry for a, b in zip(hit[0], obstacles)):
        return hit[1]
    rings = []
    for o in obstacles:
        g = o.geometry
        if g.geom_type != "Polygon" or len(g.interiors) or g.is_empty:
            rings = None
            break
        rings.append(shapely.get_coordinates(g.exterior))
    outlines = None
    if rings is not None:
        starts = np.concatenate([[0], np.cumsum([len(r) for r in rings])]).astype(np.int64)
        boxes = np.ascontiguousarray(shapely.bounds(np.array([o.geometry for o in obstacles])), float)
        outlines = (np.ascontiguousarray(np.vstack(rings), float), starts, boxes)
    if len(_OUTLINES) >= _OUTLINES_KEPT:
        _OUTLINES.clear()
    _OUTLINES[key] = (tuple(o.geometry for o in obstacles), outlines)
    return outlines


@kernel
def _segment_m(x: float, y: float, ax: float, ay: float, bx: float, by: float) -> float:
    """The distance from (x, y) to the segment a-b, as GEOS computes it (algorithm/Distance.cpp
    pointToSegment), operation for operation: the same figure to the bit."""
    if ax == bx and ay == by:
        dx, dy = x - ax, y - ay
        return math.sqrt(dx * dx + dy * dy)
    len2 = (bx - ax) * (bx - ax) + (by - ay) * (by - ay)
    r = ((x - ax) * (bx - ax) + (y - ay) * (by - ay)) / len2
    if r <= 0.0:
        dx, dy = x - ax, y - ay
        return math.sqrt(dx * dx + dy * dy)
    if r >= 1.0:
        dx, dy = x - bx, y - by
        return math.sqrt(dx * dx + dy * dy)
    s = ((ay - y) * (bx - ax) - (ax - x) * (by - ay)) / len2
    return abs(s) * math.sqrt(len2)


@kernel
def _outline_signed(x: float, y: float, vertices, first: int, end: int) -> float:
    """The signed distance from (x, y) to the closed ring vertices[first:end] (negative inside:
    an even-odd crossing count)."""
    d = math.inf
    inside = False
    for j in range(first, end - 1):
        ax, ay, bx, by = vertices[j, 0], vertices[j, 1], vertices[j + 1, 0], vertices[j + 1, 1]
        d = min(d, _segment_m(x, y, ax, ay, bx, by))
        if (ay > y) != (by > y) and x < ax + (y - ay) * (bx - ax) / (by - ay):
            inside = not inside
    return -d if inside else d


def nearest_obstacle_index(scenario: Scenario, point) -> int:
    """The index of the obstacle nearest ``point`` (shapely's distance: 0 inside; the first of equals),
    as ``min(obstacles, key=distance)`` says, compiled where signed_clearances_m is."""
    x, y = (float(v) for v in point)
    outlines = _outlines(scenario.obstacles)
    if outlines is not None:
        distances = _outline_distances(x, y, outlines[0], outlines[1])
        if not np.any(np.abs(distances) <= NEAR_OUTLINE_M):
            return int(np.argmin(np.maximum(distances, 0.0)))
    here = shapely.Point(x, y)
    return min(range(len(scenario.obstacles)), key=lambda i: scenario.obstacles[i].geometry.distance(here))


@kernel
def _outline_distances(x: float, y: float, vertices, starts):
    """The signed distance from (x, y) to each obstacle's outline (negative inside)."""
    out = np.empty(starts.shape[0] - 1)
    for i in range(out.shape[0]):
        out[i] = _outline_signed(x, y, vertices, starts[i], starts[i + 1])
    return out


@kernel
def _outline_kernel_all(xs, ys, vertices, starts, boxes, near_m: float):
    """signed_clearances_m's (clearance, obstacle) per point, and whether any point lay within
    ``near_m`` of an outline (then the caller asks shapely)."""
    n, m = xs.shape[0], starts.shape[0] - 1
    clear, which = np.full(n, np.inf), np.full(n, -1, np.int64)
    unsure = False
    for k in range(n):
        for i in range(m):
            d = _outline_signed(xs[k], ys[k], vertices, starts[i], starts[i + 1])
            if abs(d) <= near_m:
                unsure = True
            if d < clear[k]:
                clear[k], which[k] = d, i
    return clear, which, unsure


@kernel
def _outline_kernel_nearest(xs, ys, vertices, starts, boxes, near_m: float):
    """nearest_clearance_m's (smallest clearance, first point with it), and whether a point
    measured lay within ``near_m`` of an outline (:func:`_outline_kernel_nearer` from none)."""
    best, at, unsure = _outline_kernel_nearer(xs, ys, vertices, starts, boxes, near_m, math.inf)
    return best, max(at, 0), unsure


@kernel
def _outline_kernel_nearer(xs, ys, vertices, starts, boxes, near_m: float, best: float):
    """(the smallest clearance below ``best``, the first point with it, -1 if none is below; whether a
    point measured lay within ``near_m`` of an outline). An obstacle whose bounding box lies outside a
    point and further from it than the smallest clearance so far (by more than the rounding:
    BOX_SLACK_M and a relative 1e-12) cannot hold that point's nearest: not measured. So a track
    measured in pieces, each from the smallest clearance of those before it, measures what it does
    whole (mission.flown_track.Px4Tracks)."""
    at = -1
    unsure = False
    for k in range(xs.shape[0]):
        x, y = xs[k], ys[k]
        for i in range(starts.shape[0] - 1):
            dx = max(boxes[i, 0] - x, x - boxes[i, 2], 0.0)
            dy = max(boxes[i, 1] - y, y - boxes[i, 3], 0.0)
            gap = math.sqrt(dx * dx + dy * dy)
            if gap > 0.0 and gap - BOX_SLACK_M - 1e-12 * gap > best:  # inside the box: it may hold the point
                continue
            d = _outline_signed(x, y, vertices, starts[i], starts[i + 1])
            if abs(d) <= near_m:
                unsure = True
            if d < best:
                best, at = d, k
    return best, at, unsure


def _signed(scenario: Scenario, points: np.ndarray, bounds: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """signed_clearances_m given the (obstacles, points) lower bounds (_distance_bounds_m)."""
    geoms = shapely.points(points)
    rows = bounds.copy()
    best = np.full(len(points), np.inf)
    done = np.zeros(rows.shape, bool)
    first = np.argmin(rows, axis=0)

    def measure(i: int, at: np.ndarray) -> None:
        o = scenario.obstacles[i]
        d = shapely.distance(o.geometry, geoms[at])
        inside = shapely.contains_xy(o.geometry, points[at, 0], points[at, 1])
        if inside.any():
            d[inside] = -shapely.distance(o.geometry.boundary, geoms[at[inside]])
        rows[i, at], done[i, at] = d, True
        best[at] = np.minimum(best[at], d)

    for i in np.unique(first):
        measure(int(i), np.flatnonzero(first == i))
    for i in range(len(scenario.obstacles)):
        at = np.flatnonzero((rows[i] <= best) & ~done[i])
        if len(at):
            measure(i, at)
    return rows.min(axis=0), rows.argmin(axis=0)


def _box_gaps_m(obstacles, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(obstacles, points) x and y gaps from each point to each obstacle's bounding box (0 inside it)."""
    box = shapely.bounds(np.array([o.geometry for o in obstacles]))
    x, y = points[None, :, 0], points[None, :, 1]
    dx = np.maximum(np.maximum(box[:, 0, None] - x, x - box[:, 2, None]), 0.0)
    dy = np.maximum(np.maximum(box[:, 1, None] - y, y - box[:, 3, None]), 0.0)
    return dx, dy


def _box_bound_m(obstacles, points: np.ndarray) -> np.ndarray:
    """(points,) a lower bound of the distance from each point to the nearest obstacle, less
    BOX_SLACK_M: to the nearest bounding box; -inf inside any box (it may lie inside the obstacle)."""
    dx, dy = _box_gaps_m(obstacles, points)
    nearest_sq = (dx * dx + dy * dy).min(axis=0)
    return np.where(nearest_sq > 0.0, np.sqrt(nearest_sq) - BOX_SLACK_M, -np.inf)


def _distance_bounds_m(obstacles, points: np.ndarray) -> np.ndarray:
    """(obstacles, points) lower bounds of the distance from each point to each obstacle, less
    BOX_SLACK_M: the larger of the distance to its bounding box and how far the point lies outside
    the disk about its vertex mean that holds all its vertices; -inf inside the box."""
    dx, dy = _box_gaps_m(obstacles, points)
    x, y = points[None, :, 0], points[None, :, 1]
    vertices = [shapely.get_coordinates(o.geometry) for o in obstacles]
    centres = np.array([v.mean(axis=0) for v in vertices])
    radii = np.array([float(np.hypot(*(v - c).T).max()) for v, c in zip(vertices, centres)])
    disk = np.hypot(x - centres[:, 0, None], y - centres[:, 1, None]) - radii[:, None]
    to_box = np.hypot(dx, dy)
    return np.where(to_box > 0.0, np.maximum(to_box, disk) - BOX_SLACK_M, -np.inf)


def _px4_hold_candidates(interior, holds, offsets, s_m: float) -> list[int]:
    """Where a hold helps PX4's track at arc length ``s_m``: the waypoint its leg starts at (the
    bend it swings out of; PX4 flies the leg on the line from where it switched, inside the planned
    one all along it), else the one the leg ends at (PX4 switches within the acceptance radius
    of it); [] when both hold already."""
    passed = [i for i in interior if offsets[i] <= s_m + 1e-9]
    ahead = [i for i in interior if offsets[i] > s_m + 1e-9]
    for i in passed[-1:] + ahead[:1]:
        if i not in holds:
            return [i]
    return []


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
                  safety_factor: float = CUT_SAFETY_FACTOR,
                  model: TrackModel = ARDUPILOT_TRACK) -> tuple[CornerCheck, ...]:
    """One CornerCheck per interior waypoint of ``waypoints`` (start first, goal last) on
    ``scenario``'s map (already scaled). Pure: no items, no side effects.

    Holds are placed greedily: predict the flown track, find its point closest to an obstacle; if
    that is nearer than ``required_clearance_m``, put a hold at the un-held waypoint nearest (in arc
    length, within the blend window) to that point, predict again with the vehicle stopping there,
    and repeat until the predicted track keeps the clearance. A sharp bend next to an obstacle gets
    one hold; a straight line or a gentle bend gets none; an arc of many small turns (the planner's
    polygonised round margins) gets a hold only where the blend reaches across it too far. With a
    PX4 ``model`` the hold goes to the waypoint the leg of that point starts at (its swing out of
    that bend, and the leg's line from where PX4 switched: ``_px4_hold_candidates``).
    """
    p = np.asarray(waypoints, float)
    half = float(path_half_windows_m(p, speed_m_s, safety_factor).max()) if len(p) >= 3 and not model.px4 else 0.0
    offsets = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(p, axis=0).T))]) if len(p) else np.zeros(0)
    names = [o.name for o in scenario.obstacles]
    interior = list(range(1, len(p) - 1))

    s0, track0 = predicted_track(p, speed_m_s, safety_factor=safety_factor, model=model)
    clear0, which0 = signed_clearances_m(scenario, track0)
    holds: set[int] = set()
    s, worst_m, worst = s0, float(clear0.min()), int(np.argmin(clear0))
    while interior:
        if worst_m >= required_clearance_m:
            break
        if model.px4:
            free = _px4_hold_candidates(interior, holds, offsets, float(s[worst]))
        else:
            free = [i for i in interior if i not in holds and abs(offsets[i] - s[worst]) <= half + 1e-9]
        if not free:
            break
        holds.add(min(free, key=lambda i: abs(offsets[i] - s[worst])))
        s, track = predicted_track(p, speed_m_s, stops=holds, safety_factor=safety_factor, model=model)
        worst_m, worst = nearest_clearance_m(scenario, track)

    checks = []
    for i in interior:
        if model.px4:  # PX4: from its switch before the waypoint to the end of the leg after it
            window = (s0 >= offsets[i] - model.acceptance_radius_m - 1e-12) & (s0 <= offsets[i + 1] + 1e-12)
        else:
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
                          safety_factor: float = CUT_SAFETY_FACTOR, model: TrackModel = ARDUPILOT_TRACK) -> float:
    """The smallest predicted clearance of the modelled flown track (see predicted_track)."""
    _, track = predicted_track(waypoints, speed_m_s, stops=stops, safety_factor=safety_factor, model=model)
    return nearest_clearance_m(scenario, track)[0]

