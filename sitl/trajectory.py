"""Jerk-limited straight legs and ArduPilot-like corner blending.

A ``Leg`` is a straight line flown with a time-parameterised, jerk-limited speed profile
(accelerate to the leg's cruise speed, cruise, decelerate to a stop at the end), as ArduPilot's
S-curves (AC_WPNav / SCurve) are. ``Path`` flies legs one after another and can start the next
leg while the previous one is still decelerating: the two target motions add, which rounds the
corner. This is SCurve::advance_target_along_track's "fast waypoint" overlap:

    the next leg starts ``2 * tau`` before the current leg ends, with ``tau`` the largest time
    for which the blended target at the midpoint of the overlap stays within
    ``CORNER_RADIUS_FACTOR * WPNAV_RADIUS`` of the corner and its horizontal speed below
    ``CORNER_SPEED_FACTOR * min(cruise speeds)``.

ArduPilot uses factors 1.0 with its snap-limited profile and position controller; our profile
is jerk-limited only and the controller simpler, so the two factors are calibrated against
ArduPilot 4.7 SITL flown with default WPNAV parameters at a 90-degree corner (closest approach to
the corner waypoint 0.17 m at 1 m/s, 1.05 m at 3 m/s, 1.57 m at 8 m/s). With WPNAV_ACCEL
2.5 m/s^2, WPNAV_JERK 1 m/s^3 and WPNAV_RADIUS 2 m the emulator passes at 0.19 m, 0.96 m and
1.56 m (tests/sitl/test_corner_cut.py measures it on the ground-truth track). Below about 3 m/s
the speed condition decides (the pass distance grows like speed^1.5 / sqrt(jerk)); above it the
radius condition caps it near CORNER_RADIUS_FACTOR * WPNAV_RADIUS.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

CORNER_SPEED_FACTOR = 0.60
CORNER_RADIUS_FACTOR = 0.78

Vec3 = tuple[float, float, float]


class SpeedChange:
    """Jerk-limited change of speed from ``v0`` to ``v1`` (accel limit ``a``, jerk limit ``j``)."""

    def __init__(self, v0: float, v1: float, a: float, j: float) -> None:
        self.v0, self.v1 = v0, v1
        dv = abs(v1 - v0)
        self.sign = 1.0 if v1 >= v0 else -1.0
        self.j = j
        self.a = min(a, math.sqrt(dv * j)) if dv > 0 else 0.0
        self.t1 = self.a / j if dv > 0 else 0.0
        self.t2 = max(dv / self.a - self.t1, 0.0) if dv > 0 else 0.0
        self.duration = 2.0 * self.t1 + self.t2
        self.distance = 0.5 * (v0 + v1) * self.duration

    def sample(self, u: float) -> tuple[float, float, float]:
        """(distance, speed, acceleration) ``u`` seconds after the change began."""
        sg, j, a, t1, t2 = self.sign, self.j, self.a, self.t1, self.t2
        v0 = self.v0
        if u <= 0.0:
            return 0.0, v0, 0.0
        if u >= self.duration:
            return self.distance + self.v1 * (u - self.duration), self.v1, 0.0
        if u <= t1:
            return v0 * u + sg * j * u ** 3 / 6.0, v0 + sg * j * u * u / 2.0, sg * j * u
        va = v0 + sg * j * t1 * t1 / 2.0
        sa = v0 * t1 + sg * j * t1 ** 3 / 6.0
        if u <= t1 + t2:
            w = u - t1
            return sa + va * w + sg * a * w * w / 2.0, va + sg * a * w, sg * a
        vb = va + sg * a * t2
        sb = sa + va * t2 + sg * a * t2 * t2 / 2.0
        w = u - t1 - t2
        return (sb + vb * w + sg * (a * w * w / 2.0 - j * w ** 3 / 6.0),
                vb + sg * (a * w - j * w * w / 2.0), sg * (a - j * w))


class Profile:
    """Along-track motion over ``length``: from ``v_start`` up (or down) to a cruise speed of at
    most ``v_max``, cruise, then down to a stop exactly at ``length``."""

    def __init__(self, length: float, v_start: float, v_max: float, a: float, j: float) -> None:
        self.length = length
        v_start = max(v_start, 0.0)
        v_peak = v_max
        if self._distance(v_start, v_max, a, j) > length:
            lo, hi = (0.0, min(v_start, v_max)) if v_start > v_max else (v_start, v_max)
            if v_start <= v_max and self._distance(v_start, v_start, a, j) > length:
                v_peak = v_start  # cannot even hold the entry speed: brake as hard as allowed
            else:
                for _ in range(40):
                    mid = 0.5 * (lo + hi)
                    if self._distance(v_start, mid, a, j) > length:
                        hi = mid
                    else:
                        lo = mid
                v_peak = lo
        self.up = SpeedChange(v_start, v_peak, a, j)
        self.down = SpeedChange(v_peak, 0.0, a, j)
        self.v_peak = v_peak
        cruise = length - self.up.distance - self.down.distance
        self.t_cruise = cruise / v_peak if v_peak > 1e-9 and cruise > 0 else 0.0
        self.duration = self.up.duration + self.t_cruise + self.down.duration

    @staticmethod
    def _distance(v_start: float, v_peak: float, a: float, j: float) -> float:
        return SpeedChange(v_start, v_peak, a, j).distance + SpeedChange(v_peak, 0.0, a, j).distance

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


class Leg:
    """A straight move from ``start`` to ``end`` (NED metres) with its speed profile."""

    def __init__(self, start: Vec3, end: Vec3, limits: Limits3, v_start: float = 0.0) -> None:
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
            self.profile = Profile(self.length, min(v_start, v), v, a, max(limits.jerk, 0.1))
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


def corner_start_time(leg: Leg, next_leg: Leg, wp_radius_m: float) -> float | None:
    """Elapsed time on ``leg`` at which ``next_leg`` should start (None: no blending)."""
    if leg.length < 1e-3 or next_leg.length < 1e-3:
        return None
    speed_limit = CORNER_SPEED_FACTOR * min(leg.v_max, next_leg.v_max)
    radius = CORNER_RADIUS_FACTOR * wp_radius_m
    t_end = leg.duration
    tau_max = min(leg.profile.down.duration, next_leg.profile.up.duration + next_leg.profile.t_cruise,
                  t_end / 2.0, next_leg.duration / 2.0)

    def ok(tau: float) -> bool:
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
        self.leg = Leg(pos, self.leg.end, limits, v_start=speed)
        self.elapsed = 0.0
