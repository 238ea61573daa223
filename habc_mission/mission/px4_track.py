"""PX4's flown track through a mission's waypoints: corner speed, switch at the acceptance radius,
and the swing outside a bend that follows (issue 14).

    px4_corner_speed_m_s(before, corner, after, *, cruise_m_s, radius_m) -> m/s
    px4_track(waypoints, speed_m_s, *, radius_m, stops=(), hold_s=1, rests=(), start_velocity_m_s=...,
              start_integrator_m_s2=...) -> Px4Track
    px4_integrator_estimate(integrator_m_s2, velocity_m_s, dt_s) -> (ax, ay)

PX4 1.15 flies a mission's waypoints unlike ArduPilot's S-curve blend (mission.corner_cut), which
cuts inside a bend: it flies each leg straight at a waypoint, slowed to its corner speed
(src/lib/motion_planning/TrajectoryConstraints.hpp:76-91 computeStartXYSpeedFromWaypoints ->
src/lib/mathlib/math/TrajMath.hpp:87 computeMaxSpeedInWaypoint: sqrt(MPC_XY_TRAJ_P MPC_ACC_HOR R
tan(alpha / 2)), alpha the angle at the waypoint between its two legs, R the acceptance radius;
0 when the next waypoint is within R: ``waypoint_overlap``), and the navigator takes the next item
once the vehicle is within the item's acceptance radius (src/modules/navigator/mission_block.cpp:
331-338, a multicopter takes the item's param2 when set; :668-670 hands it to the setpoint
triplet the corner speed uses). From there the new leg heads for the next waypoint while the
vehicle still moves along the old one at its corner speed: the position controller brings that
velocity round (MPC_XY_P 0.95, MPC_XY_VEL_P_ACC 1.8: src/modules/mc_pos_control/
multicopter_position_control_gain_params.c:58, 84), so the vehicle swings outside the new leg,
the farther the shorter that leg (its line, from where the vehicle switched, meets the planned
leg only at its end). The emulator's PX4 (sitl/modes.py ``_start_waypoint``,
``_within_acceptance``) follows the same sources; README ("In-flight replanning", session 7)
and ``tools/px4_corner_fit.py`` compare the two.

The model (``px4_track``): a point vehicle following PX4's setpoints. The setpoint is PX4's one
PositionSmoothing (lib/motion_planning/PositionSmoothing.cpp; ``_smoothing_step``), its state carried
from waypoint to waypoint: it heads for the waypoint (or, turning, the L1 point on the leg's line
from the previous waypoint) at the speed that reaches it at its corner speed (0 where it holds or
stops: a hold time, the goal, a next leg shorter than the radius), recomputed every cycle from the
trajectory's position and the next waypoint (computeXYSpeedFromWaypoints<3>, so a short next leg
slows the corner), jerk-limited (MPC_JERK_AUTO 4 m/s^3, MPC_ACC_HOR 3 m/s^2), in time slowed by the
vehicle's lag (MPC_XY_ERR_MAX); so the setpoint itself rounds a bend outside it. The vehicle follows
it at PX4's gains (PositionControl.cpp:147: PI on velocity, the integrator MPC_XY_VEL_I_ACC 0.4, D
on the measured acceleration MPC_XY_VEL_D_ACC 0.2) through SIH's airframe, which achieves the
commanded acceleration 0.1 s late and then with a 0.05 s lag, against its drag (1/s), which leaves
it 0.2-0.3 m behind at cruise and, through the integrator, carries it on past a held corner. The
same as the emulator's PX4 (sitl/physics.py transition with PX4_GAINS, sitl/trajectory.py
Px4Smoother), written again here: the planner does not import the emulator. The next leg begins once
the vehicle is within the radius of a waypoint it passes; a hold counts from entering the radius
(mission_block.cpp:443-448); a stop without one ends when the setpoint has arrived. Off its line by
more than the radius it heads for the line's closest point (PX4's offtrack rule,
FlightTaskAuto.cpp:626-700). Integrated at ``STEP_S``. A track flown from a moving vehicle (a swap's
rejoin) starts with the velocity integrator the vehicle has then (``start_integrator_m_s2``, from
:func:`px4_integrator_estimate`): PX4 never resets it in flight, a new mission included
(mc_pos_control/MulticopterPositionControl.cpp:465-473 resets it only before takeoff), and from zero
the modelled vehicle slowed at once against the drag while the real one was pushed on along its
earlier heading. Against the emulator's PX4 (``python tools/px4_corner_fit.py``): README, "In-flight
replanning", session 7 "px4refit" and session 9 "px4model" (after px4fid's airframe and corner speed).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..planning.kernel import kernel

# PX4 1.15 defaults (src/modules/mc_pos_control/multicopter_position_control_gain_params.c:58, 84;
# multicopter_autonomous_params.c:103, 114; replan's PX4 stop uses the same two limits)
PX4_XY_P = 0.95  # MPC_XY_P, 1/s
PX4_XY_VEL_P = 1.8  # MPC_XY_VEL_P_ACC, 1/s
PX4_ACCEL_M_S2 = 3.0  # MPC_ACC_HOR
PX4_JERK_M_S3 = 4.0  # MPC_JERK_AUTO
PX4_TRAJ_P = 0.5  # MPC_XY_TRAJ_P
PX4_XY_VEL_I = 0.4  # MPC_XY_VEL_I_ACC, 1/s^2 (multicopter_position_control_gain_params.c)
# SIH's airframe (PX4 1.15 simulator_sih/sih_params.c:53, 215): mass 1 kg, linear drag SIH_KDV 1 N/(m/s);
# with no feed-forward for it the vehicle lags its setpoint by 0.2-0.3 m at 0.8-0.9 m/s (docs/px4-sih.md)
PX4_DRAG_PER_S = 1.0
# MPC_XY_VEL_D_ACC (multicopter_position_control_gain_params.c:137): PositionControl.cpp:147 subtracts it
# times the vehicle's measured acceleration (no filter in the emulator's PX4, sitl/physics.py)
PX4_XY_VEL_D = 0.2
# SIH's attitude loop and motors (simulator_sih): the achieved horizontal acceleration is the command of
# this long ago, then a first-order lag of this (fitted on noise-free PX4 1.15.4 SIH, docs/px4-sih.md;
# the emulator's PX4_GAINS accel_delay_s / accel_lag_s)
PX4_ACCEL_DELAY_S = 0.1
PX4_ACCEL_LAG_S = 0.05
# the horizontal acceleration the tilt allows (MPC_TILTMAX_AIR 45 degrees: g tan 45; the emulator's clip)
PX4_ACCEL_XY_MAX_M_S2 = 9.8
PX4_XY_ERR_MAX_M = 2.0  # MPC_XY_ERR_MAX (multicopter_autonomous_params.c)
PX4_L1_M = 5.0  # PositionSmoothing::_getL1Point: l1 = max(acceptance radius, 5 m)
# the takeoff before the first leg (multicopter_autonomous_params.c, navigator_params.c): the climb at
# MPC_TKO_SPEED, accelerating at MPC_TKO_SPEED / MPC_TKO_RAMP_T (FlightTaskAuto.cpp:828-834, below
# MPC_LAND_ALT1 10 m), the first leg taken within NAV_MC_ALT_RAD of the altitude (at most half of it:
# the emulator's _verify_takeoff, measured on 1.15.4 SIH at 1.2-1.4 m of a 2 m takeoff); on the leg
# the climb's end at MPC_Z_V_AUTO_UP / MPC_ACC_UP_MAX-MPC_ACC_DOWN_MAX
PX4_TKO_SPEED_M_S = 1.5
PX4_TKO_RAMP_S = 3.0
PX4_ALT_RAD_M = 0.8
PX4_Z_SPEED_UP_M_S = 3.0
PX4_ACCEL_Z_M_S2 = 3.0
_ACCURACY_M_S = 0.5  # TrajectoryConstraints.hpp clampToXYNorm / clampToZNorm's accuracy
PX4_RETARGET_S = 0.1  # off its line: how often the target moves to the line's closest point (the emulator's rate)
STEP_S = 0.02  # integration step of the model
# The first leg starts this long after the takeoff's altitude is accepted: the navigator runs every
# 50 ms (navigator_main.cpp:178) and the new triplet reaches FlightTaskAuto a cycle later; measured on
# PX4 1.15.4 SIH, 22 flights: median 0.10 s; 0.08 s here as in the emulator (sitl/modes.py
# PX4_TAKEOFF_SWITCH_S), whose first leg then starts a step later, like this model's. Started at once,
# the model's first leg began lower and cut the first bend 0.09 m more than the emulator (0.346 m
# against 0.258 m in test_px4_track's first bend after the takeoff; 0.08 s: within 0.03 m).
PX4_TAKEOFF_SWITCH_S = 0.08
_DELAY_STEPS = max(int(round(PX4_ACCEL_DELAY_S / STEP_S)), 1)
MAX_SETTLE_S = 10.0  # a stop that has not settled within the radius by then is taken as reached
HOLD_S_DEFAULT = 1.0
# How PX4's velocity integrator follows the drag it makes up for: with the setpoint tracked, PositionControl.cpp
# :147 (acceleration = P x velocity error + integrator) against the drag gives velocity error = (drag x v -
# integrator) / MPC_XY_VEL_P_ACC, and :201 (integrator += MPC_XY_VEL_I_ACC x error x dt) makes the integrator a
# first-order lag of drag x v with this time constant (4.5 s)
PX4_INTEGRATOR_LAG_S = PX4_XY_VEL_P / PX4_XY_VEL_I


def px4_corner_speed_m_s(before, corner, after, *, cruise_m_s: float, radius_m: float,
                         accel_m_s2: float = PX4_ACCEL_M_S2, traj_p: float = PX4_TRAJ_P) -> float:
    """The speed PX4 passes ``corner`` at from ``before`` on to ``after`` (module docstring): 0 when
    the next leg is shorter than the radius (TrajectoryConstraints.hpp's waypoint overlap)."""
    u = np.asarray(corner, float) - np.asarray(before, float)
    w = np.asarray(corner, float) - np.asarray(after, float)
    nu, nw = float(np.hypot(*u)), float(np.hypot(*w))
    if nu < 1e-3 or nw < max(radius_m, 1e-3):
        return 0.0
    alpha = min(math.acos(max(-1.0, min(1.0, float(u @ w) / (nu * nw)))), math.pi - 1e-6)
    return min(float(cruise_m_s), math.sqrt(max(traj_p * accel_m_s2 * radius_m * math.tan(alpha / 2.0), 0.0)))


@dataclass(frozen=True)
class Px4Track:
    """The modelled track: points (m, 2), the waypoint index each point's leg flies to (1..n-1),
    and the arc length of the planned path each point lies at (its projection on that leg)."""

    points: np.ndarray
    leg_to: np.ndarray
    s: np.ndarray


@kernel(inline=True)
def _tracked(vel: float, acc: float, target: float, accel: float, dt: float) -> float:
    """One axis of VelocitySmoothing's jerk-limited tracking of a velocity target (the emulator's
    sitl/trajectory.py _track): the acceleration after a step of ``dt``."""
    gap = target - vel
    want = 0.0
    if abs(gap) > 1e-9:
        want = math.copysign(min(accel, math.sqrt(2.0 * PX4_JERK_M_S3 * abs(gap))), gap)
    step = want - acc
    return acc + (step if abs(step) <= PX4_JERK_M_S3 * dt else math.copysign(PX4_JERK_M_S3 * dt, step))


@kernel(inline=True)
def _speed_from_distance(distance_m: float, final_m_s: float, accel: float) -> float:
    """TrajMath.hpp:61-71 computeMaxSpeedFromDistance: the speed from which PX4 still reaches
    ``final_m_s`` within ``distance_m`` (v^2 + (4 a^2 / j) v = 2 a d + v_final^2)."""
    b = 4.0 * accel * accel / PX4_JERK_M_S3
    c = -2.0 * accel * max(distance_m, 0.0) - final_m_s * final_m_s
    return max(0.5 * (-b + math.sqrt(b * b - 4.0 * c)), final_m_s)


@kernel(inline=True)
def _start_speed(px: float, py: float, gx: float, gy: float, nx: float, ny: float, exit_m_s: float,
                 cruise: float, radius_m: float, level: bool) -> float:
    """TrajectoryConstraints.hpp:70-99 computeStartXYSpeedFromWaypoints: the speed at (px, py) that
    reaches the target (gx, gy) at the speed of its turn towards (nx, ny), at most ``exit_m_s``; 0
    there where the next point is within the radius or the trajectory is not yet ``level`` with the
    target (farther than NAV_MC_ALT_RAD: the end of a takeoff's climb)."""
    d_next = math.hypot(gx - nx, gy - ny)
    at_target = 0.0
    if d_next > 0.001 and d_next >= radius_m and level:
        ux, uy = gx - px, gy - py
        nu = math.hypot(ux, uy)
        cos_alpha = (ux * (gx - nx) + uy * (gy - ny)) / (nu * d_next) if nu > 0.0 else 0.0  # unit_or_zero
        alpha = min(max(math.acos(max(-1.0, min(1.0, cos_alpha))), 0.0), math.pi - 1e-6)
        turn = math.sqrt(max(PX4_TRAJ_P * PX4_ACCEL_M_S2 * radius_m * math.tan(alpha / 2.0), 0.0))
        at_target = min(turn, exit_m_s, cruise)
    return min(cruise, _speed_from_distance(math.hypot(px - gx, py - gy), at_target, PX4_ACCEL_M_S2))


@kernel(inline=True)
def _waypoints_speed(px: float, py: float, gx: float, gy: float, nx: float, ny: float, cruise: float,
                     radius_m: float, level: bool) -> float:
    """TrajectoryConstraints.hpp:111-127 computeXYSpeedFromWaypoints<3> on (trajectory position,
    target, next), as PositionSmoothing.cpp:85-105 (_getMaxXYSpeed) asks it every cycle: backwards
    from a stop at the next point, so the speed through the target also still stops at the next one
    (a short next leg slows the corner), and the turn's angle is the one from where the trajectory
    is (the emulator's sitl/trajectory.py px4_xy_speed_m_s)."""
    exit_m_s = _start_speed(gx, gy, nx, ny, nx, ny, 0.0, cruise, radius_m, True)
    return _start_speed(px, py, gx, gy, nx, ny, exit_m_s, cruise, radius_m, level)


@kernel
def _take_off(climb_m: float, dt: float):
    """The takeoff's climb to ``climb_m`` (vertical only, at the takeoff ramp's limits) until the
    first leg is taken, PX4_TAKEOFF_SWITCH_S after it came within min(NAV_MC_ALT_RAD, half the
    climb) of the altitude: the
    trajectory's (height relative to the altitude, climb rate, vertical acceleration) then."""
    z, vz, az = -climb_m, 0.0, 0.0
    accel = min(PX4_ACCEL_Z_M_S2, PX4_TKO_SPEED_M_S / PX4_TKO_RAMP_S)
    below = min(PX4_ALT_RAD_M, 0.5 * climb_m)
    switch_steps = math.ceil(PX4_TAKEOFF_SWITCH_S / dt - 1e-9)  # climbed on once the altitude is accepted
    left = -1  # steps still to climb, once the altitude was accepted
    for _ in range(int(60.0 / dt)):
        if left < 0 and z > -below:
            left = switch_steps
        if left == 0:
            break
        if left > 0:
            left -= 1
        az = _tracked(vz, az, min(PX4_TKO_SPEED_M_S, _speed_from_distance(-z, 0.0, accel)), accel, dt)
        vz += az * dt
        z += vz * dt
    return z, vz, az


@kernel(inline=True)
def _clamped(vx: float, vy: float, vz: float, xy_limit: float, z_limit: float):
    """TrajectoryConstraints.hpp clampToXYNorm then clampToZNorm (the emulator's _clamp_norm):
    over the limit on its axes, the whole vector scales (only those axes when both are small)."""
    size = math.hypot(vx, vy)
    if size > xy_limit and size > 1e-9:
        k = xy_limit / size
        vx, vy = vx * k, vy * k
        if not (xy_limit < _ACCURACY_M_S and size < _ACCURACY_M_S):
            vz *= k
    size = abs(vz)
    if size > z_limit and size > 1e-9:
        k = z_limit / size
        vz *= k
        if not (z_limit < _ACCURACY_M_S and size < _ACCURACY_M_S):
            vx, vy = vx * k, vy * k
    return vx, vy, vz


@kernel(inline=True)
def _smoothing_step(state, dt: float, fx: float, fy: float, gx: float, gy: float, cruise: float,
                    radius_m: float, x: float, y: float, nx: float, ny: float, has_next: bool) -> None:
    """One cycle of PX4's one PositionSmoothing (lib/motion_planning/PositionSmoothing.cpp),
    ``state`` = [x, y, vx, vy, ax, ay, speed lock (-1: none), z, vz, az] carried from one
    waypoint to the next: the velocity target points at the waypoint (gx, gy), or, while the
    trajectory turns (_isTurning: over 0.2 m/s and over 11.5 degrees off the direction to a
    waypoint farther than the radius), at the L1 point 5 m ahead on the line from (fx, fy)
    (_getL1Point), at the speed that still reaches the waypoint at its corner speed towards the
    next point (nx, ny) (``has_next``; recomputed every cycle: _waypoints_speed) or stops there
    (locked while turning), and the trajectory follows it jerk-limited (VelocitySmoothing), in time slowed by
    how far the vehicle (x, y) is behind (_generateTrajectory, MPC_XY_ERR_MAX). So the setpoint
    itself rounds a bend outside it. While a takeoff's climb ends (z, vz, az) the velocity target
    is 3D (towards the waypoint's altitude at hypot(xy, z speed), clamped to each, the whole vector
    scaled: _generateVelocitySetpoint), so near the altitude the slow vertical speed holds the
    horizontal one back, as PX4 and the emulator's PX4 do (its horizontal speed fell to 0.26 m/s
    before a first bend 1.2 m on, paper case6)."""
    px, py, vx, vy = state[0], state[1], state[2], state[3]
    dn, de = gx - px, gy - py
    dist, speed = math.hypot(dn, de), math.hypot(vx, vy)
    if has_next:
        xy_speed = _waypoints_speed(px, py, gx, gy, nx, ny, cruise, radius_m, abs(state[7]) < PX4_ALT_RAD_M)
    else:
        xy_speed = min(cruise, _speed_from_distance(dist, 0.0, PX4_ACCEL_M_S2))
    if speed > 0.2 and dist > radius_m and (vx * dn + vy * de) / (speed * dist) < 0.98:
        if state[6] >= 0.0:
            xy_speed = min(state[6], xy_speed)
        ux, uy = gx - fx, gy - fy
        length = math.hypot(ux, uy)
        if length > 1e-6:
            ux, uy = ux / length, uy / length
            along = (px - fx) * ux + (py - fy) * uy
            cx, cy = fx + ux * along, fy + uy * along
            cross = math.hypot(cx - px, cy - py)
            l1 = max(radius_m, PX4_L1_M)
            ahead = math.sqrt(l1 * l1 - cross * cross) if l1 > cross else 0.0
            dn, de = cx + ahead * ux - px, cy + ahead * uy - py
    else:
        state[6] = xy_speed
    norm = math.hypot(dn, de)
    tx, ty = (dn / norm * xy_speed, de / norm * xy_speed) if norm > 1e-6 else (0.0, 0.0)
    ex, ey = px - x, py - y
    stretch = 1.0 if ex * vx + ey * vy < 0.0 else 1.0 - min(math.hypot(ex, ey) / PX4_XY_ERR_MAX_M, 1.0)
    t = dt * stretch
    if abs(state[7]) > 1e-4 or abs(state[8]) > 1e-4 or abs(state[9]) > 1e-4:
        dz = -state[7]
        z_speed = min(PX4_Z_SPEED_UP_M_S, _speed_from_distance(abs(dz), 0.0, PX4_ACCEL_Z_M_S2))
        norm3 = math.sqrt(dn * dn + de * de + dz * dz)
        vz_target = 0.0
        if norm3 > 1e-6:
            total = math.hypot(xy_speed, z_speed)
            tx, ty, vz_target = _clamped(dn / norm3 * total, de / norm3 * total, dz / norm3 * total, xy_speed, z_speed)
        state[9] = _tracked(state[8], state[9], vz_target, PX4_ACCEL_Z_M_S2, t)
        state[8] += state[9] * t
        state[7] += state[8] * t
        if abs(state[7]) < 1e-4 and abs(state[8]) < 1e-3:
            state[7] = state[8] = state[9] = 0.0
    gx_, gy_ = tx - vx, ty - vy
    gap = math.hypot(gx_, gy_)
    want = min(PX4_ACCEL_M_S2, math.sqrt(2.0 * PX4_JERK_M_S3 * gap)) / gap if gap > 1e-9 else 0.0
    dax, day = gx_ * want - state[4], gy_ * want - state[5]
    da = math.hypot(dax, day)
    k = min(1.0, PX4_JERK_M_S3 * t / da) if da > 1e-12 else 1.0
    state[4] += k * dax
    state[5] += k * day
    state[2] = vx + state[4] * t
    state[3] = vy + state[5] * t
    state[0] = px + state[2] * t
    state[1] = py + state[3] * t


@kernel(inline=True)
def _grown(a, n: int):
    if n < a.shape[0]:
        return a
    b = np.empty(2 * a.shape[0], a.dtype)
    b[:a.shape[0]] = a
    return b


# The carried state of the modelled flight between legs (_fly_leg): the vehicle's position, velocity,
# PX4's velocity integrator, the achieved acceleration, the ring of delayed commands' next slot, then
# PositionSmoothing's state (_smoothing_step) and the ring itself
CARRY_X, CARRY_Y, CARRY_VX, CARRY_VY, CARRY_IX, CARRY_IY, CARRY_AX, CARRY_AY, CARRY_SLOT = range(9)
CARRY_STATE = 9  # 10 values: _smoothing_step's state
CARRY_QUEUE = CARRY_STATE + 10  # 2 x _DELAY_STEPS values: the commands on their way (x, y per step)
CARRY_SIZE = CARRY_QUEUE + 2 * _DELAY_STEPS


@kernel
def _fly_start(x: float, y: float, v0x: float, v0y: float, climb_m: float, i0x: float, i0y: float):
    """The carry (CARRY_*) at the start (x, y): moving at (v0x, v0y) with PX4's integrator (i0x, i0y),
    after a takeoff's climb to ``climb_m`` (0: none)."""
    carry = np.zeros(CARRY_SIZE)
    carry[CARRY_X], carry[CARRY_Y], carry[CARRY_VX], carry[CARRY_VY] = x, y, v0x, v0y
    carry[CARRY_IX], carry[CARRY_IY] = i0x, i0y
    state = carry[CARRY_STATE:CARRY_QUEUE]
    state[0], state[1], state[2], state[3], state[6] = x, y, v0x, v0y, -1.0
    if climb_m > 0:
        state[7], state[8], state[9] = _take_off(climb_m, STEP_S)
    # a moving start holds its speed against the drag (telemetry gives no acceleration)
    carry[CARRY_AX], carry[CARRY_AY] = PX4_DRAG_PER_S * v0x, PX4_DRAG_PER_S * v0y
    for j in range(_DELAY_STEPS):
        carry[CARRY_QUEUE + 2 * j], carry[CARRY_QUEUE + 2 * j + 1] = carry[CARRY_AX], carry[CARRY_AY]
    return carry


@kernel
def _fly_leg(corners, radii, stop_flags, hold_flags, speed_m_s: float, hold_s: float, offsets, carry, k: int,
             xs, ys, legs, along, m: int):
    """The leg to waypoint ``k`` flown from ``carry`` (updated in place), its points appended to
    (xs, ys, legs, along) from index ``m``: (xs, ys, legs, along, m) after it (the arrays grown as
    needed). Leg k reads corners k-1, k (and k+1 unless it stops at k), radii[k], the flags at k,
    offsets[k - 1] and the carry: nothing else of the path."""
    n = corners.shape[0]
    dt, kp, kv, ki, kd = STEP_S, PX4_XY_P, PX4_XY_VEL_P, PX4_XY_VEL_I, PX4_XY_VEL_D
    x, y, vx, vy = carry[CARRY_X], carry[CARRY_Y], carry[CARRY_VX], carry[CARRY_VY]
    ix, iy, ax, ay = carry[CARRY_IX], carry[CARRY_IY], carry[CARRY_AX], carry[CARRY_AY]
    slot = int(carry[CARRY_SLOT])
    state = carry[CARRY_STATE:CARRY_QUEUE]
    # the achieved horizontal acceleration and the commands still on their way to it (a ring, oldest at ``slot``)
    queue = carry[CARRY_QUEUE:]
    lag = min(dt / PX4_ACCEL_LAG_S, 1.0)
    radius_k = radii[k]  # the item flown to: its own acceptance radius
    r2 = radius_k * radius_k
    tx, ty = corners[k, 0], corners[k, 1]
    ax_, ay_ = corners[k - 1, 0], corners[k - 1, 1]
    stop_here = k == n - 1 or stop_flags[k]
    lx, ly = tx - ax_, ty - ay_
    leg_len2 = lx * lx + ly * ly
    leg_len = math.sqrt(leg_len2)
    wait_s = hold_s if hold_flags[k] else 0.0
    limit = math.hypot(tx - x, ty - y) / max(min(speed_m_s, 1e9), 0.05) * 4.0 + wait_s + MAX_SETTLE_S
    t, arrived = 0.0, -1.0
    nx, ny = (tx, ty) if stop_here else (corners[k + 1, 0], corners[k + 1, 1])
    gx, gy, fx, fy, offtrack_t = tx, ty, ax_, ay_, -1.0
    next_x, next_y, has_next = nx, ny, not stop_here
    while t < limit:
        t += dt
        _smoothing_step(state, dt, fx, fy, gx, gy, speed_m_s, radius_k, x, y, next_x, next_y,
                        has_next)
        # PX4's cascade (PositionControl.cpp:147): velocity setpoint + P on position, then PI on velocity,
        # D on the vehicle's acceleration, plus the feed-forward; SIH's airframe answers it late (the
        # delay, then the lag) against its drag
        ex, ey = state[2] + kp * (state[0] - x) - vx, state[3] + kp * (state[1] - y) - vy
        ix, iy = ix + ki * ex * dt, iy + ki * ey * dt
        cx = state[4] + kv * ex + ix - kd * (ax - PX4_DRAG_PER_S * vx)
        cy = state[5] + kv * ey + iy - kd * (ay - PX4_DRAG_PER_S * vy)
        size = math.hypot(cx, cy)
        if size > PX4_ACCEL_XY_MAX_M_S2:
            cx, cy = cx * PX4_ACCEL_XY_MAX_M_S2 / size, cy * PX4_ACCEL_XY_MAX_M_S2 / size
        late_x, late_y = queue[2 * slot], queue[2 * slot + 1]
        queue[2 * slot], queue[2 * slot + 1] = cx, cy
        slot = (slot + 1) % _DELAY_STEPS
        ax, ay = ax + lag * (late_x - ax), ay + lag * (late_y - ay)
        vx, vy = vx + (ax - PX4_DRAG_PER_S * vx) * dt, vy + (ay - PX4_DRAG_PER_S * vy) * dt
        x, y = x + vx * dt, y + vy * dt
        xs, ys, along, legs = _grown(xs, m), _grown(ys, m), _grown(along, m), _grown(legs, m)
        u = 0.0 if leg_len2 < 1e-18 else min(max(((x - ax_) * lx + (y - ay_) * ly) / leg_len2, 0.0), 1.0)
        xs[m], ys[m], legs[m], along[m] = x, y, k, offsets[k - 1] + u * leg_len
        m += 1
        near = (x - tx) ** 2 + (y - ty) ** 2 <= r2
        if not stop_here and near:
            break  # PX4 takes the next item within the radius (mission_block.cpp)
        if stop_here and near and arrived < 0.0:
            arrived = t
        if stop_here and arrived >= 0.0 and t - arrived >= wait_s:
            settled = math.hypot(tx - state[0], ty - state[1]) < 0.01 and math.hypot(state[2], state[3]) < 0.05
            if wait_s > 0 or settled:
                break  # a hold counts from entering the radius (mission_block.cpp:443-448)
        # PX4's offtrack rule (FlightTaskAuto.cpp:626-700): off the line by more than the radius,
        # the target is the line's closest point until the vehicle is back
        px, py = ax_ + u * lx, ay_ + u * ly
        if leg_len > 1e-3 and math.hypot(x - px, y - py) > radius_k:
            if offtrack_t < 0.0 or t - offtrack_t >= PX4_RETARGET_S - 1e-9:
                # the waypoint the next point (FlightTaskAuto.cpp:680-684)
                offtrack_t, gx, gy, fx, fy = t, px, py, x, y
                next_x, next_y, has_next = tx, ty, True
        elif offtrack_t >= 0.0:
            offtrack_t, gx, gy, fx, fy = -1.0, tx, ty, ax_, ay_
            next_x, next_y, has_next = nx, ny, not stop_here
    carry[CARRY_X], carry[CARRY_Y], carry[CARRY_VX], carry[CARRY_VY] = x, y, vx, vy
    carry[CARRY_IX], carry[CARRY_IY], carry[CARRY_AX], carry[CARRY_AY] = ix, iy, ax, ay
    carry[CARRY_SLOT] = slot
    return xs, ys, legs, along, m


@kernel
def _track_buffers(size: int):
    return np.empty(size), np.empty(size), np.empty(size, np.int64), np.empty(size)


@kernel
def _fly(corners, radii, stop_flags, hold_flags, speed_m_s: float, hold_s: float, v0x: float, v0y: float,
         climb_m: float, offsets, i0x: float, i0y: float):
    """px4_track's integration (compiled): (xs, ys, legs, along) of the modelled vehicle, leg by leg."""
    carry = _fly_start(corners[0, 0], corners[0, 1], v0x, v0y, climb_m, i0x, i0y)
    xs, ys, legs, along = _track_buffers(1024)
    xs[0], ys[0], along[0], legs[0] = corners[0, 0], corners[0, 1], 0.0, 1
    m = 1
    for k in range(1, corners.shape[0]):
        xs, ys, legs, along, m = _fly_leg(corners, radii, stop_flags, hold_flags, speed_m_s, hold_s, offsets, carry,
                                          k, xs, ys, legs, along, m)
    return xs[:m], ys[:m], legs[:m], along[:m]


def px4_integrator_estimate(integrator_m_s2, velocity_m_s, dt_s: float) -> tuple[float, float]:
    """PX4's horizontal velocity integrator (m/s^2) ``dt_s`` after ``integrator_m_s2``, the vehicle
    moving at ``velocity_m_s`` (telemetry) meanwhile: the lag PX4_INTEGRATOR_LAG_S of PX4_DRAG_PER_S x
    velocity (zero on the ground: MulticopterPositionControl.cpp:465-473). Against the emulator's PX4
    (sitl/physics.py, the same PI): within 0.04 m/s^2 at the swaps of test_inflight's lifted zone."""
    k = min(max(float(dt_s), 0.0) / PX4_INTEGRATOR_LAG_S, 1.0)
    ix, iy = (float(a) for a in integrator_m_s2)
    vx, vy = (float(v) for v in velocity_m_s)
    return ix + k * (PX4_DRAG_PER_S * vx - ix), iy + k * (PX4_DRAG_PER_S * vy - iy)


def px4_track(waypoints, speed_m_s: float, *, radius_m: float, stops=(), hold_s: float = HOLD_S_DEFAULT,
              rests=(), start_velocity_m_s=(0.0, 0.0), radii=None, climb_m: float = 0.0,
              start_integrator_m_s2=(0.0, 0.0)) -> Px4Track:
    """PX4's modelled flown track of ``waypoints`` (start first, goal last) at ``speed_m_s`` with
    the items' acceptance radius ``radius_m`` (``radii``: {waypoint index: radius} where an item's
    param2 differs: PX4 takes each item's own, mission_block.cpp:331-338, 668-670); the vehicle
    stops at the goal, at the indices in ``stops`` (a hold of ``hold_s``) and in ``rests`` (no
    hold), and starts at the start with ``start_velocity_m_s``; ``climb_m``: from the ground, after
    a takeoff to that altitude (the first leg starts before the climb ends); ``start_integrator_m_s2``:
    PX4's velocity integrator then (:func:`px4_integrator_estimate`). Compiled (numba,
    planning.kernel): the mission builder evaluates it a few dozen times per mission, in flight too."""
    p_all, per_item, stop_flags, holds, offsets = px4_inputs(waypoints, radius_m=radius_m, stops=stops, rests=rests,
                                                             radii=radii)
    vx, vy = (float(v) for v in start_velocity_m_s)
    ix, iy = (float(i) for i in start_integrator_m_s2)
    xs, ys, legs, along = _fly(p_all, per_item, stop_flags, holds, float(speed_m_s), float(hold_s), vx, vy,
                               float(climb_m), offsets, ix, iy)
    return Px4Track(np.column_stack([xs, ys]), legs.copy(), along.copy())


def px4_inputs(waypoints, *, radius_m: float, stops=(), rests=(), radii=None):
    """What px4_track's integration reads of a path, per waypoint: (corners (n, 2), acceptance radii,
    stop flags, hold flags, arc length offsets)."""
    p_all = np.ascontiguousarray(np.asarray(waypoints, float).reshape(-1, 2))
    n = len(p_all)
    holds = np.zeros(n, np.bool_)
    stop_flags = np.zeros(n, np.bool_)
    for i in stops:
        holds[int(i)] = stop_flags[int(i)] = True
    for i in rests:
        stop_flags[int(i)] = True
    per_item = np.full(n, float(radius_m))
    for i, r in dict(radii or {}).items():
        per_item[int(i)] = float(r)
    offsets = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(p_all, axis=0).T))])
    return p_all, per_item, stop_flags, holds, offsets
