"""The simulated vehicle: state, parameters, modes, mission, messages in and out.

``Vehicle.handle(msg, link)`` processes one incoming message (never raises): the mission
protocol's, the commands (sitl/commands.py) and the rest (sitl/handlers.py). ``Vehicle.tick(dt)``
advances one simulated step: sensors, the current mode's setpoint, physics, land detection,
auto-disarm, the failsafes (sitl/failsafes.py), battery, and the ground-truth track. The server
calls both from one thread and sends due telemetry after each tick.

Where ArduPilot and PX4 differ the vehicle reads a field of its personality; modes see it only
through ``sitl.modes.ModeContext``.
"""
from __future__ import annotations

import logging
import math
import random
import time
from dataclasses import dataclass, replace
from typing import Callable

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sitl import commands, handlers
from sitl.battery import Battery, flight_current_a
from sitl.failsafes import Failsafes
from sitl.mission_protocol import MissionProtocol
from sitl.mission_store import MissionStore
from sitl.modes import MODE_CLASSES, AutoMode, HoldMode, Mode, TakeoffMode, first_nav_item
from sitl.params import ParamTable
from sitl.personality import FlightLimits, Personality
from sitl.physics import Gains, State, geodetic_to_ned, ned_to_geodetic, transition
from sitl.telemetry import Telemetry
from sitl.trajectory import Limits3
from sitl.truth import TruthTrack

log = logging.getLogger(__name__)
M = mavlink2

Home = tuple[float, float, float]  # lat_deg, lon_deg, alt_m AMSL


@dataclass(frozen=True)
class Environment:
    """Optional seeded disturbances: steady wind (from ``wind_from_deg``), gusts, GPS noise."""

    wind_m_s: float = 0.0
    wind_from_deg: float = 0.0
    gust_m_s: float = 0.0
    gps_noise_m: float = 0.0
    drag_per_s: float = 0.25


class Vehicle:
    """One multicopter with an autopilot personality."""

    def __init__(self, personality: Personality, *, now: Callable[[], float],
                 home: tuple[float, float, float, float], sysid: int = 1, compid: int = 1,
                 prearm_delay_s: float | None = None, busy_after_change_s: float = 0.0,
                 environment: Environment = Environment(), seed: int | None = None,
                 links: Callable[[], list] = lambda: [], param_overrides: dict | None = None,
                 storage_ready_after_s: float = 0.0) -> None:
        self.personality = personality
        self._now = now
        self.sysid, self.compid = sysid, compid
        self._links = links
        self.rng = random.Random(seed)
        self.boot_unix_s = time.time()
        self.env = environment
        self.params = ParamTable(personality.params, bytewise=personality.bytewise_params)
        self.params.set(personality.sysid_param, sysid)
        for name, value in (param_overrides or {}).items():
            if not self.params.set(name, value):
                raise ValueError(f"parameter {name!r} unknown to the {personality.name} personality")
        self.telemetry = Telemetry(self)
        self.store = MissionStore(personality.mission.capacity)
        behaviour = replace(personality.mission, storage_ready_after_s=storage_ready_after_s)
        self.mission = MissionProtocol(self.store, behaviour, now=now,
                                       home=self._home_for_mission, send_all=self.send_all,
                                       sysid=sysid, compid=compid, mission_state=self._mission_state)
        delay = personality.prearm_delay_s if prearm_delay_s is None else prearm_delay_s
        self.ready_at_s = now() + max(delay, 0.0)
        self.gps_at_s = now() + min(max(delay, 0.0), personality.gps_fix_within_s)
        self.busy_after_change_s = busy_after_change_s
        self.gains = personality.gains
        self._gains_version = -1
        self.statustexts: list[tuple[float, int, str]] = []
        self.reached: list[int] = []
        self.truth_track = TruthTrack()  # bounded (sitl/truth.py); reads like a list of row tuples
        self._pending_after_ack: list[tuple[object, object]] = []
        self._gust = [0.0, 0.0]
        self._prearm_text_s = -math.inf
        self._gps_err = [0.0, 0.0]
        self._boot(home)

    def _boot(self, home: tuple[float, float, float, float]) -> None:
        lat, lon, alt, heading = home
        self.origin: Home = (lat, lon, alt)
        self.home: Home = (lat, lon, alt)
        self.home_set = False
        self.state = State(yaw_rad=math.radians(heading))
        self.armed = False
        self.armed_at_s = 0.0
        self.landed = True
        self.landed_at_s = self.now()
        self.took_off_since_arm = False
        self._ground_s = 0.0
        self.speed_override: dict[str, float] = {}
        self._limits_key = None
        self.limits_version = 0
        self.busy_until_s = -1.0
        self.pending_takeoff_alt_m: float | None = None
        self._mission_version = self.store.version
        self.failsafes = Failsafes(self)
        rules = self.personality.battery
        cells = rules.cells if rules.cells_param is None else int(self.params.get(rules.cells_param, rules.cells))
        cap = self.params.get("BATT_CAPACITY", 0) or self.params.get("BAT1_CAPACITY", 5000)
        self.battery = Battery(cells, cap)
        self.mode: Mode = HoldMode(self, self.personality.initial_mode)
        self.mode.init()
        self.mode_name = self.personality.initial_mode

    # -- clock and frames ---------------------------------------------------------------------------
    def now(self) -> float:
        return self._now()

    def now_ms(self) -> int:
        return int(round(self._now() * 1000.0)) & 0xFFFFFFFF

    @property
    def home_ned(self):
        return geodetic_to_ned(*self.home, self.origin)

    @property
    def alt_rel_m(self) -> float:
        """Altitude above home."""
        return self.home_ned[2] - self.state.d_m

    def geodetic(self) -> Home:
        s = self.state
        return ned_to_geodetic(s.n_m, s.e_m, s.d_m, self.origin)

    def reported_ned(self):
        s = self.state
        return s.n_m + self._gps_err[0], s.e_m + self._gps_err[1], s.d_m

    def reported_geodetic(self) -> Home:
        return ned_to_geodetic(*self.reported_ned(), self.origin)

    def item_alt_rel_m(self, item) -> float:
        """An item's altitude above home, whatever its frame."""
        if item.frame in (M.MAV_FRAME_GLOBAL, M.MAV_FRAME_GLOBAL_INT):
            return item.z - self.home[2]
        return item.z  # relative (and terrain, the ground being flat)

    def item_ned(self, item):
        """Where an item points in local NED (its own position, or here when it has none)."""
        s = self.state
        alt_rel = self.item_alt_rel_m(item)
        d = self.home_ned[2] - alt_rel
        if item.x == 0 and item.y == 0:
            return (s.n_m, s.e_m, d if item.z != 0 or item.command != M.MAV_CMD_NAV_WAYPOINT else s.d_m)
        n, e, _ = geodetic_to_ned(item.x / 1e7, item.y / 1e7, 0.0, self.origin)
        return (n, e, d)

    def stopping_point(self):
        s = self.state
        a = max(self.limits.accel_xy_m_s2, 0.5)
        k = s.ground_speed_m_s / (2.0 * a)
        return (s.n_m + s.vn_m_s * k, s.e_m + s.ve_m_s * k, min(s.d_m + s.vd_m_s * abs(s.vd_m_s) / 4.0, 0.0))

    # -- limits (parameters plus DO_CHANGE_SPEED overrides) ------------------------------------------
    @property
    def limits(self) -> FlightLimits:
        key = (self.params.version, tuple(sorted(self.speed_override.items())))
        if key != self._limits_key:
            lim = self.personality.limits(self.params)
            self._limits = replace(lim, **self.speed_override)
            self._limits_key = key
            self.limits_version += 1
        return self._limits

    def leg_limits(self) -> Limits3:
        lim = self.limits
        return Limits3(lim.speed_xy_m_s, lim.speed_up_m_s, lim.speed_down_m_s,
                       lim.accel_xy_m_s2, lim.accel_z_m_s2, lim.jerk_m_s3, lim.jerk_time_s,
                       lim.corner_speed_factor)

    def change_speed(self, kind: float, speed: float) -> bool:
        if not math.isfinite(kind):
            return False
        kind = int(kind)
        field = {0: "speed_xy_m_s", 1: "speed_xy_m_s", 2: "speed_up_m_s", 3: "speed_down_m_s"}.get(kind)
        if field is None or not math.isfinite(speed):
            return False
        if speed == -2:
            self.speed_override.pop(field, None)
        elif speed > 0:
            self.speed_override[field] = speed
        return True

    # -- readiness ------------------------------------------------------------------------------------
    @property
    def gps_fix(self) -> bool:
        return self.now() >= self.gps_at_s

    @property
    def position_ready(self) -> bool:
        if self.personality.position_ready_at_gps_fix:
            return self.gps_fix
        return self.now() >= self.ready_at_s

    def prearm_ok(self) -> bool:
        return self.now() >= self.ready_at_s and self.home_set

    # -- heartbeat fields -------------------------------------------------------------------------------
    def custom_mode(self) -> int:
        return self.personality.modes[self.mode_name]

    def base_mode(self) -> int:
        flags = (M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | M.MAV_MODE_FLAG_STABILIZE_ENABLED
                 | self.personality.mode_flags[self.mode_name])
        if self.armed:
            flags |= M.MAV_MODE_FLAG_SAFETY_ARMED
        return flags

    def system_status(self) -> int:
        if self.failsafes.gcs is not None and self.armed:
            return M.MAV_STATE_CRITICAL
        if self.armed:
            return M.MAV_STATE_ACTIVE
        return M.MAV_STATE_STANDBY if self.now() >= self.gps_at_s or self.now() > 1.0 else M.MAV_STATE_BOOT

    def landed_state(self) -> int:
        # As ArduCopter's GCS_MAVLINK_Copter::landed_state: ON_GROUND once landing is detected,
        # LANDING for as long as a landing mode runs (also the second on the ground before that).
        if self.landed:
            return M.MAV_LANDED_STATE_ON_GROUND
        if getattr(self.mode, "landing", False):
            return M.MAV_LANDED_STATE_LANDING
        if self.alt_rel_m < 1.0 and self.state.vd_m_s < -0.1:
            return M.MAV_LANDED_STATE_TAKEOFF
        return M.MAV_LANDED_STATE_IN_AIR

    def autopilot_version(self):
        p = self.personality
        return M.MAVLink_autopilot_version_message(
            p.capabilities, p.flight_sw_version, 0, 0, 0, list(p.flight_custom_version), [0] * 8,
            [0] * 8, p.vendor_id, p.product_id, 0x0123456789ABCDEF + self.sysid)

    def _home_for_mission(self):
        return self.home if self.home_set else None

    def _mission_state(self) -> int:
        items = self.store.items()
        if len(items) <= self.personality.mission_first_seq:
            return M.MISSION_STATE_NO_MISSION
        if isinstance(self.mode, AutoMode):
            if self.mode.running:
                return M.MISSION_STATE_ACTIVE
            if self.mode.complete:
                return M.MISSION_STATE_COMPLETE
            return M.MISSION_STATE_PAUSED
        return M.MISSION_STATE_NOT_STARTED

    # -- messages out ------------------------------------------------------------------------------
    def send_all(self, msg) -> None:
        for link in self._links():
            link.send(msg)

    def statustext(self, severity: int, text: str) -> None:
        self.statustexts.append((self.now(), severity, text))
        log.info("STATUSTEXT %s", text)
        self.send_all(M.MAVLink_statustext_message(severity, text.encode("ascii", "replace")[:50]))

    def after_ack(self, link, msg) -> None:
        """Queue ``msg`` to go out on ``link`` right after the COMMAND_ACK being prepared."""
        self._pending_after_ack.append((link, msg))

    def mission_item_reached(self, seq: int) -> None:
        self.reached.append(seq)
        self.send_all(M.MAVLink_mission_item_reached_message(seq))
        if self.personality.reached_text is not None:
            self.statustext(M.MAV_SEVERITY_INFO, self.personality.reached_text.format(seq=seq))

    def set_mission_current(self, seq: int) -> None:
        if seq != self.store.current_seq and 0 <= seq < len(self.store.items()):
            self.store.set_current(seq)
            self.send_all(self.mission.mission_current_message())

    # -- messages in --------------------------------------------------------------------------------
    def handle(self, msg, link) -> None:
        """Process one incoming message; an exception in a handler is logged, never raised."""
        try:
            if self.mission.handle(msg, link):
                return
            handler = handlers.HANDLERS.get(msg.get_type())
            if handler is not None and self._for_us(msg):
                handler(self, msg, link)
        except Exception:
            log.exception("handler for %s failed", getattr(msg, "get_type", lambda: "?")())

    def _for_us(self, msg) -> bool:
        target = getattr(msg, "target_system", 0)
        comp = getattr(msg, "target_component", 0)
        return target in (0, self.sysid) and comp in (0, self.compid)

    def send_after_ack(self) -> None:
        """Send what ``after_ack`` queued (the COMMAND_ACK has just gone out)."""
        pending, self._pending_after_ack = self._pending_after_ack, []
        for target_link, out in pending:
            target_link.send(out)

    # -- actions (commands call these) ------------------------------------------------------------
    def arm(self, *, force: bool = False) -> int:
        if self.armed:
            return commands.ACCEPTED
        if self.now() < self.busy_until_s:
            return M.MAV_RESULT_TEMPORARILY_REJECTED
        if not force:
            if not self.prearm_ok():
                for text in self.personality.prearm_texts:
                    self.statustext(M.MAV_SEVERITY_CRITICAL, text)
                return self.personality.arm_refused_result
            if not self.mode.allows_arming:
                self.statustext(M.MAV_SEVERITY_CRITICAL, "Arm: Mode not armable")
                return commands.FAILED
        self.armed = True
        self.armed_at_s = self.now()
        self.took_off_since_arm = False
        if self.personality.armed_text is not None:
            self.statustext(M.MAV_SEVERITY_INFO, self.personality.armed_text)
        return commands.ACCEPTED

    def disarm_command(self, *, force: bool = False) -> int:
        if not self.armed:
            return commands.ACCEPTED
        if not self.landed and not force:
            if self.personality.disarm_flying_text is not None:
                self.statustext(M.MAV_SEVERITY_CRITICAL, self.personality.disarm_flying_text)
            return self.personality.refused_result
        self.disarm("command")
        return commands.ACCEPTED

    def disarm(self, reason: str) -> None:
        if not self.armed:
            return
        self.armed = False
        self.speed_override.clear()
        log.info("disarmed (%s)", reason)
        p = self.personality
        if p.disarmed_text is not None:
            self.statustext(M.MAV_SEVERITY_INFO,
                            p.disarmed_text.format(reason=p.disarm_reason_words.get(reason, reason)))
        first = self.personality.mission_first_seq
        if self.personality.reset_current_after_disarm and len(self.store.items()) > first:
            self.set_mission_current(self._restart_seq(first) if isinstance(self.mode, AutoMode) else first)

    def _restart_seq(self, first: int) -> int:
        """ArduPilot disarmed in AUTO: the reset mission restarts from ``first`` (AP_Mission::start ->
        advance_current_nav_cmd) and stops at its first NAV item, whose seq becomes current. A later
        AUTO resumes there (AP_Mission::resume, AP_Mission.cpp:127-172, MIS_RESTART 0), so the DO
        items before it (a mission's DO_CHANGE_SPEED) do not run again, also for a new mission
        uploaded meanwhile (the upload keeps the index: mission_protocol.py _finish). Measured on
        real ArduCopter 4.5.7: a second mission on one vehicle flew at WPNAV_SPEED."""
        nav = first_nav_item(self.store.items(), first)
        return first if nav is None else nav.seq

    def set_custom_mode(self, custom_mode: int) -> int:
        name = self.personality.mode_name(custom_mode)
        if name is None:
            return self.personality.unknown_mode_result
        return self.set_mode(name)

    def set_mode(self, name: str) -> int:
        if name == self.mode_name:
            return commands.ACCEPTED
        cls = MODE_CLASSES.get(name)
        if cls is None or name not in self.personality.modes:
            return commands.UNSUPPORTED
        mode = cls(self, name)
        reason = mode.init()
        if reason is not None:
            self.statustext(M.MAV_SEVERITY_WARNING, f"Flight mode change failed: {reason}")
            return commands.FAILED
        self.mode.exit()
        self.mode, self.mode_name = mode, name
        self.busy_until_s = self.now() + self.busy_after_change_s
        return commands.ACCEPTED

    def takeoff(self, alt_rel_m: float | None) -> int:
        if not self.armed:
            return self.personality.refused_result
        if not self.landed:
            return commands.FAILED
        alt = alt_rel_m if alt_rel_m is not None else self.limits.takeoff_alt_m
        if alt <= 0:
            return commands.DENIED
        takeoff_mode = self.personality.takeoff_mode
        if takeoff_mode is not None:
            self.pending_takeoff_alt_m = alt
            if self.mode_name == takeoff_mode:  # again in the takeoff mode: start over
                self.mode = TakeoffMode(self, takeoff_mode)
                self.mode.init()
                return commands.ACCEPTED
            return self.set_mode(takeoff_mode)
        if self.mode_name not in self.personality.takeoff_modes or not isinstance(self.mode, HoldMode):
            return commands.FAILED
        self.mode.takeoff(alt)
        return commands.ACCEPTED

    def mission_start(self) -> int:
        auto = self.personality.mode_names["auto"]
        result = self.set_mode(auto)
        if result != commands.ACCEPTED:
            return result
        if isinstance(self.mode, AutoMode) and not self.mode.running:
            self.mode.start_mission()
        return commands.ACCEPTED

    def jump_to_item(self, seq: int) -> bool:
        if not self.mission.set_current(seq):
            return False
        if isinstance(self.mode, AutoMode):
            self.mode.jump_to(seq)
        return True

    def reposition(self, lat, lon, alt_amsl, *, speed_m_s, change_mode: bool) -> int:
        p = self.personality
        if self.mode_name not in p.guided_modes:
            change_mode = change_mode or p.reposition_changes_mode
            if not change_mode or self.set_mode(p.mode_names["guided"]) != commands.ACCEPTED:
                return commands.FAILED
        if self.landed:
            return commands.FAILED
        s = self.state
        if lat is None:
            n, e = s.n_m, s.e_m
        else:
            n, e, _ = geodetic_to_ned(lat, lon, 0.0, self.origin)
        d = s.d_m if alt_amsl is None else self.origin[2] - alt_amsl
        if speed_m_s is not None:
            self.change_speed(1, speed_m_s)
        self.mode.goto((n, e, d))
        return commands.ACCEPTED

    def set_home(self, lat: float, lon: float, alt: float) -> None:
        self.home = (lat, lon, alt)
        self.home_set = True
        self.send_all(self.telemetry.build(M.MAVLINK_MSG_ID_HOME_POSITION))

    def set_home_here(self) -> None:
        self.set_home(*self.geodetic())

    def set_home_from_item(self, item) -> None:
        if item.param1 >= 0.5 or (item.x == 0 and item.y == 0):
            self.set_home_here()
        else:
            self.set_home(item.x / 1e7, item.y / 1e7, item.z)

    def reset(self, home: tuple[float, float, float, float]) -> None:
        """Campaign helper: disarm on the ground and move to a new home (same clock, params, store)."""
        self.armed = False
        self._boot(home)
        if self.position_ready:
            self.set_home(*self.origin)

    # -- the simulation step ---------------------------------------------------------------------------
    def tick(self, dt: float) -> None:
        now = self.now()
        self.mission.tick()
        if self.store.version != self._mission_version:
            self._mission_version = self.store.version
            self.busy_until_s = now + self.busy_after_change_s
        if not self.home_set and self.position_ready:
            self.set_home_here()
            self.statustext(M.MAV_SEVERITY_INFO, self.personality.home_set_text)
        repeat_s = self.personality.prearm_text_repeat_s
        if (repeat_s is not None and not self.armed and not self.prearm_ok()
                and now - self._prearm_text_s >= repeat_s and now >= 2.0):
            self._prearm_text_s = now
            for text in self.personality.prearm_texts:
                self.statustext(M.MAV_SEVERITY_CRITICAL, text)
        sp = self.mode.run(dt)
        if not self.armed:
            sp = replace(sp, thrust=False)
        self._step_physics(sp, dt)
        self._detect_landing(dt)
        self._auto_disarm()
        self.failsafes.check_fence()
        self.failsafes.check_gcs()
        self.battery.step(dt, flight_current_a(armed=self.armed, landed=self.landed, state=self.state))
        self.failsafes.check_battery(self.battery, dt)
        s = self.state
        lat, lon, alt = self.geodetic()
        self.truth_track.append((self.now(), lat, lon, alt, s.n_m, s.e_m, s.d_m,
                                 s.vn_m_s, s.ve_m_s, s.vd_m_s))

    def _step_physics(self, sp, dt: float) -> None:
        env = self.env
        dist = (0.0, 0.0, 0.0)
        if not self.landed and (env.wind_m_s > 0 or env.gust_m_s > 0):
            tau = 2.0
            for i in range(2):
                self._gust[i] += (-self._gust[i] / tau) * dt + env.gust_m_s * math.sqrt(2 * dt / tau) \
                    * self.rng.gauss(0.0, 1.0)
            to = math.radians(env.wind_from_deg + 180.0)
            wind = (env.wind_m_s * math.cos(to) + self._gust[0], env.wind_m_s * math.sin(to) + self._gust[1])
            s = self.state
            # the push is the airframe's drag on the air's velocity; physics applies its still-air part
            drag = self.gains.drag_per_s or env.drag_per_s
            still_air = 0.0 if self.gains.drag_per_s else env.drag_per_s
            dist = (drag * wind[0] - still_air * s.vn_m_s, drag * wind[1] - still_air * s.ve_m_s, 0.0)
        if env.gps_noise_m > 0:
            tau = 5.0
            for i in range(2):
                self._gps_err[i] += (-self._gps_err[i] / tau) * dt + env.gps_noise_m * \
                    math.sqrt(2 * dt / tau) * self.rng.gauss(0.0, 1.0)
        err = self._gps_err
        est = replace(self.state, n_m=self.state.n_m + err[0], e_m=self.state.e_m + err[1])
        nxt = transition(est, sp, self._physics_gains(), dt, dist)
        self.state = replace(nxt, n_m=nxt.n_m - err[0], e_m=nxt.e_m - err[1])

    def _physics_gains(self) -> Gains:
        lim = self.limits  # first: it bumps limits_version when the parameters changed
        if self._gains_version != self.limits_version:
            self._gains_version = self.limits_version
            self.gains = self.personality.physics_gains(lim)
        return self.gains

    def _detect_landing(self, dt: float) -> None:
        s = self.state
        if self.landed:
            if self.armed and s.d_m < -0.3:
                self.landed = False
                self.took_off_since_arm = True
                self._ground_s = 0.0
            return
        if s.on_ground:
            self._ground_s += dt
            if self._ground_s >= 1.0:
                self.landed = True
                self.landed_at_s = self.now()
        else:
            self._ground_s = 0.0

    def _auto_disarm(self) -> None:
        if not self.armed or not self.landed:
            return
        now = self.now()
        lim = self.limits
        after_landing_s = lim.land_disarm_s if self.personality.disarm_delay_after_landing else None
        if getattr(self.mode, "landing", False) and self.took_off_since_arm:
            if now - self.landed_at_s >= (after_landing_s or 0.0):
                self.disarm("landed")
            return
        since = max(self.armed_at_s, self.landed_at_s)
        delay = after_landing_s if (self.took_off_since_arm and after_landing_s is not None) \
            else lim.preflight_disarm_s
        if delay > 0 and now - since >= delay:
            self.disarm("preflight" if not self.took_off_since_arm else "landed")
