"""How long a multicopter takes over a mission's waypoint legs: the time half of planning for the
flown track (mission.corner_cut models the track, this module its timing).

    speed_change_s(dv_m_s)                  duration of an S-curve speed change by dv
    leg_profile(length_m, speed_m_s)        (peak speed, rest-to-rest duration, stop duration)
    path_time_s(waypoints, speed_m_s)       modelled time from the start to the goal

The model follows ArduPilot Copter 4.5.7's S-curves (libraries/AP_Math/SCurve.cpp): every leg is
a rest-to-rest profile (SCurve::add_segments: accelerate, cruise, decelerate; jerk WPNAV_JERK with
raised-cosine ramps of 2 ATC_INPUT_TC, acceleration WPNAV_ACCEL), and at a waypoint without a hold
the next leg starts while the current one decelerates (SCurve::advance_target_along_track, lines
489-520), which saves the overlap. The overlap is 2 tau, tau the largest for which

- the current leg is past half its length (``position_sq >= 0.25 * track.length_squared()``);
- the remaining time is under half of the next leg's (``get_time_remaining() < next_leg.time_end()
  * 0.5``: tau < T_next / 4);
- the overlap fits the current leg's stop plus the next leg's time to its last jerk pulse
  (``time_turn_out() - next_leg.time_turn_in()``);
- at the overlap's midpoint the blended speed 2 w cos(theta / 2) is under the legs' speed limit
  (``speed_min``: SCurve's vel_max, the cruise speed, not the peak a short leg reaches).

The radius condition (WPNAV_RADIUS 2 m) does not bind at the paper's 1 m/s. What the model shows
(and the placement in mission.flown_track uses): a leg too short to reach the cruise speed is
limited by the jerk, not the speed (1.5 m takes 4.1 s rest to rest at any cruise speed, peak
0.74 m/s), so a higher speed on it (DO_CHANGE_SPEED) saves nothing there; between short legs the
overlap is capped by the past-half and T_next / 4 conditions, so what changes the time is how the
legs split the path, not its length. A leg's profile equals the emulator's S-curve leg
(sitl/trajectory.py) to 0.1 % (tests/mission/test_flown_time.py). Against real ArduPilot 4.5.7
SITL (the paper's 11 missions, before and after the time polish; ``tools/corner_cut_fit.py
--times``) the model runs 2.0-2.4 s longer than the flown time from leaving the start to reaching
the goal (it counts the whole first acceleration and the last stop, which the flown figure leaves
inside the acceptance radius), the same offset before and after: it ranks placements as the
vehicle flies them.
"""
from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

ACCEL_M_S2 = 2.5  # WPNAV_ACCEL default (copter.parm: 250 cm/s^2)
JERK_M_S3 = 1.0  # WPNAV_JERK default (copter.parm)
JERK_RAMP_S = 0.3  # 2 ATC_INPUT_TC, ATC_INPUT_TC 0.15 s default
_BISECT_STEPS = 24  # the peak speed to 6e-8 of the cruise speed


def _pulse(dv_m_s: float) -> tuple[float, float]:
    """(duration, half-duration of the acceleration rise) of a speed change by ``dv_m_s``: the jerk
    ramps up over JERK_RAMP_S as a raised cosine (mean J / 2), holds, ramps down; the acceleration
    peaks at J (ramp + hold), capped at ACCEL_M_S2; the change is two mirrored acceleration pulses
    and dv = a_peak (2 ramp + hold + const), as SCurve::calculate_path. A change too small for the
    full ramp keeps the snap and shortens the ramps."""
    dv = abs(float(dv_m_s))
    if dv <= 0.0:
        return 0.0, 0.0
    j, tj = JERK_M_S3, JERK_RAMP_S
    if dv < 2.0 * j * tj * tj:  # shortened ramps, snap J / tj kept: dv = 2 J t^3 / tj
        t = (dv * tj / (2.0 * j)) ** (1.0 / 3.0)
        return 4.0 * t, t
    # a_peak = J (tj + t2), dv = a_peak (2 tj + t2)  ->  t2^2 + 3 tj t2 + 2 tj^2 - dv / J = 0
    t2 = (-3.0 * tj + math.sqrt(tj * tj + 4.0 * dv / j)) / 2.0
    a_peak = j * (tj + t2)
    if a_peak <= ACCEL_M_S2:
        return 2.0 * (2.0 * tj + t2), 2.0 * tj + t2
    t2 = ACCEL_M_S2 / j - tj
    const = dv / ACCEL_M_S2 - (2.0 * tj + t2)
    return 2.0 * (2.0 * tj + t2) + const, 2.0 * tj + t2 + const


def speed_change_s(dv_m_s: float) -> float:
    """Duration of an S-curve speed change by ``dv_m_s`` (see ``_pulse``); 2.3 s for 1 m/s."""
    return _pulse(dv_m_s)[0]


def _stop_m(speed_m_s: float) -> float:
    """Distance of a stop from ``speed_m_s`` (the speed curve is point-symmetric)."""
    return 0.5 * speed_m_s * speed_change_s(speed_m_s)


@lru_cache(maxsize=4096)  # the time polish (mission.flown_track) moves a few legs at a time
def leg_profile(length_m: float, speed_m_s: float) -> tuple[float, float, float]:
    """(peak speed, duration, stop duration) of a rest-to-rest leg of ``length_m`` at a cruise
    speed of ``speed_m_s``: the peak is the highest speed from which the leg still stops in its
    length (SCurve's solution without a cruise for a short leg)."""
    length, v = float(length_m), float(speed_m_s)
    if length <= 0.0 or v <= 0.0:
        return 0.0, 0.0, 0.0
    peak = v
    if 2.0 * _stop_m(v) > length:
        lo, hi = 0.0, v
        for _ in range(_BISECT_STEPS):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if 2.0 * _stop_m(mid) <= length else (lo, mid)
        peak = lo
    stop_s = speed_change_s(peak)
    cruise_s = max(length - 2.0 * _stop_m(peak), 0.0) / peak if peak > 0 else 0.0
    return peak, 2.0 * stop_s + cruise_s, stop_s


def _time_left_at_share(stop_s: float, speed_ratio: float) -> float:
    """Seconds before the end of a stop of ``stop_s`` at which the speed is ``speed_ratio`` of its
    start: the stop's speed curve is point-symmetric about its middle, and the jerk-limited
    halves are parabolic in time (r = x^2 / 2 in the last half, x the time before the end over
    half the stop)."""
    r = min(max(speed_ratio, 0.0), 1.0)
    x = math.sqrt(2.0 * r) if r <= 0.5 else 2.0 - math.sqrt(2.0 * (1.0 - r))
    return 0.5 * x * stop_s


def share_at_time_left(stop_s: float, time_left_s: float) -> float:
    """The inverse of ``_time_left_at_share``: the speed, as a share of the stop's start, at
    ``time_left_s`` before the end of a stop of ``stop_s``."""
    if stop_s <= 0.0:
        return 0.0
    x = min(max(2.0 * time_left_s / stop_s, 0.0), 2.0)
    return x * x / 2.0 if x <= 1.0 else 1.0 - (2.0 - x) ** 2 / 2.0


def short_leg_time_cap_s(before: tuple[float, float, float], after: tuple[float, float, float]) -> float:
    """The largest tau two of the overlap's time conditions allow, whatever the turn: past half the
    current leg and under a quarter of the next leg's time (module docstring). ``before``/``after``:
    the legs' ``leg_profile``. Between legs too short to cruise these limit the blend, not the speed
    condition: two such legs overlap from the middle of the shorter one."""
    peak, duration, stop_s = before
    if peak <= 0.0 or after[0] <= 0.0:
        return 0.0
    half_to_end_s = stop_s + 0.5 * (duration - 2.0 * stop_s)  # from the leg's middle to its end
    return max(min(0.5 * half_to_end_s, after[1] / 4.0), 0.0)


def overlap_time_cap_s(before: tuple[float, float, float], after: tuple[float, float, float]) -> float:
    """``short_leg_time_cap_s`` and the third time condition: the overlap fits the current leg's
    stop plus the next leg's time to its last jerk pulse."""
    if before[0] <= 0.0 or after[0] <= 0.0:
        return 0.0
    turn_in_s = _pulse(after[0])[1]  # the next leg's time to its last jerk pulse
    return max(min(short_leg_time_cap_s(before, after), 0.5 * (before[2] + turn_in_s)), 0.0)


def corner_overlap_s(before: tuple[float, float, float], after: tuple[float, float, float], *,
                     turn_rad: float, speed_m_s: float) -> float:
    """The time the next leg starts before the current one ends at a waypoint without a hold
    (2 tau, module docstring). ``before``/``after``: the legs' ``leg_profile``."""
    peak, _, stop_s = before
    if peak <= 0.0 or after[0] <= 0.0:
        return 0.0
    speed_ratio = speed_m_s / (2.0 * math.cos(min(max(turn_rad, 0.0), math.pi) / 2.0) * peak) \
        if turn_rad < math.pi else 1.0
    tau_speed = _time_left_at_share(stop_s, speed_ratio)
    return 2.0 * max(min(overlap_time_cap_s(before, after), tau_speed), 0.0)


def path_time_s(waypoints, speed_m_s: float, *, stops=()) -> float:
    """Modelled seconds from leaving the start to stopping at the goal along ``waypoints`` (start
    first) at a cruise speed of ``speed_m_s``; the vehicle stops (no overlap) at indices in
    ``stops`` (holds; their hold time is not counted)."""
    p = np.asarray(waypoints, float)
    if len(p) < 2 or speed_m_s <= 0:
        return 0.0
    legs = np.diff(p, axis=0)
    lengths = np.hypot(legs[:, 0], legs[:, 1])
    profiles = [leg_profile(length, float(speed_m_s)) for length in lengths.tolist()]
    total = sum(profile[1] for profile in profiles)
    with np.errstate(invalid="ignore", divide="ignore"):
        cos = (legs[:-1] * legs[1:]).sum(axis=1) / (lengths[:-1] * lengths[1:])
    turns = np.arccos(np.clip(np.nan_to_num(cos, nan=1.0), -1.0, 1.0)).tolist()
    held = {int(i) for i in stops}
    for i in range(1, len(p) - 1):
        if i not in held:
            total -= corner_overlap_s(profiles[i - 1], profiles[i], turn_rad=turns[i - 1], speed_m_s=speed_m_s)
    return float(total)
