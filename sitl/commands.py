"""The command protocol (COMMAND_LONG / COMMAND_INT -> COMMAND_ACK), one handler per MAV_CMD.

Every command gets exactly one COMMAND_ACK: unknown commands MAV_RESULT_UNSUPPORTED, NaN or
out-of-range values in a parameter the command needs MAV_RESULT_DENIED, a handler that fails
MAV_RESULT_FAILED (the exception is logged, the vehicle keeps flying).
"""
from __future__ import annotations

import logging
import math
import struct
from dataclasses import dataclass
from typing import TYPE_CHECKING, Callable

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sitl.modes import AutoMode
from sitl.personality import px4_custom_mode

if TYPE_CHECKING:
    from sitl.transport import Link
    from sitl.vehicle import Vehicle

log = logging.getLogger(__name__)
M = mavlink2
ACCEPTED = M.MAV_RESULT_ACCEPTED
DENIED = M.MAV_RESULT_DENIED
FAILED = M.MAV_RESULT_FAILED
UNSUPPORTED = M.MAV_RESULT_UNSUPPORTED
ARM_FORCE_MAGIC = 21196


class Denied(Exception):
    """A parameter is NaN or out of range: answer MAV_RESULT_DENIED."""


@dataclass(frozen=True)
class Command:
    """A command as both COMMAND_LONG and COMMAND_INT carry it; ``lat``/``lon`` in degrees."""

    command: int
    p1: float
    p2: float
    p3: float
    p4: float
    p5: float    # x: latitude (deg) for positional commands
    p6: float    # y: longitude (deg)
    p7: float    # z: altitude (m)
    frame: int | None   # None for COMMAND_LONG
    link: "Link"
    src: tuple[int, int]

    @classmethod
    def from_message(cls, msg, link: "Link") -> "Command":
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if msg.get_type() == "COMMAND_INT":
            return cls(msg.command, msg.param1, msg.param2, msg.param3, msg.param4,
                       msg.x / 1e7 if msg.frame != M.MAV_FRAME_MISSION else float(msg.x),
                       msg.y / 1e7 if msg.frame != M.MAV_FRAME_MISSION else float(msg.y),
                       msg.z, msg.frame, link, src)
        return cls(msg.command, msg.param1, msg.param2, msg.param3, msg.param4, msg.param5,
                   msg.param6, msg.param7, None, link, src)


def finite(value: float, name: str, lo: float = -math.inf, hi: float = math.inf) -> float:
    if not math.isfinite(value) or not lo <= value <= hi:
        raise Denied(f"{name}={value} out of range [{lo}, {hi}]")
    return value


def execute(v: "Vehicle", cmd: Command) -> int:
    """Run ``cmd`` and return its MAV_RESULT (never raises)."""
    handler = HANDLERS.get(cmd.command)
    if handler is None:
        return UNSUPPORTED
    try:
        return handler(v, cmd)
    except Denied as why:
        log.info("command %d denied: %s", cmd.command, why)
        return DENIED
    except Exception:
        log.exception("command %d failed", cmd.command)
        return FAILED


# -- handlers ------------------------------------------------------------------------------------
def arm_disarm(v: "Vehicle", cmd: Command) -> int:
    arm = finite(cmd.p1, "param1", 0, 1)
    force = cmd.p2 == ARM_FORCE_MAGIC
    return v.arm(force=force) if arm >= 0.5 else v.disarm_command(force=force)


def do_set_mode(v: "Vehicle", cmd: Command) -> int:
    base = int(finite(cmd.p1, "base_mode", 0, 255))
    if not base & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
        return UNSUPPORTED
    if v.personality.set_mode_main_sub:  # PX4 Commander: param2 main mode, param3 sub mode
        custom = px4_custom_mode(int(finite(cmd.p2, "main_mode", 0, 255)),
                                 int(finite(cmd.p3, "sub_mode", 0, 255)) if math.isfinite(cmd.p3) else 0)
    else:
        custom = int(finite(cmd.p2, "custom_mode", 0, 2 ** 32 - 1))
    return v.set_custom_mode(custom)


def nav_takeoff(v: "Vehicle", cmd: Command) -> int:
    alt_rel = None
    if math.isfinite(cmd.p7):
        alt_rel = cmd.p7 - v.home[2] if _altitude_is_amsl(v, cmd) else cmd.p7
        finite(alt_rel, "altitude", -1000, 10000)
    return v.takeoff(alt_rel)


def _altitude_is_amsl(v: "Vehicle", cmd: Command) -> bool:
    """COMMAND_INT says by its frame; in COMMAND_LONG PX4 means AMSL, ArduPilot above home."""
    if cmd.frame is None:
        return v.personality.command_long_alt_amsl
    return cmd.frame in (M.MAV_FRAME_GLOBAL, M.MAV_FRAME_GLOBAL_INT)


def nav_land(v: "Vehicle", cmd: Command) -> int:
    return v.set_mode(v.personality.mode_names["land"])


def nav_rtl(v: "Vehicle", cmd: Command) -> int:
    return v.set_mode(v.personality.mode_names["rtl"])


def mission_start(v: "Vehicle", cmd: Command) -> int:
    if v.personality.mission_start_first_item and math.isfinite(cmd.p1) and cmd.p1 > 0:
        v.mission.set_current(int(cmd.p1))
    return v.mission_start()


def do_change_speed(v: "Vehicle", cmd: Command) -> int:
    kind = int(finite(cmd.p1, "speed type", 0, 3))
    speed = finite(cmd.p2, "speed", -2, 100)
    return ACCEPTED if v.change_speed(kind, speed) else DENIED


def do_reposition(v: "Vehicle", cmd: Command) -> int:
    lat = cmd.p5 if math.isfinite(cmd.p5) else None
    lon = cmd.p6 if math.isfinite(cmd.p6) else None
    if (lat is None) != (lon is None):
        raise Denied("latitude and longitude must both be given or both be NaN")
    if lat is not None:
        finite(lat, "latitude", -90, 90)
        finite(lon, "longitude", -180, 180)
    alt_amsl = None
    if math.isfinite(cmd.p7):
        alt_amsl = cmd.p7 if _altitude_is_amsl(v, cmd) else cmd.p7 + v.home[2]
        finite(alt_amsl - v.home[2], "altitude", -1000, 10000)
    speed = cmd.p1 if math.isfinite(cmd.p1) and cmd.p1 > 0 else None
    change_mode = math.isfinite(cmd.p2) and int(cmd.p2) & M.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE
    return v.reposition(lat, lon, alt_amsl, speed_m_s=speed, change_mode=bool(change_mode))


def do_set_mission_current(v: "Vehicle", cmd: Command) -> int:
    if not v.personality.set_mission_current_command:
        return UNSUPPORTED
    seq = int(finite(cmd.p1, "seq", 0, 65535))
    return ACCEPTED if v.jump_to_item(seq) else DENIED


def set_message_interval(v: "Vehicle", cmd: Command) -> int:
    msgid = int(finite(cmd.p1, "message id", 0, 2 ** 24))
    interval = finite(cmd.p2, "interval", -1, 1e9)
    return ACCEPTED if v.telemetry.set_interval(cmd.link, msgid, interval) else DENIED


def get_message_interval(v: "Vehicle", cmd: Command) -> int:
    msgid = int(finite(cmd.p1, "message id", 0, 2 ** 24))
    v.after_ack(cmd.link, M.MAVLink_message_interval_message(msgid, v.telemetry.interval_us(cmd.link, msgid)))
    return ACCEPTED


def request_message(v: "Vehicle", cmd: Command) -> int:
    """MAV_CMD_REQUEST_MESSAGE, answered as each autopilot does for a message it cannot send:
    ArduPilot MAV_RESULT_FAILED (GCS_Common.cpp handle_command_request_message: no ap_message for
    the id, which includes PROTOCOL_VERSION: ArduPilot has no such stream), PX4 MAV_RESULT_DENIED
    (mavlink_receiver.cpp handle_request_message_command: no stream sent it). PX4 does answer
    PROTOCOL_VERSION (streams/PROTOCOL_VERSION.hpp), which MAVSDK and QGroundControl ask for."""
    msgid = int(finite(cmd.p1, "message id", 0, 2 ** 24))
    cannot = v.personality.refused_result
    if msgid == M.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
        v.after_ack(cmd.link, v.autopilot_version())
        return ACCEPTED
    if msgid == MSG_ID_PROTOCOL_VERSION:
        if not v.personality.sends_protocol_version:
            return cannot
        v.after_ack(cmd.link, ProtocolVersionMessage())
        return ACCEPTED
    if msgid == M.MAVLINK_MSG_ID_MESSAGE_INTERVAL:
        return get_message_interval(v, Command(cmd.command, cmd.p2, 0, 0, 0, 0, 0, 0, None,
                                               cmd.link, cmd.src))
    msg = v.telemetry.build(msgid)
    if msg is None:
        return cannot
    v.after_ack(cmd.link, msg)
    return ACCEPTED


MSG_ID_PROTOCOL_VERSION = 300


class ProtocolVersionMessage(mavlink2.MAVLink_message):
    """PROTOCOL_VERSION (id 300, MAVLink 2 only), which pymavlink's generated dialects leave out.
    As PX4 sends it: version 200, min 100, max 200; the spec and library hashes are zeros here."""

    id = MSG_ID_PROTOCOL_VERSION
    msgname = "PROTOCOL_VERSION"
    fieldnames = ["version", "min_version", "max_version", "spec_version_hash", "library_version_hash"]
    ordered_fieldnames = fieldnames
    crc_extra = 217  # x25 over "PROTOCOL_VERSION uint16_t version ... uint8_t library_version_hash 8"
    unpacker = struct.Struct("<HHH8B8B")
    instance_field = None
    instance_offset = -1

    def __init__(self, version: int = 200, min_version: int = 100, max_version: int = 200,
                 spec_version_hash: bytes = bytes(8), library_version_hash: bytes = bytes(8)) -> None:
        super().__init__(self.id, self.msgname)
        self._fieldnames = self.fieldnames
        self._instance_field = None
        self._instance_offset = -1
        self.version, self.min_version, self.max_version = version, min_version, max_version
        self.spec_version_hash = bytes(spec_version_hash)
        self.library_version_hash = bytes(library_version_hash)

    def pack(self, mav, force_mavlink1: bool = False) -> bytes:
        return self._pack(mav, self.crc_extra, self.unpacker.pack(
            self.version, self.min_version, self.max_version, *self.spec_version_hash,
            *self.library_version_hash))


def request_autopilot_capabilities(v: "Vehicle", cmd: Command) -> int:
    v.after_ack(cmd.link, v.autopilot_version())
    return ACCEPTED


def do_set_home(v: "Vehicle", cmd: Command) -> int:
    if cmd.p1 >= 0.5:
        v.set_home_here()
        return ACCEPTED
    lat = finite(cmd.p5, "latitude", -90, 90)
    lon = finite(cmd.p6, "longitude", -180, 180)
    alt = finite(cmd.p7, "altitude", -1000, 10000)
    v.set_home(lat, lon, alt)
    return ACCEPTED


def do_fence_enable(v: "Vehicle", cmd: Command) -> int:
    enable = int(finite(cmd.p1, "enable", 0, 2))
    param = v.personality.fence.enable_param
    if param is None:  # PX4 has no fence switch
        return UNSUPPORTED
    v.params.set(param, 1 if enable == 1 else 0)
    return ACCEPTED


def do_pause_continue(v: "Vehicle", cmd: Command) -> int:
    resume = int(finite(cmd.p1, "continue", 0, 1))
    if not isinstance(v.mode, AutoMode):
        return FAILED
    return ACCEPTED if (v.mode.resume() if resume else v.mode.pause()) else FAILED


HANDLERS: dict[int, Callable[["Vehicle", Command], int]] = {
    M.MAV_CMD_COMPONENT_ARM_DISARM: arm_disarm,
    M.MAV_CMD_DO_SET_MODE: do_set_mode,
    M.MAV_CMD_NAV_TAKEOFF: nav_takeoff,
    M.MAV_CMD_NAV_LAND: nav_land,
    M.MAV_CMD_NAV_RETURN_TO_LAUNCH: nav_rtl,
    M.MAV_CMD_MISSION_START: mission_start,
    M.MAV_CMD_DO_CHANGE_SPEED: do_change_speed,
    M.MAV_CMD_DO_REPOSITION: do_reposition,
    M.MAV_CMD_DO_SET_MISSION_CURRENT: do_set_mission_current,
    M.MAV_CMD_SET_MESSAGE_INTERVAL: set_message_interval,
    M.MAV_CMD_GET_MESSAGE_INTERVAL: get_message_interval,
    M.MAV_CMD_REQUEST_MESSAGE: request_message,
    M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: request_autopilot_capabilities,
    M.MAV_CMD_DO_SET_HOME: do_set_home,
    M.MAV_CMD_DO_FENCE_ENABLE: do_fence_enable,
    M.MAV_CMD_DO_PAUSE_CONTINUE: do_pause_continue,
}
