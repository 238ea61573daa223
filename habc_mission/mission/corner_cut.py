"""The corner-cut model: the track a multicopter flies through a planned path, and where it holds.

    corner_cut_90_m(speed_m_s), corner_cut_m(speed_m_s, turn_rad)   (closest approach to a corner)
    predicted_track(waypoints, speed_m_s, stops=()) -> (s, track)     (the modelled flown track)
    check_corners(scenario, waypoints, speed_m_s=..., required_clearance_m=...) -> CornerChecks
    predicted_clearance_m(scenario, waypoints, speed_m_s=..., stops=()) -> metres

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

Margin budget: the planner keeps the path ``margin`` from every obstacle. The mission keeps the
modelled flown track ``margin`` away too (less the degE7 rounding), tracking error and GPS noise
may use half of it, and the flown track must keep the other half (``FLIGHT_MARGIN_FRACTION``,
the default verify margin of habc_mission.verify).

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

import math
from dataclasses import dataclass

import numpy as np
import shapely

from ..scenario import Scenario

HOLD_S = 1.0  # hold at a waypoint whose corner would cut too close (whole seconds, see above)

# Corner-cut model, fitted to ArduPilot 4.7 SITL at a 90-degree corner (see the module docstring).
CUT_MAX_M = 1.57
CUT_SPEED_M_S = 2.86
CUT_EXPONENT = 2.06
CUT_SAFETY_FACTOR = 1.25
FLIGHT_MARGIN_FRACTION = 0.5  # the flown track must keep this share of it (default verify margin)
_MAX_SAMPLES = 20_000  # per stretch between stops, for the corner-cut model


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


def signed_clearances_m(scenario: Scenario, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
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
    clear0, which0 = signed_clearances_m(scenario, track0)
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
        clear, _ = signed_clearances_m(scenario, track)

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
    return float(signed_clearances_m(scenario, track)[0].min())

