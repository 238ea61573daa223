"""The emulator's airframe and velocity controller (sitl/physics.py transition)."""
from __future__ import annotations

import math

import pytest

from sitl.personality import PX4_GAINS
from sitl.physics import Gains, Setpoint, State, inv_sqrt_controller, position_correction_xy, transition

FILTERED = Gains(vel_i=1.0, vel_d=0.5, vel_filt_hz=5.0)


def test_the_first_filtered_update_starts_at_the_raw_error_with_no_derivative():
    # AC_PID_2D::update_all (AC_PID_2D.cpp:82-86): a reset filter takes the error as it is, derivative 0
    state = State(d_m=-5.0)
    nxt = transition(state, Setpoint(pos=None, vel=(2.0, -1.0, 0.0)), FILTERED, 0.01)
    assert (nxt.err_n_m_s, nxt.err_e_m_s) == pytest.approx((2.0, -1.0))
    assert (nxt.derr_n_m_s2, nxt.derr_e_m_s2) == (0.0, 0.0)
    later = transition(nxt, Setpoint(pos=None, vel=(2.0, -1.0, 0.0)), FILTERED, 0.01)
    assert later.err_n_m_s < 2.0  # then it filters


def test_a_zero_time_step_leaves_the_filter_finite():
    # AC_PID_2D.cpp:91: the derivative only for dt > 0
    state = transition(State(d_m=-5.0), Setpoint(pos=None, vel=(1.0, 0.0, 0.0)), FILTERED, 0.01)
    nxt = transition(state, Setpoint(pos=None, vel=(2.0, 0.0, 0.0)), FILTERED, 0.0)
    assert all(math.isfinite(x) for x in (nxt.err_n_m_s, nxt.derr_n_m_s2, nxt.vn_m_s))


def test_a_large_position_error_asks_only_for_the_speed_that_stops_at_the_target():
    # AC_P_2D::update_all -> sqrt_controller (AP_Math/control.cpp:400-433): beyond accel / p^2 the
    # correction is sqrt(2 a (e - accel / (2 p^2))), below it p e; the error counts at most as far as
    # inv_sqrt_controller(speed) (AC_P_2D::set_limits)
    gains = Gains(pos_xy_accel_m_s2=2.5, pos_xy_speed_m_s=10.0)
    assert position_correction_xy(1.0, 0.0, gains) == pytest.approx((1.0, 0.0))
    n, e = position_correction_xy(6.0, 8.0, gains)  # 10 m away
    assert math.hypot(n, e) == pytest.approx(math.sqrt(2 * 2.5 * (10.0 - 1.25)))
    assert n / e == pytest.approx(6.0 / 8.0)
    far = position_correction_xy(100.0, 0.0, gains)[0]
    assert far == pytest.approx(10.0)  # clipped to the error that asks WPNAV_SPEED
    assert inv_sqrt_controller(10.0, 1.0, 2.5) == pytest.approx(21.25)


def test_transition_limits_the_correction_only_when_given_the_limits():
    state, sp = State(d_m=-5.0), Setpoint(pos=(10.0, 0.0, -5.0))
    plain = transition(state, sp, Gains(vel_p=0.1), 0.01)
    limited = transition(state, sp, Gains(vel_p=0.1, pos_xy_accel_m_s2=2.5), 0.01)
    assert plain.an_m_s2 == pytest.approx(0.1 * 10.0)  # PX4's MPC_XY_P: proportional
    assert limited.an_m_s2 == pytest.approx(0.1 * math.sqrt(2 * 2.5 * 8.75))


def test_px4s_airframe_answers_a_command_after_its_delay():
    # PX4 SIH (noise-free tlogs): the achieved acceleration follows the position controller's output
    # 0.1 s late and then with a 0.05 s lag (sitl/personality.py PX4_GAINS); the emulator had answered
    # at once
    airframe = Gains(vel_p=0.0, accel_delay_s=PX4_GAINS.accel_delay_s, accel_lag_s=PX4_GAINS.accel_lag_s)
    state, dt = State(d_m=-5.0, filter_reset=False), 0.02
    accel = []
    for _ in range(20):
        state = transition(state, Setpoint(pos=None, vel=(0.0, 0.0, 0.0), acc=(1.0, 0.0, 0.0)), airframe, dt)
        accel.append(state.an_m_s2)
    assert max(accel[:4]) == 0.0  # nothing for the first 0.08 s
    assert 0.2 < accel[5] < 0.6 and accel[-1] > 0.95  # then it comes, within the lag


def test_px4s_velocity_controller_damps_with_the_vehicles_acceleration():
    # PositionControl.cpp:147: acc_sp = P * vel_error + I - MPC_XY_VEL_D_ACC * vel_dot; with the vehicle
    # accelerating north, the same error commands less than without the D term
    moving = State(d_m=-5.0, an_m_s2=2.0, vel_dot_n_m_s2=2.0, filter_reset=False)
    sp = Setpoint(pos=None, vel=(1.0, 0.0, 0.0))
    with_d = transition(moving, sp, Gains(vel_d_meas=0.2), 0.02).an_m_s2
    without = transition(moving, sp, Gains(), 0.02).an_m_s2
    assert with_d == pytest.approx(without - 0.2 * 2.0)
    # and hovering in a steady wind (thrust against it, no acceleration) it adds nothing
    held = State(d_m=-5.0, an_m_s2=2.0, filter_reset=False)
    assert transition(held, sp, Gains(vel_d_meas=0.2), 0.02).an_m_s2 == pytest.approx(
        transition(held, sp, Gains(), 0.02).an_m_s2)
