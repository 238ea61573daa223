"""Telemetry: one builder per streamed message, and the per-link scheduler.

Each link starts with the personality's default rates (ArduPilot streams almost nothing until a
client asks; PX4 streams its GCS set) and changes them with SET_MESSAGE_INTERVAL or the legacy
REQUEST_DATA_STREAM. Builders read the vehicle and return a pymavlink message, or None when the
message has nothing to say yet (e.g. HOME_POSITION before home is set).
"""
from __future__ import annotations

import logging
import math
import struct
from typing import TYPE_CHECKING, Callable

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sitl.physics import attitude_from_accel

if TYPE_CHECKING:
    from sitl.transport import Link
    from sitl.vehicle import Vehicle

log = logging.getLogger(__name__)
M = mavlink2

_SENSORS_BASE = (M.MAV_SYS_STATUS_SENSOR_3D_GYRO | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL
                 | M.MAV_SYS_STATUS_SENSOR_3D_MAG | M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
                 | M.MAV_SYS_STATUS_SENSOR_GPS | M.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
                 | M.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION | M.MAV_SYS_STATUS_SENSOR_YAW_POSITION
                 | M.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL | M.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
                 | M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS | M.MAV_SYS_STATUS_AHRS
                 | M.MAV_SYS_STATUS_SENSOR_BATTERY)
_NEEDS_ESTIMATE = M.MAV_SYS_STATUS_SENSOR_GPS | M.MAV_SYS_STATUS_AHRS


def heartbeat(v: "Vehicle"):
    return M.MAVLink_heartbeat_message(M.MAV_TYPE_QUADROTOR, v.personality.autopilot,
                                       v.base_mode(), v.custom_mode(), v.system_status(), 3)


def sys_status(v: "Vehicle"):
    present = enabled = _SENSORS_BASE
    if v.failsafes.fence_enabled():
        present |= M.MAV_SYS_STATUS_GEOFENCE
        enabled |= M.MAV_SYS_STATUS_GEOFENCE
    health = present if v.position_ready else present & ~_NEEDS_ESTIMATE
    if v.failsafes.fence_breach is not None:
        health &= ~M.MAV_SYS_STATUS_GEOFENCE
    if v.prearm_ok():
        # PX4 sets PREARM_CHECK only in health; ArduPilot in present, enabled and health.
        health |= M.MAV_SYS_STATUS_PREARM_CHECK
        if v.personality.prearm_check_in_present:
            present |= M.MAV_SYS_STATUS_PREARM_CHECK
            enabled |= M.MAV_SYS_STATUS_PREARM_CHECK
    b = v.battery
    return M.MAVLink_sys_status_message(present, enabled, health, 250, int(b.voltage_v * 1000),
                                        min(int(b.current_a * 100), 32767), int(round(b.remaining_pct)),
                                        0, 0, 0, 0, 0, 0)


def gps_raw_int(v: "Vehicle"):
    lat, lon, alt = v.reported_geodetic()
    fix = M.GPS_FIX_TYPE_3D_FIX if v.gps_fix else M.GPS_FIX_TYPE_NO_FIX
    sats = 10 if v.gps_fix else 0
    s = v.state
    cog = int(round(math.degrees(math.atan2(s.ve_m_s, s.vn_m_s)) % 360 * 100)) \
        if s.ground_speed_m_s > 0.2 else 0
    return M.MAVLink_gps_raw_int_message(int(v.now() * 1e6), fix, _e7(lat), _e7(lon),
                                         int(alt * 1000), 121 if v.gps_fix else 9999,
                                         200 if v.gps_fix else 9999,
                                         int(s.ground_speed_m_s * 100), cog, sats,
                                         int(alt * 1000), 300, 500, 100, 0, 0)


def global_position_int(v: "Vehicle"):
    if v.personality.global_position_needs_fix and not v.gps_fix:
        return None  # PX4 streams it once its position is valid
    lat, lon, alt = v.reported_geodetic()
    s = v.state
    return M.MAVLink_global_position_int_message(
        v.now_ms(), _e7(lat), _e7(lon), int(alt * 1000), int(v.alt_rel_m * 1000),
        _i16(s.vn_m_s * 100), _i16(s.ve_m_s * 100), _i16(s.vd_m_s * 100),
        int(round(math.degrees(s.yaw_rad) % 360 * 100)) % 36000)


def local_position_ned(v: "Vehicle"):
    n, e, d = v.reported_ned()
    s = v.state
    return M.MAVLink_local_position_ned_message(v.now_ms(), n, e, d, s.vn_m_s, s.ve_m_s, s.vd_m_s)


def attitude(v: "Vehicle"):
    s = v.state
    roll, pitch = attitude_from_accel(s)
    return M.MAVLink_attitude_message(v.now_ms(), roll, pitch, s.yaw_rad, 0.0, 0.0,
                                      s.yaw_rate_rad_s)


def vfr_hud(v: "Vehicle"):
    s = v.state
    _, _, alt = v.reported_geodetic()
    throttle = 0 if not v.armed else (15 if v.landed else 50)
    return M.MAVLink_vfr_hud_message(s.ground_speed_m_s, s.ground_speed_m_s,
                                     int(round(math.degrees(s.yaw_rad))) % 360, throttle, alt,
                                     -s.vd_m_s)


def home_position(v: "Vehicle"):
    if not v.home_set:
        return None
    lat, lon, alt = v.home
    n, e, d = v.home_ned
    return M.MAVLink_home_position_message(_e7(lat), _e7(lon), int(alt * 1000), n, e, d,
                                           [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0,
                                           int(v.now() * 1e6))


def extended_sys_state(v: "Vehicle"):
    return M.MAVLink_extended_sys_state_message(M.MAV_VTOL_STATE_MC, v.landed_state())


def battery_status(v: "Vehicle"):
    b = v.battery
    cells = [int(b.voltage_v / b.cells * 1000)] * b.cells + [65535] * (10 - b.cells)
    charge = {None: M.MAV_BATTERY_CHARGE_STATE_OK, "low": M.MAV_BATTERY_CHARGE_STATE_LOW,
              "critical": M.MAV_BATTERY_CHARGE_STATE_CRITICAL}[v.failsafes.battery]
    time_left_s = int(3.6 * (b.capacity_mah - b.consumed_mah) / b.current_a) if b.current_a > 0 else 0
    return M.MAVLink_battery_status_message(0, M.MAV_BATTERY_FUNCTION_ALL, M.MAV_BATTERY_TYPE_LIPO,
                                            32767, cells, min(int(b.current_a * 100), 32767),
                                            int(b.consumed_mah), -1, int(round(b.remaining_pct)),
                                            max(time_left_s, 0), charge)


def mission_current(v: "Vehicle"):
    return v.mission.mission_current_message()


def altitude(v: "Vehicle"):
    _, _, alt = v.reported_geodetic()
    rel = v.alt_rel_m
    return M.MAVLink_altitude_message(int(v.now() * 1e6), alt, alt, -v.reported_ned()[2], rel,
                                      float("nan"), -1.0)


def timesync(v: "Vehicle"):
    return M.MAVLink_timesync_message(0, int(v.now() * 1e9))


def fence_status(v: "Vehicle"):
    if not v.failsafes.fence_enabled():
        return None
    return v.failsafes.fence_status_message()


def ekf_status_report(v: "Vehicle"):
    flags = M.EKF_ATTITUDE | M.EKF_VELOCITY_VERT | M.EKF_POS_VERT_ABS
    if v.position_ready:
        flags |= (M.EKF_VELOCITY_HORIZ | M.EKF_POS_HORIZ_REL | M.EKF_POS_HORIZ_ABS
                  | M.EKF_PRED_POS_HORIZ_REL | M.EKF_PRED_POS_HORIZ_ABS)
    return M.MAVLink_ekf_status_report_message(flags, 0.05, 0.04, 0.03, 0.02, 0.0, 0.0)


def attitude_quaternion(v: "Vehicle"):
    s = v.state
    roll, pitch = attitude_from_accel(s)
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(s.yaw_rad / 2), math.sin(s.yaw_rad / 2)
    return M.MAVLink_attitude_quaternion_message(
        v.now_ms(), cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy, 0.0, 0.0, s.yaw_rate_rad_s)


def system_time(v: "Vehicle"):
    return M.MAVLink_system_time_message(int((v.boot_unix_s + v.now()) * 1e6), v.now_ms())


BUILDERS: dict[str, Callable[["Vehicle"], object]] = {
    "HEARTBEAT": heartbeat, "SYS_STATUS": sys_status, "GPS_RAW_INT": gps_raw_int,
    "GLOBAL_POSITION_INT": global_position_int, "LOCAL_POSITION_NED": local_position_ned,
    "ATTITUDE": attitude, "VFR_HUD": vfr_hud, "HOME_POSITION": home_position,
    "EXTENDED_SYS_STATE": extended_sys_state, "BATTERY_STATUS": battery_status,
    "MISSION_CURRENT": mission_current, "ALTITUDE": altitude, "TIMESYNC": timesync,
    "FENCE_STATUS": fence_status, "EKF_STATUS_REPORT": ekf_status_report,
    "ATTITUDE_QUATERNION": attitude_quaternion, "SYSTEM_TIME": system_time,
}
MSG_IDS = {name: getattr(M, f"MAVLINK_MSG_ID_{name}") for name in BUILDERS}
NAMES = {msgid: name for name, msgid in MSG_IDS.items()}

# Legacy REQUEST_DATA_STREAM groups (ArduPilot's assignment of messages to streams).
DATA_STREAMS = {
    M.MAV_DATA_STREAM_EXTENDED_STATUS: ("SYS_STATUS", "GPS_RAW_INT", "MISSION_CURRENT",
                                        "EXTENDED_SYS_STATE", "FENCE_STATUS"),
    M.MAV_DATA_STREAM_POSITION: ("GLOBAL_POSITION_INT", "LOCAL_POSITION_NED"),
    M.MAV_DATA_STREAM_EXTRA1: ("ATTITUDE",),
    M.MAV_DATA_STREAM_EXTRA2: ("VFR_HUD",),
    M.MAV_DATA_STREAM_EXTRA3: ("BATTERY_STATUS", "EKF_STATUS_REPORT", "SYSTEM_TIME"),
    M.MAV_DATA_STREAM_RAW_SENSORS: (),
    M.MAV_DATA_STREAM_RC_CHANNELS: (),
    M.MAV_DATA_STREAM_RAW_CONTROLLER: (),
}


class Telemetry:
    """Per-link message intervals (in simulated seconds) and the sending of what is due."""

    def __init__(self, vehicle: "Vehicle") -> None:
        self.v = vehicle

    def default_interval_s(self, msgid: int) -> float | None:
        rate = self.v.personality.default_rates_hz.get(NAMES.get(msgid, ""))
        return 1.0 / rate if rate else None

    def attach(self, link: "Link") -> None:
        link.streams = {}
        for name, rate in self.v.personality.default_rates_hz.items():
            link.streams[MSG_IDS[name]] = 1.0 / rate
        now = self.v.now()
        link.next_due = {msgid: now for msgid in link.streams}

    def set_interval(self, link: "Link", msgid: int, interval_us: float) -> bool:
        """SET_MESSAGE_INTERVAL semantics: -1 off, 0 default, >0 microseconds. False if unknown."""
        if msgid not in NAMES:
            return False
        if interval_us < 0:
            link.streams.pop(msgid, None)
            link.next_due.pop(msgid, None)
            return True
        interval_s = self.default_interval_s(msgid) if interval_us == 0 else interval_us / 1e6
        if interval_s is None:
            link.streams.pop(msgid, None)
            return True
        link.streams[msgid] = max(interval_s, 0.001)
        link.next_due[msgid] = self.v.now()
        return True

    def interval_us(self, link: "Link", msgid: int) -> int:
        """MESSAGE_INTERVAL's value: -1 when not streamed, 0 when not available."""
        if msgid not in NAMES:
            return 0
        interval_s = link.streams.get(msgid)
        return -1 if interval_s is None else int(round(interval_s * 1e6))

    def request_data_stream(self, link: "Link", stream_id: int, rate_hz: int, start: bool) -> None:
        if stream_id == M.MAV_DATA_STREAM_ALL:
            groups = [g for g in DATA_STREAMS.values()]
        else:
            groups = [DATA_STREAMS.get(stream_id, ())]
        for group in groups:
            for name in group:
                if start and rate_hz > 0:
                    self.set_interval(link, MSG_IDS[name], 1e6 / rate_hz)
                else:
                    self.set_interval(link, MSG_IDS[name], -1)

    def send_due(self, links: list["Link"]) -> None:
        now = self.v.now()
        built: dict[int, object] = {}
        for link in links:
            for msgid, interval_s in list(link.streams.items()):
                due = link.next_due.get(msgid, now)
                if due > now + 1e-9:
                    continue
                # Stay on the grid of the interval; after a stall, restart from now.
                link.next_due[msgid] = due + interval_s if now - due < interval_s else now + interval_s
                if msgid not in built:
                    try:
                        built[msgid] = BUILDERS[NAMES[msgid]](self.v)
                    except Exception:  # a telemetry bug must not stop the vehicle
                        log.exception("building %s failed", NAMES[msgid])
                        built[msgid] = None
                msg = built[msgid]
                if msg is not None:
                    try:
                        link.send(msg)
                    except (struct.error, OverflowError) as error:
                        # A field out of its wire range (e.g. after absurd parameters, found by
                        # tools/fuzz_emulator.py) loses this message, not the rest of the stream.
                        log.warning("cannot pack %s: %s", NAMES[msgid], error)
                        built[msgid] = None

    def build(self, msgid: int):
        name = NAMES.get(msgid)
        return BUILDERS[name](self.v) if name else None


def _e7(deg: float) -> int:
    return int(round(deg * 1e7))


def _i16(x: float) -> int:
    return max(-32768, min(32767, int(round(x))))
