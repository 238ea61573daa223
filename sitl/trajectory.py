"""Jerk-limited straight legs and ArduPilot-like corner blending.

A ``Leg`` is a straight line flown with a time-parameterised speed profile (accelerate to the
leg's cruise speed, cruise, decelerate to a stop at the end). ArduPilot's S-curves (AC_WPNav /
SCurve) also limit the snap: the jerk ramps up over ``jerk_time_s`` (2 * ATC_INPUT_TC, 0.3 s by
default), so a stop from 1 m/s takes 2.32 s, not the 2 s of a jerk-limited profile
(``SpeedChange``); PX4's profile steps the jerk (``jerk_time_s`` 0). ``Path`` flies legs one
after another and can start the next leg while the previous one is still decelerating: the two
target motions add, which rounds the corner. This is SCurve::advance_target_along_track's "fast
waypoint" overlap (``corner_start_time``): the next leg starts ``2 * tau`` before the current leg
ends, with ``tau`` the largest time for which the blended target at the midpoint of the overlap
stays within ``CORNER_RADIUS_FACTOR * WPNAV_RADIUS`` of the corner and its horizontal speed below
``corner_speed_factor * min(cruise speeds)`` (``Limits3``, from the personality), past the
middle of the leg.

ArduPilot's speed condition has factor 1.0, and so has its personality. The radius factor 0.78 is fitted to
ArduPilot 4.5.7 SITL at a 90-degree corner with default WPNAV parameters (closest approach to the
corner waypoint 0.376 m at 1 m/s, 1.793 m at 3 m/s, 1.429 m at 8 m/s; the emulator 0.42, 1.45 and
1.34 m with its ArduPilot airframe, sitl/personality.py ARDUPILOT_GAINS;
tests/sitl/test_corner_cut.py). Below about 3 m/s the speed condition decides; above it the radius
condition caps the pass distance. How the airframe then follows the target (overshoot, drift, the
lag) is physics.py's part, its parameters the personality's.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

CORNER_SPEED_FACTOR = 1.0
CORNER_RADIUS_FACTOR = 0.78

Vec3 = tuple[float, float, float]


class SpeedChange:
    """Change of speed from ``v0`` to ``v1`` with acceleration limit ``a`` and jerk limit ``j``.

    With ``tj = 0`` the jerk steps between 0 and +-j (PX4's VelocitySmoothing). With ``tj > 0`` it
    ramps over ``tj`` seconds as a raised cosine (a limited snap, as ArduPilot's SCurve does:
    tj = j * pi / (2 * snap), and AC_WPNav takes snap so that tj = 2 * ATC_INPUT_TC). The speed
    change is then two mirrored acceleration pulses (jerk ramp up, constant jerk, ramp down) with a
    constant acceleration between them. A change too small for the jerk to reach ``j`` keeps the
    snap and shortens the ramps instead."""

    def __init__(self, v0: float, v1: float, a: float, j: float, tj: float = 0.0) -> None:
        self.v0, self.v1 = v0, v1
        dv = abs(v1 - v0)
        self.sign = sign = 1.0 if v1 >= v0 else -1.0
        self._segments: list[tuple[float, float, float, float, float, float]] = []
        self.turn_in_s = 0.0  # when the last acceleration pulse begins (SCurve's "turn in")
        if dv > 0:
            jm, tj, t2, am, t4 = _pulse_shape(dv, a, j, tj)
            self.turn_in_s = 2.0 * tj + t2 + t4
            acc, vel, pos = 0.0, v0, 0.0
            for duration, c0, c1 in ((tj, jm / 2, -jm / 2), (t2, jm, 0.0), (tj, jm / 2, jm / 2), (t4, 0.0, 0.0),
                                     (tj, -jm / 2, jm / 2), (t2, -jm, 0.0), (tj, -jm / 2, -jm / 2)):
                if duration <= 0.0:
                    continue
                seg = (duration, sign * c0, sign * c1, acc, vel, pos)
                self._segments.append(seg)
                pos, vel, acc = _integrate(seg, duration)
        self.duration = sum(seg[0] for seg in self._segments)
        self.distance = 0.5 * (v0 + v1) * self.duration  # the speed curve is point-symmetric

    def sample(self, u: float) -> tuple[float, float, float]:
        """(distance, speed, acceleration) ``u`` seconds after the change began."""
        if u <= 0.0:
            return 0.0, self.v0, 0.0
        if u >= self.duration:
            return self.distance + self.v1 * (u - self.duration), self.v1, 0.0
        for seg in self._segments:
            if u <= seg[0]:
                return _integrate(seg, u)
            u -= seg[0]
        return self.distance, self.v1, 0.0


def _pulse_shape(dv: float, a: float, j: float, tj: float) -> tuple[float, float, float, float, float]:
    """(jerk, ramp time, constant-jerk time, peak acceleration, constant-acceleration time) of a
    speed change by ``dv``; the change takes 4 tj + 2 t2 + t4 and dv = am (2 tj + t2 + t4)."""
    if tj > 0 and dv < 2.0 * j * tj * tj:
        tj_short = (dv * tj / (2.0 * j)) ** (1.0 / 3.0)  # same snap j / tj, smaller jerk
        jm = j * tj_short / tj
        return jm, tj_short, 0.0, jm * tj_short, 0.0
    am = min(a, j * (math.sqrt(tj * tj + 4.0 * dv / j) - tj) / 2.0)
    if am < j * tj:  # the acceleration limit stops the jerk short of j
        jm, t2 = am / tj, 0.0
    else:
        jm, t2 = j, am / j - tj
    t4 = max(dv / am - 2.0 * tj - t2, 0.0)
    return jm, tj, t2, am, t4


def _integrate(seg: tuple[float, float, float, float, float, float], t: float) -> tuple[float, float, float]:
    """(position, speed, acceleration) ``t`` into a segment whose jerk is c0 + c1 cos(pi t / T)."""
    duration, c0, c1, a0, v0, s0 = seg
    k = duration / math.pi
    wave = math.sin(t / k) if c1 else 0.0
    acc = a0 + c0 * t + c1 * k * wave
    vel = v0 + a0 * t + c0 * t * t / 2.0 + (c1 * k * k * (1.0 - math.cos(t / k)) if c1 else 0.0)
    pos = s0 + v0 * t + a0 * t * t / 2.0 + c0 * t ** 3 / 6.0 + (c1 * k * k * (t - k * wave) if c1 else 0.0)
    return pos, vel, acc


class Profile:
    """Along-track motion over ``length``: from ``v_start`` up (or down) to a cruise speed of at
    most ``v_max``, cruise, then down to a stop exactly at ``length`` (jerk ramps of ``tj`` s)."""

    def __init__(self, length: float, v_start: float, v_max: float, a: float, j: float, tj: float = 0.0,
                 v_end: float = 0.0) -> None:
        self.length = length
        self.tj = tj
        v_start = max(v_start, 0.0)
        v_end = min(max(v_end, 0.0), v_max)  # PX4 passes a waypoint at its corner speed
        v_peak = v_max
        if self._distance(v_start, v_max, a, j, tj, v_end) > length:
            lo, hi = (0.0, min(v_start, v_max)) if v_start > v_max else (v_start, v_max)
            if v_start <= v_max and self._distance(v_start, v_start, a, j, tj, v_end) > length:
                v_peak = v_start  # cannot even hold the entry speed: brake as hard as allowed
            else:
                for _ in range(40):
                    mid = 0.5 * (lo + hi)
                    if self._distance(v_start, mid, a, j, tj, v_end) > length:
                        hi = mid
                    else:
                        lo = mid
                v_peak = lo
        self.v_end = min(v_end, v_peak)
        self.up = SpeedChange(v_start, v_peak, a, j, tj)
        self.down = SpeedChange(v_peak, self.v_end, a, j, tj)
        self.v_peak = v_peak
        cruise = length - self.up.distance - self.down.distance
        self.t_cruise = cruise / v_peak if v_peak > 1e-9 and cruise > 0 else 0.0
        self.duration = self.up.duration + self.t_cruise + self.down.duration

    @staticmethod
    def _distance(v_start: float, v_peak: float, a: float, j: float, tj: float, v_end: float = 0.0) -> float:
        return (SpeedChange(v_start, v_peak, a, j, tj).distance
                + SpeedChange(v_peak, min(v_end, v_peak), a, j, tj).distance)

    def sample(self, t: float) -> tuple[float, float, float]:
        if t <= self.up.duration:
            s, v, acc = self.up.sample(t)
            return min(s, self.length), v, acc
        t -= self.up.duration
        if t <= self.t_cruise:
            return self.up.distance + self.v_peak * t, self.v_peak, 0.0
        t -= self.t_cruise
        s, v, acc = self.down.sample(t)
        base = self.up.distance + self.v_peak * self.t_cruise
        if t >= self.down.duration:
            return self.length, 0.0, 0.0
        return min(base + s, self.length), v, acc


@dataclass(frozen=True)
class Limits3:
    speed_xy: float
    speed_up: float
    speed_down: float
    accel_xy: float
    accel_z: float
    jerk: float
    jerk_time_s: float = 0.0  # jerk ramp time (SpeedChange's tj); 0: the jerk steps
    corner_speed_factor: float = CORNER_SPEED_FACTOR  # corner_start_time's speed condition


class Leg:
    """A straight move from ``start`` to ``end`` (NED metres) with its speed profile."""

    def __init__(self, start: Vec3, end: Vec3, limits: Limits3, v_start: float = 0.0, v_end: float = 0.0) -> None:
        self.start, self.end = start, end
        delta = (end[0] - start[0], end[1] - start[1], end[2] - start[2])
        self.length = math.sqrt(delta[0] ** 2 + delta[1] ** 2 + delta[2] ** 2)
        if self.length < 1e-6:
            self.unit = (0.0, 0.0, 0.0)
            self.profile = Profile(0.0, 0.0, 1.0, 1.0, 1.0)
        else:
            self.unit = (delta[0] / self.length, delta[1] / self.length, delta[2] / self.length)
            h = math.hypot(self.unit[0], self.unit[1])
            z = self.unit[2]
            speed_z = limits.speed_down if z > 0 else limits.speed_up
            v = _axis_limit(h, abs(z), limits.speed_xy, speed_z)
            a = _axis_limit(h, abs(z), limits.accel_xy, limits.accel_z)
            v, a = max(v, 0.05), max(a, 0.05)  # parameters are not range-checked on PARAM_SET
            self.profile = Profile(self.length, min(v_start, v), v, a, max(limits.jerk, 0.1),
                                   max(limits.jerk_time_s, 0.0), v_end=v_end)
        self.limits = limits
        self.v_max = self.profile.v_peak

    @property
    def duration(self) -> float:
        return self.profile.duration

    def sample(self, t: float) -> tuple[Vec3, Vec3, Vec3]:
        s, v, a = self.profile.sample(t)
        u = self.unit
        return ((self.start[0] + u[0] * s, self.start[1] + u[1] * s, self.start[2] + u[2] * s),
                (u[0] * v, u[1] * v, u[2] * v), (u[0] * a, u[1] * a, u[2] * a))


def _axis_limit(h: float, z: float, lim_xy: float, lim_z: float) -> float:
    candidates = []
    if h > 1e-9:
        candidates.append(lim_xy / h)
    if z > 1e-9:
        candidates.append(lim_z / z)
    return min(candidates) if candidates else lim_xy


def px4_corner_speed_m_s(start: Vec3, corner: Vec3, nxt: Vec3, *, cruise_m_s: float, accel_m_s2: float,
                         traj_gain: float, radius_m: float) -> float:
    """The speed PX4 1.15 passes ``corner`` at on its way from ``start`` to ``nxt``.

    lib/motion_planning/TrajectoryConstraints.hpp computeStartXYSpeedFromWaypoints: with alpha the
    angle between (corner - start) and (corner - nxt) (pi straight on, 0 a U-turn), the speed in the
    turn is TrajMath.hpp computeMaxSpeedInWaypoint = sqrt(MPC_XY_TRAJ_P * MPC_ACC_HOR * radius *
    tan(alpha / 2)), at most the cruise speed; radius is the acceptance radius the navigator
    switches the target at. Measured on 1.15.4 SIH (EKF2 tuned, docs/px4-sih.md): 0.74-0.82 m/s at
    a 51 degree turn of case 1 (the formula: 0.79)."""
    u = [corner[i] - start[i] for i in range(2)]
    w = [corner[i] - nxt[i] for i in range(2)]
    nu, nw = math.hypot(*u), math.hypot(*w)
    if nu < 1e-3 or nw < max(radius_m, 1e-3):  # waypoint_overlap: stop there
        return 0.0
    cos_alpha = max(-1.0, min(1.0, (u[0] * w[0] + u[1] * w[1]) / (nu * nw)))
    alpha = min(math.acos(cos_alpha), math.pi - 1e-6)
    return min(cruise_m_s, math.sqrt(max(traj_gain * accel_m_s2 * radius_m * math.tan(alpha / 2.0), 0.0)))


def corner_start_time(leg: Leg, next_leg: Leg, wp_radius_m: float) -> float | None:
    """Elapsed time on ``leg`` at which ``next_leg`` should start (None: no blending).

    The overlap is ``2 tau`` long, the largest for which (SCurve::advance_target_along_track):
    it starts past the middle of ``leg`` and no earlier than the next leg's acceleration can fill
    (``leg``'s deceleration plus the next leg's time to its last jerk pulse), the overlap is under
    half the next leg's time (ArduPilot 4.5.7 SCurve.cpp:507, ``get_time_remaining() <
    next_leg.time_end() * 0.5``: ``tau`` under a quarter of it; this was half, which let the
    emulator start a short next leg early and cut the bend before it 0.03-0.09 m more than the real
    vehicle on the refitted missions), and at the overlap's midpoint the blended target is within
    the radius of the corner and slower than the slower leg's cruise speed (times the two factors)."""
    if leg.length < 1e-3 or next_leg.length < 1e-3:
        return None
    speed_limit = leg.limits.corner_speed_factor * min(leg.v_max, next_leg.v_max)
    radius = CORNER_RADIUS_FACTOR * wp_radius_m
    t_end = leg.duration
    tau_max = min((leg.profile.down.duration + next_leg.profile.up.turn_in_s) / 2.0,
                  next_leg.duration / 4.0, t_end / 2.0)

    def ok(tau: float) -> bool:
        if leg.profile.sample(t_end - 2.0 * tau)[0] < leg.length / 2.0:
            return False
        p1, v1, _ = leg.sample(t_end - tau)
        p2, v2, _ = next_leg.sample(tau)
        turn = [p1[i] - leg.end[i] + p2[i] - next_leg.start[i] for i in range(3)]
        vel_xy = math.hypot(v1[0] + v2[0], v1[1] + v2[1])
        return math.sqrt(sum(c * c for c in turn)) < radius and vel_xy < speed_limit

    if tau_max <= 0 or not ok(1e-3):
        return None
    lo, hi = 1e-3, tau_max
    if ok(hi):
        lo = hi
    else:
        for _ in range(30):
            mid = 0.5 * (lo + hi)
            if ok(mid):
                lo = mid
            else:
                hi = mid
    return max(t_end - 2.0 * lo, 0.0)


class Path:
    """The target the position controller follows: the active leg, plus the tail of the previous
    leg while the two overlap at a corner."""

    def __init__(self, leg: Leg) -> None:
        self.leg = leg
        self.elapsed = 0.0
        self.prev: Leg | None = None
        self.prev_elapsed = 0.0

    def advance(self, dt: float) -> None:
        self.elapsed += dt
        if self.prev is not None:
            self.prev_elapsed += dt
            if self.prev_elapsed >= self.prev.duration:
                self.prev = None

    def start_next(self, leg: Leg) -> None:
        self.prev, self.prev_elapsed = self.leg, self.elapsed
        self.leg, self.elapsed = leg, 0.0

    @property
    def finished(self) -> bool:
        return self.prev is None and self.elapsed >= self.leg.duration

    def target(self) -> tuple[Vec3, Vec3, Vec3]:
        pos, vel, acc = self.leg.sample(self.elapsed)
        if self.prev is None:
            return pos, vel, acc
        p2, v2, a2 = self.prev.sample(self.prev_elapsed)
        end = self.prev.end
        return (tuple(pos[i] + p2[i] - end[i] for i in range(3)),
                tuple(vel[i] + v2[i] for i in range(3)),
                tuple(acc[i] + a2[i] for i in range(3)))

    def replan(self, limits: Limits3) -> None:
        """New speed limits take effect now, from the current target (not while blending)."""
        if self.prev is not None or self.finished:
            return
        pos, vel, _ = self.leg.sample(self.elapsed)
        speed = math.sqrt(sum(c * c for c in vel))
        self.leg = Leg(pos, self.leg.end, limits, v_start=speed, v_end=self.leg.profile.v_end)
        self.elapsed = 0.0


# -- PX4 1.15's trajectory: PositionSmoothing recomputed every cycle --------------------------------
PX4_L1_MIN_M = 5.0  # PositionSmoothing::_getL1Point: l1 = max(acceptance radius, 5 m)


def px4_speed_from_distance(jerk: float, accel: float, distance_m: float, final_m_s: float) -> float:
    """The speed from which PX4 reaches ``final_m_s`` within ``distance_m`` (TrajMath.hpp:61-71,
    computeMaxSpeedFromDistance): v^2 + (4 a^2 / j) v = 2 a d + v_final^2, at least v_final. It is
    the speed target of every approach, so PX4 slows long before a stop: from 1 m/s over the last
    1.7 m (MPC_ACC_HOR 3, MPC_JERK_AUTO 4), at 0.2-0.6 m/s^2, not at its acceleration limit."""
    b = 4.0 * accel * accel / jerk
    c = -2.0 * accel * max(distance_m, 0.0) - final_m_s * final_m_s
    return max(0.5 * (-b + math.sqrt(b * b - 4.0 * c)), final_m_s)


@dataclass(frozen=True)
class Px4Corner:
    """What PX4's corner speed reads besides the motion limits (PositionSmoothing::_getMaxXYSpeed's
    VehicleDynamicLimits): MPC_XY_TRAJ_P, the target's acceptance radius, NAV_MC_ALT_RAD."""

    traj_gain: float
    radius_m: float
    z_accept_m: float


def _px4_start_speed(start: Vec3, target: Vec3, nxt: Vec3, exit_m_s: float, lim: "Limits3",
                     corner: Px4Corner) -> float:
    """TrajectoryConstraints.hpp:70-99 computeStartXYSpeedFromWaypoints: the speed at ``start`` that
    reaches ``target`` at the speed of its turn towards ``nxt`` (at most ``exit_m_s``; 0 where the
    next point overlaps the target, or the target or the next point is at another altitude)."""
    d_next = math.hypot(target[0] - nxt[0], target[1] - nxt[1])
    at_target = 0.0
    if d_next > 0.001 and d_next >= corner.radius_m and abs(target[2] - start[2]) < corner.z_accept_m \
            and abs(nxt[2] - target[2]) < corner.z_accept_m:
        u = (target[0] - start[0], target[1] - start[1])
        nu = math.hypot(*u)
        w = ((target[0] - nxt[0]) / d_next, (target[1] - nxt[1]) / d_next)
        cos_alpha = (u[0] * w[0] + u[1] * w[1]) / nu if nu > 0.0 else 0.0  # unit_or_zero
        alpha = min(max(math.acos(max(-1.0, min(1.0, cos_alpha))), 0.0), math.pi - 1e-6)
        turn = math.sqrt(max(corner.traj_gain * max(lim.accel_xy, 0.05) * corner.radius_m * math.tan(alpha / 2.0), 0.0))
        at_target = min(turn, exit_m_s, lim.speed_xy)
    start_to_target = math.hypot(start[0] - target[0], start[1] - target[1])
    return min(lim.speed_xy, px4_speed_from_distance(max(lim.jerk, 0.1), max(lim.accel_xy, 0.05),
                                                     start_to_target, at_target))


def px4_xy_speed_m_s(pos: Vec3, target: Vec3, nxt: Vec3, lim: "Limits3", corner: Px4Corner) -> float:
    """TrajectoryConstraints.hpp:111-127 computeXYSpeedFromWaypoints<3> on (trajectory position,
    target, next): backwards from a stop at the next point, so the speed through the target is also
    what still stops at the next one (a short next leg slows the corner)."""
    exit_m_s = _px4_start_speed(target, nxt, nxt, 0.0, lim, corner)
    return _px4_start_speed(pos, target, nxt, exit_m_s, lim, corner)


class Px4Smoother:
    """PX4 1.15.4's trajectory towards one target (lib/motion_planning/PositionSmoothing.cpp),
    advanced a cycle at a time: its state (position, velocity, acceleration) carries over from one
    target to the next, as PX4's does when the navigator switches waypoints.

    Each cycle (_generateVelocitySetpoint) the velocity target points from the trajectory's position
    to the target, or, while the trajectory turns (_isTurning: > 0.2 m/s and > 11.5 degrees off the
    direction to a target farther than the acceptance radius), to the L1 point of the line
    ``line_start`` -> target 5 m ahead (_getL1Point), at the speed that still reaches the target at
    ``v_end`` (px4_speed_from_distance; locked while turning) and at most the cruise speed; vertically
    at the speed that stops at the target's altitude. The trajectory follows it jerk-limited
    (VelocitySmoothing; here a jerk-limited tracker of the velocity target per horizontal vector and
    vertical axis, without PX4's per-axis time synchronisation), in time stretched by how far the
    vehicle is behind (_generateTrajectory: 1 - error / MPC_XY_ERR_MAX). Its motion rounds a bend
    outside the corner (the velocity turns at the acceleration limit), and ends a stop slowly."""

    def __init__(self, pos: Vec3, vel: Vec3, acc: Vec3, line_start: Vec3, target: Vec3, *,
                 v_end: float, radius_m: float, speed_lock: float | None = None,
                 next_target: Vec3 | None = None, corner: Px4Corner | None = None) -> None:
        self.pos, self.vel, self.acc = list(pos), list(vel), list(acc)
        self.line_start, self.target = line_start, target
        self.v_end = max(v_end, 0.0)
        # with both: the speed through the target recomputed every cycle from the trajectory's
        # position (PositionSmoothing.cpp:85-105 _getMaxXYSpeed), not the fixed v_end
        self.next_target, self.corner = next_target, corner
        # a landing's descent: the vertical velocity target (m/s down) instead of the target's altitude
        # (FlightTaskAuto.cpp:301-303: a NaN altitude, the land speed as the vertical velocity)
        self.descend_m_s: float | None = None
        self.radius_m = radius_m
        self.speed_lock = speed_lock  # _max_speed_previous, carried on with the trajectory

    def _turning(self) -> bool:
        vel = math.hypot(self.vel[0], self.vel[1])
        dn, de = self.target[0] - self.pos[0], self.target[1] - self.pos[1]
        dist = math.hypot(dn, de)
        if vel <= 0.2 or dist <= self.radius_m:
            return False
        return (self.vel[0] * dn + self.vel[1] * de) / (vel * dist) < 0.98

    def _l1_point(self) -> Vec3:
        a, b = self.line_start, self.target
        u = [b[i] - a[i] for i in range(3)]
        length = math.sqrt(sum(c * c for c in u))
        if length < 1e-6:
            return b
        u = [c / length for c in u]
        along = sum((self.pos[i] - a[i]) * u[i] for i in range(3))
        closest = [a[i] + u[i] * along for i in range(3)]
        cross = math.sqrt(sum((closest[i] - self.pos[i]) ** 2 for i in range(3)))
        l1 = max(self.radius_m, PX4_L1_MIN_M)
        ahead = math.sqrt(l1 * l1 - cross * cross) if l1 > cross else 0.0
        return tuple(closest[i] + ahead * u[i] for i in range(3))

    def velocity_target(self, lim: "Limits3") -> list[float]:
        tgt, pos = self.target, self.pos
        dxy = math.hypot(tgt[0] - pos[0], tgt[1] - pos[1])
        dz = tgt[2] - pos[2]
        jerk = max(lim.jerk, 0.1)
        if self.next_target is not None and self.corner is not None:
            xy_speed = px4_xy_speed_m_s(tuple(pos), tgt, self.next_target, lim, self.corner)
        else:
            xy_speed = min(lim.speed_xy, px4_speed_from_distance(jerk, max(lim.accel_xy, 0.05), dxy, self.v_end))
        z_max = lim.speed_down if dz > 0 else lim.speed_up
        z_speed = min(z_max, px4_speed_from_distance(jerk, max(lim.accel_z, 0.05), abs(dz), 0.0))
        if self._turning():
            xy_speed = min(self.speed_lock if self.speed_lock is not None else xy_speed, xy_speed)
            crossing = self._l1_point()
        else:
            self.speed_lock = xy_speed
            crossing = tgt
        if self.descend_m_s is not None:  # PositionSmoothing.cpp:210-240, the horizontal target alone
            dn, de = crossing[0] - pos[0], crossing[1] - pos[1]
            norm = math.hypot(dn, de)
            k = xy_speed / norm if norm > 1e-6 else 0.0
            return [dn * k, de * k, self.descend_m_s]
        d = [crossing[i] - pos[i] for i in range(3)]
        norm = math.sqrt(sum(c * c for c in d))
        if norm < 1e-6:
            return [0.0, 0.0, 0.0]
        vt = [c / norm * math.hypot(xy_speed, z_speed) for c in d]
        _clamp_norm(vt, (0, 1), xy_speed)
        _clamp_norm(vt, (2,), z_speed)
        return vt

    def step(self, dt: float, lim: "Limits3", stretch: float) -> tuple[Vec3, Vec3, Vec3]:
        vt = self.velocity_target(lim)
        jerk = max(lim.jerk, 0.1)
        t = dt * stretch  # the whole jerk polynomial runs in stretched time (VelocitySmoothing.cpp:240-242)
        h = _track(self.vel[:2], self.acc[:2], vt[:2], max(lim.accel_xy, 0.05), jerk, t)
        z = _track(self.vel[2:], self.acc[2:], vt[2:], max(lim.accel_z, 0.05), jerk, t)
        self.acc = h + z
        for i in range(3):
            self.vel[i] += self.acc[i] * t
            self.pos[i] += self.vel[i] * t
        return tuple(self.pos), tuple(self.vel), tuple(self.acc)

    @property
    def done(self) -> bool:
        return math.sqrt(sum((self.target[i] - self.pos[i]) ** 2 for i in range(3))) < 0.01 and \
            math.sqrt(sum(c * c for c in self.vel)) < 0.05


def _clamp_norm(vec: list[float], axes: tuple[int, ...], limit: float, accuracy: float = 0.5) -> None:
    """TrajectoryConstraints.hpp clampToXYNorm / clampToZNorm: over the limit on ``axes``, the whole
    vector scales down (only those axes when both are small, below ``accuracy``)."""
    norm = math.sqrt(sum(vec[i] ** 2 for i in axes))
    if norm <= limit or norm < 1e-9:
        return
    k = limit / norm
    scaled = range(len(vec)) if not (limit < accuracy and norm < accuracy) else axes
    for i in scaled:
        vec[i] *= k


def _track(vel: list[float], acc: list[float], target: list[float], a_max: float, jerk: float,
           dt: float) -> list[float]:
    """The acceleration after one cycle of jerk-limited tracking of a velocity target: towards the
    largest acceleration that the jerk can still bring to zero as the velocity arrives."""
    dv = [target[i] - vel[i] for i in range(len(vel))]
    gap = math.sqrt(sum(c * c for c in dv))
    want = [0.0] * len(vel) if gap < 1e-9 else [c / gap * min(a_max, math.sqrt(2.0 * jerk * gap)) for c in dv]
    da = [want[i] - acc[i] for i in range(len(vel))]
    step = math.sqrt(sum(c * c for c in da))
    k = min(1.0, jerk * dt / step) if step > 1e-12 else 1.0
    return [acc[i] + k * da[i] for i in range(len(vel))]
