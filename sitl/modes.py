"""Flight modes as explicit classes, after ArduCopter's mode.h: ``init()`` may refuse (returns the
reason, None to accept), ``run(dt)`` returns the setpoint for the position controller each tick,
``exit()`` cleans up. AUTO runs each mission command as a start/verify pair
(ArduCopter mode_auto.cpp ``start_command`` / ``verify_command``).

The guidance pieces modes share (hold a point, fly a path of legs, take off, land, return to
launch) are small classes too; a mode composes them. Neither sees the whole vehicle: pieces read
a ``Body`` (motion, limits, home, clock), modes a ``ModeContext`` (that, plus arming state, the
personality's rules, the stored mission and a few actions). ``sitl.vehicle.Vehicle`` satisfies
both; tests/sitl/test_mode_view.py checks that modes use nothing else. What differs between
ArduPilot and PX4 is read from the personality (sitl/personality.py), never asked by name.
"""
from __future__ import annotations

import math
from dataclasses import replace
from typing import Callable, Protocol, runtime_checkable

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sitl.mission_store import MISSION, MissionItem
from sitl.mission_swap import (ARDUPILOT_POS_XY_P, ardupilot_submode, mission_replaced, set_current_restarts,
                               stopping_distance_m)
from sitl.personality import FlightLimits, Personality
from sitl.physics import Setpoint, State, Vec3
from sitl.trajectory import (Leg, Limits3, Path, Px4Corner, Px4Smoother, SpeedChange, corner_start_time,
                             px4_corner_speed_m_s)

C = mavlink2
PX4_RETARGET_S = 0.1  # PX4 off its track: how often the emulator moves the target to the closest point
# PX4 from the takeoff altitude passed to the next item's trajectory: the navigator looks at most every 50 ms
# (navigator_main.cpp:178, orb_set_interval(_local_pos_sub, 50)) on the fused global position, and the
# new triplet reaches FlightTaskAuto at mc_pos_control's next update. Measured on PX4 1.15.4 SIH
# (flights-px4-quiet-s10, -s10b, 22 flights: the estimate passing 1.2 m of a 2 m takeoff to the trajectory's
# first horizontal acceleration): median 0.10 s (0.05-0.19 s); MISSION_ITEM_REACHED median 0.055 s after.
PX4_TAKEOFF_SWITCH_S = 0.08  # + the emulator's own 0.02-0.03 s (a tick to see it, a tick to accelerate)
NAV_COMMANDS = frozenset({
    C.MAV_CMD_NAV_WAYPOINT, C.MAV_CMD_NAV_TAKEOFF, C.MAV_CMD_NAV_LAND,
    C.MAV_CMD_NAV_RETURN_TO_LAUNCH, C.MAV_CMD_NAV_LOITER_UNLIM, C.MAV_CMD_NAV_LOITER_TIME,
    C.MAV_CMD_NAV_LOITER_TURNS, C.MAV_CMD_NAV_SPLINE_WAYPOINT, C.MAV_CMD_NAV_DELAY,
    C.MAV_CMD_NAV_LOITER_TO_ALT,
})


# -- what modes see of the vehicle ---------------------------------------------------------------
class StoredMission(Protocol):
    """The mission store as AUTO reads it."""

    @property
    def version(self) -> int: ...  # bumps on every change of the MISSION list

    @property
    def current_seq(self) -> int: ...

    @property
    def current_requests(self) -> int: ...  # bumps on every ground-station MISSION_SET_CURRENT

    def items(self, mission_type: int = MISSION) -> tuple[MissionItem, ...]: ...


@runtime_checkable
class Body(Protocol):
    """What the guidance pieces read: the vehicle's motion, its limits, home and the clock."""

    state: State
    landed: bool
    limits_version: int  # bumps when ``limits`` changes (a path replans)

    @property
    def limits(self) -> FlightLimits: ...

    @property
    def home_ned(self) -> Vec3: ...

    @property
    def alt_rel_m(self) -> float: ...  # above home

    def now(self) -> float: ...

    def leg_limits(self) -> Limits3: ...

    def stopping_point(self) -> Vec3: ...


@runtime_checkable
class ModeContext(Body, Protocol):
    """What a flight mode reads and does beyond guidance."""

    armed: bool
    home_set: bool
    pending_takeoff_alt_m: float | None  # NAV_TAKEOFF's altitude for the takeoff mode
    mode: "Mode"                         # the mode flying (PX4's takeoff hands its climb to the loiter)
    personality: Personality             # data only: the rules that differ per autopilot
    store: StoredMission

    def set_mode(self, name: str) -> int: ...

    def statustext(self, severity: int, text: str) -> None: ...

    def mission_item_reached(self, seq: int) -> None: ...

    def set_mission_current(self, seq: int) -> None: ...

    def change_speed(self, kind: float, speed: float) -> bool: ...

    def set_home_from_item(self, item: MissionItem) -> None: ...

    def item_ned(self, item: MissionItem) -> Vec3: ...

    def reported_ned(self) -> Vec3: ...  # where the autopilot believes it is (its estimate)

    def item_alt_rel_m(self, item: MissionItem) -> float: ...


# -- guidance pieces -------------------------------------------------------------------------------
class Hold:
    """Stop and hold a point (the stopping point of the current motion, or a given one)."""

    def __init__(self, v: "Body", point: Vec3 | None = None) -> None:
        if point is None:
            point = v.stopping_point()
        if v.landed:
            point = (v.state.n_m, v.state.e_m, 0.0)
        self.point = point
        self.yaw = v.state.yaw_rad

    def tick(self, v: "Body", dt: float) -> Setpoint:
        if v.landed:
            return Setpoint(pos=(self.point[0], self.point[1], None), vel=(0.0, 0.0, 0.5),
                            yaw_rad=self.yaw)
        return Setpoint(pos=self.point, yaw_rad=self.yaw)

    @property
    def done(self) -> bool:
        return True


class Fly:
    """Follow a Path of legs; the vehicle faces the direction of travel."""

    def __init__(self, v: "Body", end: Vec3, *, v_start: float | None = None,
                 start: Vec3 | None = None, limits=None, v_end: float = 0.0, track_scale: float = 1.0,
                 track_scaled: bool = True) -> None:
        start = start if start is not None else v.state.pos
        if v_start is None:
            v_start = _speed_towards(v, start, end)
        self._fixed_limits = limits
        self.path = Path(Leg(start, end, limits or v.leg_limits(), v_start=v_start, v_end=v_end))
        self.yaw = v.state.yaw_rad
        self._limits_version = v.limits_version
        self.track_scale = track_scale  # ArduPilot's _track_scalar_dt, carried from leg to leg
        self.track_scaled = track_scaled  # False: not an AC_WPNav leg (ArduCopter's takeoff)

    @property
    def end(self) -> Vec3:
        return self.path.leg.end

    def _time_scale(self, v: "Body", dt: float) -> float:
        tc = v.limits.track_scaler_tc_s
        if tc is None or not self.track_scaled:
            return _time_stretch(v, self.path.target())
        # AC_WPNav.cpp:504: the scaler follows its raw value with the time constant WPNAV_ACCEL / WPNAV_JERK
        self.track_scale += (_track_scaler(v, self.path.target()) - self.track_scale) * min(dt / max(tc, 1e-3), 1.0)
        return self.track_scale

    def tick(self, v: "Body", dt: float) -> Setpoint:
        if v.limits_version != self._limits_version and self._fixed_limits is None:
            self._limits_version = v.limits_version
            self.path.replan(v.leg_limits())
        self.path.advance(dt * self._time_scale(v, dt))
        pos, vel, acc = self.path.target()
        self.yaw = _heading_of_travel(vel, self.yaw)
        return Setpoint(pos=pos, vel=vel, acc=acc, yaw_rad=self.yaw)

    @property
    def done(self) -> bool:
        return self.path.finished

    @property
    def v_end(self) -> float:
        return self.path.leg.profile.v_end


class Px4Fly:
    """PX4's mission leg: its trajectory (trajectory.Px4Smoother) towards ``end``, passing it at
    ``v_end``, on the line from ``line_start``; it carries on from ``carry``'s trajectory when that
    was one too (PX4 keeps its trajectory when the navigator switches the target)."""

    def __init__(self, v: "Body", end: Vec3, *, v_end: float = 0.0, line_start: Vec3 | None = None,
                 radius_m: float = 0.2, carry=None, limits: Limits3 | None = None,
                 next_target: Vec3 | None = None) -> None:
        carry = getattr(carry, "fly", carry)  # a takeoff's climb carries on too
        self.fixed_limits = limits  # None: the vehicle's limits of the moment
        speed_lock = None
        if isinstance(carry, Px4Fly):  # one PositionSmoothing, its turn speed lock too (PositionSmoothing.cpp:187-193)
            s = carry.smoother
            pos, vel, acc, speed_lock = tuple(s.pos), tuple(s.vel), tuple(s.acc), s.speed_lock
        else:
            pos, vel, acc = v.state.pos, v.state.vel, (0.0, 0.0, 0.0)
        lim = v.limits
        corner = Px4Corner(lim.corner_traj_gain, radius_m, lim.alt_accept_radius_m or 0.0) \
            if next_target is not None and lim.corner_traj_gain is not None else None
        self.smoother = Px4Smoother(pos, vel, acc, line_start if line_start is not None else pos, end,
                                    v_end=v_end, radius_m=radius_m, speed_lock=speed_lock,
                                    next_target=next_target, corner=corner)
        self.end = end
        self.v_end = self.smoother.v_end
        self.yaw = carry.yaw if isinstance(carry, Px4Fly) else v.state.yaw_rad

    def tick(self, v: "Body", dt: float) -> Setpoint:
        s = self.smoother
        stretch = _time_stretch(v, (tuple(s.pos), tuple(s.vel), tuple(s.acc)))
        pos, vel, acc = s.step(dt, self.fixed_limits or v.leg_limits(), stretch)
        self.yaw = _heading_of_travel(vel, self.yaw)
        return Setpoint(pos=pos, vel=vel, acc=acc, yaw_rad=self.yaw)

    @property
    def done(self) -> bool:
        return self.smoother.done


def _heading_of_travel(vel: Vec3, yaw: float) -> float:
    """The vehicle faces the direction of travel; when it barely moves, it keeps its heading."""
    return math.atan2(vel[1], vel[0]) if math.hypot(vel[0], vel[1]) > 0.3 else yaw


def _time_stretch(v: "Body", target: tuple[Vec3, Vec3, Vec3]) -> float:
    """How fast the trajectory runs: PX4 slows it while the vehicle is behind it
    (lib/motion_planning/PositionSmoothing.cpp:270-290, _generateTrajectory: time_stretch =
    1 - horizontal error / MPC_XY_ERR_MAX, unless the vehicle is ahead of it); others do not."""
    err_max = v.limits.traj_err_max_m
    if err_max is None:
        return 1.0
    pos, vel, _ = target
    s = v.state
    dn, de = pos[0] - s.n_m, pos[1] - s.e_m
    if dn * vel[0] + de * vel[1] < 0.0:
        return 1.0
    return 1.0 - min(math.hypot(dn, de) / err_max, 1.0)


def _track_scaler(v: "Body", target: tuple[Vec3, Vec3, Vec3]) -> float:
    """ArduPilot's raw track scaler (AC_WPNav.cpp:476-486, advance_wp_target_along_track): along
    the target's direction of motion, 0.05 + (the vehicle's speed - PSC_POSXY_P x how far the target is
    ahead) / the target's speed, within 0.1-1; 1 while the target stands. It slows the S-curve's
    time (not its velocity) while the vehicle cannot keep up: after a restart at the stopping point
    the new leg's target waits there until the vehicle, still braking towards it, comes round."""
    pos, vel, _ = target
    speed = math.sqrt(sum(c * c for c in vel))
    if speed <= 0.0:
        return 1.0
    s = v.state
    ahead_m = sum((pos[i] - s.pos[i]) * vel[i] for i in range(3)) / speed
    along_m_s = sum(s.vel[i] * vel[i] for i in range(3)) / speed
    return min(max(0.05 + (along_m_s - ARDUPILOT_POS_XY_P * ahead_m) / speed, 0.1), 1.0)


def _stopping_point_ahead(v: "Body") -> Vec3:
    """ArduPilot's stopping point of the horizontal motion at the current altitude
    (mission_swap.stopping_distance_m)."""
    s = v.state
    speed = math.hypot(s.vn_m_s, s.ve_m_s)
    if speed < 1e-6:
        return s.pos
    k = stopping_distance_m(speed, v.limits.accel_xy_m_s2) / speed
    return (s.n_m + s.vn_m_s * k, s.e_m + s.ve_m_s * k, s.d_m)


def _speed_towards(v: "Body", start: Vec3, end: Vec3) -> float:
    d = [end[i] - start[i] for i in range(3)]
    length = math.sqrt(sum(c * c for c in d))
    if length < 1e-6:
        return 0.0
    vel = v.state.vel
    return max(0.0, sum(vel[i] * d[i] for i in range(3)) / length)


class Takeoff:
    """Climb vertically to ``alt_m`` above home at the takeoff speed."""

    def __init__(self, v: "Body", alt_m: float) -> None:
        s = v.state
        self.target_alt_m = alt_m
        climb = replace(v.leg_limits(), speed_up=v.limits.takeoff_speed_m_s)
        target, start = (s.n_m, s.e_m, v.home_ned[2] - alt_m), (s.n_m, s.e_m, min(s.d_m, 0.0))
        ramp = v.limits.takeoff_ramp_s
        self.ramp_limits: Limits3 | None = None
        if ramp is not None and ramp > 0:  # PX4: its trajectory, at the takeoff ramp's limits near the ground
            self.ramp_limits = replace(climb, accel_z=min(climb.accel_z, v.limits.takeoff_speed_m_s / ramp))
            self.fly = Px4Fly(v, target, line_start=start, limits=self.ramp_limits)
            return
        # ArduCopter climbs with AC_PosControl's own z shaping (takeoff.cpp AutoTakeoff::run ->
        # input_pos_vel_accel_z), not an AC_WPNav leg: no track scaler
        self.fly = Fly(v, target, v_start=0.0, start=start, limits=climb, track_scaled=False)

    def tick(self, v: "Body", dt: float) -> Setpoint:
        if self.ramp_limits is not None:  # PX4 limits the climb only below MPC_LAND_ALT1 (FlightTaskAuto.cpp:829)
            self.fly.fixed_limits = self.ramp_limits if v.alt_rel_m < v.limits.takeoff_ramp_below_m else None
        return self.fly.tick(v, dt)

    def reached(self, v: "Body") -> bool:
        return self.fly.done and abs(v.alt_rel_m - self.target_alt_m) < 0.5


class Land:
    """Hold position horizontally and descend: fast above LAND_ALT_LOW, slow below it.

    With ``carry`` a PX4 trajectory (Px4Fly) and a ``point``: PX4's mission landing, which hands
    the land point to the same PositionSmoothing (FlightTaskAuto.cpp:229-305 _prepareLandSetpoints,
    then :166-184): horizontally the trajectory carries on to the point and ends its stop slowly
    (px4_speed_from_distance), vertically it follows the land speed jerk-limited. On noise-free
    PX4 1.15.4 SIH (paper case 5) the setpoint was still 0.3 m short of the point 1 s after the
    switch and the vehicle came to rest 0.22 m past it; holding the point at once (as before) pulled
    the vehicle on, to 0.30 m past it."""

    def __init__(self, v: "Body", point: Vec3 | None = None, carry=None) -> None:
        self.hold = Hold(v, point)
        self.yaw = v.state.yaw_rad
        self.ramp: SpeedChange | None = None  # ArduPilot: the descent speed's jerk-limited change
        self.ramp_s = 0.0
        carry = getattr(carry, "fly", carry)
        self.fly: Px4Fly | None = None
        if point is not None and isinstance(carry, Px4Fly):
            self.fly = Px4Fly(v, (point[0], point[1], carry.smoother.pos[2]), carry=carry,
                              radius_m=carry.smoother.radius_m)

    def tick(self, v: "Body", dt: float) -> Setpoint:
        lim = v.limits
        alt = v.alt_rel_m
        speed = lim.land_speed_high_m_s if alt > lim.land_alt_low_m else lim.land_speed_m_s
        if lim.land_crawl_m_s is not None and alt <= lim.land_crawl_below_m:
            speed = lim.land_crawl_m_s
        if self.fly is not None and not v.landed:
            self.fly.smoother.descend_m_s = speed
            sp = self.fly.tick(v, dt)
            return Setpoint(pos=(sp.pos[0], sp.pos[1], None), vel=sp.vel, acc=(sp.acc[0], sp.acc[1], 0.0),
                            yaw_rad=self.yaw)
        p = self.hold.point
        vz, az = speed, 0.0
        if lim.land_jerk_z_m_s3 is not None:
            vz, az = self._shaped(v, speed, dt)
        return Setpoint(pos=(p[0], p[1], None), vel=(0.0, 0.0, vz), acc=(0.0, 0.0, az), yaw_rad=self.yaw,
                        thrust=not v.landed)

    def _shaped(self, v: "Body", speed: float, dt: float) -> tuple[float, float]:
        """The descent speed asked of the vehicle, brought to ``speed`` at WPNAV_ACCEL_Z and PSC_JERK_Z
        (AC_PosControl::land_at_climb_rate_cm -> input_vel_accel_z), not at once."""
        if self.ramp is None or self.ramp.v1 != speed:
            v0 = self.ramp.sample(self.ramp_s)[1] if self.ramp is not None else max(v.state.vd_m_s, 0.0)
            lim = v.limits
            # (parameters are not range-checked on PARAM_SET)
            self.ramp = SpeedChange(v0, speed, max(lim.accel_z_m_s2, 0.05), max(lim.land_jerk_z_m_s3, 0.1))
            self.ramp_s = 0.0
        self.ramp_s += dt
        _, vz, az = self.ramp.sample(self.ramp_s)
        return vz, az


class ReturnToLaunch:
    """Climb to the return altitude, fly home, loiter, descend, land (ArduPilot RTL / PX4 RTL).

    The end differs (``personality.rtl_*``): PX4 descends to RTL_DESCEND_ALT only from above it,
    then lands; ArduPilot descends to RTL_ALT_FINAL when that is > 0 and holds there."""

    def __init__(self, v: "Body", personality: Personality) -> None:
        self.descend_only_from_above = personality.rtl_descend_only_from_above
        self.land_after_descent = personality.rtl_land_after_descent
        self.phase = "climb"
        self.phase_start = v.now()
        lim = v.limits
        s = v.state
        alt = max(v.alt_rel_m, lim.rtl_alt_m)
        self.return_alt_m = alt
        self.piece = Fly(v, (s.n_m, s.e_m, v.home_ned[2] - alt), v_start=0.0)
        if v.landed:
            self.phase, self.piece = "land", Land(v)

    def tick(self, v: "Body", dt: float) -> Setpoint:
        lim = v.limits
        home = v.home_ned
        if self.phase == "climb" and self.piece.done:
            self._next(v, "return", Fly(v, (home[0], home[1], home[2] - self.return_alt_m),
                                        v_start=0.0))
        elif self.phase == "return" and self.piece.done:
            self._next(v, "loiter", Hold(v, self.piece.end))
        elif self.phase == "loiter" and v.now() - self.phase_start >= lim.rtl_loiter_s:
            final = lim.rtl_descend_alt_m
            descend = final < self.return_alt_m if self.descend_only_from_above else final > 0.0
            if descend:
                self._next(v, "descend", Fly(v, (home[0], home[1], home[2] - final), v_start=0.0))
            else:
                self._next(v, "land", Land(v, (home[0], home[1], v.state.d_m)))
        elif self.phase == "descend" and self.piece.done:
            if self.land_after_descent:
                self._next(v, "land", Land(v, (home[0], home[1], v.state.d_m)))
            else:
                self._next(v, "hold", Hold(v, self.piece.end))
        return self.piece.tick(v, dt)

    def _next(self, v: "Body", phase: str, piece) -> None:
        self.phase, self.piece, self.phase_start = phase, piece, v.now()

    @property
    def landing(self) -> bool:
        return self.phase == "land"


# -- modes --------------------------------------------------------------------------------------
class Mode:
    """A flight mode. Subclasses override ``init`` (refuse by returning the reason), ``run``
    (the setpoint for this tick) and ``exit``."""

    allows_arming = True
    landing = False  # a landing mode: EXTENDED_SYS_STATE says LANDING, touchdown disarms

    def __init__(self, v: "ModeContext", name: str) -> None:
        self.v = v
        self.name = name

    def init(self) -> str | None:
        return None

    def run(self, dt: float) -> Setpoint:
        raise NotImplementedError

    def exit(self) -> None:
        pass


class HoldMode(Mode):
    """LOITER, BRAKE, POSHOLD, AUTO.LOITER, POSCTL ... and, without RC sticks, the manual modes."""

    def init(self) -> str | None:
        self.piece = Hold(self.v)
        return None

    def run(self, dt: float) -> Setpoint:
        if self.v.landed and not isinstance(self.piece, Takeoff):
            self.piece = Hold(self.v)
        elif isinstance(self.piece, Takeoff) and self.piece.reached(self.v):
            self.piece = Hold(self.v, self.piece.fly.end)
        return self.piece.tick(self.v, dt)

    def takeoff(self, alt_m: float) -> None:
        self.piece = Takeoff(self.v, alt_m)


class GuidedMode(HoldMode):
    """GUIDED (ArduPilot) / OFFBOARD and the reposition target of PX4's Hold."""

    def goto(self, point: Vec3) -> None:
        if self.v.landed:
            return
        self.piece = Fly(self.v, point)

    def velocity(self, vel: Vec3, until_s: float) -> None:
        self.piece = _Velocity(vel, until_s)

    def run(self, dt: float) -> Setpoint:
        if isinstance(self.piece, _Velocity) and self.v.now() > self.piece.until_s:
            self.piece = Hold(self.v)
        return super().run(dt)


class _Velocity:
    def __init__(self, vel: Vec3, until_s: float) -> None:
        self.vel, self.until_s = vel, until_s

    def tick(self, v: "Body", dt: float) -> Setpoint:
        yaw = math.atan2(self.vel[1], self.vel[0]) if math.hypot(*self.vel[:2]) > 0.3 else None
        return Setpoint(pos=None, vel=self.vel, yaw_rad=yaw)


class TakeoffMode(Mode):
    """PX4 AUTO.TAKEOFF: climb to the requested altitude, then AUTO.LOITER."""

    def init(self) -> str | None:
        self.piece = Hold(self.v)
        self.alt_m = self.v.pending_takeoff_alt_m or self.v.limits.takeoff_alt_m
        if self.v.armed:
            self.piece = Takeoff(self.v, self.alt_m)
        return None

    def run(self, dt: float) -> Setpoint:
        v = self.v
        if isinstance(self.piece, Hold) and v.armed and v.landed:
            self.piece = Takeoff(v, self.alt_m)
        if isinstance(self.piece, Takeoff) and self._completed():
            climb = self.piece
            v.set_mode(v.personality.mode_names["hold"])
            if isinstance(v.mode, HoldMode):
                # the loiter item is the takeoff's setpoint (takeoff.cpp:78-83,
                # setLoiterItemFromCurrentPositionSetpoint): the climb carries on to its altitude
                v.mode.piece = climb
        return self.piece.tick(v, dt)

    def _completed(self) -> bool:
        """Navigator's takeoff test (takeoff.cpp:68 -> mission_block.cpp:214-226): above the takeoff
        altitude less NAV_MC_ALT_RAD (half the altitude when that is lower). The emulator had waited
        for its trajectory's last centimetres, which PositionSmoothing flies slowly (from 1.9 to
        1.98 m of a 2 m climb: 4 s)."""
        accepted = _takeoff_accepted(self.v, self.piece.target_alt_m)
        return self.piece.reached(self.v) if accepted is None else accepted


class LandMode(Mode):
    landing = True

    def init(self) -> str | None:
        self.piece = Land(self.v)
        return None

    def run(self, dt: float) -> Setpoint:
        return self.piece.tick(self.v, dt)


class RtlMode(Mode):
    def init(self) -> str | None:
        if not self.v.home_set:
            return "home not set"
        self.piece = ReturnToLaunch(self.v, self.v.personality)
        return None

    def run(self, dt: float) -> Setpoint:
        return self.piece.tick(self.v, dt)

    @property
    def landing(self) -> bool:
        return self.piece.landing


class AutoMode(Mode):
    """Fly the stored mission, one command at a time, each as a start / verify pair
    (``COMMANDS``): start sets the guidance piece, verify says each tick whether it is done."""

    def __init__(self, v: "ModeContext", name: str) -> None:
        super().__init__(v, name)
        self.allows_arming = v.personality.arm_in_auto  # ArduPilot: "Mode not armable"

    def init(self) -> str | None:
        v = self.v
        first = v.personality.mission_first_seq
        if len(v.store.items()) <= first:
            return "no mission"
        if v.personality.auto_needs_takeoff_on_ground and v.armed and v.landed:
            nav = next((i for i in v.store.items()[first:] if i.command in NAV_COMMANDS), None)
            if nav is None or nav.command != C.MAV_CMD_NAV_TAKEOFF:
                return "Auto: Missing Takeoff Cmd"
        self.running = False
        self.item = None
        self.piece = Hold(v)
        self.preloaded: tuple[int, Leg] | None = None
        self.jumps_left = {}
        self.paused: Hold | None = None
        self.version = v.store.version
        self.items_seen = v.store.items()  # the list being flown, to compare a new upload with
        self.requests_seen = v.store.current_requests
        self.leg_origin: Vec3 | None = None  # ArduPilot: the next leg starts here after a swap
        self.px4_line: tuple[Vec3, Vec3] | None = None  # PX4: (previous waypoint, target) of the leg
        self.px4_from: Vec3 | None = None  # PX4: the waypoint just reached, the next leg's previous
        self.complete = False
        if not v.landed or v.personality.auto_starts_when_armed:
            self.start_mission()
        return None

    @property
    def landing(self) -> bool:
        piece = self.piece
        return isinstance(piece, Land) or (isinstance(piece, ReturnToLaunch) and piece.landing)

    def start_mission(self) -> None:
        """MISSION_START, or entering AUTO in the air: run from the current item."""
        v = self.v
        seq = max(v.store.current_seq, v.personality.mission_first_seq)
        self.running = True
        self.complete = False
        self.jumps_left: dict[int, int] = {}
        self._begin(seq)

    def jump_to(self, seq: int) -> None:
        """DO_SET_MISSION_CURRENT while flying: start item ``seq`` now."""
        self.requests_seen = self.v.store.current_requests  # this request is served here
        if self.running:
            self.preloaded = None
            self._restart_origin(seq)
            self._begin(seq)

    def _restart_origin(self, seq: int) -> None:
        """ArduPilot flies a waypoint made current in flight (MISSION_SET_CURRENT,
        DO_SET_MISSION_CURRENT: AP_Mission::set_current_cmd -> do_nav_wp ->
        AC_WPNav::set_wp_destination) from the stopping point of the motion then, as a swap's
        restart: an interrupted leg is re-initialised there (AC_WPNav.cpp:294, 193-195), the
        stopping point taken from the vehicle's position and velocity (AC_PosControl.cpp:1083-1105
        get_stopping_point_xy_cm). Flown from where the vehicle was instead, the set-current after a
        swap's upload had it turn ~0.4 m before the stopping point the upload's restart had set and
        fly 0.3 m inside the leg (pop-up campaign, paper case4 seed 3 at 60 %)."""
        v = self.v
        # a DO item made current is run and the NAV item after it started at once, as the same
        # restart (AP_Mission::set_current_cmd -> advance_current_nav_cmd, AP_Mission.cpp:624)
        nav = first_nav_item(v.store.items(), seq)
        if v.personality.mission_swap.restart_from_stopping_point and isinstance(self.piece, Fly) \
                and nav is not None and nav.command == C.MAV_CMD_NAV_WAYPOINT:
            self.leg_origin = _stopping_point_ahead(v)

    # -- item sequencing ---------------------------------------------------------------------------
    def _begin(self, seq: int) -> None:
        v = self.v
        items = v.store.items()
        for _ in range(10 * len(items) + 10):  # DO_JUMP loops without a NAV item end the mission
            if seq >= len(items):
                break
            item = items[seq]
            v.set_mission_current(seq)
            self.item = item
            if item.command == C.MAV_CMD_DO_JUMP:
                target = self._jump(item)
                if target is not None:
                    seq = target
                    continue
            if item.command in NAV_COMMANDS:
                if not v.armed:
                    self.running = False  # PX4: waits for arming in AUTO.MISSION
                    return
                self.item_start_s = v.now()
                self.reached_sent = False
                start, _ = self.COMMANDS.get(item.command, self.WAYPOINT)
                start(self, item)
                return
            self._do_command(item)
            if v.personality.reached_for_all_items:
                v.mission_item_reached(seq)
            seq += 1
        self._finish()

    def _jump(self, item) -> int | None:
        """DO_JUMP: the target seq while repeats remain (param2; -1 = forever), else None."""
        left = self.jumps_left.setdefault(item.seq, int(_num(item.param2)))
        target = int(item.param1)
        if left == 0 or not 0 <= target < len(self.v.store.items()):
            return None
        if left > 0:
            self.jumps_left[item.seq] = left - 1
        return target

    def _finish(self) -> None:
        v = self.v
        self.item = None
        self.running = False
        self.complete = True
        v.statustext(C.MAV_SEVERITY_INFO, v.personality.mission_complete_text)
        if v.personality.hold_after_mission and not v.landed:
            v.set_mode(v.personality.mode_names["hold"])
            return
        self.piece = Hold(v)

    def _advance(self, report: bool = True) -> None:
        seq = self.item.seq
        self.px4_from = self.px4_line[1] if self.px4_line is not None else None
        if report and not self.reached_sent:
            self.v.mission_item_reached(seq)
        self._begin(seq + 1)

    def run(self, dt: float) -> Setpoint:
        v = self.v
        # A MISSION_SET_CURRENT served in the same tick as an upload wins over the upload's restart
        # (which moves the current seq): on ArduPilot the upload's change is acted on within a
        # loop, before the set-current that follows it (AP_Mission::set_current_cmd), or the index
        # changed and the change detector reports nothing (AP_Mission_ChangeDetector.cpp).
        replaced, wanted_seq = v.store.version != self.version, v.store.current_seq
        if replaced:
            self.version = v.store.version
            self._mission_replaced()
        if not self.running and v.armed and not self.complete and v.personality.auto_starts_when_armed:
            self.start_mission()
        requested = v.store.current_requests != self.requests_seen
        self.requests_seen = v.store.current_requests
        target = wanted_seq if requested and replaced else v.store.current_seq
        # (a stale item past the end of a new list has no seq in the store to compare with)
        flying_seq = self.item.seq if self.item else -1
        if self.running and v.armed and self.item is not None and (
                set_current_restarts(v.personality.mission_swap, flying_seq, target) if requested
                else v.store.current_seq != flying_seq and flying_seq < len(v.store.items())):
            self.preloaded = None  # MISSION_SET_CURRENT from a ground station: go there now
            if requested:
                self._restart_origin(target)
            self._begin(target)
        if self.paused is not None:
            return self.paused.tick(v, dt)
        if self.running and self.item is not None:
            _, verify = self.COMMANDS.get(self.item.command, self.WAYPOINT)
            if verify(self, self.item):
                self._advance(report=not (self.item.command == C.MAV_CMD_NAV_LAND
                                          and not v.personality.reached_for_final_land))
        return self.piece.tick(v, dt)

    def _mission_replaced(self) -> None:
        """A new MISSION list while AUTO runs: restart the current item from it, or keep flying
        the stale one, as the personality's autopilot does (sitl/mission_swap.py)."""
        v = self.v
        old, self.items_seen = self.items_seen, v.store.items()
        if not self.running:
            return
        self.preloaded = None
        seq = self.item.seq if self.item is not None else v.store.current_seq
        if v.personality.mission_swap.restart_at_uploaded_current:
            seq = v.store.current_seq  # a swap near the goal had ended the mission (pop-up campaign, warehouse)
        descending = isinstance(self.piece, Land)
        submode = ardupilot_submode(self.item.command, descending=descending) if self.item is not None else "wp"
        decision = mission_replaced(v.personality.mission_swap, old, self.items_seen, seq, submode)
        if decision.ends:
            self._begin(len(self.items_seen))  # nothing left at the current index: the mission ends
            return
        if seq >= len(self.items_seen):  # ArduPilot: the stale item flies on (mission_swap.py)
            if decision.statustext is not None:
                v.statustext(*decision.statustext)
            return
        if not decision.restart:
            v.set_mission_current(seq)  # the item being flown stays current (MISSION_CURRENT kept)
            return
        if decision.statustext is not None:
            v.statustext(*decision.statustext)
        if decision.decelerate_first:
            self._px4_stop_for_swap(decision.seq)
            return
        if decision.from_stopping_point:
            self.leg_origin = _stopping_point_ahead(v)
        self._begin(decision.seq)

    def _px4_stop_for_swap(self, seq: int) -> None:
        """PX4 after a mission upload in flight: item ``seq`` at once, on the line from where the
        vehicle is, its trajectory carried on (no stop of its own first).

        mission_base.cpp:137-141 (onMissionUpdate) resets the triplets and sets the items again in the
        same cycle: the new triplet's previous is invalid (mission.cpp:275-279 copies the reset
        current), so FlightTaskAuto.cpp:446-452 takes the vehicle's position as the line's start; its
        one PositionSmoothing is not reset (FlightTaskAuto.cpp:60-71 resets it only on activation), so
        the old velocity is brought round jerk-limited (MPC_JERK_AUTO, MPC_ACC_HOR) towards the new
        target, and off the line by more than the item's acceptance radius the vehicle heads back to
        it (_px4_follow_track). Measured on PX4 1.15.4 SIH (tools/measure_swap.py, docs/
        swap-measurements.md): 4.0 -> 0.4 m/s in 3 s going on north to N27; from 0.88 m/s on 0.50 m
        along the old velocity, back to the line, then along it. The emulator had stopped first with
        an S-curve along the old heading and started the item from that stop: the vehicle came out of
        it 0.25 m off the new line where this trajectory leaves it 0.15 m off, and crawled there by the
        offtrack rule, 0.098 m from 'ellipse' (test_inflight's lifted zone on PX4, 3 of 4 failed)."""
        self.px4_from = self.v.reported_ned()
        self._begin(seq)

    def pause(self) -> bool:
        """DO_PAUSE_CONTINUE 0: stop where we are, stay in AUTO."""
        if not self.running or self.v.landed:
            return False
        self.paused = Hold(self.v)
        return True

    def resume(self) -> bool:
        """DO_PAUSE_CONTINUE 1: fly the current item again from here."""
        if self.paused is None:
            return False
        # the item's trajectory stopped at the pause: the leg starts again from the held vehicle, at
        # rest (PX4's one PositionSmoothing ran on through the hold), not from that stale state
        self.piece, self.paused = self.paused, None
        self.preloaded = None
        if self.item is not None:
            self._begin(self.item.seq)
        return True

    # -- commands without a position (DO_*) ---------------------------------------------------------
    def _do_command(self, item) -> None:
        v = self.v
        if item.command == C.MAV_CMD_DO_CHANGE_SPEED:
            v.change_speed(item.param1, item.param2)
        elif item.command == C.MAV_CMD_DO_SET_HOME:
            v.set_home_from_item(item)

    # -- NAV_TAKEOFF --------------------------------------------------------------------------------
    def _start_takeoff(self, item) -> None:
        v = self.v
        self.px4_line = None
        self.takeoff_accepted_s: float | None = None  # PX4: when the altitude was first accepted
        alt = v.item_alt_rel_m(item)
        if not v.landed and v.alt_rel_m >= alt:
            self.piece = Hold(v)
            return
        self.piece = Takeoff(v, alt)

    def _verify_takeoff(self, item) -> bool:
        v = self.v
        if isinstance(self.piece, Takeoff):
            # PX4 heads for the next item while it still climbs (measured on 1.15.4 SIH: at 1.2-1.4 m
            # of a 2 m takeoff, NAV_MC_ALT_RAD 0.8), PX4_TAKEOFF_SWITCH_S after passing the altitude
            accepted = _takeoff_accepted(v, self.piece.target_alt_m)
            if accepted is not None:
                return self._px4_switch_due(accepted)
        return isinstance(self.piece, Hold) or self.piece.reached(v)

    def _px4_switch_due(self, accepted: bool) -> bool:
        """PX4's takeoff counts as done PX4_TAKEOFF_SWITCH_S after it was first accepted: the
        vehicle climbs on the takeoff's trajectory meanwhile. Switched at once, the emulator began the
        first leg ~0.1 m lower than PX4 1.15.4 SIH; the 3D velocity target near the first waypoint
        (PositionSmoothing.cpp:195-197, clampToZNorm scaling the whole vector while the vertical part
        is above 0.5 m/s) then slowed it to 0.38 m/s where the real one went on at ~0.9 m/s, and it cut
        the first bend 0.15 m more (paper case 10 of flights-px4-quiet-s10: 0.204 m from the corner
        against 0.056 m)."""
        if not accepted:
            self.takeoff_accepted_s = None
            return False
        if self.takeoff_accepted_s is None:
            self.takeoff_accepted_s = self.v.now()
        return self.v.now() - self.takeoff_accepted_s >= PX4_TAKEOFF_SWITCH_S - 1e-9

    # -- NAV_WAYPOINT (and the loiters, which fly to their point first) --------------------------------
    def _start_waypoint(self, item) -> None:
        v = self.v
        target = v.item_ned(item)
        origin, self.leg_origin = self.leg_origin, None
        nxt = self._next_nav(item.seq)
        passes = item.command == C.MAV_CMD_NAV_WAYPOINT and _num(item.param1) <= 0 and nxt is not None \
            and nxt.command in (C.MAV_CMD_NAV_WAYPOINT, C.MAV_CMD_NAV_SPLINE_WAYPOINT)
        gain = v.limits.corner_traj_gain
        if self.preloaded is not None and self.preloaded[0] == item.seq and isinstance(self.piece, Fly):
            pass  # the corner blend already started this leg
        elif origin is not None:
            self.piece = Fly(v, target, start=origin, v_start=0.0)  # restarted from rest there
        elif gain is not None:  # PX4: its trajectory, on at its corner speed (no blend) or to a stop
            v_end = self._px4_corner_speed(v.state.pos, target, v.item_ned(nxt), item) if passes else 0.0
            line_start = self.px4_from if self.px4_from is not None else v.state.pos
            self.piece = Px4Fly(v, target, v_end=v_end, line_start=line_start, radius_m=self._radius(item),
                                carry=self.piece, next_target=v.item_ned(nxt) if passes else None)
        else:  # on from the leg before: ArduPilot re-initialises only an interrupted one (AC_WPNav.cpp:294)
            self.piece = Fly(v, target, track_scale=getattr(self.piece, "track_scale", 1.0))
        if gain is not None:
            # the previous waypoint of the triplet; after a jump, a swap or the takeoff, where the
            # vehicle is (FlightTaskAuto.cpp:452 without a valid previous)
            self.px4_line = (self.px4_from if self.px4_from is not None else v.state.pos, target)
            self.px4_from = None
            self.px4_next = v.item_ned(nxt) if passes else None
            self.px4_state = "none"  # FlightTaskAuto's State of the trajectory just made
            self.px4_offtrack_s = 0.0  # when offtrack last moved the target to the line
            self._px4_follow_track(item)  # the new triplet's state at once (FlightTaskAuto.cpp:478-483)
        self.preloaded = None
        self.arrived_s: float | None = None
        self.turn_at_s = None
        if passes and gain is None:
            self.next_leg = Leg(target, v.item_ned(nxt), v.leg_limits())
            self.next_seq = nxt.seq
            self.turn_at_s = corner_start_time(self.piece.path.leg, self.next_leg,
                                               self._radius(item))

    def _px4_corner_speed(self, start: Vec3, corner: Vec3, nxt: Vec3 | None, item) -> float:
        if nxt is None:
            return 0.0
        lim = self.v.limits
        return px4_corner_speed_m_s(start, corner, nxt, cruise_m_s=lim.speed_xy_m_s, accel_m_s2=lim.accel_xy_m_s2,
                                    traj_gain=lim.corner_traj_gain, radius_m=self._radius(item))

    def _px4_follow_track(self, item) -> None:
        """PX4's line following: FlightTaskAuto's state of the vehicle against its triplet, and the
        internal waypoints its PositionSmoothing then flies (PX4 1.15.4 FlightTaskAuto.cpp).

        _getCurrentState (:626-657), on the vehicle's estimate and the line previous waypoint ->
        target, with the target's acceptance radius (the item's param2, mission_block.cpp:668-673):
        past the target along the line, "target behind"; behind the previous waypoint along the line
        and farther from it than the radius, "previous in front"; farther from the line than the
        radius, "offtrack"; else none. _updateInternalWaypoints (:660-693), run when the triplet or
        the state changes and, offtrack, every cycle (:481-482), makes the (target, previous, next)
        of the trajectory:
        - target behind: (target, the vehicle, next): straight at the target;
        - previous in front: (previous waypoint, the vehicle, target): back to the previous waypoint
          first, at the speed of the turn there towards the target: where a waypoint with a 0.5 m
          radius is followed by one with 0.2 m, the switch 0.5 m before the corner leaves the
          vehicle more than 0.2 m short of it, and PX4 slows nearly to a stop at the corner;
        - offtrack: (the closest point of the line, the vehicle, target): PositionSmoothing's speed
          (TrajectoryConstraints.hpp computeXYSpeedFromWaypoints) then allows only what stops or
          turns at a point ~0.2 m away: in PX4 1.15.4 SIH's tlogs the setpoint slows to 0.0-0.5 m/s
          mid-leg whenever the estimate is > 0.2 m off the line (docs/px4-sih.md);
        - none: (target, previous waypoint, next)."""
        v = self.v
        prev, target = self.px4_line
        pos = v.reported_ned()
        state, closest = px4_track_state(prev, target, pos, self._radius(item))
        now = v.now()
        changed = state != self.px4_state
        self.px4_state = state
        if state == "offtrack":
            if not changed and now - self.px4_offtrack_s < PX4_RETARGET_S:
                return
            self.px4_offtrack_s = now
            goal, line_start, nxt = (closest[0], closest[1], target[2]), pos, target
        elif not changed:
            return
        elif state == "previous_infront":
            goal, line_start, nxt = prev, pos, target
        elif state == "target_behind":
            goal, line_start, nxt = target, pos, self.px4_next
        else:
            goal, line_start, nxt = target, prev, self.px4_next
        self.piece = Px4Fly(v, goal, v_end=self._px4_corner_speed(v.state.pos, goal, nxt, item),
                            line_start=line_start, radius_m=self._radius(item), carry=self.piece,
                            next_target=nxt)

    def _within_acceptance(self, item, end: Vec3) -> bool:
        """PX4's waypoint test (navigator/mission_block.cpp:331-338, 395): horizontally within the item's
        acceptance radius (param2) and vertically within NAV_MC_ALT_RAD."""
        s = self.v.state
        dz = abs(s.d_m - end[2])
        return math.hypot(s.n_m - end[0], s.e_m - end[1]) <= self._radius(item) and \
            dz <= (self.v.limits.alt_accept_radius_m or 0.0)

    def _radius(self, item) -> float:
        if item.command == C.MAV_CMD_NAV_WAYPOINT and item.param2 > 0 and math.isfinite(item.param2):
            return item.param2
        return self.v.limits.wp_radius_m

    def _verify_waypoint(self, item) -> bool:
        v = self.v
        fly = self.piece
        if not isinstance(fly, (Fly, Px4Fly)):
            return self._verify_hold(item)
        if self.turn_at_s is not None and fly.path.prev is None and fly.path.elapsed >= self.turn_at_s:
            fly.path.start_next(self.next_leg)
            self.preloaded = (self.next_seq, self.next_leg)
            return True
        if self.px4_line is not None:
            return self._verify_px4_position(item)
        end = fly.end
        if not fly.done:
            return False
        if _distance(v.state.pos, end) > max(self._radius(item), 0.1):
            return False
        if self.arrived_s is None:
            self.arrived_s = v.now()
            if item.command == C.MAV_CMD_NAV_WAYPOINT:
                v.mission_item_reached(item.seq)
                self.reached_sent = True
        return self._verify_hold(item)

    def _verify_px4_position(self, item) -> bool:
        """PX4's test of an item with a position: reached on entering its acceptance radius
        (mission_block.cpp:395-402), also before a stop (its trajectory still slows for it); the
        hold (param1 of a waypoint, LOITER_TIME) counts from then (:443-448, get_time_inside), and
        only its end reports the item reached (mission_base.cpp:309-313, via _advance). A
        LOITER_UNLIM is never reached (:105-107). Meanwhile the trajectory flies on to the point."""
        if self.arrived_s is None and self._within_acceptance(item, self.px4_line[1]):
            self.arrived_s = self.v.now()
        if self.arrived_s is not None and self._verify_hold(item):
            return True
        self._px4_follow_track(item)
        return False

    def _verify_hold(self, item) -> bool:
        if self.arrived_s is None:
            self.arrived_s = self.v.now()
        if item.command == C.MAV_CMD_NAV_LOITER_UNLIM:
            return False
        hold_s = _num(item.param1) if item.command in (C.MAV_CMD_NAV_WAYPOINT,
                                                      C.MAV_CMD_NAV_LOITER_TIME) else 0.0
        return self.v.now() - self.arrived_s >= max(hold_s, 0.0)

    def _next_nav(self, seq: int):
        for item in self.v.store.items()[seq + 1:]:
            if item.command in NAV_COMMANDS:
                return item
        return None

    # -- NAV_LAND -------------------------------------------------------------------------------------
    def _start_land(self, item) -> None:
        v = self.v
        self.land_target = None
        if (item.x != 0 or item.y != 0) and v.personality.land_leg_at_current_alt:
            self._ardupilot_fly_to_land(item)
            return
        if item.x != 0 or item.y != 0:
            n, e, _ = v.item_ned(item)
            if math.hypot(n - v.state.n_m, e - v.state.e_m) > 1.0:
                self.land_target = (n, e, v.state.d_m)
                self.piece = Fly(v, self.land_target)
                return
            if v.personality.land_holds_item_point:
                # the vehicle that overshot the last waypoint is pulled back to it while it descends
                self.piece = Land(v, (n, e, v.state.d_m), carry=self.piece)
                return
        self.piece = Land(v)

    def _ardupilot_fly_to_land(self, item) -> None:
        """ArduCopter's NAV_LAND at a location: first a leg to it at the current altitude, then the
        descent (mode_auto.cpp:1575-1593 do_land -> wp_start; verify_land :2013-2020 starts the descent
        once wp_nav has reached it). The altitude is current_loc's, whole centimetres truncated
        (inertia.cpp:20, int32 of the estimate; shift_alt_to_current_alt, mode_auto.cpp:1436-1443), and
        the leg starts at the last waypoint's destination (AC_WPNav.cpp:302, origin = destination): a
        vehicle hovering a few mm under its target (SITL's does: personality.ARDUPILOT_GAINS
        accel_z_sag_m_s2) gets a 1 cm leg, which the S-curve still flies in 8 jerk times
        (SCurve.cpp:743-778, calculate_path), over a second before the descent (README, ArduPilot
        fidelity); one hovering on or above its target descends at once."""
        v = self.v
        n, e, _ = v.item_ned(item)
        alt_cm = math.trunc(-v.reported_ned()[2] * 100.0)
        start = self.piece.end if isinstance(self.piece, Fly) and self.piece.done else v.state.pos
        self.land_target = (n, e, -alt_cm / 100.0)
        self.piece = Fly(v, self.land_target, start=start, v_start=0.0,
                         track_scale=getattr(self.piece, "track_scale", 1.0))

    def _verify_land(self, item) -> bool:
        v = self.v
        if isinstance(self.piece, Fly) and self.piece.done:
            self.piece = Land(v, self.piece.end)
        if not v.armed and v.landed:
            return True
        return False

    # -- NAV_RETURN_TO_LAUNCH ---------------------------------------------------------------------
    def _start_return_to_launch(self, item) -> None:
        self.piece = ReturnToLaunch(self.v, self.v.personality)

    def _verify_return_to_launch(self, item) -> bool:
        return not self.v.armed and self.v.landed

    # -- the start / verify pair of each NAV command; the others fly as a waypoint to their point ----
    WAYPOINT: tuple[Callable, Callable] = (_start_waypoint, _verify_waypoint)
    COMMANDS: dict[int, tuple[Callable, Callable]] = {
        C.MAV_CMD_NAV_TAKEOFF: (_start_takeoff, _verify_takeoff),
        C.MAV_CMD_NAV_WAYPOINT: WAYPOINT,
        C.MAV_CMD_NAV_LOITER_UNLIM: WAYPOINT,  # _verify_hold never ends it
        C.MAV_CMD_NAV_LOITER_TIME: WAYPOINT,   # held param1 seconds once there
        C.MAV_CMD_NAV_LAND: (_start_land, _verify_land),
        C.MAV_CMD_NAV_RETURN_TO_LAUNCH: (_start_return_to_launch, _verify_return_to_launch),
    }


def _takeoff_accepted(v: "Body", target_alt_m: float) -> bool | None:
    """PX4's takeoff test (navigator/mission_block.cpp:214-226): above the takeoff altitude less
    NAV_MC_ALT_RAD, or less half the altitude when that is lower; None without NAV_MC_ALT_RAD
    (ArduPilot: the climb's end)."""
    below = v.limits.alt_accept_radius_m
    if below is None:
        return None
    return v.alt_rel_m > target_alt_m - (target_alt_m / 2.0 if 0 < target_alt_m < below else below)


def first_nav_item(items, seq: int) -> MissionItem | None:
    """The first NAV item at or after ``seq``: where ArduPilot's mission stops once it has run the DO
    items before it (AP_Mission::advance_current_nav_cmd)."""
    return next((item for item in items[max(seq, 0):] if item.command in NAV_COMMANDS), None)


def _num(value: float, default: float = 0.0) -> float:
    """A mission parameter, with NaN ("use the default") read as ``default``."""
    return value if math.isfinite(value) else default


def _distance(a: Vec3, b: Vec3) -> float:
    return math.sqrt(sum((a[i] - b[i]) ** 2 for i in range(3)))


def px4_track_state(prev: Vec3, target: Vec3, pos: Vec3, radius_m: float) -> tuple[str, Vec3]:
    """FlightTaskAuto::_getCurrentState (PX4 1.15.4 FlightTaskAuto.cpp:626-657): "none",
    "target_behind", "previous_infront" or "offtrack" for a vehicle at ``pos`` on the line ``prev``
    -> ``target`` with the target's acceptance radius, and the closest point of the line."""
    closest, off_m = _closest_on_line(prev, target, pos)
    dn, de = target[0] - prev[0], target[1] - prev[1]
    length = math.hypot(dn, de)
    if length < 1e-6:  # FLT_EPSILON on the unit vector: no line to follow
        return "none", closest
    un, ue = dn / length, de / length
    if un * (target[0] - pos[0]) + ue * (target[1] - pos[1]) < 0.0:
        return "target_behind", closest
    along_prev = un * (pos[0] - prev[0]) + ue * (pos[1] - prev[1])
    if along_prev < 0.0 and math.hypot(pos[0] - prev[0], pos[1] - prev[1]) > radius_m:
        return "previous_infront", closest
    if off_m > radius_m:
        return "offtrack", closest
    return "none", closest


def _closest_on_line(a: Vec3, b: Vec3, p: Vec3) -> tuple[Vec3, float]:
    """The horizontal foot of ``p`` on the (unbounded) line a -> b, and p's horizontal distance from it."""
    dn, de = b[0] - a[0], b[1] - a[1]
    length2 = dn * dn + de * de
    u = ((p[0] - a[0]) * dn + (p[1] - a[1]) * de) / length2 if length2 > 1e-12 else 0.0
    foot = (a[0] + u * dn, a[1] + u * de, b[2])
    return foot, math.hypot(p[0] - foot[0], p[1] - foot[1])


MODE_CLASSES: dict[str, type[Mode]] = {
    # ArduPilot Copter
    "STABILIZE": HoldMode, "ACRO": HoldMode, "ALT_HOLD": HoldMode, "AUTO": AutoMode,
    "GUIDED": GuidedMode, "LOITER": HoldMode, "RTL": RtlMode, "CIRCLE": HoldMode,
    "LAND": LandMode, "DRIFT": HoldMode, "SPORT": HoldMode, "POSHOLD": HoldMode,
    "BRAKE": HoldMode, "SMART_RTL": RtlMode,
    # PX4
    "MANUAL": HoldMode, "ALTCTL": HoldMode, "POSCTL": HoldMode, "OFFBOARD": GuidedMode,
    "STABILIZED": HoldMode, "AUTO.READY": HoldMode, "AUTO.TAKEOFF": TakeoffMode,
    "AUTO.LOITER": GuidedMode, "AUTO.MISSION": AutoMode, "AUTO.RTL": RtlMode,
    "AUTO.LAND": LandMode,
}
