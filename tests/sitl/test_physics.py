"""The emulator's airframe and velocity controller (sitl/physics.py transition)."""
from __future__ import annotations

import math

import pytest

from sitl.personality import PX4_GAINS
from sitl.physics import Gains, Setpoint, State, transition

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
