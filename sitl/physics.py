"""Multicopter point-mass dynamics as a pure transition of state over a simulated time step.

``transition(state, setpoint, gains, dt, disturbance)`` returns the next ``State``; nothing here
keeps state between calls. The controller is ArduPilot's cascade in miniature: position error ->
velocity command (PSC_POSXY_P), velocity error -> acceleration (PSC_VELXY_P, and with ``vel_i``
the integrator PSC_VELXY_I, kept in the state), plus the guidance's velocity and acceleration
feed-forward, limited in tilt (acceleration) per axis. ``Gains`` also holds what the airframe
does with that command: still-air drag, a lag of the achieved acceleration behind the command,
and a turn of it (the personality chooses them; all 0 is a perfect airframe). The ground is the
plane ``d_m = 0`` (the EKF origin's altitude). Frames: local NED in metres.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

GRAVITY_M_S2 = 9.80665
WGS84_A_M = 6_378_137.0
WGS84_E2 = 6.69437999014e-3

Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class State:
    """Ground truth of the airframe. ``d_m`` is down, so altitude above the origin is ``-d_m``; the
    accelerations are what the thrust gives (drag and disturbances not included)."""

    n_m: float = 0.0
    e_m: float = 0.0
    d_m: float = 0.0
    vn_m_s: float = 0.0
    ve_m_s: float = 0.0
    vd_m_s: float = 0.0
    an_m_s2: float = 0.0
    ae_m_s2: float = 0.0
    ad_m_s2: float = 0.0
    yaw_rad: float = 0.0
    yaw_rate_rad_s: float = 0.0
    int_n_m_s2: float = 0.0  # the velocity controller's integrator (horizontal acceleration it adds)
    int_e_m_s2: float = 0.0
    err_n_m_s: float = 0.0   # the velocity controller's filtered error and its filtered derivative
    err_e_m_s: float = 0.0   # (only with Gains.vel_filt_hz > 0)
    derr_n_m_s2: float = 0.0
    derr_e_m_s2: float = 0.0
    filter_reset: bool = True  # the next update starts that filter afresh (AC_PID_2D's _reset_filter)
    # the horizontal accelerations commanded in the last Gains.accel_delay_s, oldest first (n, e pairs)
    acc_queue: tuple[tuple[float, float], ...] = ()
    # the vehicle's own horizontal acceleration over the last step (drag and disturbances included)
    vel_dot_n_m_s2: float = 0.0
    vel_dot_e_m_s2: float = 0.0

    @property
    def pos(self) -> Vec3:
        return (self.n_m, self.e_m, self.d_m)

    @property
    def vel(self) -> Vec3:
        return (self.vn_m_s, self.ve_m_s, self.vd_m_s)

    @property
    def alt_m(self) -> float:
        return -self.d_m

    @property
    def ground_speed_m_s(self) -> float:
        return math.hypot(self.vn_m_s, self.ve_m_s)

    @property
    def on_ground(self) -> bool:
        return self.d_m >= -0.02 and self.vd_m_s >= -0.05


@dataclass(frozen=True)
class Setpoint:
    """What the guidance asks for. ``pos`` components may be None (velocity control on that axis);
    ``pos=None`` altogether means velocity control on every axis. ``thrust=False``: motors idle."""

    pos: tuple[float | None, float | None, float | None] | None = None
    vel: Vec3 = (0.0, 0.0, 0.0)
    acc: Vec3 = (0.0, 0.0, 0.0)
    yaw_rad: float | None = None
    thrust: bool = True


@dataclass(frozen=True)
class Gains:
    pos_p: float = 1.0          # 1/s, PSC_POSXY_P
    vel_p: float = 2.0          # 1/s, PSC_VELXY_P
    pos_z_p: float = 1.0
    vel_z_p: float = 5.0
    accel_xy_max_m_s2: float = 9.8   # about ANGLE_MAX 30-45 deg
    accel_z_max_m_s2: float = 5.0
    yaw_rate_max_rad_s: float = math.radians(90.0)
    vel_i: float = 0.0              # 1/s^2, PSC_VELXY_I: integrator on the horizontal velocity error
    vel_imax_m_s2: float = 10.0     # PSC_VELXY_IMAX
    accel_lag_s: float = 0.0        # the horizontal acceleration follows the command with this lag
    drag_per_s: float = 0.0         # airframe drag in still air: -drag_per_s * horizontal velocity
    accel_turn_rad: float = 0.0     # the achieved horizontal acceleration is the command turned left by this
    vel_d: float = 0.0              # s, PSC_VELXY_D: on the filtered velocity error's derivative
    vel_filt_hz: float = 0.0        # PSC_VELXY_FLTE / FLTD: low-pass on the error and on its derivative (0: none)
    # ArduPilot's horizontal position correction is a square-root controller, not a plain P: beyond
    # pos_xy_accel_m_s2 / pos_p^2 it asks only for the speed that stops at the target with this
    # deceleration, and the error counts at most as far as the one that asks pos_xy_speed_m_s
    # (AC_P_2D::update_all, AP_Math/control.cpp sqrt_controller; AC_WPNav sets both to WPNAV_SPEED and
    # WPNAV_ACCEL, set_correction_speed_accel_xy). 0: proportional, unlimited.
    pos_xy_accel_m_s2: float = 0.0
    pos_xy_speed_m_s: float = 0.0
    # downwards, m/s^2: what the vertical acceleration falls short of its command by, so that the
    # vehicle hovers accel_z_sag_m_s2 / (pos_z_p x vel_z_p) under its altitude target
    accel_z_sag_m_s2: float = 0.0
    accel_delay_s: float = 0.0      # the horizontal acceleration is the command of this long ago (then accel_lag_s)
    vel_d_meas: float = 0.0         # s, PX4's MPC_XY_VEL_D_ACC: minus this times the vehicle's acceleration
                                    # (State.vel_dot_*, the last step's; MPC_VELD_LP's 5 Hz filter left out)


def transition(state: State, sp: Setpoint, gains: Gains, dt: float,
               disturbance_m_s2: Vec3 = (0.0, 0.0, 0.0)) -> State:
    """The state after ``dt`` seconds flying towards ``sp`` with an external acceleration."""
    if not sp.thrust:
        return _unpowered(state, dt)
    pos = state.pos
    vel = state.vel
    pos_sp = sp.pos if sp.pos is not None else (None, None, None)
    vcmd = []
    for axis in range(3):
        kp = gains.pos_z_p if axis == 2 else gains.pos_p
        target = pos_sp[axis]
        vcmd.append(sp.vel[axis] + (kp * (target - pos[axis]) if target is not None else 0.0))
    if gains.pos_xy_accel_m_s2 > 0 and pos_sp[0] is not None and pos_sp[1] is not None:
        corr_n, corr_e = position_correction_xy(pos_sp[0] - pos[0], pos_sp[1] - pos[1], gains)
        vcmd[0], vcmd[1] = sp.vel[0] + corr_n, sp.vel[1] + corr_e
    err_n, err_e = vcmd[0] - vel[0], vcmd[1] - vel[1]
    d_n = d_e = 0.0
    if gains.vel_filt_hz > 0 and not state.filter_reset:
        # AC_PID_2D::update_all (AC_PID_2D.cpp:87-94): the error, then its derivative (dt > 0 only), low-passed;
        # after a reset the raw error with derivative 0 (:82-86)
        k = _filter_alpha(gains.vel_filt_hz, dt)
        err_n, err_e = state.err_n_m_s + k * (err_n - state.err_n_m_s), state.err_e_m_s + k * (err_e - state.err_e_m_s)
        d_n, d_e = state.derr_n_m_s2, state.derr_e_m_s2
        if dt > 0:
            d_n += k * ((err_n - state.err_n_m_s) / dt - d_n)
            d_e += k * ((err_e - state.err_e_m_s) / dt - d_e)
    int_n, int_e = state.int_n_m_s2, state.int_e_m_s2
    if gains.vel_i > 0:
        int_n, int_e = _clip_xy(int_n + gains.vel_i * err_n * dt, int_e + gains.vel_i * err_e * dt,
                                gains.vel_imax_m_s2)
    an = sp.acc[0] + gains.vel_p * err_n + int_n + gains.vel_d * d_n
    ae = sp.acc[1] + gains.vel_p * err_e + int_e + gains.vel_d * d_e
    if gains.vel_d_meas:
        an -= gains.vel_d_meas * state.vel_dot_n_m_s2
        ae -= gains.vel_d_meas * state.vel_dot_e_m_s2
    ad = sp.acc[2] + gains.vel_z_p * (vcmd[2] - vel[2])
    an, ae = _clip_xy(an, ae, gains.accel_xy_max_m_s2)
    queue = state.acc_queue
    if gains.accel_delay_s > 0 and dt > 0:
        steps = max(int(round(gains.accel_delay_s / dt)), 1)
        # a fresh state (after the ground, or built in the air) has no history: its acceleration stands in
        queue = ((state.an_m_s2, state.ae_m_s2),) * max(steps - len(queue), 0) + queue
        queue = (queue + ((an, ae),))[-(steps + 1):]
        an, ae = queue[0]
    if gains.accel_lag_s > 0:  # the tilt (and with it the acceleration) takes time to change
        k = min(dt / gains.accel_lag_s, 1.0)
        an, ae = state.an_m_s2 + k * (an - state.an_m_s2), state.ae_m_s2 + k * (ae - state.ae_m_s2)
    ad = min(max(ad, -gains.accel_z_max_m_s2), gains.accel_z_max_m_s2)
    an_true, ae_true = an, ae
    if gains.accel_turn_rad:  # turned anticlockwise seen from above: north towards west
        c, s_ = math.cos(gains.accel_turn_rad), math.sin(gains.accel_turn_rad)
        an_true, ae_true = c * an + s_ * ae, -s_ * an + c * ae
    vn = vel[0] + (an_true - gains.drag_per_s * vel[0] + disturbance_m_s2[0]) * dt
    ve = vel[1] + (ae_true - gains.drag_per_s * vel[1] + disturbance_m_s2[1]) * dt
    vd = vel[2] + (ad + gains.accel_z_sag_m_s2 + disturbance_m_s2[2]) * dt
    n = pos[0] + vn * dt
    e = pos[1] + ve * dt
    d = pos[2] + vd * dt
    if d > 0.0:  # the ground (which also holds the integrator, as ArduPilot relaxes it when landed)
        d, vd = 0.0, min(vd, 0.0)
        vn *= max(0.0, 1.0 - 5.0 * dt)
        ve *= max(0.0, 1.0 - 5.0 * dt)
        int_n = int_e = 0.0
    yaw, yaw_rate = _yaw_step(state.yaw_rad, sp.yaw_rad, gains.yaw_rate_max_rad_s, dt)
    return State(n, e, d, vn, ve, vd, an, ae, ad, yaw, yaw_rate, int_n, int_e, err_n, err_e, d_n, d_e,
                 filter_reset=False, acc_queue=queue,
                 vel_dot_n_m_s2=(vn - vel[0]) / dt if dt > 0 else state.vel_dot_n_m_s2,
                 vel_dot_e_m_s2=(ve - vel[1]) / dt if dt > 0 else state.vel_dot_e_m_s2)


def position_correction_xy(err_n_m: float, err_e_m: float, gains: Gains) -> tuple[float, float]:
    """The velocity the horizontal position error asks for (AC_P_2D::update_all): the error
    limited in length to inv_sqrt_controller(pos_xy_speed_m_s), then sqrt_controller."""
    err = math.hypot(err_n_m, err_e_m)
    if err <= 0.0:
        return 0.0, 0.0
    p, accel = gains.pos_p, gains.pos_xy_accel_m_s2
    if gains.pos_xy_speed_m_s > 0:
        err_max = inv_sqrt_controller(gains.pos_xy_speed_m_s, p, accel)
        err_n_m, err_e_m = _clip_xy(err_n_m, err_e_m, err_max)
        err = min(err, err_max)
    linear_m = accel / (p * p)
    speed = p * err if err <= linear_m else math.sqrt(2.0 * accel * (err - linear_m / 2.0))
    return err_n_m * speed / err, err_e_m * speed / err


def inv_sqrt_controller(output: float, p: float, accel: float) -> float:
    """The error at which the square-root controller asks for ``output`` (AP_Math/control.cpp
    inv_sqrt_controller, p and accel > 0): output / p below the linear speed accel / p, else
    accel / (2 p^2) + output^2 / (2 accel). For a speed it is ArduPilot's stopping distance."""
    if output < accel / p:
        return output / p
    return accel / (2.0 * p * p) + output * output / (2.0 * accel)


def _filter_alpha(cutoff_hz: float, dt: float) -> float:
    """AP's low-pass alpha (calc_lowpass_alpha_dt): dt / (dt + 1 / (2 pi f))."""
    return dt / (dt + 1.0 / (2.0 * math.pi * cutoff_hz))


def _clip_xy(x: float, y: float, limit: float) -> tuple[float, float]:
    norm = math.hypot(x, y)
    if norm > limit:
        return x * limit / norm, y * limit / norm
    return x, y


def _unpowered(state: State, dt: float) -> State:
    if state.d_m >= 0.0:
        return replace(state, d_m=0.0, vn_m_s=0.0, ve_m_s=0.0, vd_m_s=0.0, an_m_s2=0.0,
                       ae_m_s2=0.0, ad_m_s2=0.0, yaw_rate_rad_s=0.0, int_n_m_s2=0.0, int_e_m_s2=0.0,
                       err_n_m_s=0.0, err_e_m_s=0.0, derr_n_m_s2=0.0, derr_e_m_s2=0.0, filter_reset=True,
                       acc_queue=(), vel_dot_n_m_s2=0.0, vel_dot_e_m_s2=0.0)
    vd = state.vd_m_s + GRAVITY_M_S2 * dt
    d = min(state.d_m + vd * dt, 0.0)
    return replace(state, d_m=d, vd_m_s=vd if d < 0.0 else 0.0, ad_m_s2=GRAVITY_M_S2)


def _yaw_step(yaw: float, target: float | None, rate_max: float, dt: float) -> tuple[float, float]:
    if target is None:
        return yaw, 0.0
    err = wrap_pi(target - yaw)
    step = min(max(err, -rate_max * dt), rate_max * dt)
    return wrap_pi(yaw + step), step / dt if dt > 0 else 0.0


def wrap_pi(angle: float) -> float:
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


def attitude_from_accel(state: State) -> tuple[float, float]:
    """(roll, pitch) in radians that produce the state's horizontal acceleration."""
    c, s = math.cos(state.yaw_rad), math.sin(state.yaw_rad)
    fwd = c * state.an_m_s2 + s * state.ae_m_s2
    right = -s * state.an_m_s2 + c * state.ae_m_s2
    return math.atan2(right, GRAVITY_M_S2), -math.atan2(fwd, GRAVITY_M_S2)


# -- geodesy: local NED around an origin (lat, lon, alt AMSL) ---------------------------------------
def _radii_m(lat_deg: float) -> tuple[float, float]:
    s = math.sin(math.radians(lat_deg))
    w = math.sqrt(1.0 - WGS84_E2 * s * s)
    meridian = WGS84_A_M * (1.0 - WGS84_E2) / (w ** 3)
    prime = WGS84_A_M / w
    return meridian, prime


def ned_to_geodetic(n_m: float, e_m: float, d_m: float,
                    origin: tuple[float, float, float]) -> tuple[float, float, float]:
    """(lat_deg, lon_deg, alt_m AMSL) of a local NED point (tangent-plane approximation)."""
    lat0, lon0, alt0 = origin
    rm, rn = _radii_m(lat0)
    lat = lat0 + math.degrees(n_m / rm)
    lon = lon0 + math.degrees(e_m / (rn * math.cos(math.radians(lat0))))
    return lat, lon, alt0 - d_m


def geodetic_to_ned(lat_deg: float, lon_deg: float, alt_m: float,
                    origin: tuple[float, float, float]) -> Vec3:
    lat0, lon0, alt0 = origin
    rm, rn = _radii_m(lat0)
    n = math.radians(lat_deg - lat0) * rm
    e = math.radians(lon_deg - lon0) * rn * math.cos(math.radians(lat0))
    return n, e, alt0 - alt_m
