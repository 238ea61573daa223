"""The emulator's PX4 through a mission's corners and its takeoff, against PX4 1.15.4 SIH
(docs/px4-sih.md; flights with EKF2 tuned to SIH's sensors, sitl/real.py PX4_SIH_EKF2):
- it passes a waypoint at its corner speed (lib/motion_planning/TrajectoryConstraints.hpp):
  0.74-0.82 m/s at case 1's 51-degree turn, acceptance radius 0.2 m, cruise 1 m/s;
- it takes the mission's 2 m takeoff as reached at 1.16-1.37 m (NAV_MC_ALT_RAD 0.8) and heads on;
- off its line by more than the acceptance radius it heads for the line and slows mid-leg
  (FlightTaskAuto "offtrack"), as the recorded flight tests/data/traces/px4-flight-groundtruth.tlog
  (case 1 on 1.15.4 SIH, setpoints, estimate and SIH's groundtruth, thinned to 1 in 5) shows."""
from __future__ import annotations

import importlib.util
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from sitl.server import Emulator, SitlConfig
from sitl.testing import M, mission_items
from sitl.traces import read_trace
from sitl.modes import px4_track_state
from sitl.trajectory import px4_corner_speed_m_s

ROOT = Path(__file__).resolve().parents[2]
GROUNDTRUTH_TLOG = ROOT / "tests" / "data" / "traces" / "px4-flight-groundtruth.tlog"

RADIUS_M = 0.2  # the paper missions' acceptance radius (NAV_WAYPOINT param2)


def corner_speed(turn_deg: float, radius_m: float = RADIUS_M) -> float:
    heading = math.radians(turn_deg)
    nxt = (5.0 + 5.0 * math.cos(heading), 5.0 * math.sin(heading), 0.0)
    return px4_corner_speed_m_s((0.0, 0.0, 0.0), (5.0, 0.0, 0.0), nxt, cruise_m_s=1.0, accel_m_s2=3.0,
                                traj_gain=0.5, radius_m=radius_m)


def test_corner_speed_is_px4s_turn_formula():
    # sqrt(MPC_XY_TRAJ_P * MPC_ACC_HOR * radius * tan(alpha / 2)), alpha = 180 deg - the turn
    assert corner_speed(90.0) == pytest.approx(math.sqrt(0.5 * 3.0 * 0.2), rel=1e-6)
    assert corner_speed(0.0) == 1.0  # straight on: cruise
    assert corner_speed(179.0) < 0.06  # a U-turn: about a stop
    assert 0.74 <= corner_speed(51.0) <= 0.82  # measured at case 1's turn
    assert corner_speed(90.0, radius_m=2.0) == 1.0  # a larger radius lets it keep cruise


def fly_corner(turn_deg: float):
    """Takeoff 2 m, 1 m/s, waypoints (0, 0) -> (5, 0) -> the turn, land; (altitude when the takeoff
    was reached, speed when the corner waypoint was)."""
    with Emulator(SitlConfig(autopilot="px4", listen=None, speedup=0, prearm_delay_s=0.5)) as emu:
        emu.step(1.0)
        heading = math.radians(turn_deg)
        legs = [(0.0, 0.0), (5.0, 0.0), (5.0 + 5.0 * math.cos(heading), 5.0 * math.sin(heading))]
        items = [replace(it, param2=RADIUS_M) if it.command == M.MAV_CMD_NAV_WAYPOINT else it
                 for it in mission_items(emu, legs, alt_m=2.0, speed_m_s=1.0)]
        corner_seq = [it.seq for it in items if it.command == M.MAV_CMD_NAV_WAYPOINT][1]  # at (5, 0)
        v = emu.vehicle
        with emu.lock:
            v.store.replace(M.MAV_MISSION_TYPE_MISSION, items, current_seq=0)
            v.set_mode("AUTO.MISSION")
            v.arm()
        seen = {}

        def watch(v):
            seen.setdefault(v.store.current_seq, (v.alt_rel_m, math.hypot(v.state.vn_m_s, v.state.ve_m_s)))
            return v.store.current_seq > corner_seq

        assert emu.run_until(watch, 120)
        takeoff_seq = next(it.seq for it in items if it.command == M.MAV_CMD_NAV_TAKEOFF)
        after_takeoff = min(s for s in seen if s > takeoff_seq)
        return seen[after_takeoff][0], seen[corner_seq + 1][1]


def test_takeoff_counts_as_reached_below_its_altitude_as_measured():
    alt_m, _ = fly_corner(51.0)
    assert 1.1 <= alt_m <= 1.45  # real 1.16-1.37 m of 2 m; before: at 1.99 m


# Straight on the vehicle flies below the 1 m/s cruise: SIH's drag leaves it behind its trajectory,
# which PX4 then slows (MPC_XY_ERR_MAX): 0.79-0.97 m/s at turns under 35 degrees on the noise-free
# SIH (docs/px4-sih.md, "SIH without its noise"; not the first waypoint after the takeoff).
@pytest.mark.parametrize("turn_deg, low, high", [(51.0, 0.65, 0.95), (90.0, 0.35, 0.75), (0.0, 0.75, 1.05)])
def test_it_passes_the_corner_at_px4s_corner_speed(turn_deg, low, high):
    _, speed = fly_corner(turn_deg)
    assert low <= speed <= high, speed


def test_a_profile_ends_at_its_corner_speed_exactly_at_its_end():
    from sitl.trajectory import Profile
    profile = Profile(5.0, 0.0, 1.0, 3.0, 4.0, v_end=0.55)
    s, v, _ = profile.sample(profile.duration - 1e-9)
    assert s == pytest.approx(5.0, abs=1e-3) and v == pytest.approx(0.55, abs=1e-3)
    short = Profile(0.3, 1.0, 1.0, 3.0, 4.0, v_end=0.9)  # too short to reach cruise and brake: clipped
    assert short.v_end <= short.v_peak <= 1.0


def fly_pushed_leg(push_m: float, autopilot: str = "px4"):
    """A 12 m leg north at 1 m/s (radius 0.2 m); 4 m along it the vehicle is moved ``push_m`` east
    (as SIH's wander moves the real one). (seconds from the push to the end waypoint, slowest
    ground speed in the 2 s after the push)."""
    with Emulator(SitlConfig(autopilot=autopilot, listen=None, speedup=0, prearm_delay_s=0.5)) as emu:
        emu.step(1.0)
        items = [replace(it, param2=RADIUS_M) if it.command == M.MAV_CMD_NAV_WAYPOINT else it
                 for it in mission_items(emu, [(0.0, 0.0), (12.0, 0.0), (12.0, 3.0)], alt_m=2.0, speed_m_s=1.0)]
        end_seq = [it.seq for it in items if it.command == M.MAV_CMD_NAV_WAYPOINT][1]
        v = emu.vehicle
        with emu.lock:
            v.store.replace(M.MAV_MISSION_TYPE_MISSION, items, current_seq=0)
            v.set_mode("AUTO.MISSION" if autopilot == "px4" else "AUTO")
            v.arm()
            if autopilot == "ardupilot":
                v.mode.start_mission()
        assert emu.run_until(lambda v: v.store.current_seq == end_seq and v.state.n_m > 4.0, 120)
        with emu.lock:
            v.state = replace(v.state, e_m=v.state.e_m + push_m)
            pushed_s = v.now()
        speeds = []

        def watch(v):
            if v.now() - pushed_s < 2.0:
                speeds.append(math.hypot(v.state.vn_m_s, v.state.ve_m_s))
            return v.store.current_seq > end_seq

        assert emu.run_until(watch, 120)
        return v.now() - pushed_s, min(speeds)


def test_px4_off_its_track_heads_for_the_track_and_slows_mid_leg():
    # FlightTaskAuto's "offtrack" state (estimate > the acceptance radius from the line): the
    # target becomes the line's closest point; real SIH's setpoint slows to 0.0-0.5 m/s there
    calm_s, calm_speed = fly_pushed_leg(0.0)
    inside_s, inside_speed = fly_pushed_leg(0.15)  # within the 0.2 m radius: no change of target
    pushed_s, pushed_speed = fly_pushed_leg(0.4)
    assert calm_speed > 0.9 and inside_speed > 0.8
    assert pushed_speed < 0.5, pushed_speed
    assert pushed_s > calm_s + 0.5 and inside_s < calm_s + 0.5, (calm_s, inside_s, pushed_s)


# FlightTaskAuto::_getCurrentState (PX4 1.15.4 FlightTaskAuto.cpp:626-657) on the line (0, 0) -> (5, 0)
# (north, east), radius 0.2 m: the states are tested in this order, so past the target the vehicle
# goes straight for it and behind the line's start it heads back for the start, however far off
# the line it is
@pytest.mark.parametrize("pos, state", [
    ((2.0, 0.1), "none"), ((2.0, 0.3), "offtrack"),
    ((5.3, 0.5), "target_behind"),
    ((-0.3, 0.1), "previous_infront"), ((-0.3, 0.4), "previous_infront"),
    ((-0.15, 0.1), "none"),  # behind the start, but within the radius of it
])
def test_px4s_state_against_its_line(pos, state):
    assert px4_track_state((0.0, 0.0, -2.0), (5.0, 0.0, -2.0), (*pos, -2.0), 0.2)[0] == state
    assert px4_track_state((1.0, 1.0, -2.0), (1.0, 1.0, -2.0), (*pos, -2.0), 0.2)[0] == "none"  # no line


def fly_radius_change(turn_deg: float):
    """Takeoff 2 m, 1 m/s, waypoints (0, 0) -> (5, 0) with PX4's 0.5 m radius -> the turn with the
    paper's 0.2 m; (closest approach to the corner (5, 0), lowest speed within 0.6 m of it)."""
    with Emulator(SitlConfig(autopilot="px4", listen=None, speedup=0, prearm_delay_s=0.5)) as emu:
        emu.step(1.0)
        heading = math.radians(turn_deg)
        legs = [(0.0, 0.0), (5.0, 0.0), (5.0 + 5.0 * math.cos(heading), 5.0 * math.sin(heading))]
        items = mission_items(emu, legs, alt_m=2.0, speed_m_s=1.0)
        seqs = [it.seq for it in items if it.command == M.MAV_CMD_NAV_WAYPOINT]
        radius = {seqs[0]: 0.5, seqs[1]: 0.5, seqs[2]: RADIUS_M}
        items = [replace(it, param2=radius[it.seq]) if it.seq in radius else it for it in items]
        v = emu.vehicle
        with emu.lock:
            v.store.replace(M.MAV_MISSION_TYPE_MISSION, items, current_seq=0)
            v.set_mode("AUTO.MISSION")
            v.arm()
        home = v.home_ned
        gaps, speeds = [], []

        def watch(v):
            gap = math.hypot(v.state.n_m - home[0] - 5.0, v.state.e_m - home[1])
            gaps.append(gap)
            if gap < 0.6:
                speeds.append(math.hypot(v.state.vn_m_s, v.state.ve_m_s))
            return v.store.current_seq > seqs[1] and gap > 1.0

        assert emu.run_until(watch, 120)
        return min(gaps), min(speeds)


def test_behind_the_next_lines_start_px4_heads_back_for_the_corner():
    # PX4 takes the 0.5 m waypoint 0.5 m before the corner; the next one's radius is 0.2 m, so the
    # vehicle is behind the new line's start by more than that: "previous in front", the corner
    # itself the target (FlightTaskAuto.cpp:674-678), at its turn speed. Taken as "offtrack"
    # (the line's closest point the target) the emulator cut the corner by 0.022 m at 0.86 m/s.
    closest_m, slowest_m_s = fly_radius_change(30.0)
    assert closest_m < 0.012, closest_m
    assert slowest_m_s < 0.82, slowest_m_s


def _accuracy_tool():
    spec = importlib.util.spec_from_file_location("px4_sih_accuracy", ROOT / "tools" / "px4_sih_accuracy.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_real_px4s_mid_leg_slow_downs_come_with_its_offtrack_state():
    r = _accuracy_tool().offtrack_slowdowns(GROUNDTRUTH_TLOG)
    assert r["slow_samples"] >= 10  # the setpoint below 0.35 m/s mid-leg (cruise 1 m/s)
    assert r["slow_near_offtrack_share"] >= 0.9, r
    assert r["offtrack_share"] > 0.1  # SIH's estimate > 0.2 m off the line this much of the time


def test_the_trace_reader_keeps_sihs_groundtruth_beside_the_estimate():
    trace = read_trace(GROUNDTRUTH_TLOG)
    truth, estimate = trace.truth, trace.positions
    assert len(truth) > 100 and abs(truth[0, 3]) < 0.05  # on the ground at the start
    assert truth[:, 3].max() > 1.5  # it flew
    # the truth is not the estimate: within a metre of it horizontally, but not equal
    lat = np.interp(estimate[:, 0] - estimate[0, 0], truth[:, 0] - truth[0, 0], truth[:, 1])
    gap_m = np.abs(lat - estimate[:, 1]) * 111e3
    assert 0.0 < np.median(gap_m) < 1.0
