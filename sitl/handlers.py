"""Incoming messages other than commands (sitl/commands.py) and the mission protocol
(sitl/mission_protocol.py): ground-station heartbeats, SET_MODE, parameters, TIMESYNC, legacy
stream requests and position / velocity setpoints. One function per message type, each taking
the vehicle, the message and the link it came on (``Vehicle.handle`` has checked the target)."""
from __future__ import annotations

import math
from typing import TYPE_CHECKING, Callable

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sitl import commands
from sitl.modes import GuidedMode
from sitl.physics import geodetic_to_ned

if TYPE_CHECKING:
    from sitl.transport import Link
    from sitl.vehicle import Vehicle

M = mavlink2
VELOCITY_HOLD_S = 3.0  # a velocity setpoint not repeated within this long ends in a hold


def heartbeat(v: "Vehicle", msg, link: "Link") -> None:
    if msg.type == M.MAV_TYPE_GCS:
        v.failsafes.gcs_heartbeat()
        link.peer_sysid = msg.get_srcSystem()


def command(v: "Vehicle", msg, link: "Link") -> None:
    cmd = commands.Command.from_message(msg, link)
    result = commands.execute(v, cmd)
    link.send(M.MAVLink_command_ack_message(cmd.command, result, 0, 0, cmd.src[0], cmd.src[1]))
    v.send_after_ack()


def set_mode(v: "Vehicle", msg, link: "Link") -> None:
    if msg.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
        v.set_custom_mode(msg.custom_mode)


def param_request_list(v: "Vehicle", msg, link: "Link") -> None:
    for name in v.params.names():
        link.send(v.params.param_value_msg(name))


def param_request_read(v: "Vehicle", msg, link: "Link") -> None:
    if msg.param_index >= 0:
        name = v.params.name_at(msg.param_index)
    else:
        name = _param_name(msg.param_id)
    if name is not None and name in v.params:
        link.send(v.params.param_value_msg(name))


def param_set(v: "Vehicle", msg, link: "Link") -> None:
    name = _param_name(msg.param_id)
    if name not in v.params:
        return  # both autopilots stay silent for an unknown name
    value = v.params.decode(name, msg.param_value, msg.param_type)
    v.params.set(name, value)
    v.send_all(v.params.param_value_msg(name))


def timesync(v: "Vehicle", msg, link: "Link") -> None:
    if msg.tc1 == 0:
        link.send(M.MAVLink_timesync_message(int(v.now() * 1e9), msg.ts1))


def request_data_stream(v: "Vehicle", msg, link: "Link") -> None:
    v.telemetry.request_data_stream(link, msg.req_stream_id, msg.req_message_rate, bool(msg.start_stop))


def _accepts_setpoints(v: "Vehicle") -> bool:
    """SET_POSITION_TARGET_* steer the vehicle only in GUIDED (ArduPilot) / OFFBOARD (PX4)."""
    return isinstance(v.mode, GuidedMode) and v.mode_name in v.personality.setpoint_modes


def position_target_global(v: "Vehicle", msg, link: "Link") -> None:
    if not _accepts_setpoints(v):
        return
    mask = msg.type_mask
    if not mask & M.POSITION_TARGET_TYPEMASK_X_IGNORE:
        relative = msg.coordinate_frame in (M.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                                            M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)
        alt = msg.alt + v.home[2] if relative else msg.alt
        if not all(math.isfinite(x) for x in (msg.lat_int, msg.lon_int, alt)):
            return
        n, e, d = geodetic_to_ned(msg.lat_int / 1e7, msg.lon_int / 1e7, alt, v.origin)
        v.mode.goto((n, e, d))
    elif not mask & M.POSITION_TARGET_TYPEMASK_VX_IGNORE:
        _velocity_setpoint(v, msg)


def position_target_local(v: "Vehicle", msg, link: "Link") -> None:
    if not _accepts_setpoints(v):
        return
    if msg.coordinate_frame != M.MAV_FRAME_LOCAL_NED:
        return
    mask = msg.type_mask
    if not mask & M.POSITION_TARGET_TYPEMASK_X_IGNORE:
        if all(math.isfinite(x) for x in (msg.x, msg.y, msg.z)):
            v.mode.goto((msg.x, msg.y, msg.z))
    elif not mask & M.POSITION_TARGET_TYPEMASK_VX_IGNORE:
        _velocity_setpoint(v, msg)


def _velocity_setpoint(v: "Vehicle", msg) -> None:
    """A SET_POSITION_TARGET_* velocity, held for VELOCITY_HOLD_S unless repeated."""
    vel = (msg.vx, msg.vy, msg.vz)
    if all(math.isfinite(x) for x in vel) and not v.landed:
        v.mode.velocity(vel, v.now() + VELOCITY_HOLD_S)


def _param_name(raw) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", "replace")
    return str(raw).split("\x00", 1)[0]


HANDLERS: dict[str, Callable[["Vehicle", object, "Link"], None]] = {
    "HEARTBEAT": heartbeat,
    "COMMAND_LONG": command,
    "COMMAND_INT": command,
    "SET_MODE": set_mode,
    "PARAM_REQUEST_LIST": param_request_list,
    "PARAM_REQUEST_READ": param_request_read,
    "PARAM_SET": param_set,
    "TIMESYNC": timesync,
    "REQUEST_DATA_STREAM": request_data_stream,
    "SET_POSITION_TARGET_GLOBAL_INT": position_target_global,
    "SET_POSITION_TARGET_LOCAL_NED": position_target_local,
}
