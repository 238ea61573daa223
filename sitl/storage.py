"""How each autopilot turns an uploaded MISSION item into the record it keeps.

A real autopilot does not keep MISSION_ITEM_INT as it arrived: it converts it to a command record
of its own, refuses what the record cannot hold, and on download rebuilds a message from the
record. The emulator does the same, so that a client that assumes otherwise fails here as it does
on the real vehicle, and the vehicle flies what the record says (ArduPilot Copter has no per-
waypoint acceptance radius: it flies WPNAV_RADIUS).

    store(model, item) -> (MAV_MISSION_RESULT, reason, stored item)      (model: "ardupilot", "px4")

ArduPilot 4.5.7 (libraries/AP_Mission/AP_Mission.cpp): ``sanity_check_params`` refuses NaN except
in param4 of NAV_WAYPOINT / NAV_LAND / NAV_TAKEOFF and infinity everywhere (INVALID_PARAMn);
``mavlink_int_to_mission_cmd`` keeps per command a few slots (a uint16 ``p1``, a location with the
altitude in int32 centimetres, a few typed fields) and answers UNSUPPORTED for commands it does not
know; ``mission_cmd_to_mavlink_int`` rebuilds frame 0 and zero params, then the kept slots.
PX4 1.15 (src/modules/mavlink/mavlink_mission.cpp, ``parse_mavlink_mission_item``): a global-frame
item must be a nav command (a DO_ command there is UNSUPPORTED), keeps the params that command uses
and loses the rest (``format_mavlink_mission_item`` returns them as 0); yaw is kept in radians
wrapped to [0, 2 pi). A MAV_FRAME_MISSION item keeps all seven values.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Callable

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from .mission_store import FENCE, MISSION, RALLY, MissionItem

_C = mavlink2
ACCEPTED = _C.MAV_MISSION_ACCEPTED
_INVALID_PARAM = (_C.MAV_MISSION_INVALID_PARAM1, _C.MAV_MISSION_INVALID_PARAM2,
                  _C.MAV_MISSION_INVALID_PARAM3, _C.MAV_MISSION_INVALID_PARAM4)


@dataclass(frozen=True)
class Slot:
    """One field of an ArduPilot command record: the MAVLink param it is filled from, its C type."""

    param: int  # 1..4
    ctype: str  # "u16" (AP's p1), "u8", "i16", "f32", "sign" (loiter_ccw: -1 / +1), "flag" (> 0)


def _to_ctype(value: float, ctype: str) -> float:
    if ctype == "f32":
        return value
    if ctype == "sign":
        return -1.0 if (not math.isnan(value) and value < 0) else 1.0
    if ctype == "flag":
        return 1.0 if value > 0 else 0.0
    # x86-64 converts a float to a narrow C integer through int32 (cvttss2si: NaN and values out of
    # int32's range become INT32_MIN) and keeps the low bits.
    in_range = math.isfinite(value) and -2.0 ** 31 <= value < 2.0 ** 31
    whole = int(value) if in_range else -2 ** 31
    bits = 8 if ctype == "u8" else 16
    low = whole % (1 << bits)
    if ctype == "i16" and low >= 1 << 15:
        low -= 1 << 16
    return float(low)


# ArduCopter's record per command: (slots, stored in a location?). The download puts each slot
# back into the param it came from, except NAV_LOITER_UNLIM's radius (p1, returned in param3 with
# the sign of loiter_ccw) and NAV_LAND's loiter_ccw (returned as param4 -1 / +1).
_ARDUPILOT_RECORDS: dict[int, tuple[tuple[Slot, ...], bool]] = {
    _C.MAV_CMD_NAV_WAYPOINT: ((Slot(1, "u16"),), True),
    _C.MAV_CMD_NAV_LOITER_UNLIM: ((Slot(3, "u16"),), True),
    _C.MAV_CMD_NAV_LOITER_TURNS: ((Slot(1, "u8"), Slot(3, "u8"), Slot(4, "flag")), True),
    _C.MAV_CMD_NAV_LOITER_TIME: ((Slot(1, "u16"), Slot(3, "sign"), Slot(4, "flag")), True),
    _C.MAV_CMD_NAV_RETURN_TO_LAUNCH: ((), False),
    _C.MAV_CMD_NAV_LAND: ((Slot(1, "u16"), Slot(4, "sign")), True),
    _C.MAV_CMD_NAV_TAKEOFF: ((Slot(1, "u16"),), True),
    _C.MAV_CMD_NAV_SPLINE_WAYPOINT: ((Slot(1, "u16"),), True),
    _C.MAV_CMD_NAV_DELAY: ((Slot(1, "f32"), Slot(2, "f32"), Slot(3, "f32"), Slot(4, "f32")), False),
    _C.MAV_CMD_CONDITION_DELAY: ((Slot(1, "f32"),), False),
    _C.MAV_CMD_CONDITION_DISTANCE: ((Slot(1, "f32"),), False),
    _C.MAV_CMD_CONDITION_YAW: ((Slot(1, "f32"), Slot(2, "f32"), Slot(3, "f32"), Slot(4, "f32")), False),
    _C.MAV_CMD_DO_JUMP: ((Slot(1, "u16"), Slot(2, "i16")), False),
    _C.MAV_CMD_DO_CHANGE_SPEED: ((Slot(1, "u8"), Slot(2, "f32"), Slot(3, "f32")), False),
    _C.MAV_CMD_DO_SET_HOME: ((Slot(1, "u16"),), True),
    _C.MAV_CMD_DO_SET_RELAY: ((Slot(1, "u8"), Slot(2, "u8")), False),
    _C.MAV_CMD_DO_SET_SERVO: ((Slot(1, "u8"), Slot(2, "u16")), False),
    _C.MAV_CMD_DO_LAND_START: ((), True),
    _C.MAV_CMD_DO_SET_ROI: ((Slot(1, "u16"),), True),
    _C.MAV_CMD_DO_SET_CAM_TRIGG_DIST: ((Slot(1, "f32"), Slot(3, "u8")), False),
    _C.MAV_CMD_DO_FENCE_ENABLE: ((Slot(1, "u16"),), False),
    _C.MAV_CMD_DO_DIGICAM_CONTROL: ((Slot(1, "u8"), Slot(2, "u8"), Slot(3, "u8"), Slot(4, "u8")), False),
    _C.MAV_CMD_DO_MOUNT_CONTROL: ((Slot(1, "f32"), Slot(2, "f32"), Slot(3, "f32")), False),
    _C.MAV_CMD_IMAGE_START_CAPTURE: ((Slot(1, "u8"), Slot(2, "f32"), Slot(3, "u16"), Slot(4, "u16")), False),
    _C.MAV_CMD_IMAGE_STOP_CAPTURE: ((Slot(1, "u16"),), False),
}
_ARDUPILOT_NAN_PARAM4 = frozenset({_C.MAV_CMD_NAV_WAYPOINT, _C.MAV_CMD_NAV_LAND, _C.MAV_CMD_NAV_TAKEOFF})
_RELATIVE = frozenset({_C.MAV_FRAME_GLOBAL_RELATIVE_ALT, _C.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT})
_TERRAIN = frozenset({_C.MAV_FRAME_GLOBAL_TERRAIN_ALT, _C.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT})
_ABSOLUTE = frozenset({_C.MAV_FRAME_MISSION, _C.MAV_FRAME_GLOBAL, _C.MAV_FRAME_GLOBAL_INT})


def _loiter_turns_record(turns: float, radius_m: float) -> tuple[float, float]:
    """(param1, param3) back from NAV_LOITER_TURNS's one uint16: turns in its low byte (fractions
    of a turn stored x 256 with a flag), the radius in the high byte (/ 10 with a flag above 255 m),
    its sign from loiter_ccw."""
    fraction = 0 < turns < 1
    low = _to_ctype(min(255.0, turns * 256.0 if fraction else turns), "u16") % 256  # MIN(255, .) first
    radius = abs(radius_m)
    high = _to_ctype(radius, "u8") if radius <= 255 else min(255.0, _to_ctype(radius * 0.1, "u8")) * 10.0
    return (low / 256.0 if fraction else low), (-high if radius_m < 0 else high)


def _ardupilot_params_ok(item: MissionItem) -> tuple[int, str]:
    for n, value in enumerate((item.param1, item.param2, item.param3, item.param4), start=1):
        nan_ok = n == 4 and item.command in _ARDUPILOT_NAN_PARAM4
        if math.isinf(value) or (math.isnan(value) and not nan_ok):
            return _INVALID_PARAM[n - 1], f"param{n} is {value}"
    return ACCEPTED, ""


def _ardupilot_location(item: MissionItem) -> tuple[int, str, int]:
    """(result, reason, stored frame): the altitude reference the record keeps."""
    if not (math.isfinite(item.z) and abs(item.z) < 83_000):  # LOCATION_ALT_MAX_M
        return _C.MAV_MISSION_INVALID_PARAM7, f"altitude {item.z} out of range", 0
    if item.frame in _RELATIVE:
        return ACCEPTED, "", _C.MAV_FRAME_GLOBAL_RELATIVE_ALT
    if item.frame in _TERRAIN:
        return ACCEPTED, "", _C.MAV_FRAME_GLOBAL_TERRAIN_ALT
    if item.frame in _ABSOLUTE:
        return ACCEPTED, "", _C.MAV_FRAME_GLOBAL
    return _C.MAV_MISSION_UNSUPPORTED_FRAME, f"frame {item.frame} is not supported", 0


def _ardupilot_store(item: MissionItem) -> tuple[int, str, MissionItem]:
    result, reason = _ardupilot_params_ok(item)
    if result != ACCEPTED:
        return result, reason, item
    record = _ARDUPILOT_RECORDS.get(item.command)
    if record is None:
        return _C.MAV_MISSION_UNSUPPORTED, f"command {item.command} is not supported", item
    slots, in_location = record
    sent = (item.param1, item.param2, item.param3, item.param4)
    params = [0.0, 0.0, 0.0, 0.0]
    for slot in slots:
        params[slot.param - 1] = _to_ctype(sent[slot.param - 1], slot.ctype)
    if item.command == _C.MAV_CMD_NAV_LOITER_UNLIM:
        params[2] = math.copysign(_to_ctype(abs(item.param3), "u16"), -1.0 if item.param3 < 0 else 1.0)
    if item.command == _C.MAV_CMD_NAV_LOITER_TURNS:
        params[0], params[2] = _loiter_turns_record(item.param1, item.param3)
    frame, x, y, z = _C.MAV_FRAME_GLOBAL, 0, 0, 0.0
    if in_location:
        result, reason, frame = _ardupilot_location(item)
        if result != ACCEPTED:
            return result, reason, item
        x, y, z = item.x, item.y, math.trunc(item.z * 100.0) / 100.0
    return ACCEPTED, "", replace(item, frame=frame, autocontinue=1, param1=params[0], param2=params[1],
                                 param3=params[2], param4=params[3], x=x, y=y, z=z)


_PX4_GLOBAL_FRAMES = frozenset({_C.MAV_FRAME_GLOBAL, _C.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                                _C.MAV_FRAME_GLOBAL_INT, _C.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT})
# Which of params 1..4 PX4 keeps for a nav command in a global frame ("yaw": param4 as an angle).
_PX4_NAV_KEPT: dict[int, tuple[object, ...]] = {
    _C.MAV_CMD_NAV_WAYPOINT: (1, 2, "yaw"),
    _C.MAV_CMD_NAV_LOITER_UNLIM: (3, "yaw"),
    _C.MAV_CMD_NAV_LOITER_TIME: (1, "flag2", 3, "flag4"),
    _C.MAV_CMD_NAV_LAND: (2, "yaw"),
    _C.MAV_CMD_NAV_TAKEOFF: ("yaw",),
    _C.MAV_CMD_NAV_LOITER_TO_ALT: ("flag1", 2, "flag4"),
    _C.MAV_CMD_DO_SET_ROI_LOCATION: (),
    _C.MAV_CMD_NAV_RALLY_POINT: (),
}
_PX4_MISSION_FRAME_COMMANDS = frozenset({
    _C.MAV_CMD_DO_JUMP, _C.MAV_CMD_DO_SET_ROI, _C.MAV_CMD_DO_CHANGE_SPEED, _C.MAV_CMD_DO_SET_HOME,
    _C.MAV_CMD_DO_LAND_START, _C.MAV_CMD_DO_TRIGGER_CONTROL, _C.MAV_CMD_DO_DIGICAM_CONTROL,
    _C.MAV_CMD_DO_MOUNT_CONFIGURE, _C.MAV_CMD_DO_MOUNT_CONTROL, _C.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW,
    _C.MAV_CMD_IMAGE_START_CAPTURE, _C.MAV_CMD_IMAGE_STOP_CAPTURE, _C.MAV_CMD_VIDEO_START_CAPTURE,
    _C.MAV_CMD_VIDEO_STOP_CAPTURE, _C.MAV_CMD_DO_SET_CAM_TRIGG_DIST, _C.MAV_CMD_DO_SET_CAM_TRIGG_INTERVAL,
    _C.MAV_CMD_SET_CAMERA_MODE, _C.MAV_CMD_NAV_DELAY, _C.MAV_CMD_NAV_RETURN_TO_LAUNCH,
    _C.MAV_CMD_DO_SET_ROI_NONE, _C.MAV_CMD_CONDITION_DELAY, _C.MAV_CMD_CONDITION_DISTANCE,
    _C.MAV_CMD_DO_GRIPPER, _C.MAV_CMD_DO_WINCH, _C.MAV_CMD_DO_SET_ROI_WPNEXT_OFFSET,
})


def _px4_kept(item: MissionItem, rule: object) -> tuple[int, float]:
    sent = (item.param1, item.param2, item.param3, item.param4)
    if rule == "yaw":
        yaw = sent[3]
        return 4, math.degrees(math.radians(yaw) % (2.0 * math.pi)) if math.isfinite(yaw) else yaw
    if isinstance(rule, str):  # "flagN": kept as a bool
        n = int(rule[-1])
        return n, 1.0 if sent[n - 1] > 0 else 0.0
    return int(rule), sent[int(rule) - 1]


def _px4_store(item: MissionItem) -> tuple[int, str, MissionItem]:
    if item.frame == _C.MAV_FRAME_MISSION:
        if item.command not in _PX4_MISSION_FRAME_COMMANDS:
            return _C.MAV_MISSION_UNSUPPORTED, f"command {item.command} is not supported in MAV_FRAME_MISSION", item
        return ACCEPTED, "", item
    if item.frame not in _PX4_GLOBAL_FRAMES:
        return _C.MAV_MISSION_UNSUPPORTED_FRAME, f"frame {item.frame} is not supported", item
    kept = _PX4_NAV_KEPT.get(item.command)
    if kept is None:
        return _C.MAV_MISSION_UNSUPPORTED, f"command {item.command} is not supported in frame {item.frame}", item
    params = [0.0, 0.0, 0.0, 0.0]
    for rule in kept:
        n, value = _px4_kept(item, rule)
        params[n - 1] = value
    return ACCEPTED, "", replace(item, param1=params[0], param2=params[1], param3=params[2], param4=params[3])


def _ardupilot_rally(item: MissionItem) -> MissionItem:
    """RallyLocation: lat, lng, int16 metres of altitude, its frame."""
    return replace(item, autocontinue=0, param1=0.0, param2=0.0, param3=0.0, param4=0.0,
                   z=float(math.trunc(item.z)) if math.isfinite(item.z) else item.z)


@dataclass(frozen=True)
class StorageModel:
    """One autopilot's records: how a MISSION item is kept (or refused), and a rally point."""

    mission: Callable[[MissionItem], tuple[int, str, MissionItem]]
    rally: Callable[[MissionItem], MissionItem] | None = None  # None: kept as sent


MODELS = {"ardupilot": StorageModel(_ardupilot_store, _ardupilot_rally), "px4": StorageModel(_px4_store)}


def store(model_name: str | None, item: MissionItem) -> tuple[int, str, MissionItem]:
    """The record the autopilot ``model_name`` keeps of an item, or the result it refuses it with.

    Fence items lose their autocontinue; ArduPilot keeps of a rally point only its position, in
    whole metres of altitude. A name without a model (None) keeps items as sent."""
    model = MODELS.get(model_name)
    if model is None:
        return ACCEPTED, "", item
    if item.mission_type == FENCE:
        # Neither AC_PolyFenceItem nor PX4's mission_fence_point_s has an autocontinue.
        return ACCEPTED, "", replace(item, autocontinue=0)
    if item.mission_type == RALLY:
        return ACCEPTED, "", item if model.rally is None else model.rally(item)
    if item.mission_type != MISSION:
        return ACCEPTED, "", item
    return model.mission(item)
