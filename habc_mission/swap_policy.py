"""What a swap does when the machine makes it late (issue 14): the late-swap rules
habc_mission.inflight.InFlight follows on every autopilot, and the one thing ArduPilot and PX4 do
differently there, how far the vehicle goes on once told to stop.

    replans_late(in_a_row) -> bool               a late swap whose way on is no longer clear replans
                                                 from where the vehicle is (else BRAKE, replan at rest)
    learnt_s(before_s, seen_s, cap_s) -> float   what the next swap allows for (its making, its latency)
    policy_for(autopilot) -> SwapPolicy          "ardupilot" or "px4"
    SwapPolicy.stop_m(speed_m_s, decel_m_s2)     how far the vehicle goes on once it is told to stop

The rules (session 9's apbrake on ArduPilot, PX4's since session 10): a swap made late by the
machine's load is not a reason to stop (the issue's rule: brake only inside a zone's margin or
unable to stop before it): a late swap replans from where the vehicle is, up to MAX_LATE_REPLANS
times in a row; the watchdog waits while the vehicle can still stop short of every known zone's
margin (inflight.InFlight._can_still_stop, with the autopilot's stop_m); the making time missions
are made for and the latency the replan allows for are learnt from the swaps seen, damped
(learnt_s): one stall does not teach its whole length. Session 10 had these as methods of each
autopilot's policy; they were the same on both, so they are one rule each here. The stops differ:
ArduPilot's BRAKE at a constant deceleration; PX4's Hold at its braking distance after the mode
switch (PX4SwapPolicy.stop_m),
0.97 m from 1 m/s, where the constant 2.5 m/s^2 the watchdog had allowed for says 0.2 m. With that
optimistic stop (session 9), test_inflight's two zones [px4] flew 0.02-0.09 m from a zone or
'ellipse' in 6 of 9 runs.
"""
from __future__ import annotations

from typing import Protocol

from .mission.px4_track import PX4_ACCEL_M_S2
from .replan import PX4_SWITCH_S, stopping_distance_m

# A late swap with its way on no longer clear replans from where the vehicle is this many times in
# a row (each with the latency learnt from the late one), then brakes
MAX_LATE_REPLANS = 2
MAX_MADE_FOR_S = 60.0  # vehicle s: the most a making is made for (what ReplanSettings.swap_latency_s takes)
# The swaps learnt from (learnt_s): the last this many, besides the time measured before the flight
LEARN_FROM = 5
# PX4 1.15's Hold (AUTO.LOITER) for a multicopter loiters at its braking distance ahead
# (loiter.cpp:108-110 setLoiterItemFromCurrentPositionWithBreaking -> navigator_main.cpp:1476-1490
# calculate_breaking_stop: TrajMath.hpp:107-111 computeBrakingDistanceFromVelocity(v, MPC_JERK_AUTO,
# MPC_ACC_HOR, 0.6 MPC_JERK_AUTO) = v (v / (2 MPC_ACC_HOR) + 0.6 s))
PX4_LOITER_DELAY_S = 0.6


def replans_late(in_a_row: int) -> bool:
    """A swap late with its way on no longer clear, after ``in_a_row`` late replans since the last
    on-time swap, replans from where the vehicle is (False: BRAKE, then replan at rest)."""
    return in_a_row < MAX_LATE_REPLANS


def learnt_s(before_s: float, seen_s, cap_s: float = MAX_MADE_FOR_S) -> float:
    """The time (vehicle s) the next swap allows for (the making its mission is made for, or the
    swap's latency), after the swaps that took ``seen_s`` (oldest first) in a flight that had
    measured ``before_s`` before it began (the dry run's): the median, the lower middle of an even
    count, of ``before_s`` and the last LEARN_FROM seen; never below ``before_s``, at most ``cap_s``.
    One stall teaches nothing (two of three do): the longest seen, learnt whole, had a making
    stalled to 1.3 s raise the latency allowed for from 0.55 to 6.47 s for the rest of the flight,
    and one of 3.3 s at rest to ~22 s, after which every event found the goal reached before a new
    mission could take effect (test_inflight under load). A late swap is caught by its checks
    (inflight.InFlight._too_late, _check_late), not by what is learnt."""
    times = sorted([float(before_s), *(float(s) for s in list(seen_s)[-LEARN_FROM:])])
    return min(max(float(before_s), times[(len(times) - 1) // 2]), cap_s)


class SwapPolicy(Protocol):
    """How one autopilot stops in a swap (module docstring)."""

    autopilot: str

    def stop_m(self, speed_m_s: float, decel_m_s2: float) -> float:
        """Metres the vehicle goes on at ``speed_m_s`` once told to stop (BRAKE / LOITER), at
        most ``decel_m_s2`` where the autopilot's stop is a constant deceleration."""


class ArduPilotSwapPolicy:
    """ArduPilot: BRAKE, at the replan's deceleration (less than BRAKE mode's 7.5 m/s^2: replan's docstring)."""

    autopilot = "ardupilot"

    def stop_m(self, speed_m_s: float, decel_m_s2: float) -> float:
        return stopping_distance_m(speed_m_s, decel_m_s2)


class PX4SwapPolicy:
    """PX4: Hold (LOITER) at its braking distance after the mode switch."""

    autopilot = "px4"

    def stop_m(self, speed_m_s: float, decel_m_s2: float) -> float:
        # Hold's braking distance (PX4_LOITER_DELAY_S) from where the mode switch lands (replan's
        # PX4_SWITCH_S on at the old speed): 0.97 m from 1 m/s, where 2.5 m/s^2 says 0.2 m
        v = max(float(speed_m_s), 0.0)
        return v * PX4_SWITCH_S + v * (v / (2.0 * PX4_ACCEL_M_S2) + PX4_LOITER_DELAY_S)


POLICIES: dict[str, SwapPolicy] = {p.autopilot: p for p in (ArduPilotSwapPolicy(), PX4SwapPolicy())}


def policy_for(autopilot: str) -> SwapPolicy:
    """The swap policy of ``autopilot`` ("ardupilot" or "px4"; ValueError otherwise)."""
    try:
        return POLICIES[autopilot]
    except KeyError:
        raise ValueError(f"no swap policy for autopilot {autopilot!r}: one of {sorted(POLICIES)}") from None
