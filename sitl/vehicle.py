"""The simulated vehicle: state, parameters, modes, mission, messages in and out.

``Vehicle.handle(msg, link)`` processes one incoming message (never raises); ``Vehicle.tick(dt)``
advances one simulated step: sensors, the current mode's setpoint, physics, land detection,
auto-disarm, geofence, battery, and the ground-truth track. The server calls both from one
thread and sends due telemetry after each tick.
"""
from __future__ import annotations

import logging
import math
import random
import time
from dataclasses import dataclass, replace
from typing import Callable

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sitl import commands
from sitl.fence import Fence
from sitl.mission_protocol import BEHAVIOURS, MissionProtocol
from sitl.mission_store import FENCE, MissionStore
from sitl.modes import MODE_CLASSES, AutoMode, GuidedMode, HoldMode, Mode, TakeoffMode
from sitl.params import ParamTable
from sitl.personality import FlightLimits, Personality
from sitl.physics import State, geodetic_to_ned, ned_to_geodetic, transition
from sitl.telemetry import Telemetry
from sitl.trajectory import Limits3
from sitl.truth import TruthTrack

log = logging.getLogger(__name__)
M = mavlink2

Home = tuple[float, float, float]  # lat_deg, lon_deg, alt_m AMSL


@dataclass
class Battery:
    """A simple drain model: current from the flight phase, voltage sagging with charge used."""

    cells: int
    capacity_mah: float
    consumed_mah: float = 0.0
    current_a: float = 0.0
    v_full_cell: float = 4.2
    v_empty_cell: float = 3.5

    @property
    def remaining_pct(self) -> float:
        if self.capacity_mah <= 0:
            return 100.0
        return max(0.0, 100.0 * (1.0 - self.consumed_mah / self.capacity_mah))

    @property
    def voltage_v(self) -> float:
        frac = self.remaining_pct / 100.0
        cell = self.v_empty_cell + (self.v_full_cell - self.v_empty_cell) * frac
        return max(self.cells * cell - 0.01 * self.current_a, 0.0)

    def step(self, dt: float, current_a: float) -> None:
        self.current_a = current_a
        self.consumed_mah += current_a * dt / 3.6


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
        id_param = "SYSID_THISMAV" if personality.name == "ardupilot" else "MAV_SYS_ID"
        self.params.set(id_param, sysid)
        for name, value in (param_overrides or {}).items():
            if not self.params.set(name, value):
                raise ValueError(f"parameter {name!r} unknown to the {personality.name} personality")
        self.telemetry = Telemetry(self)
        self.store = MissionStore(BEHAVIOURS[personality.name].capacity)
        behaviour = replace(BEHAVIOURS[personality.name], storage_ready_after_s=storage_ready_after_s)
        self.mission = MissionProtocol(self.store, behaviour, now=now,
                                       home=self._home_for_mission, send_all=self.send_all,
                                       sysid=sysid, compid=compid, mission_state=self._mission_state)
        delay = personality.prearm_delay_s if prearm_delay_s is None else prearm_delay_s
        self.ready_at_s = now() + max(delay, 0.0)
        self.gps_at_s = now() + min(max(delay, 0.0), 3.0 if personality.name == "ardupilot" else 5.0)
        self.busy_after_change_s = busy_after_change_s
        self.gains = personality.gains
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
        self.fence_breach: str | None = None
        self.fence_breach_count = 0
        self.fence_breach_time_ms = 0
        self._fence_key = None
        self._fence = None
        self._mission_version = self.store.version
        self.last_gcs_heartbeat_s: float | None = None
        self.failsafe: str | None = None
        self.battery_failsafe: str | None = None
        self._battery_low_s = 0.0
        cells = 3 if self.personality.name == "ardupilot" else int(self.params.get("BAT1_N_CELLS", 4))
        cap = self.params.get("BATT_CAPACITY", 0) or self.params.get("BAT1_CAPACITY", 5000)
        self.battery = Battery(cells, cap)
        self.mode: Mode = HoldMode(self, self.personality.initial_mode)
        self.mode.enter()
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
        if self.personality.name == "px4":
            return self.gps_fix
        return self.now() >= self.ready_at_s

    def prearm_ok(self) -> bool:
        return self.now() >= self.ready_at_s and self.home_set

    def fence_enabled(self) -> bool:
        if self.personality.name == "ardupilot":
            return self.params["FENCE_ENABLE"] >= 1
        return self.params["GF_ACTION"] != 0 and (
            bool(self.store.items(FENCE)) or self.params["GF_MAX_HOR_DIST"] > 0
            or self.params["GF_MAX_VER_DIST"] > 0)

    # -- heartbeat fields -------------------------------------------------------------------------------
    def custom_mode(self) -> int:
        return self.personality.modes[self.mode_name]

    def base_mode(self) -> int:
        flags = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | M.MAV_MODE_FLAG_STABILIZE_ENABLED
        if self.personality.name == "ardupilot":
            flags |= M.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
            if self.mode_name in ("AUTO", "GUIDED", "RTL", "LAND", "SMART_RTL", "LOITER", "BRAKE"):
                flags |= M.MAV_MODE_FLAG_GUIDED_ENABLED
        else:
            if self.mode_name.startswith("AUTO") or self.mode_name == "OFFBOARD":
                flags |= M.MAV_MODE_FLAG_AUTO_ENABLED | M.MAV_MODE_FLAG_GUIDED_ENABLED
            else:
                flags |= M.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
        if self.armed:
            flags |= M.MAV_MODE_FLAG_SAFETY_ARMED
        return flags

    def system_status(self) -> int:
        if self.failsafe is not None and self.armed:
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
        custom = (b"4a1b2c3d" if self.personality.name == "ardupilot" else b"1f2e3d4c")
        return M.MAVLink_autopilot_version_message(
            self.personality.capabilities, self.personality.flight_sw_version, 0, 0, 0,
            list(custom), [0] * 8, [0] * 8, 0x1209 if self.personality.name == "ardupilot" else 0x26AC,
            0x5740 if self.personality.name == "ardupilot" else 0x0011,
            0x0123456789ABCDEF + self.sysid)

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
        if self.personality.name == "ardupilot":
            self.statustext(M.MAV_SEVERITY_INFO, f"Reached command #{seq}")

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
            handler = _HANDLERS.get(msg.get_type())
            if handler is not None and self._for_us(msg):
                handler(self, msg, link)
        except Exception:
            log.exception("handler for %s failed", getattr(msg, "get_type", lambda: "?")())

    def _for_us(self, msg) -> bool:
        target = getattr(msg, "target_system", 0)
        comp = getattr(msg, "target_component", 0)
        return target in (0, self.sysid) and comp in (0, self.compid)

    def _on_heartbeat(self, msg, link) -> None:
        if msg.type == M.MAV_TYPE_GCS:
            self.last_gcs_heartbeat_s = self.now()
            link.peer_sysid = msg.get_srcSystem()

    def _on_command(self, msg, link) -> None:
        cmd = commands.Command.from_message(msg, link)
        result = commands.execute(self, cmd)
        link.send(M.MAVLink_command_ack_message(cmd.command, result, 0, 0, cmd.src[0], cmd.src[1]))
        pending, self._pending_after_ack = self._pending_after_ack, []
        for target_link, out in pending:
            target_link.send(out)

    def _on_set_mode(self, msg, link) -> None:
        if msg.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            self.set_custom_mode(msg.custom_mode)

    def _on_param_request_list(self, msg, link) -> None:
        for name in self.params.names():
            link.send(self.params.param_value_msg(name))

    def _on_param_request_read(self, msg, link) -> None:
        if msg.param_index >= 0:
            name = self.params.name_at(msg.param_index)
        else:
            name = _param_name(msg.param_id)
        if name is not None and name in self.params:
            link.send(self.params.param_value_msg(name))

    def _on_param_set(self, msg, link) -> None:
        name = _param_name(msg.param_id)
        if name not in self.params:
            return  # both autopilots stay silent for an unknown name
        value = self.params.decode(name, msg.param_value, msg.param_type)
        self.params.set(name, value)
        self.send_all(self.params.param_value_msg(name))

    def _on_timesync(self, msg, link) -> None:
        if msg.tc1 == 0:
            link.send(M.MAVLink_timesync_message(int(self.now() * 1e9), msg.ts1))

    def _on_request_data_stream(self, msg, link) -> None:
        self.telemetry.request_data_stream(link, msg.req_stream_id, msg.req_message_rate,
                                           bool(msg.start_stop))

    def _accepts_setpoints(self) -> bool:
        """SET_POSITION_TARGET_* steer the vehicle only in GUIDED (ArduPilot) / OFFBOARD (PX4)."""
        return isinstance(self.mode, GuidedMode) and self.mode_name in ("GUIDED", "OFFBOARD")

    def _on_position_target_global(self, msg, link) -> None:
        if not self._accepts_setpoints():
            return
        mask = msg.type_mask
        if not mask & M.POSITION_TARGET_TYPEMASK_X_IGNORE:
            relative = msg.coordinate_frame in (M.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                                                M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)
            alt = msg.alt + self.home[2] if relative else msg.alt
            if not all(math.isfinite(x) for x in (msg.lat_int, msg.lon_int, alt)):
                return
            n, e, d = geodetic_to_ned(msg.lat_int / 1e7, msg.lon_int / 1e7, alt, self.origin)
            self.mode.goto((n, e, d))
        elif not mask & M.POSITION_TARGET_TYPEMASK_VX_IGNORE:
            self._velocity_setpoint(msg)

    def _on_position_target_local(self, msg, link) -> None:
        if not self._accepts_setpoints():
            return
        if msg.coordinate_frame != M.MAV_FRAME_LOCAL_NED:
            return
        mask = msg.type_mask
        if not mask & M.POSITION_TARGET_TYPEMASK_X_IGNORE:
            if all(math.isfinite(x) for x in (msg.x, msg.y, msg.z)):
                self.mode.goto((msg.x, msg.y, msg.z))
        elif not mask & M.POSITION_TARGET_TYPEMASK_VX_IGNORE:
            self._velocity_setpoint(msg)

    def _velocity_setpoint(self, msg) -> None:
        """A SET_POSITION_TARGET_* velocity, held for 3 s unless repeated."""
        vel = (msg.vx, msg.vy, msg.vz)
        if all(math.isfinite(x) for x in vel) and not self.landed:
            self.mode.velocity(vel, self.now() + 3.0)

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
        if self.personality.name == "px4":
            self.statustext(M.MAV_SEVERITY_INFO, "Armed by external command")
        return commands.ACCEPTED

    def disarm_command(self, *, force: bool = False) -> int:
        if not self.armed:
            return commands.ACCEPTED
        if not self.landed and not force:
            if self.personality.name == "ardupilot":
                self.statustext(M.MAV_SEVERITY_CRITICAL, "Disarm: vehicle is flying")
            return commands.FAILED if self.personality.name == "ardupilot" else commands.DENIED
        self.disarm("command")
        return commands.ACCEPTED

    def disarm(self, reason: str) -> None:
        if not self.armed:
            return
        self.armed = False
        self.speed_override.clear()
        log.info("disarmed (%s)", reason)
        if self.personality.name == "px4":
            self.statustext(M.MAV_SEVERITY_INFO, "Disarmed by " + ("auto preflight disarming"
                                                                  if reason == "preflight" else reason))
        first = self.personality.mission_first_seq
        if self.personality.reset_current_after_disarm and len(self.store.items()) > first:
            self.set_mission_current(first)

    def set_custom_mode(self, custom_mode: int) -> int:
        name = self.personality.mode_name(custom_mode)
        if name is None:
            return commands.UNSUPPORTED if self.personality.name == "px4" else commands.FAILED
        return self.set_mode(name)

    def set_mode(self, name: str) -> int:
        if name == self.mode_name:
            return commands.ACCEPTED
        cls = MODE_CLASSES.get(name)
        if cls is None or name not in self.personality.modes:
            return commands.UNSUPPORTED
        mode = cls(self, name)
        reason = mode.enter()
        if reason is not None:
            self.statustext(M.MAV_SEVERITY_WARNING, f"Flight mode change failed: {reason}")
            return commands.FAILED
        self.mode.exit()
        self.mode, self.mode_name = mode, name
        self.busy_until_s = self.now() + self.busy_after_change_s
        return commands.ACCEPTED

    def takeoff(self, alt_rel_m: float | None) -> int:
        if not self.armed:
            return commands.FAILED if self.personality.name == "ardupilot" else commands.DENIED
        if not self.landed:
            return commands.FAILED
        alt = alt_rel_m if alt_rel_m is not None else self.limits.takeoff_alt_m
        if alt <= 0:
            return commands.DENIED
        if self.personality.name == "px4":
            self.pending_takeoff_alt_m = alt
            if self.mode_name == "AUTO.TAKEOFF":
                self.mode = TakeoffMode(self, "AUTO.TAKEOFF")
                self.mode.enter()
                return commands.ACCEPTED
            return self.set_mode("AUTO.TAKEOFF")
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
        if isinstance(self.mode, AutoMode) and self.mode.running:
            self.mode.preloaded = None
            self.mode._begin(seq)
        return True

    def reposition(self, lat, lon, alt_amsl, *, speed_m_s, change_mode: bool) -> int:
        if self.personality.name == "px4":
            if self.mode_name not in self.personality.guided_modes:
                if self.set_mode("AUTO.LOITER") != commands.ACCEPTED:
                    return commands.FAILED
        elif self.mode_name != "GUIDED":
            if not change_mode or self.set_mode("GUIDED") != commands.ACCEPTED:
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
            self.statustext(M.MAV_SEVERITY_INFO, "EKF3 IMU0 is using GPS" if self.personality.name ==
                            "ardupilot" else "home set")
        if (self.personality.name == "ardupilot" and not self.armed and not self.prearm_ok()
                and now - self._prearm_text_s >= 30.0 and now >= 2.0):
            self._prearm_text_s = now  # ArduPilot repeats failing pre-arm checks every 30 s
            for text in self.personality.prearm_texts:
                self.statustext(M.MAV_SEVERITY_CRITICAL, text)
        sp = self.mode.tick(dt)
        if not self.armed:
            sp = replace(sp, thrust=False)
        self._step_physics(sp, dt)
        self._detect_landing(dt)
        self._auto_disarm()
        self._check_fence()
        self._check_failsafes()
        self._drain_battery(dt)
        self._check_battery(dt)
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
            still_air = 0.0 if self.gains.drag_per_s else env.drag_per_s  # physics has the still-air drag
            dist = (env.drag_per_s * wind[0] - still_air * s.vn_m_s,
                    env.drag_per_s * wind[1] - still_air * s.ve_m_s, 0.0)
        if env.gps_noise_m > 0:
            tau = 5.0
            for i in range(2):
                self._gps_err[i] += (-self._gps_err[i] / tau) * dt + env.gps_noise_m * \
                    math.sqrt(2 * dt / tau) * self.rng.gauss(0.0, 1.0)
        err = self._gps_err
        est = replace(self.state, n_m=self.state.n_m + err[0], e_m=self.state.e_m + err[1])
        nxt = transition(est, sp, self.gains, dt, dist)
        self.state = replace(nxt, n_m=nxt.n_m - err[0], e_m=nxt.e_m - err[1])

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
        if getattr(self.mode, "landing", False) and self.took_off_since_arm:
            if now - self.landed_at_s >= (lim.land_disarm_s if self.personality.name == "px4" else 0.0):
                self.disarm("landed")
            return
        since = max(self.armed_at_s, self.landed_at_s)
        delay = lim.land_disarm_s if (self.took_off_since_arm and self.personality.name == "px4") \
            else lim.preflight_disarm_s
        if delay > 0 and now - since >= delay:
            self.disarm("preflight" if not self.took_off_since_arm else "landed")

    # -- geofence ------------------------------------------------------------------------------------
    def _fence_now(self):
        key = (self.store.type_version(FENCE), self.params.version, self.home)
        if key != self._fence_key:
            self._fence_key = key
            alt_max = None
            if self.personality.name == "ardupilot" and int(self.params["FENCE_TYPE"]) & 1:
                alt_max = self.params["FENCE_ALT_MAX"]
            elif self.personality.name == "px4" and self.params["GF_MAX_VER_DIST"] > 0:
                alt_max = self.params["GF_MAX_VER_DIST"]
            use_items = self.personality.name == "px4" or int(self.params["FENCE_TYPE"]) & 4
            self._fence = self.store.fence(alt_max_m=alt_max) if use_items else Fence.build(alt_max_m=alt_max)
        return self._fence

    def _home_circle_breach(self) -> str | None:
        if self.personality.name == "ardupilot":
            if not int(self.params["FENCE_TYPE"]) & 2:
                return None
            radius = self.params["FENCE_RADIUS"]
        else:
            radius = self.params["GF_MAX_HOR_DIST"]
            if radius <= 0:
                return None
        home = self.home_ned
        dist = math.hypot(self.state.n_m - home[0], self.state.e_m - home[1])
        return f"{dist:.0f} m from home beyond circle {radius:.0f} m" if dist > radius else None

    def _check_fence(self) -> None:
        if not self.fence_enabled() or not self.armed or self.landed:
            self.fence_breach = None
            return
        lat, lon, _ = self.geodetic()
        reason = self._fence_now().breach(lat, lon, self.alt_rel_m) or self._home_circle_breach()
        if reason is None:
            self.fence_breach = None
            return
        if self.fence_breach is not None:
            return  # still outside: the action already ran
        self.fence_breach = reason
        self.fence_breach_count += 1
        self.fence_breach_time_ms = self.now_ms()
        if self.personality.name == "ardupilot":
            self.statustext(M.MAV_SEVERITY_CRITICAL, f"Fence Breached: {reason}"[:50])
            action = int(self.params["FENCE_ACTION"])
            target = {0: None, 1: "RTL", 2: "LAND", 3: "RTL", 4: "BRAKE", 5: "RTL"}.get(action, "RTL")
        else:
            self.statustext(M.MAV_SEVERITY_CRITICAL, f"Geofence violation: {reason}"[:50])
            action = int(self.params["GF_ACTION"])
            target = {0: None, 1: None, 2: "AUTO.LOITER", 3: "AUTO.RTL", 4: "TERMINATE",
                      5: "AUTO.LAND"}.get(action)
        self._failsafe_action(target)
        self.send_all(self.fence_status_message())

    def fence_status_message(self):
        breach = self.fence_breach
        kind = M.FENCE_BREACH_NONE
        if breach is not None:
            kind = M.FENCE_BREACH_MAXALT if breach.startswith("altitude") else M.FENCE_BREACH_BOUNDARY
        return M.MAVLink_fence_status_message(int(breach is not None), self.fence_breach_count, kind,
                                              self.fence_breach_time_ms, M.FENCE_MITIGATE_VEL_LIMIT
                                              if breach else M.FENCE_MITIGATE_NONE)

    # -- failsafes --------------------------------------------------------------------------------------
    def _check_failsafes(self) -> None:
        if not self.armed or self.landed:
            self.failsafe = None
            return
        if self.failsafe is not None or self.last_gcs_heartbeat_s is None:
            return
        if self.personality.name == "ardupilot":
            enable = int(self.params["FS_GCS_ENABLE"])
            timeout = self.params["FS_GCS_TIMEOUT"]
            action = {1: "RTL", 2: "RTL", 3: "RTL", 4: "RTL", 5: "LAND"}.get(enable)
        else:
            timeout = self.params["COM_DL_LOSS_T"]
            action = {1: "AUTO.LOITER", 2: "AUTO.RTL", 3: "AUTO.LAND", 5: "AUTO.LOITER"}.get(
                int(self.params["NAV_DLL_ACT"]))
        if action is None or self.now() - self.last_gcs_heartbeat_s <= timeout:
            return
        self.failsafe = "gcs"
        self.statustext(M.MAV_SEVERITY_CRITICAL, "GCS Failsafe" if self.personality.name == "ardupilot"
                        else "Connection to ground station lost")
        self._failsafe_action(action)

    def _failsafe_action(self, target: str | None) -> None:
        """Run a failsafe's action: a mode (LAND if that mode refuses), TERMINATE, or None."""
        if target == "TERMINATE":
            self.disarm("flight termination")
        elif target is not None and self.set_mode(target) != commands.ACCEPTED:
            self.set_mode(self.personality.mode_names["land"])

    def _check_battery(self, dt: float) -> None:
        """Low / critical battery: ArduPilot BATT_LOW_VOLT, BATT_LOW_MAH -> BATT_FS_LOW_ACT (and
        CRT); PX4 BAT_LOW_THR (warning), BAT_CRIT_THR -> COM_LOW_BAT_ACT."""
        b = self.battery
        if self.personality.name == "ardupilot":
            p = self.params
            left_mah = b.capacity_mah - b.consumed_mah
            low = (0 < b.voltage_v < p["BATT_LOW_VOLT"]) or (0 < p["BATT_LOW_MAH"] and left_mah < p["BATT_LOW_MAH"])
            crit = (0 < b.voltage_v < p["BATT_CRT_VOLT"]) or (0 < p["BATT_CRT_MAH"] and left_mah < p["BATT_CRT_MAH"])
            level = "critical" if crit else "low" if low else None
            self._battery_low_s = self._battery_low_s + dt if level else 0.0
            if level is None or self._battery_low_s < 10.0 or self.battery_failsafe in (level, "critical"):
                return
            self.battery_failsafe = level
            self.statustext(M.MAV_SEVERITY_CRITICAL,
                            f"Battery 1 is {level} {b.voltage_v:.2f}V used {b.consumed_mah:.0f} mAh")
            action = int(p["BATT_FS_CRT_ACT" if crit else "BATT_FS_LOW_ACT"])
            target = {1: "LAND", 2: "RTL", 3: "RTL", 4: "LAND", 5: "TERMINATE"}.get(action)
        else:
            frac = b.remaining_pct / 100.0
            p = self.params
            level = ("critical" if frac < p["BAT_CRIT_THR"] else "low" if frac < p["BAT_LOW_THR"]
                     else None)
            if level is None or self.battery_failsafe in (level, "critical"):
                return
            self.battery_failsafe = level
            if level == "low":
                self.statustext(M.MAV_SEVERITY_WARNING, "Low battery level! Return advised")
                return
            self.statustext(M.MAV_SEVERITY_CRITICAL, "Critical battery level! Landing advised")
            target = {2: "AUTO.LAND", 3: "AUTO.RTL"}.get(int(p["COM_LOW_BAT_ACT"]))
        if self.armed and not self.landed:
            self._failsafe_action(target)

    def _drain_battery(self, dt: float) -> None:
        if not self.armed:
            current = 0.3
        elif self.landed:
            current = 1.5
        else:
            current = 14.0 + 0.15 * self.state.ground_speed_m_s ** 2 + 3.0 * max(-self.state.vd_m_s, 0)
        self.battery.step(dt, current)


def _param_name(raw) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", "replace")
    return str(raw).split("\x00", 1)[0]


_HANDLERS: dict[str, Callable] = {
    "HEARTBEAT": Vehicle._on_heartbeat,
    "COMMAND_LONG": Vehicle._on_command,
    "COMMAND_INT": Vehicle._on_command,
    "SET_MODE": Vehicle._on_set_mode,
    "PARAM_REQUEST_LIST": Vehicle._on_param_request_list,
    "PARAM_REQUEST_READ": Vehicle._on_param_request_read,
    "PARAM_SET": Vehicle._on_param_set,
    "TIMESYNC": Vehicle._on_timesync,
    "REQUEST_DATA_STREAM": Vehicle._on_request_data_stream,
    "SET_POSITION_TARGET_GLOBAL_INT": Vehicle._on_position_target_global,
    "SET_POSITION_TARGET_LOCAL_NED": Vehicle._on_position_target_local,
}
