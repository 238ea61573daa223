"""PX4 1.15's trajectory in the emulator (sitl/trajectory.py Px4Smoother, PositionSmoothing every
cycle): it slows for a stop from far off, rounds a bend outside its corner, and runs slower while
the vehicle lags it (docs/px4-sih.md, "SIH without its noise")."""
from __future__ import annotations

import math

import pytest

from sitl.trajectory import Limits3, Px4Smoother, px4_speed_from_distance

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
