"""What makes the vehicle look like ArduPilot Copter 4.7 or PX4 1.15 (SIH) on the wire.

A personality is data (mode numbers, parameter table, default telemetry rates, texts, result
codes, which parameters drive the fence and the failsafes, the mission-protocol behaviour) plus
small functions that read the parameter table into the units the flight code uses
(``FlightLimits``, the battery level). The flight code itself is shared (vehicle.py, modes.py,
commands.py, telemetry.py): it reads these fields and never asks which autopilot it is.
Personalities differ only where the real autopilots differ, each difference named here.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from types import MappingProxyType
from typing import Callable, Mapping, Protocol

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sitl import mission_protocol, mission_swap
from sitl.mission_protocol import MissionBehaviour
from sitl.mission_swap import SwapRule
from sitl.params import INT8, INT16, INT32, REAL32, ParamSpec, ParamTable
from sitl.physics import Gains

M = mavlink2


@dataclass(frozen=True)
class FlightLimits:
    """Parameters read into SI units for the flight code."""

    speed_xy_m_s: float
    accel_xy_m_s2: float
    jerk_m_s3: float
    speed_up_m_s: float
    speed_down_m_s: float
    accel_z_m_s2: float
    wp_radius_m: float
    takeoff_speed_m_s: float
    land_speed_m_s: float
    land_speed_high_m_s: float
    land_alt_low_m: float
    rtl_alt_m: float
    rtl_descend_alt_m: float
    rtl_loiter_s: float
    rtl_speed_m_s: float
    takeoff_alt_m: float
    preflight_disarm_s: float
    land_disarm_s: float
    jerk_time_s: float = 0.0  # S-curve jerk ramp (ArduPilot: 2 * ATC_INPUT_TC, see trajectory.SpeedChange)
    corner_speed_factor: float = 1.0  # trajectory.corner_start_time's speed condition (ArduPilot's: 1)
    # PX4 (None for ArduPilot): NAV_MC_ALT_RAD, the vertical acceptance radius: a mission takeoff
    # counts as reached this far below its altitude (or at half the takeoff altitude when that is
    # lower: navigator/mission_block.cpp:214-226), a waypoint within it vertically (:395)
    alt_accept_radius_m: float | None = None
    # PX4 (None: ArduPilot's S-curve blend): MPC_XY_TRAJ_P, the gain of PX4's corner speed
    # (trajectory.px4_corner_speed_m_s); the target switches once within the acceptance radius
    corner_traj_gain: float | None = None
    # PX4 (None: the target never waits): MPC_XY_ERR_MAX, PositionSmoothing's time stretch: while the
    # vehicle is behind its trajectory by e metres the trajectory runs at (1 - e / this) of real time
    traj_err_max_m: float | None = None
    # PX4 (None: the climb accelerates as any other): MPC_TKO_RAMP_T, a takeoff below MPC_LAND_ALT1
    # (takeoff_ramp_below_m) climbs at most at MPC_TKO_SPEED and accelerates at MPC_TKO_SPEED / this;
    # above it as any climb (FlightTaskAuto.cpp:828-834, _updateTrajConstraints)
    takeoff_ramp_s: float | None = None
    takeoff_ramp_below_m: float = math.inf
    # ArduPilot (None: the target never waits): the time constant of AC_WPNav's track scaler, which
    # runs the S-curve slower while the vehicle cannot keep up with it (trajectory.ArduPilotTrackScale)
    track_scaler_tc_s: float | None = None
    # ArduPilot (None: the descent speed is asked at once): the vertical jerk a landing's descent speed
    # is shaped with (AC_PosControl::land_at_climb_rate_cm -> input_vel_accel_z, PSC_JERK_Z), at
    # most accel_z_m_s2
    land_jerk_z_m_s3: float | None = None
    # PX4 (None: no crawl): MPC_LAND_CRWL, the landing's speed below MPC_LAND_ALT3 (land_crawl_below_m)
    # when a distance sensor measures the height (FlightTaskAuto.cpp:240-242); SIH's airframe has one
    # (DISTANCE_SENSOR in its tlogs; noise-free SIH descends at 0.30-0.36 m/s below ~1 m, 0.7 above)
    land_crawl_m_s: float | None = None
    land_crawl_below_m: float = 0.0


# -- what the fence and the failsafes read -------------------------------------------------------
TERMINATE = "TERMINATE"  # a failsafe action that is not a mode: disarm in the air


@dataclass(frozen=True)
class FenceRules:
    """Which parameters configure the geofence, and what a breach does.

    ArduPilot (AC_Fence.h AC_FENCE_TYPE_*): FENCE_ENABLE switches it, FENCE_TYPE's bits choose the parts (1 maximum
    altitude, 2 circle around home, 4 polygons), FENCE_ACTION the response. PX4 (Geofence): no
    switch and no type mask: a part exists once its parameter is set (GF_MAX_VER_DIST,
    GF_MAX_HOR_DIST > 0) or fence items are stored, and GF_ACTION 0 disables it all."""

    enable_param: str | None            # None: enabled by the action and a defined fence
    type_param: str | None              # None: a part exists when its parameter is > 0
    alt_max_param: str
    radius_param: str
    action_param: str
    actions: Mapping[int, str | None]   # action value -> mode name, TERMINATE or None
    default_action: str | None          # for a value missing from ``actions``
    breach_text: str                    # STATUSTEXT, ``{reason}`` filled in


@dataclass(frozen=True)
class GcsFailsafeRules:
    """The ground-station-loss failsafe: its timeout and action parameters."""

    action_param: str
    timeout_param: str                  # seconds
    actions: Mapping[int, str]          # action value -> mode name (missing: no failsafe)
    text: str


class BatteryReading(Protocol):
    voltage_v: float
    capacity_mah: float
    consumed_mah: float
    remaining_pct: float


@dataclass(frozen=True)
class BatteryLevelRule:
    """What one battery level (low, critical) says and does."""

    severity: int                       # MAV_SEVERITY of the STATUSTEXT
    text: str                           # ``{level}``, ``{voltage_v}``, ``{consumed_mah}`` filled in
    action_param: str | None            # None: a warning only
    actions: Mapping[int, str]


@dataclass(frozen=True)
class BatteryRules:
    """The battery model's size and its failsafe levels."""

    cells: int                          # used when ``cells_param`` is None
    cells_param: str | None
    level_fn: Callable[[BatteryReading, ParamTable], str | None]  # "low", "critical" or None
    persist_s: float                    # how long a level must hold before the failsafe runs
    low: BatteryLevelRule
    critical: BatteryLevelRule

    def level(self, battery: BatteryReading, params: ParamTable) -> str | None:
        return self.level_fn(battery, params)


def ardupilot_battery_level(b: BatteryReading, p: ParamTable) -> str | None:
    """AP_BattMonitor: BATT_LOW_VOLT / BATT_LOW_MAH, BATT_CRT_VOLT / BATT_CRT_MAH (0 = unused)."""
    left_mah = b.capacity_mah - b.consumed_mah
    low = (0 < b.voltage_v < p["BATT_LOW_VOLT"]) or (0 < p["BATT_LOW_MAH"] and left_mah < p["BATT_LOW_MAH"])
    crit = (0 < b.voltage_v < p["BATT_CRT_VOLT"]) or (0 < p["BATT_CRT_MAH"] and left_mah < p["BATT_CRT_MAH"])
    return "critical" if crit else "low" if low else None


def px4_battery_level(b: BatteryReading, p: ParamTable) -> str | None:
    """PX4 battery_status: the remaining fraction under BAT_CRIT_THR / BAT_LOW_THR."""
    frac = b.remaining_pct / 100.0
    return "critical" if frac < p["BAT_CRIT_THR"] else "low" if frac < p["BAT_LOW_THR"] else None


def _frozen(mapping: dict) -> Mapping:
    return MappingProxyType(dict(mapping))


# -- ArduPilot Copter ---------------------------------------------------------------------------
ARDUPILOT_MODES = {
    "STABILIZE": 0, "ACRO": 1, "ALT_HOLD": 2, "AUTO": 3, "GUIDED": 4, "LOITER": 5, "RTL": 6,
    "CIRCLE": 7, "LAND": 9, "DRIFT": 11, "SPORT": 13, "POSHOLD": 16, "BRAKE": 17, "SMART_RTL": 21,
}

_AP_PARAMS = (
    ParamSpec("SYSID_THISMAV", 1, INT16, 1, 255),
    ParamSpec("SYSID_MYGCS", 255, INT16, 1, 255),
    ParamSpec("FORMAT_VERSION", 120, INT16),
    ParamSpec("FRAME_CLASS", 1, INT8),
    ParamSpec("FRAME_TYPE", 1, INT8),
    ParamSpec("ARMING_CHECK", 1, INT32),
    ParamSpec("DISARM_DELAY", 10, INT8, 0, 127),
    ParamSpec("ANGLE_MAX", 3000, INT16, 1000, 8000),
    ParamSpec("PILOT_SPEED_UP", 250, INT16, 50, 500),
    ParamSpec("PILOT_SPEED_DN", 0, INT16, 0, 500),
    ParamSpec("PILOT_TKOFF_ALT", 0, REAL32, 0, 1000),
    ParamSpec("WPNAV_SPEED", 1000, REAL32, 10, 2000),
    ParamSpec("WPNAV_RADIUS", 200, REAL32, 5, 1000),
    ParamSpec("WPNAV_SPEED_UP", 250, REAL32, 10, 1000),
    ParamSpec("WPNAV_SPEED_DN", 150, REAL32, 10, 500),
    ParamSpec("WPNAV_ACCEL", 250, REAL32, 50, 500),
    ParamSpec("WPNAV_ACCEL_Z", 100, REAL32, 50, 500),
    ParamSpec("WPNAV_ACCEL_C", 0, REAL32, 0, 500),
    ParamSpec("WPNAV_JERK", 1, REAL32, 1, 20),
    ParamSpec("WPNAV_RFND_USE", 1, INT8, 0, 1),
    ParamSpec("WP_YAW_BEHAVIOR", 2, INT8, 0, 3),
    ParamSpec("LOIT_SPEED", 1250, REAL32, 20, 3500),
    ParamSpec("LAND_SPEED", 50, INT16, 30, 200),
    ParamSpec("LAND_SPEED_HIGH", 0, INT16, 0, 2500),
    ParamSpec("LAND_ALT_LOW", 1000, INT16, 100, 10000),
    ParamSpec("RTL_ALT", 1500, INT32, 200, 300000),
    ParamSpec("RTL_ALT_FINAL", 0, INT32, 0, 1000),
    ParamSpec("RTL_CLIMB_MIN", 0, INT16, 0, 3000),
    ParamSpec("RTL_SPEED", 0, INT16, 0, 2000),
    ParamSpec("RTL_LOIT_TIME", 5000, INT32, 0, 60000),
    ParamSpec("MIS_TOTAL", 0, INT16),
    ParamSpec("MIS_RESTART", 0, INT8, 0, 1),
    ParamSpec("MIS_OPTIONS", 0, INT16),
    ParamSpec("FENCE_ENABLE", 0, INT8, 0, 1),
    ParamSpec("FENCE_TYPE", 7, INT8, 0, 15),
    ParamSpec("FENCE_ACTION", 1, INT8, 0, 5),
    ParamSpec("FENCE_ALT_MAX", 100, REAL32, 10, 1000),
    ParamSpec("FENCE_ALT_MIN", -10, REAL32, -100, 100),
    ParamSpec("FENCE_RADIUS", 300, REAL32, 30, 10000),
    ParamSpec("FENCE_MARGIN", 2, REAL32, 1, 10),
    ParamSpec("FENCE_TOTAL", 0, INT8),
    ParamSpec("RALLY_TOTAL", 0, INT8),
    ParamSpec("FS_GCS_ENABLE", 0, INT8, 0, 7),
    ParamSpec("FS_GCS_TIMEOUT", 5, REAL32, 2, 120),
    ParamSpec("FS_THR_ENABLE", 1, INT8, 0, 7),
    ParamSpec("FS_OPTIONS", 16, INT32),
    ParamSpec("BATT_MONITOR", 4, INT8),
    ParamSpec("BATT_CAPACITY", 3300, INT32, 0, 100000),
    ParamSpec("BATT_LOW_VOLT", 10.5, REAL32, 0, 100),
    ParamSpec("BATT_CRT_VOLT", 0, REAL32, 0, 100),
    ParamSpec("BATT_LOW_MAH", 0, REAL32, 0, 100000),
    ParamSpec("BATT_CRT_MAH", 0, REAL32, 0, 100000),
    ParamSpec("BATT_FS_LOW_ACT", 0, INT8, 0, 5),
    ParamSpec("BATT_FS_CRT_ACT", 0, INT8, 0, 5),
    ParamSpec("BATT_ARM_VOLT", 0, REAL32, 0, 100),
    ParamSpec("SR0_POSITION", 0, INT16, 0, 50),
    ParamSpec("SR0_EXTRA1", 0, INT16, 0, 50),
    ParamSpec("ATC_INPUT_TC", 0.15, REAL32, 0, 1),
    ParamSpec("PSC_POSXY_P", 1.0, REAL32, 0.5, 2),
    ParamSpec("PSC_VELXY_P", 2.0, REAL32, 0.1, 6),
    ParamSpec("SIM_SPEEDUP", 1, REAL32, 0, 1000),
)


# PSC_JERK_Z's default (AC_PosControl.h:28 POSCONTROL_JERK_Z), not in the emulator's parameter table;
# AC_PosControl.cpp:718-723 caps it at min(g, WPNAV_ACCEL_Z) x 2 pi PSC_ACCZ_FLTE / 5 = 25 m/s^3
ARDUPILOT_JERK_Z_M_S3 = 5.0


def ardupilot_limits(p: ParamTable) -> FlightLimits:
    land_speed = p["LAND_SPEED"] / 100.0
    speed_dn = p["WPNAV_SPEED_DN"] / 100.0
    return FlightLimits(
        speed_xy_m_s=p["WPNAV_SPEED"] / 100.0,
        accel_xy_m_s2=p["WPNAV_ACCEL"] / 100.0,
        jerk_m_s3=p["WPNAV_JERK"],
        speed_up_m_s=p["WPNAV_SPEED_UP"] / 100.0,
        speed_down_m_s=speed_dn,
        accel_z_m_s2=p["WPNAV_ACCEL_Z"] / 100.0,
        wp_radius_m=p["WPNAV_RADIUS"] / 100.0,
        takeoff_speed_m_s=p["WPNAV_SPEED_UP"] / 100.0,
        land_speed_m_s=land_speed,
        land_speed_high_m_s=(p["LAND_SPEED_HIGH"] / 100.0) or speed_dn,
        land_alt_low_m=p["LAND_ALT_LOW"] / 100.0,
        rtl_alt_m=p["RTL_ALT"] / 100.0,
        rtl_descend_alt_m=p["RTL_ALT_FINAL"] / 100.0,
        rtl_loiter_s=p["RTL_LOIT_TIME"] / 1000.0,
        rtl_speed_m_s=(p["RTL_SPEED"] / 100.0) or p["WPNAV_SPEED"] / 100.0,
        takeoff_alt_m=max(p["PILOT_TKOFF_ALT"] / 100.0, 1.0),
        preflight_disarm_s=p["DISARM_DELAY"],
        land_disarm_s=1.0 if p["DISARM_DELAY"] > 0 else 0.0,
        # AC_WPNav::calc_scurve_jerk_and_snap: snap = jerk * pi / (2 * max(ATC_INPUT_TC, 0.1)) / 2
        jerk_time_s=2.0 * max(p["ATC_INPUT_TC"], 0.1),
        # AC_WPNav::advance_wp_target_along_track: 0.01 * WPNAV_ACCEL (cm/s^2) / WPNAV_JERK (m/s^3)
        track_scaler_tc_s=p["WPNAV_ACCEL"] / 100.0 / p["WPNAV_JERK"] if p["WPNAV_JERK"] > 0 else 1.0,
        land_jerk_z_m_s3=ARDUPILOT_JERK_Z_M_S3,
    )


# -- PX4 -----------------------------------------------------------------------------------------
PX4_MAIN = {"MANUAL": 1, "ALTCTL": 2, "POSCTL": 3, "AUTO": 4, "ACRO": 5, "OFFBOARD": 6,
            "STABILIZED": 7}
PX4_AUTO_SUB = {"READY": 1, "TAKEOFF": 2, "LOITER": 3, "MISSION": 4, "RTL": 5, "LAND": 6}


def px4_custom_mode(main: int, sub: int = 0) -> int:
    """PX4's custom_mode: ``main_mode << 16 | sub_mode << 24`` (px4_custom_mode union)."""
    return (main << 16) | (sub << 24)


PX4_MODES = {name: px4_custom_mode(num) for name, num in PX4_MAIN.items() if name != "AUTO"}
PX4_MODES.update({f"AUTO.{sub}": px4_custom_mode(PX4_MAIN["AUTO"], num)
                  for sub, num in PX4_AUTO_SUB.items()})

_PX4_PARAMS = (
    ParamSpec("MAV_SYS_ID", 1, INT32, 1, 250),
    ParamSpec("MAV_COMP_ID", 1, INT32, 1, 250),
    ParamSpec("MAV_TYPE", 2, INT32),
    ParamSpec("SYS_AUTOSTART", 10040, INT32),
    ParamSpec("SYS_HITL", 2, INT32),
    ParamSpec("MPC_XY_CRUISE", 5.0, REAL32, 3.0, 20.0),
    ParamSpec("MPC_XY_VEL_MAX", 12.0, REAL32, 0.0, 20.0),
    ParamSpec("MPC_ACC_HOR", 3.0, REAL32, 2.0, 15.0),
    ParamSpec("MPC_ACC_HOR_MAX", 5.0, REAL32, 2.0, 15.0),
    ParamSpec("MPC_JERK_AUTO", 4.0, REAL32, 1.0, 80.0),
    ParamSpec("MPC_XY_TRAJ_P", 0.5, REAL32, 0.1, 1.0),
    ParamSpec("MPC_XY_ERR_MAX", 2.0, REAL32, 0.1, 10.0),
    ParamSpec("MPC_Z_VEL_MAX_UP", 3.0, REAL32, 0.5, 8.0),
    ParamSpec("MPC_Z_VEL_MAX_DN", 1.5, REAL32, 0.5, 4.0),
    ParamSpec("MPC_Z_V_AUTO_UP", 3.0, REAL32, 0.5, 8.0),
    ParamSpec("MPC_Z_V_AUTO_DN", 1.5, REAL32, 0.5, 4.0),
    ParamSpec("MPC_ACC_UP_MAX", 4.0, REAL32, 1.0, 15.0),
    ParamSpec("MPC_ACC_DOWN_MAX", 3.0, REAL32, 1.0, 15.0),
    ParamSpec("MPC_TKO_SPEED", 1.5, REAL32, 1.0, 5.0),
    ParamSpec("MPC_TKO_RAMP_T", 3.0, REAL32, 0.1, 10.0),
    ParamSpec("MPC_LAND_SPEED", 0.7, REAL32, 0.6, 4.0),
    ParamSpec("MPC_LAND_ALT1", 10.0, REAL32, 0.0, 122.0),
    ParamSpec("MPC_LAND_ALT2", 5.0, REAL32, 0.0, 122.0),
    ParamSpec("MPC_LAND_ALT3", 1.0, REAL32, 0.0, 122.0),
    ParamSpec("MPC_LAND_CRWL", 0.3, REAL32, 0.1, 100.0),
    ParamSpec("NAV_ACC_RAD", 2.0, REAL32, 0.05, 200.0),  # a multicopter's: rc.mc_defaults sets 2 (PX4's own 10)
    ParamSpec("NAV_MC_ALT_RAD", 0.8, REAL32, 0.05, 200.0),
    ParamSpec("NAV_DLL_ACT", 0, INT32, 0, 6),
    ParamSpec("NAV_RCL_ACT", 2, INT32, 0, 6),
    ParamSpec("MIS_TAKEOFF_ALT", 2.5, REAL32, 0.0, 80.0),
    ParamSpec("MIS_DIST_1WP", 900.0, REAL32, 0.0, 10000.0),
    ParamSpec("RTL_RETURN_ALT", 30.0, REAL32, 0.0, 150.0),  # rc.mc_defaults:20 (rtl_params.c: 60)
    ParamSpec("RTL_DESCEND_ALT", 10.0, REAL32, 2.0, 100.0),  # rc.mc_defaults:21 (rtl_params.c: 30)
    ParamSpec("RTL_LAND_DELAY", 0.0, REAL32, -1.0, 300.0),
    ParamSpec("GF_ACTION", 2, INT32, 0, 5),
    ParamSpec("GF_MAX_HOR_DIST", 0.0, REAL32, 0.0, 10000.0),
    ParamSpec("GF_MAX_VER_DIST", 0.0, REAL32, 0.0, 10000.0),
    ParamSpec("GF_SOURCE", 0, INT32, 0, 1),
    ParamSpec("COM_DL_LOSS_T", 10, INT32, 5, 300),
    ParamSpec("COM_DISARM_LAND", 2.0, REAL32, -1.0, 20.0),
    ParamSpec("COM_DISARM_PRFLT", 10.0, REAL32, -1.0, 20.0),
    ParamSpec("COM_RC_IN_MODE", 1, INT32, 0, 4),
    ParamSpec("COM_ARM_WO_GPS", 0, INT32, 0, 1),
    ParamSpec("COM_LOW_BAT_ACT", 0, INT32, 0, 3),
    ParamSpec("BAT1_N_CELLS", 4, INT32, 1, 16),
    ParamSpec("BAT1_CAPACITY", 5000.0, REAL32, -1.0, 100000.0),
    ParamSpec("BAT1_V_CHARGED", 4.05, REAL32, 0.0, 5.0),
    ParamSpec("BAT1_V_EMPTY", 3.6, REAL32, 0.0, 5.0),
    ParamSpec("BAT_LOW_THR", 0.15, REAL32, 0.12, 0.5),
    ParamSpec("BAT_CRIT_THR", 0.07, REAL32, 0.05, 0.25),
    ParamSpec("BAT_EMERGEN_THR", 0.05, REAL32, 0.03, 0.1),
)


def px4_limits(p: ParamTable) -> FlightLimits:
    return FlightLimits(
        speed_xy_m_s=p["MPC_XY_CRUISE"],
        accel_xy_m_s2=p["MPC_ACC_HOR"],
        jerk_m_s3=p["MPC_JERK_AUTO"],
        speed_up_m_s=p["MPC_Z_V_AUTO_UP"],
        speed_down_m_s=p["MPC_Z_V_AUTO_DN"],
        accel_z_m_s2=min(p["MPC_ACC_UP_MAX"], p["MPC_ACC_DOWN_MAX"]),
        wp_radius_m=p["NAV_ACC_RAD"],
        takeoff_speed_m_s=p["MPC_TKO_SPEED"],
        land_speed_m_s=p["MPC_LAND_SPEED"],
        land_speed_high_m_s=p["MPC_Z_V_AUTO_DN"],
        land_alt_low_m=p["MPC_LAND_ALT2"],
        rtl_alt_m=p["RTL_RETURN_ALT"],
        rtl_descend_alt_m=p["RTL_DESCEND_ALT"],
        rtl_loiter_s=max(p["RTL_LAND_DELAY"], 0.0),
        rtl_speed_m_s=p["MPC_XY_CRUISE"],
        takeoff_alt_m=p["MIS_TAKEOFF_ALT"],
        alt_accept_radius_m=p["NAV_MC_ALT_RAD"],
        corner_traj_gain=p["MPC_XY_TRAJ_P"],
        traj_err_max_m=p["MPC_XY_ERR_MAX"],
        takeoff_ramp_s=p["MPC_TKO_RAMP_T"],
        takeoff_ramp_below_m=p["MPC_LAND_ALT1"],
        land_crawl_m_s=p["MPC_LAND_CRWL"],
        land_crawl_below_m=p["MPC_LAND_ALT3"],
        preflight_disarm_s=max(p["COM_DISARM_PRFLT"], 0.0),
        land_disarm_s=max(p["COM_DISARM_LAND"], 0.0),
    )


# -- the personality record ------------------------------------------------------------------------
_CAPS_COMMON = (M.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT | M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
                | M.MAV_PROTOCOL_CAPABILITY_MISSION_INT | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
                | M.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
                | M.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | M.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
                | M.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY)

_MANUAL = M.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
_GUIDED = M.MAV_MODE_FLAG_GUIDED_ENABLED
_AUTO = M.MAV_MODE_FLAG_AUTO_ENABLED
# HEARTBEAT base_mode flags per mode, beside CUSTOM_MODE_ENABLED, STABILIZE_ENABLED and armed.
# ArduCopter 4.5.7 (GCS_Mavlink.cpp base_mode()): MANUAL_INPUT always, GUIDED in the modes that
# fly to targets; its list has CIRCLE and POSHOLD and not LAND, this one is the emulator's as it
# was. PX4 1.15 (mavlink streams/HEARTBEAT.hpp): AUTO | GUIDED under auto control (AUTO.*; here
# OFFBOARD too), MANUAL_INPUT under manual control.
_AP_GUIDED_MODES = ("AUTO", "GUIDED", "RTL", "LAND", "SMART_RTL", "LOITER", "BRAKE")
ARDUPILOT_MODE_FLAGS = {name: _MANUAL | (_GUIDED if name in _AP_GUIDED_MODES else 0)
                        for name in ARDUPILOT_MODES}
PX4_MODE_FLAGS = {name: (_AUTO | _GUIDED) if name.startswith("AUTO") or name == "OFFBOARD" else _MANUAL
                  for name in PX4_MODES}


@dataclass(frozen=True)
class Personality:
    """Everything the shared flight code reads to behave like one autopilot."""

    name: str
    autopilot: int                      # MAV_AUTOPILOT_*
    modes: dict[str, int]               # mode name -> custom_mode
    mode_flags: dict[str, int]          # mode name -> HEARTBEAT base_mode flags (see above)
    initial_mode: str
    params: tuple[ParamSpec, ...]
    sysid_param: str                    # the parameter that holds our system id
    bytewise_params: bool
    default_rates_hz: dict[str, float]  # message name -> rate on every link until changed
    mission: MissionBehaviour           # the mission protocol and the storage model it uses
    # -- identity (AUTOPILOT_VERSION) --
    capabilities: int
    flight_sw_version: int
    flight_custom_version: bytes        # 8 bytes: the git hash of the build
    vendor_id: int
    product_id: int
    # -- readiness and arming --
    prearm_delay_s: float               # sim seconds after boot before the estimate is ready
    gps_fix_within_s: float             # GPS fix at the latest this long after boot
    position_ready_at_gps_fix: bool     # PX4: position valid with the fix; ArduPilot: with the EKF
    prearm_texts: tuple[str, ...]
    prearm_text_repeat_s: float | None  # ArduPilot repeats failing pre-arm checks every 30 s
    prearm_check_in_present: bool       # SYS_STATUS: PX4 sets PREARM_CHECK only in health
    home_set_text: str
    arm_refused_result: int
    armed_text: str | None
    disarmed_text: str | None           # ``{reason}`` filled in (see disarm_reason_words)
    disarm_reason_words: dict[str, str]
    disarm_flying_text: str | None
    # The result of a command refused in the present state (disarm in flight, takeoff disarmed,
    # a message it cannot send): ArduPilot MAV_RESULT_FAILED, PX4 MAV_RESULT_DENIED.
    refused_result: int
    unknown_mode_result: int            # SET_MODE / DO_SET_MODE with a custom_mode it lacks
    # After a landing is detected: PX4 disarms COM_DISARM_LAND later, also in a landing mode;
    # ArduPilot disarms at once in a landing mode and after DISARM_DELAY otherwise.
    disarm_delay_after_landing: bool
    # -- commands --
    set_mode_main_sub: bool             # DO_SET_MODE param2/param3 are PX4's main / sub mode
    command_long_alt_amsl: bool         # COMMAND_LONG altitudes: PX4 AMSL, ArduPilot above home
    mission_start_first_item: bool      # MISSION_START param1 picks the first item (PX4)
    # MAV_CMD_DO_SET_MISSION_CURRENT handled (ArduPilot GCS_Common.cpp); PX4 1.15.4 has no handler
    # and answers UNSUPPORTED (Commander.cpp:1507-1510; session 14, real SIH: result 3 at once)
    set_mission_current_command: bool
    sends_protocol_version: bool        # REQUEST_MESSAGE(PROTOCOL_VERSION) answered
    global_position_needs_fix: bool     # GLOBAL_POSITION_INT streamed only with a GPS fix
    # NAV_TAKEOFF: PX4 switches to this mode (it climbs there); None: climb in the current mode if
    # it is one of takeoff_modes (ArduCopter: GUIDED and the position-hold modes).
    takeoff_mode: str | None
    takeoff_modes: tuple[str, ...]
    guided_modes: tuple[str, ...]       # modes DO_REPOSITION steers without a mode change
    setpoint_modes: tuple[str, ...]     # modes SET_POSITION_TARGET_* steer (GUIDED / OFFBOARD)
    reposition_changes_mode: bool       # PX4 switches to Hold for DO_REPOSITION; ArduPilot only
                                        # with MAV_DO_REPOSITION_FLAGS_CHANGE_MODE
    # -- missions (AUTO) --
    reached_for_final_land: bool        # PX4 reports the land item reached, ArduPilot disarms
    reached_for_all_items: bool         # PX4 reports DO_* items reached too
    reached_text: str | None            # ArduPilot: "Reached command #{seq}" beside the message
    # ArduPilot: the mission is reset at disarm (AP_Arming.cpp:841); disarmed in AUTO (a mission's
    # NAV_LAND, mode_auto.cpp verify_land) it is then restarted at once, running its first DO items
    # and loading its first NAV item, which becomes the current item ("Mission: 2 Takeoff")
    reset_current_after_disarm: bool
    arm_in_auto: bool                   # ArduCopter ModeAuto::allows_arming: no (AUTO_OPTIONS 0)
    auto_needs_takeoff_on_ground: bool  # ArduCopter: "Auto: Missing Takeoff Cmd" when armed on ground
    auto_starts_when_armed: bool        # PX4 flies the mission once armed in AUTO.MISSION
    mission_complete_text: str
    hold_after_mission: bool            # PX4 switches to AUTO.LOITER at the end in the air
    mission_swap: SwapRule              # a mission replaced in AUTO, MISSION_SET_CURRENT (mission_swap.py)
    # -- RTL --
    # PX4 descends to RTL_DESCEND_ALT only from above it, then lands; ArduPilot descends to
    # RTL_ALT_FINAL when it is > 0 and holds there.
    rtl_descend_only_from_above: bool
    rtl_land_after_descent: bool
    # -- fence and failsafes --
    fence: FenceRules
    gcs_failsafe: GcsFailsafeRules
    battery: BatteryRules
    limits_fn: Callable[[ParamTable], FlightLimits] = field(repr=False, default=None)
    mode_names: dict[str, str] = field(default_factory=dict)  # role -> mode name
    gains: Gains = Gains()              # how the airframe and its position controller respond
    # NAV_LAND at a location within 1 m: ArduCopter holds that location while it descends (do_land
    # flies there first, mode_auto.cpp:1575-1593, and land_start keeps the active xy controller's
    # target, :416-418); PX4 holds the item's position (FlightTaskAuto.cpp _prepareLandSetpoints:247-254,
    # the land position is the triplet's target); otherwise the stopping point of the motion is held.
    land_holds_item_point: bool = False
    # ArduPilot: the position controller's correction is limited by the waypoint speed and
    # acceleration of the moment (AC_WPNav::wp_and_spline_init and set_speed_xy ->
    # AC_PosControl::set_correction_speed_accel_xy); physics.Gains.pos_xy_accel_m_s2
    position_correction_limited: bool = False
    # ArduPilot: NAV_LAND at a location flies there at the current altitude before it descends
    # (modes.AutoMode._ardupilot_fly_to_land); otherwise land_holds_item_point decides
    land_leg_at_current_alt: bool = False

    def limits(self, params: ParamTable) -> FlightLimits:
        return self.limits_fn(params)

    def physics_gains(self, limits: FlightLimits) -> Gains:
        """The gains the airframe flies with under ``limits``."""
        if not self.position_correction_limited:
            return self.gains
        return replace(self.gains, pos_xy_accel_m_s2=limits.accel_xy_m_s2, pos_xy_speed_m_s=limits.speed_xy_m_s)

    @property
    def mission_first_seq(self) -> int:
        """The first item AUTO flies: ArduPilot keeps home at seq 0, so 1; PX4 0."""
        return 1 if self.mission.home_at_seq0 else 0

    def mode_name(self, custom_mode: int) -> str | None:
        for name, number in self.modes.items():
            if number == custom_mode:
                return name
        return None


# ArduPilot 4.5.7's position controller and SITL's airframe (README, "Emulator against real ArduPilot:
# fidelity"; docs/corner-cut-fit.md). From the source: the velocity controller is AC_PID_2D with
# PSC_VELXY_P 2, I 1, D 0.5 and its error and derivative low-passed at 5 Hz (AC_PosControl.cpp:64-70,
# AC_PID_2D::update_all); the achieved acceleration lags the command by ATC_INPUT_TC, 0.15 s (in the
# dataflash logs of 11 real flights AN follows TAN with a first-order lag of 0.15-0.16 s). Fitted to
# real flights: the drag, 0.27 /s (SITL's "+" frame: momentum drag 0.209 /s plus a quadratic 0.038
# m/s^2 at 1 m/s, SIM_Frame.cpp:467-482), which with the integrator makes the vehicle overshoot each
# stop by a few cm as the real one does; and the acceleration turned anticlockwise, 0.10 rad: the
# real vehicle strays to the left of its track while it speeds up, to the right while it slows,
# whichever way it flies and whether it yaws or not. Its EKF3 yaw is 1.8-2.2 degrees clockwise of
# SITL's true yaw during the missions (ATT.Yaw - SIM.Yaw), so the thrust it points in its own frame
# goes that much anticlockwise (AC_AttitudeControl::input_thrust_vector_heading works in the EKF's
# frame); the fitted turn also stands for what the EKF makes of it (SITL's gyro drift, SIM_DRIFT_SPEED).
# SITL's vehicle also hovers a few mm under its altitude target (PSCD.PD - TPD before NAV_LAND: 0.08-7.5
# mm in 41 of the 44 dataflash logs of the four drift-free sets, mean 3.8 mm; in case5 of nodrift-B the
# target climb rate PSCD.TVD asks 4.8 mm/s up and the acceleration target TAD 0.024 m/s^2, PSC_POSZ_P 1
# and PSC_VELZ_P 5 times the error: the thrust that holds the estimate there falls that much short).
# Modelled as 0.02 m/s^2 short, 4 mm. It decides whether NAV_LAND flies a 1 cm leg first
# (modes.AutoMode._ardupilot_fly_to_land).
ARDUPILOT_GAINS = Gains(vel_i=1.0, vel_d=0.5, vel_filt_hz=5.0, drag_per_s=0.27, accel_turn_rad=0.10,
                        accel_lag_s=0.15, accel_z_sag_m_s2=0.02)

# PX4 1.15.4 SIH with its sensor noise off (docs/px4-sih.md, "SIH without its noise"): the airframe
# is SIH's, mass SIH_MASS 1 kg with a linear drag SIH_KDV 1 N/(m/s) (sih_params.c:53, 215;
# sih.cpp generate_force_and_torques: _Fa_I = -_KDV * _v_I), flown by PX4's position controller at
# its defaults (mc_pos_control/multicopter_position_control_gain_params.c): MPC_XY_P 0.95,
# MPC_XY_VEL_P_ACC 1.8, MPC_XY_VEL_I_ACC 0.4. The drag is what leaves the real vehicle 0.2-0.3 m
# behind its setpoint at 0.8-0.9 m/s, and the lag is what PositionSmoothing's time stretch answers
# (FlightLimits.traj_err_max_m).
# MPC_XY_P, MPC_XY_VEL_P_ACC, MPC_XY_VEL_I_ACC, MPC_XY_VEL_D_ACC (multicopter_position_control_gain_params.c:137;
# PositionControl.cpp:147 subtracts it times the vehicle's acceleration); SIH's drag SIH_KDV / SIH_MASS; the
# attitude loop and motors of SIH's airframe as a delay and a lag of the achieved horizontal acceleration,
# fitted on noise-free PX4 1.15.4 SIH (POSITION_TARGET_LOCAL_NED's acceleration, which is the position
# controller's output, against the derivative of LOCAL_POSITION_NED's velocity: residual 0.05-0.08 m/s^2 with
# 0.1 s + 0.05 s, 0.13 m/s^2 with a 0.15 s lag alone, 0.32 m/s^2 with none; docs/px4-sih.md)
PX4_GAINS = Gains(pos_p=0.95, vel_p=1.8, vel_i=0.4, vel_d_meas=0.2, drag_per_s=1.0,
                  accel_delay_s=0.1, accel_lag_s=0.05)

ARDUPILOT = Personality(
    name="ardupilot",
    autopilot=M.MAV_AUTOPILOT_ARDUPILOTMEGA,
    modes=ARDUPILOT_MODES,
    mode_flags=ARDUPILOT_MODE_FLAGS,
    initial_mode="STABILIZE",
    params=_AP_PARAMS,
    sysid_param="SYSID_THISMAV",
    bytewise_params=False,
    default_rates_hz={"HEARTBEAT": 1.0, "HOME_POSITION": 0.2, "TIMESYNC": 0.1},
    mission=mission_protocol.ARDUPILOT,
    capabilities=_CAPS_COMMON | M.MAV_PROTOCOL_CAPABILITY_COMPASS_CALIBRATION | M.MAV_PROTOCOL_CAPABILITY_FTP
    | M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST,
    flight_sw_version=(4 << 24) | (7 << 16) | (0 << 8) | M.FIRMWARE_VERSION_TYPE_DEV,
    flight_custom_version=b"4a1b2c3d",
    vendor_id=0x1209,
    product_id=0x5740,
    prearm_delay_s=8.0,
    gps_fix_within_s=3.0,
    position_ready_at_gps_fix=False,
    prearm_texts=("PreArm: AHRS: waiting for home", "PreArm: Need Position Estimate"),
    prearm_text_repeat_s=30.0,
    prearm_check_in_present=True,
    home_set_text="EKF3 IMU0 is using GPS",
    arm_refused_result=M.MAV_RESULT_FAILED,
    armed_text=None,
    disarmed_text=None,
    disarm_reason_words={},
    disarm_flying_text="Disarm: vehicle is flying",
    refused_result=M.MAV_RESULT_FAILED,
    unknown_mode_result=M.MAV_RESULT_FAILED,
    disarm_delay_after_landing=False,
    set_mode_main_sub=False,
    command_long_alt_amsl=False,
    mission_start_first_item=False,
    set_mission_current_command=True,
    # GCS_Common.cpp handle_command_request_message: no ap_message for PROTOCOL_VERSION.
    sends_protocol_version=False,
    global_position_needs_fix=False,
    takeoff_mode=None,
    takeoff_modes=("GUIDED", "LOITER", "ALT_HOLD", "POSHOLD"),
    guided_modes=("GUIDED",),
    setpoint_modes=("GUIDED",),
    reposition_changes_mode=False,
    reached_for_final_land=False,
    reached_for_all_items=False,
    reached_text="Reached command #{seq}",
    reset_current_after_disarm=True,
    arm_in_auto=False,
    auto_needs_takeoff_on_ground=True,
    auto_starts_when_armed=False,
    mission_complete_text="Mission complete",
    hold_after_mission=False,
    mission_swap=mission_swap.ARDUPILOT,
    rtl_descend_only_from_above=False,
    rtl_land_after_descent=False,
    fence=FenceRules(
        enable_param="FENCE_ENABLE", type_param="FENCE_TYPE", alt_max_param="FENCE_ALT_MAX",
        radius_param="FENCE_RADIUS", action_param="FENCE_ACTION",
        actions=_frozen({0: None, 1: "RTL", 2: "LAND", 3: "RTL", 4: "BRAKE", 5: "RTL"}),
        default_action="RTL", breach_text="Fence Breached: {reason}"),
    gcs_failsafe=GcsFailsafeRules(
        action_param="FS_GCS_ENABLE", timeout_param="FS_GCS_TIMEOUT",
        actions=_frozen({1: "RTL", 2: "RTL", 3: "RTL", 4: "RTL", 5: "LAND"}), text="GCS Failsafe"),
    battery=BatteryRules(
        cells=3, cells_param=None, level_fn=ardupilot_battery_level, persist_s=10.0,
        low=BatteryLevelRule(M.MAV_SEVERITY_CRITICAL,
                             "Battery 1 is {level} {voltage_v:.2f}V used {consumed_mah:.0f} mAh",
                             "BATT_FS_LOW_ACT", _frozen({1: "LAND", 2: "RTL", 3: "RTL", 4: "LAND", 5: TERMINATE})),
        critical=BatteryLevelRule(M.MAV_SEVERITY_CRITICAL,
                                  "Battery 1 is {level} {voltage_v:.2f}V used {consumed_mah:.0f} mAh",
                                  "BATT_FS_CRT_ACT",
                                  _frozen({1: "LAND", 2: "RTL", 3: "RTL", 4: "LAND", 5: TERMINATE}))),
    limits_fn=ardupilot_limits,
    mode_names={"auto": "AUTO", "guided": "GUIDED", "hold": "LOITER", "brake": "BRAKE",
                "rtl": "RTL", "land": "LAND", "takeoff": "GUIDED"},
    gains=ARDUPILOT_GAINS,
    land_holds_item_point=True,
    position_correction_limited=True,
    land_leg_at_current_alt=True,
)

PX4 = Personality(
    name="px4",
    autopilot=M.MAV_AUTOPILOT_PX4,
    modes=PX4_MODES,
    mode_flags=PX4_MODE_FLAGS,
    initial_mode="AUTO.LOITER",
    params=_PX4_PARAMS,
    sysid_param="MAV_SYS_ID",
    bytewise_params=True,
    default_rates_hz={"HEARTBEAT": 1.0, "SYS_STATUS": 1.0, "EXTENDED_SYS_STATE": 1.0,
                      "ALTITUDE": 1.0, "GPS_RAW_INT": 5.0, "VFR_HUD": 4.0,
                      "LOCAL_POSITION_NED": 30.0, "GLOBAL_POSITION_INT": 5.0, "ATTITUDE": 20.0,
                      "MISSION_CURRENT": 1.0, "HOME_POSITION": 0.5, "BATTERY_STATUS": 0.5},
    mission=mission_protocol.PX4,
    capabilities=_CAPS_COMMON | M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
    | M.MAV_PROTOCOL_CAPABILITY_FTP,
    flight_sw_version=(1 << 24) | (15 << 16) | (0 << 8) | M.FIRMWARE_VERSION_TYPE_OFFICIAL,
    flight_custom_version=b"1f2e3d4c",
    vendor_id=0x26AC,
    product_id=0x0011,
    prearm_delay_s=38.0,
    gps_fix_within_s=5.0,
    position_ready_at_gps_fix=True,
    prearm_texts=("Preflight Fail: vertical velocity unstable",),
    prearm_text_repeat_s=None,
    prearm_check_in_present=False,
    home_set_text="home set",
    arm_refused_result=M.MAV_RESULT_TEMPORARILY_REJECTED,
    armed_text="Armed by external command",
    disarmed_text="Disarmed by {reason}",
    disarm_reason_words={"preflight": "auto preflight disarming"},
    disarm_flying_text=None,
    refused_result=M.MAV_RESULT_DENIED,
    unknown_mode_result=M.MAV_RESULT_UNSUPPORTED,
    disarm_delay_after_landing=True,
    set_mode_main_sub=True,
    command_long_alt_amsl=True,
    mission_start_first_item=True,
    set_mission_current_command=False,
    # streams/PROTOCOL_VERSION.hpp; MAVSDK and QGroundControl ask for it.
    sends_protocol_version=True,
    global_position_needs_fix=True,
    takeoff_mode="AUTO.TAKEOFF",
    takeoff_modes=tuple(PX4_MODES),
    guided_modes=("OFFBOARD", "AUTO.LOITER"),
    setpoint_modes=("OFFBOARD",),
    reposition_changes_mode=True,
    reached_for_final_land=True,
    reached_for_all_items=True,
    reached_text=None,
    reset_current_after_disarm=False,
    arm_in_auto=True,
    auto_needs_takeoff_on_ground=False,
    auto_starts_when_armed=True,
    mission_complete_text="Mission finished, loitering",
    hold_after_mission=True,
    mission_swap=mission_swap.PX4,
    rtl_descend_only_from_above=True,
    rtl_land_after_descent=True,
    fence=FenceRules(
        enable_param=None, type_param=None, alt_max_param="GF_MAX_VER_DIST",
        radius_param="GF_MAX_HOR_DIST", action_param="GF_ACTION",
        actions=_frozen({0: None, 1: None, 2: "AUTO.LOITER", 3: "AUTO.RTL", 4: TERMINATE, 5: "AUTO.LAND"}),
        default_action=None, breach_text="Geofence violation: {reason}"),
    gcs_failsafe=GcsFailsafeRules(
        action_param="NAV_DLL_ACT", timeout_param="COM_DL_LOSS_T",
        actions=_frozen({1: "AUTO.LOITER", 2: "AUTO.RTL", 3: "AUTO.LAND", 5: "AUTO.LOITER"}),
        text="Connection to ground station lost"),
    battery=BatteryRules(
        cells=4, cells_param="BAT1_N_CELLS", level_fn=px4_battery_level, persist_s=0.0,
        low=BatteryLevelRule(M.MAV_SEVERITY_WARNING, "Low battery level! Return advised", None, _frozen({})),
        critical=BatteryLevelRule(M.MAV_SEVERITY_CRITICAL, "Critical battery level! Landing advised",
                                  "COM_LOW_BAT_ACT", _frozen({2: "AUTO.LAND", 3: "AUTO.RTL"}))),
    limits_fn=px4_limits,
    gains=PX4_GAINS,
    land_holds_item_point=True,
    mode_names={"auto": "AUTO.MISSION", "guided": "AUTO.LOITER", "hold": "AUTO.LOITER",
                "brake": "AUTO.LOITER", "rtl": "AUTO.RTL", "land": "AUTO.LAND",
                "takeoff": "AUTO.TAKEOFF"},
)

PERSONALITIES = {"ardupilot": ARDUPILOT, "px4": PX4}


def get(name: str) -> Personality:
    try:
        return PERSONALITIES[name]
    except KeyError:
        raise ValueError(f"autopilot {name!r}: expected one of {', '.join(PERSONALITIES)}") from None
