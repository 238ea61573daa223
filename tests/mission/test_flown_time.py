"""The flight-time model of a mission's waypoint legs (mission.flown_time): ArduPilot's S-curve legs
and their overlap at corners, checked against SCurve's own figures and the emulator's trajectory."""
from __future__ import annotations

import math

import numpy as np
import pytest

from habc_mission.mission.corner_cut import stop_distance_m
from habc_mission.mission.flown_time import (leg_profile, path_time_s, share_at_time_left, short_leg_time_cap_s,
                                             speed_change_s)
from sitl import trajectory

# the emulator's ArduPilot legs at copter.parm's defaults (WPNAV_ACCEL 2.5, WPNAV_JERK 1, ATC_INPUT_TC 0.15)
EMULATOR_LIMITS = trajectory.Limits3(1.0, 2.5, 1.5, 2.5, 1.0, 1.0, 0.3)


def test_a_stop_from_cruise_takes_what_scurve_takes():
    assert speed_change_s(1.0) == pytest.approx(2.32, abs=0.01)  # SCurve at 1 m/s, jerk 1, tj 0.3 s
    peak, duration, stop_s = leg_profile(10.0, 1.0)
    assert peak == 1.0 and stop_s == pytest.approx(speed_change_s(1.0))
    # cruise at 1 m/s between two stops of stop_distance_m each (its closed form, v (sqrt(v / J) + tj / 2),
    # is 1 cm short of the S-curve's 1.16 m)
    assert duration == pytest.approx(2 * stop_s + (10.0 - 2 * stop_distance_m(1.0)) / 1.0, abs=0.03)


@pytest.mark.parametrize("length_m", [0.3, 1.0, 1.5, 2.0, 2.73, 6.0])
def test_a_leg_takes_as_long_as_the_emulators_scurve_leg(length_m):
    leg = trajectory.Leg((0.0, 0.0, 0.0), (length_m, 0.0, 0.0), EMULATOR_LIMITS)
    peak, duration, _ = leg_profile(length_m, 1.0)
    assert peak == pytest.approx(leg.v_max, rel=1e-3)
    assert duration == pytest.approx(leg.duration, rel=1e-3)


def test_a_short_leg_is_limited_by_the_jerk_not_the_speed():
    slow, fast = leg_profile(1.5, 1.0), leg_profile(1.5, 3.0)
    assert slow[0] < 0.8 and fast == pytest.approx(slow)  # DO_CHANGE_SPEED would save nothing here
    assert leg_profile(6.0, 3.0)[1] < leg_profile(6.0, 1.0)[1]  # a long leg is faster at 3 m/s


def test_a_corner_without_a_hold_saves_time_and_a_hold_does_not():
    bend = np.array([[0.0, 0.0], [3.0, 0.0], [3.0, 3.0]])
    through, stopped = path_time_s(bend, 1.0), path_time_s(bend, 1.0, stops=[1])
    assert stopped == pytest.approx(2 * leg_profile(3.0, 1.0)[1])
    assert through < stopped - 1.0
    # the next leg starts at most half its own time before the current one ends (tau < T_next / 4)
    assert stopped - through <= leg_profile(3.0, 1.0)[1] / 2 + 1e-9


def test_splitting_a_leg_into_short_ones_costs_time():
    straight = np.array([[0.0, 0.0], [4.0, 0.0]])
    split = np.array([[0.0, 0.0], [1.3, 0.0], [2.6, 0.0], [4.0, 0.0]])
    assert path_time_s(split, 1.0) > path_time_s(straight, 1.0) + 0.5


def test_a_gentle_bend_overlaps_less_than_a_sharp_one():
    # SCurve's speed condition: the blended speed 2 w cos(theta / 2) under the cruise speed, so a
    # gentle bend starts the next leg later (and cuts less) than a sharp one
    def bend_s(turn_deg):
        a = math.radians(turn_deg)
        return path_time_s(np.array([[0.0, 0.0], [4.0, 0.0], [4.0 + 4.0 * math.cos(a), 4.0 * math.sin(a)]]), 1.0)

    assert bend_s(10) > bend_s(90) + 0.2


def test_two_short_legs_overlap_from_the_middle_of_the_first_at_half_its_peak_speed():
    # SCurve.cpp:500 (past half the leg) and :507 (time left under half the next leg's): two 2.1 m
    # legs, too short to cruise at 1 m/s, overlap for half a leg's time, so the blend's midpoint is
    # a quarter of it before the corner, where the stop is half done
    leg = leg_profile(2.1, 1.0)
    assert leg[0] < 1.0
    tau = short_leg_time_cap_s(leg, leg)
    assert tau == pytest.approx(leg[1] / 4.0)
    assert share_at_time_left(leg[2], tau) == pytest.approx(0.5, abs=0.01)
    assert share_at_time_left(leg[2], 0.0) == 0.0 and share_at_time_left(leg[2], leg[2]) == 1.0
    # the emulator's SCurve (sitl/trajectory.py corner_start_time) starts the next leg there too, at 99 degrees
    first = trajectory.Leg((0.0, 0.0, 0.0), (2.1, 0.0, 0.0), EMULATOR_LIMITS)
    turn = math.radians(99.0)
    second = trajectory.Leg(first.end, (2.1 + 2.1 * math.cos(turn), 2.1 * math.sin(turn), 0.0), EMULATOR_LIMITS)
    start_s = trajectory.corner_start_time(first, second, 2.0)
    assert start_s == pytest.approx(first.duration - 2.0 * tau, abs=0.05)
    # a long next leg does not shorten the blend before it
    assert short_leg_time_cap_s(leg_profile(10.0, 1.0), leg_profile(10.0, 1.0)) > speed_change_s(1.0)
