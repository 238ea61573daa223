"""The emulator's airframe and velocity controller (sitl/physics.py transition)."""
from __future__ import annotations

import math

import pytest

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
