"""PX4's flown track through a mission's waypoints: corner speed, switch at the acceptance radius,
and the swing outside a bend that follows (issue 14).

    px4_corner_speed_m_s(before, corner, after, *, cruise_m_s, radius_m) -> m/s
    px4_track(waypoints, speed_m_s, *, radius_m, stops=(), hold_s=1, rests=(), start_velocity_m_s=...) -> Px4Track

PX4 1.15 flies a mission's waypoints unlike ArduPilot's S-curve blend (mission.corner_cut), which
cuts inside a bend: it flies each leg straight at a waypoint, slowed to its corner speed
(src/lib/motion_planning/TrajectoryConstraints.hpp:76-91 computeStartXYSpeedFromWaypoints ->
src/lib/mathlib/math/TrajMath.hpp:87 computeMaxSpeedInWaypoint: sqrt(MPC_XY_TRAJ_P MPC_ACC_HOR R
tan(alpha / 2)), alpha the angle at the waypoint between its two legs, R the acceptance radius;
0 when the next waypoint is within R: ``waypoint_overlap``), and the navigator takes the next item
once the vehicle is within the item's acceptance radius (src/modules/navigator/mission_block.cpp:
331-338, a multicopter takes the item's param2 when set; :668-670 hands it to the setpoint
triplet the corner speed uses). From there the new leg heads for the next waypoint while the
vehicle still moves along the old one at its corner speed: the position controller brings that
velocity round (MPC_XY_P 0.95, MPC_XY_VEL_P_ACC 1.8: src/modules/mc_pos_control/
multicopter_position_control_gain_params.c:58, 84), so the vehicle swings outside the new leg,
the farther the shorter that leg (its line, from where the vehicle switched, meets the planned
leg only at its end). The emulator's PX4 (sitl/modes.py ``_start_waypoint``,
``_within_acceptance``) follows the same sources; README ("In-flight replanning", session 7)
and ``tools/px4_corner_fit.py`` compare the two.

The model (``px4_track``): a point vehicle following PX4's setpoints at its position controller's
gains. Each leg's setpoint runs from where the vehicle took the item to its waypoint, jerk-
limited (MPC_JERK_AUTO 4 m/s^3; VelocitySmoothing steps the jerk) from the vehicle's speed along
the leg to the corner speed at the waypoint (0 where it holds or stops: a hold time, the goal, a
next leg shorter than the radius); the next leg begins once the vehicle is within the radius of a
waypoint it passes, or, where it stops, when its setpoint has arrived, the vehicle is within the
radius and the hold has run. Integrated at ``STEP_S``. Not modelled: PX4's offtrack rule (off its
line by more than the radius it heads for the line first, FlightTaskAuto.cpp:626-700), which only
brings a swing back sooner.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

# PX4 1.15 defaults (src/modules/mc_pos_control/multicopter_position_control_gain_params.c:58, 84;
# multicopter_autonomous_params.c:103, 114; replan's PX4 stop uses the same two limits)
PX4_XY_P = 0.95  # MPC_XY_P, 1/s
PX4_XY_VEL_P = 1.8  # MPC_XY_VEL_P_ACC, 1/s
PX4_ACCEL_M_S2 = 3.0  # MPC_ACC_HOR
PX4_JERK_M_S3 = 4.0  # MPC_JERK_AUTO
PX4_TRAJ_P = 0.5  # MPC_XY_TRAJ_P
STEP_S = 0.02  # integration step of the model
MAX_SETTLE_S = 10.0  # a stop that has not settled within the radius by then is taken as reached
HOLD_S_DEFAULT = 1.0


def px4_corner_speed_m_s(before, corner, after, *, cruise_m_s: float, radius_m: float,
                         accel_m_s2: float = PX4_ACCEL_M_S2, traj_p: float = PX4_TRAJ_P) -> float:
    """The speed PX4 passes ``corner`` at from ``before`` on to ``after`` (module docstring): 0 when
    the next leg is shorter than the radius (TrajectoryConstraints.hpp's waypoint overlap)."""
    u = np.asarray(corner, float) - np.asarray(before, float)
    w = np.asarray(corner, float) - np.asarray(after, float)
    nu, nw = float(np.hypot(*u)), float(np.hypot(*w))
    if nu < 1e-3 or nw < max(radius_m, 1e-3):
        return 0.0
    alpha = min(math.acos(max(-1.0, min(1.0, float(u @ w) / (nu * nw)))), math.pi - 1e-6)
    return min(float(cruise_m_s), math.sqrt(max(traj_p * accel_m_s2 * radius_m * math.tan(alpha / 2.0), 0.0)))


@dataclass(frozen=True)
class Px4Track:
    """The modelled track: points (m, 2), the waypoint index each point's leg flies to (1..n-1),
    and the arc length of the planned path each point lies at (its projection on that leg)."""

    points: np.ndarray
    leg_to: np.ndarray
    s: np.ndarray


class _Profile:
    """Along-track setpoint of one leg: from ``v0`` to at most ``v_max`` and down to ``v_end`` at
    ``length`` (jerk-limited speed changes with a stepped jerk, acceleration under a^2 / j: each
    change of dv takes 2 sqrt(dv / j) and covers its mean speed times that)."""

    def __init__(self, length: float, v0: float, v_max: float, v_end: float, jerk: float = PX4_JERK_M_S3):
        self.length, self.j = length, jerk
        v_end = min(max(v_end, 0.0), v_max)
        v0 = max(v0, 0.0)

        def needed(peak: float) -> float:
            return _change_m(v0, peak, jerk) + _change_m(peak, min(v_end, peak), jerk)

        peak = v_max
        if needed(peak) > length:
            lo, hi = 0.0, max(v_max, v0)
            for _ in range(30):
                mid = 0.5 * (lo + hi)
                lo, hi = (mid, hi) if needed(mid) <= length else (lo, mid)
            peak = lo
        self.v0, self.peak, self.v_end = v0, peak, min(v_end, peak)
        self.t_up = _change_s(v0, peak, jerk)
        self.d_up = _change_m(v0, peak, jerk)
        self.t_down = _change_s(peak, self.v_end, jerk)
        self.d_down = _change_m(peak, self.v_end, jerk)
        cruise = max(length - self.d_up - self.d_down, 0.0)
        self.t_cruise = cruise / peak if peak > 1e-9 else 0.0
        self.duration = self.t_up + self.t_cruise + self.t_down

    def sample(self, t: float) -> tuple[float, float, float]:
        """(distance, speed, acceleration) at ``t``; held at the end after the duration."""
        if t <= self.t_up:
            return _change_sample(self.v0, self.peak, self.j, t)
        t2 = t - self.t_up
        if t2 <= self.t_cruise:
            return self.d_up + self.peak * t2, self.peak, 0.0
        t3 = t2 - self.t_cruise
        if t3 <= self.t_down:
            d, v, a = _change_sample(self.peak, self.v_end, self.j, t3)
            return self.d_up + self.peak * self.t_cruise + d, v, a
        return self.length, self.v_end, 0.0


def _change_s(v0: float, v1: float, jerk: float) -> float:
    return 2.0 * math.sqrt(abs(v1 - v0) / jerk)


def _change_m(v0: float, v1: float, jerk: float) -> float:
    return 0.5 * (v0 + v1) * _change_s(v0, v1, jerk)


def _change_sample(v0: float, v1: float, jerk: float, t: float) -> tuple[float, float, float]:
    """(distance, speed, acceleration) ``t`` into a stepped-jerk change from v0 to v1."""
    half = 0.5 * _change_s(v0, v1, jerk)
    sign = 1.0 if v1 >= v0 else -1.0
    j = sign * jerk
    if t <= half:
        return v0 * t + j * t ** 3 / 6.0, v0 + 0.5 * j * t * t, j * t
    d_half, v_half = v0 * half + j * half ** 3 / 6.0, v0 + 0.5 * j * half * half
    u = t - half
    a_half = j * half
    return d_half + v_half * u + 0.5 * a_half * u * u - j * u ** 3 / 6.0, v_half + a_half * u - 0.5 * j * u * u, \
        a_half - j * u


def px4_track(waypoints, speed_m_s: float, *, radius_m: float, stops=(), hold_s: float = HOLD_S_DEFAULT,
              rests=(), start_velocity_m_s=(0.0, 0.0)) -> Px4Track:
    """PX4's modelled flown track of ``waypoints`` (start first, goal last) at ``speed_m_s`` with
    the items' acceptance radius ``radius_m``; the vehicle stops at the goal, at the indices in
    ``stops`` (a hold of ``hold_s``) and in ``rests`` (no hold), and starts at the start with
    ``start_velocity_m_s``."""
    p_all = np.asarray(waypoints, float)
    holds = {int(i) for i in stops}
    stops = holds | {int(i) for i in rests}
    corners = p_all.tolist()
    x, y = corners[0]
    vx, vy = (float(v) for v in start_velocity_m_s)
    offsets = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(p_all, axis=0).T))]).tolist()
    xs, ys, legs, along = [x], [y], [1], [0.0]
    dt, kp, kv, r2 = STEP_S, PX4_XY_P, PX4_XY_VEL_P, radius_m * radius_m
    for k in range(1, len(corners)):
        tx, ty = corners[k]
        length = math.hypot(tx - x, ty - y)
        dx, dy = ((tx - x) / length, (ty - y) / length) if length > 1e-9 else (0.0, 0.0)
        stop_here = k == len(corners) - 1 or k in stops
        v_end = 0.0 if stop_here else px4_corner_speed_m_s((x, y), (tx, ty), corners[k + 1], cruise_m_s=speed_m_s,
                                                           radius_m=radius_m)
        profile = _Profile(length, vx * dx + vy * dy, speed_m_s, v_end)
        x0, y0, t, settled = x, y, 0.0, 0.0
        ax_, ay_ = corners[k - 1]
        lx, ly = tx - ax_, ty - ay_
        leg_len2 = lx * lx + ly * ly
        leg_len = math.sqrt(leg_len2)
        wait_s = hold_s if k in holds else 0.0
        limit = profile.duration + wait_s + MAX_SETTLE_S
        while t < limit:
            t += dt
            s, v, a = profile.sample(t)
            # PX4's cascade: velocity setpoint + P on position, then P on velocity, plus the feed-forward
            cx = a * dx + kv * (v * dx + kp * (x0 + s * dx - x) - vx)
            cy = a * dy + kv * (v * dy + kp * (y0 + s * dy - y) - vy)
            vx, vy = vx + cx * dt, vy + cy * dt
            x, y = x + vx * dt, y + vy * dt
            xs.append(x)
            ys.append(y)
            legs.append(k)
            u = 0.0 if leg_len2 < 1e-18 else min(max(((x - ax_) * lx + (y - ay_) * ly) / leg_len2, 0.0), 1.0)
            along.append(offsets[k - 1] + u * leg_len)
            near = (x - tx) ** 2 + (y - ty) ** 2 <= r2
            if not stop_here and near:
                break  # PX4 takes the next item within the radius (mission_block.cpp)
            if stop_here and t >= profile.duration and near:
                settled += dt
                if settled >= wait_s:
                    break
    return Px4Track(np.column_stack([xs, ys]), np.array(legs), np.array(along))
