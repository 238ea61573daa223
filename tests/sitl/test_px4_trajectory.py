"""PX4 1.15's trajectory in the emulator (sitl/trajectory.py Px4Smoother, PositionSmoothing every
cycle): it slows for a stop from far off, rounds a bend outside its corner, and runs slower while
the vehicle lags it (docs/px4-sih.md, "SIH without its noise")."""
from __future__ import annotations

import math
from types import SimpleNamespace

import pytest

from sitl.modes import Px4Fly
from sitl.physics import State
from sitl.trajectory import Limits3, Px4Corner, Px4Smoother, px4_speed_from_distance, px4_xy_speed_m_s

LIMITS = Limits3(speed_xy=1.0, speed_up=3.0, speed_down=1.5, accel_xy=3.0, accel_z=3.0, jerk=4.0)
DT = 0.02


def test_the_speed_target_is_px4s_speed_from_distance():
    # TrajMath.hpp computeMaxSpeedFromDistance: v^2 + (4 a^2 / j) v = 2 a d + v_final^2
    v = px4_speed_from_distance(4.0, 3.0, 1.0, 0.0)
    assert v * v + 9.0 * v == pytest.approx(6.0)
    assert px4_speed_from_distance(4.0, 3.0, 0.0, 0.4) == 0.4  # never below the final speed
    assert px4_speed_from_distance(4.0, 3.0, 1.67, 0.0) == pytest.approx(1.0, abs=0.01)


def fly(smoother: Px4Smoother, seconds: float, stretch: float = 1.0):
    samples = []
    for _ in range(int(seconds / DT)):
        samples.append(smoother.step(DT, LIMITS, stretch))
    return samples


def test_a_stop_begins_long_before_the_target_and_ends_on_it():
    s = Px4Smoother((0.0, 0.0, -2.0), (1.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, -2.0), (5.0, 0.0, -2.0),
                    v_end=0.0, radius_m=0.2)
    samples = fly(s, 15.0)
    speeds = [math.hypot(v[0], v[1]) for _, v, _ in samples]
    where = [p[0] for p, _, _ in samples]
    slowing = next(i for i, v in enumerate(speeds) if v < 0.95)
    assert 5.0 - where[slowing] > 1.2  # slower than cruise 1.2+ m before the stop (its S-curve stop took 0.5 m)
    assert max(-a[0] for _, _, a in samples) < 1.0  # gently: PX4 does not brake at MPC_ACC_HOR (3)
    assert s.done and s.pos[0] == pytest.approx(5.0, abs=0.01)


def test_a_bend_is_rounded_outside_its_corner():
    # from (0,0) north to the corner (5,0) at its corner speed, then a 90-degree turn east
    s = Px4Smoother((0.0, 0.0, -2.0), (1.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, -2.0), (5.0, 0.0, -2.0),
                    v_end=0.55, radius_m=0.2)
    while math.hypot(5.0 - s.pos[0], s.pos[1]) > 0.2:
        s.step(DT, LIMITS, 1.0)
    s = Px4Smoother(tuple(s.pos), tuple(s.vel), tuple(s.acc), (5.0, 0.0, -2.0), (5.0, 5.0, -2.0),
                    v_end=0.0, radius_m=0.2)
    past = max(p[0] for p, _, _ in fly(s, 3.0))
    assert 5.03 < past < 5.4  # on north past the corner before the turn takes: outside it


def test_the_trajectory_runs_slower_while_the_vehicle_lags():
    def distance(stretch):
        s = Px4Smoother((0.0, 0.0, -2.0), (1.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, -2.0),
                        (50.0, 0.0, -2.0), v_end=0.0, radius_m=0.2)
        fly(s, 5.0, stretch)
        return s.pos[0]
    assert distance(0.875) == pytest.approx(0.875 * distance(1.0), rel=0.01)


def test_time_stretch_slows_the_whole_trajectory_acceleration_too():
    # VelocitySmoothing::updateTraj (VelocitySmoothing.cpp:240-242, PositionSmoothing.cpp:292-293)
    # advances the whole jerk polynomial by dt * time_stretch: at stretch 0.5 the trajectory after 2 T
    # is the one at stretch 1 after T (same cycles of dt / 2)
    def run(dt, stretch, cycles):
        s = Px4Smoother((0.0, 0.0, -2.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, -2.0), (50.0, 0.0, -2.0),
                        v_end=0.0, radius_m=0.2)
        for _ in range(cycles):
            s.step(dt, LIMITS, stretch)
        return s.pos + s.vel + s.acc
    assert run(DT, 0.5, 50) == pytest.approx(run(DT / 2, 1.0, 50), abs=1e-9)
    assert run(DT, 0.0, 50) == pytest.approx([0.0, 0.0, -2.0] + [0.0] * 6)  # frozen


def test_the_turn_speed_lock_carries_on_to_the_next_waypoints_trajectory():
    # PX4 has one PositionSmoothing whose _max_speed_previous outlives a waypoint switch
    # (PositionSmoothing.cpp:187-193): through the corner it turns at the speed it had, no faster
    body = SimpleNamespace(state=State(n_m=0.0, e_m=0.0, d_m=-2.0), limits=SimpleNamespace(traj_err_max_m=None),
                           leg_limits=lambda: LIMITS)
    first = Px4Fly(body, (30.0, 0.0, -2.0), v_end=0.55, radius_m=0.2, limits=LIMITS)
    while math.hypot(30.0 - first.smoother.pos[0], first.smoother.pos[1]) > 0.2:
        first.tick(body, DT)
    after = Px4Fly(body, (30.0, 30.0, -2.0), line_start=(30.0, 0.0, -2.0), radius_m=0.2, carry=first,
                   limits=LIMITS)
    assert after.smoother.speed_lock == pytest.approx(0.55, abs=0.01)
    past = max(after.tick(body, DT).pos[0] for _ in range(int(4.0 / DT)))
    assert past - 30.0 < 0.06  # without the lock it swung 0.09 m past the corner at 1 m/s


def test_a_short_next_leg_slows_the_corner():
    # TrajectoryConstraints.hpp:111-127 computeXYSpeedFromWaypoints<3>, recomputed every cycle
    # (PositionSmoothing.cpp:85-105): the speed through a corner is at most the one that still stops
    # at the next waypoint. A 90-degree bend at 0.5 m radius allows sqrt(0.5 * 3 * 0.5) = 0.87 m/s;
    # with the next waypoint 0.6 m on, PX4 passes the corner at the speed that stops in 0.6 m (0.38).
    # The fixed corner speed the emulator had ignored the next leg's length.
    corner = Px4Corner(traj_gain=0.5, radius_m=0.5, z_accept_m=0.8)
    at_corner = (4.999, 0.0, -2.0)
    assert px4_xy_speed_m_s(at_corner, (5.0, 0.0, -2.0), (5.0, 0.6, -2.0), LIMITS, corner) == \
        pytest.approx(px4_speed_from_distance(4.0, 3.0, 0.6, 0.0), abs=0.01)
    assert px4_xy_speed_m_s(at_corner, (5.0, 0.0, -2.0), (5.0, 4.0, -2.0), LIMITS, corner) == \
        pytest.approx(math.sqrt(0.5 * 3.0 * 0.5), abs=0.01)

    def passing_speed(nxt):
        s = Px4Smoother((0.0, 0.0, -2.0), (1.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, -2.0), (5.0, 0.0, -2.0),
                        v_end=0.87, radius_m=0.5, next_target=nxt, corner=corner)
        while s.pos[0] < 4.5:
            s.step(DT, LIMITS, 1.0)
        return math.hypot(s.vel[0], s.vel[1])
    assert passing_speed((5.0, 0.6, -2.0)) < passing_speed((5.0, 4.0, -2.0)) - 0.15


def test_a_next_waypoint_at_another_altitude_makes_the_corner_a_stop():
    # TrajectoryConstraints.hpp:76-86: no corner speed unless the target and the next point are within
    # NAV_MC_ALT_RAD of the trajectory's altitude
    corner = Px4Corner(traj_gain=0.5, radius_m=0.5, z_accept_m=0.8)
    assert px4_xy_speed_m_s((5.0, 0.0, -2.0), (5.0, 0.0, -2.0), (9.0, 4.0, -5.0), LIMITS, corner) == 0.0
