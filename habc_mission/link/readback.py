"""What an autopilot hands back when a mission item it stored is downloaded again.

Neither ArduPilot nor PX4 stores MISSION_ITEM_INT as sent: each converts an item to its own
command record and rebuilds the message from that record on download. ``expected_readback(item,
autopilot)`` predicts the rebuilt item, so the upload check can compare exactly what the vehicle
should return instead of tolerating differences field by field.

ArduPilot 4.5.7, libraries/AP_Mission/AP_Mission.cpp:
- ``mavlink_int_to_mission_cmd`` keeps per command only what its 15-byte record has room for
  (NAV_WAYPOINT: the hold time as uint16 seconds; NAV_LAND: param1 and the sign of param4; ...).
- ``mission_cmd_to_mavlink_int`` starts from frame 0 and params 0, fills in the stored fields
  (NAV_LAND's param4 comes back as -1 or +1, never 0), and for commands ``stored_in_location``
  sets x/y, z in whole centimetres and the frame from the stored altitude reference (3 relative,
  0 absolute, 10 terrain). A DO_ command thus comes back in frame 0 whatever it was sent in.
PX4 1.15, src/modules/mavlink/mavlink_mission.cpp:
- ``parse_mavlink_mission_item``: an item in a global frame becomes a nav item whose used params
  are kept; ``format_mavlink_mission_item`` zeroes the rest on download (NAV_TAKEOFF keeps only
  the yaw, param4). Yaw is stored in radians wrapped to [0, 2 pi) and returned in degrees.
- An item in MAV_FRAME_MISSION keeps all seven params as sent.
Commands outside these tables are predicted unchanged, so an unknown command is checked strictly.
"""
from __future__ import annotations

import math
from dataclasses import replace
from typing import Callable

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from .items import FENCE, MISSION, RALLY, MissionItem

_C = mavlink2
Params = tuple[float, float, float, float]


def _c_int(value: float, bits: int, *, signed: bool = False) -> float:
    """A float param stored in a C integer field, as x86-64 builds convert it: truncated to int32
    (NaN and out-of-range values become INT32_MIN), then the low ``bits`` kept: -1.0 in a uint16
    reads back as 65535, 70000.0 as 4464."""
    whole = int(value) if math.isfinite(value) and -2.0 ** 31 <= value < 2.0 ** 31 else -2 ** 31
    low = whole & ((1 << bits) - 1)
    if signed and low >= 1 << (bits - 1):
        low -= 1 << bits
    return float(low)


def _uint16(value: float) -> float:
    return _c_int(value, 16)


def _sign(value: float) -> float:
    return -1.0 if value < 0 else 1.0


def _loiter_turns(p: Params) -> Params:
    """NAV_LOITER_TURNS packs turns and radius into one uint16: turns in the low byte (x 256 for
    0 < turns < 1), the radius in whole metres in the high byte (/ 10 above 255 m), the sign of the
    radius as loiter_ccw; param4 > 0 is the exit-on-tangent flag."""
    turns = p[0] * 256.0 if 0 < p[0] < 1 else p[0]
    turns_stored = _c_int(min(255.0, turns), 8)  # MIN(255, turns) into the uint16, its low byte kept
    if 0 < p[0] < 1:
        turns_stored /= 256.0
    radius = abs(p[2])
    radius_stored = _c_int(radius, 8) if radius <= 255 else min(255.0, _c_int(radius * 0.1, 8)) * 10.0
    return turns_stored, 0.0, _sign(p[2]) * radius_stored if radius_stored else 0.0, 1.0 if p[3] > 0 else 0.0


# ArduPilot: params as rebuilt from the stored record, by command (AP_Mission.cpp, the two
# conversion functions named above).
_ARDUPILOT_PARAMS: dict[int, Callable[[Params], Params]] = {
    _C.MAV_CMD_NAV_WAYPOINT: lambda p: (_uint16(p[0]), 0.0, 0.0, 0.0),
    _C.MAV_CMD_NAV_LOITER_UNLIM: lambda p: (0.0, 0.0, _sign(p[2]) * _uint16(abs(p[2])), 0.0),
    _C.MAV_CMD_NAV_LOITER_TIME: lambda p: (_uint16(p[0]), 0.0, _sign(p[2]), 1.0 if p[3] > 0 else 0.0),
    _C.MAV_CMD_NAV_RETURN_TO_LAUNCH: lambda p: (0.0, 0.0, 0.0, 0.0),
    _C.MAV_CMD_NAV_LAND: lambda p: (_uint16(p[0]), 0.0, 0.0,
                                    -1.0 if not math.isnan(p[3]) and p[3] < 0 else 1.0),
    _C.MAV_CMD_NAV_TAKEOFF: lambda p: (_uint16(p[0]), 0.0, 0.0, 0.0),
    _C.MAV_CMD_NAV_SPLINE_WAYPOINT: lambda p: (_uint16(p[0]), 0.0, 0.0, 0.0),
    _C.MAV_CMD_CONDITION_DELAY: lambda p: (p[0], 0.0, 0.0, 0.0),
    _C.MAV_CMD_CONDITION_DISTANCE: lambda p: (p[0], 0.0, 0.0, 0.0),
    _C.MAV_CMD_DO_JUMP: lambda p: (_uint16(p[0]), _c_int(p[1], 16, signed=True), 0.0, 0.0),
    _C.MAV_CMD_DO_CHANGE_SPEED: lambda p: (_c_int(p[0], 8), p[1], p[2], 0.0),
    _C.MAV_CMD_DO_SET_ROI: lambda p: (_uint16(p[0]), 0.0, 0.0, 0.0),
    _C.MAV_CMD_DO_SET_CAM_TRIGG_DIST: lambda p: (p[0], 0.0, _c_int(p[2], 8), 0.0),
    _C.MAV_CMD_DO_LAND_START: lambda p: (0.0, 0.0, 0.0, 0.0),
    _C.MAV_CMD_IMAGE_START_CAPTURE: lambda p: (_c_int(p[0], 8), p[1], _uint16(p[2]), _uint16(p[3])),
    _C.MAV_CMD_NAV_LOITER_TURNS: lambda p: _loiter_turns(p),
}

# AP_Mission::stored_in_location: the commands whose x / y / z are kept as a location.
_ARDUPILOT_LOCATION_COMMANDS = frozenset({
    _C.MAV_CMD_NAV_WAYPOINT, _C.MAV_CMD_NAV_LOITER_UNLIM, _C.MAV_CMD_NAV_LOITER_TURNS,
    _C.MAV_CMD_NAV_LOITER_TIME, _C.MAV_CMD_NAV_LAND, _C.MAV_CMD_NAV_TAKEOFF,
    _C.MAV_CMD_NAV_CONTINUE_AND_CHANGE_ALT, _C.MAV_CMD_NAV_LOITER_TO_ALT,
    _C.MAV_CMD_NAV_SPLINE_WAYPOINT, _C.MAV_CMD_NAV_GUIDED_ENABLE, _C.MAV_CMD_DO_SET_HOME,
    _C.MAV_CMD_DO_LAND_START, _C.MAV_CMD_DO_GO_AROUND, _C.MAV_CMD_DO_SET_ROI,
    _C.MAV_CMD_NAV_VTOL_TAKEOFF, _C.MAV_CMD_NAV_VTOL_LAND, _C.MAV_CMD_NAV_PAYLOAD_PLACE,
})

_RELATIVE_FRAMES = frozenset({_C.MAV_FRAME_GLOBAL_RELATIVE_ALT, _C.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT})
_TERRAIN_FRAMES = frozenset({_C.MAV_FRAME_GLOBAL_TERRAIN_ALT, _C.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT})
_GLOBAL_FRAMES = frozenset({_C.MAV_FRAME_GLOBAL, _C.MAV_FRAME_GLOBAL_INT}) | _RELATIVE_FRAMES
# The frames ArduPilot and PX4 report on download: the _INT variants come back without it
# (ArduPilot always; PX4 as it was sent, see _PX4_INT_FRAME).
_PLAIN_FRAME = {
    _C.MAV_FRAME_GLOBAL_INT: _C.MAV_FRAME_GLOBAL,
    _C.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT: _C.MAV_FRAME_GLOBAL_RELATIVE_ALT,
    _C.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT: _C.MAV_FRAME_GLOBAL_TERRAIN_ALT,
}


def _ardupilot_location_frame(frame: int) -> int:
    if frame in _TERRAIN_FRAMES:
        return _C.MAV_FRAME_GLOBAL_TERRAIN_ALT
    return _C.MAV_FRAME_GLOBAL_RELATIVE_ALT if frame in _RELATIVE_FRAMES else _C.MAV_FRAME_GLOBAL


def _ardupilot(item: MissionItem) -> MissionItem:
    if item.mission_type == FENCE:
        # AC_PolyFenceItem keeps no autocontinue (MissionItemProtocol_Fence::get_item_as_mission_item;
        # recorded on 4.5.7 SITL: "item 0: autocontinue 1 != 0").
        return replace(item, autocontinue=0)
    if item.mission_type == RALLY:
        # RallyLocation: lat, lng, an int16 altitude in metres and its frame; nothing else comes back.
        return replace(item, autocontinue=0, param1=0.0, param2=0.0, param3=0.0, param4=0.0,
                       z=float(math.trunc(item.z)))
    if item.mission_type != MISSION or item.command not in _ARDUPILOT_PARAMS:
        return item
    params = _ARDUPILOT_PARAMS[item.command]((item.param1, item.param2, item.param3, item.param4))
    if item.command in _ARDUPILOT_LOCATION_COMMANDS:
        frame = _ardupilot_location_frame(item.frame)
        x, y, z = item.x, item.y, math.trunc(item.z * 100.0) / 100.0  # int32 centimetres
    else:
        frame, x, y, z = _C.MAV_FRAME_GLOBAL, 0, 0, 0.0
    return replace(item, frame=frame, autocontinue=1, param1=params[0], param2=params[1],
                   param3=params[2], param4=params[3], x=x, y=y, z=z)


def _px4_yaw_deg(yaw_deg: float) -> float:
    """wrap_2pi(radians(yaw)) stored, degrees() returned: -90 comes back as 270."""
    return math.degrees(math.radians(yaw_deg) % (2.0 * math.pi)) if math.isfinite(yaw_deg) else yaw_deg


# PX4: params of a global-frame item as format_mavlink_mission_item returns them.
_PX4_PARAMS: dict[int, Callable[[Params], Params]] = {
    _C.MAV_CMD_NAV_WAYPOINT: lambda p: (p[0], p[1], 0.0, _px4_yaw_deg(p[3])),
    _C.MAV_CMD_NAV_LOITER_UNLIM: lambda p: (0.0, 0.0, p[2], _px4_yaw_deg(p[3])),
    _C.MAV_CMD_NAV_LOITER_TIME: lambda p: (p[0], float(p[1] > 0), p[2], float(p[3] > 0)),
    _C.MAV_CMD_NAV_LAND: lambda p: (0.0, p[1], 0.0, _px4_yaw_deg(p[3])),
    _C.MAV_CMD_NAV_TAKEOFF: lambda p: (0.0, 0.0, 0.0, _px4_yaw_deg(p[3])),
}


def _px4(item: MissionItem) -> MissionItem:
    if item.mission_type == FENCE:
        # Fence points are stored as mission_fence_point_s, which has no autocontinue: a download
        # rebuilds them with 0 (recorded on PX4 1.15.4 SIH: "item 0: autocontinue 1 != 0").
        return replace(item, autocontinue=0)
    if item.mission_type != MISSION or item.frame not in _GLOBAL_FRAMES or item.command not in _PX4_PARAMS:
        return item
    params = _PX4_PARAMS[item.command]((item.param1, item.param2, item.param3, item.param4))
    return replace(item, param1=params[0], param2=params[1], param3=params[2], param4=params[3])


_MODELS = {"ardupilot": _ardupilot, "px4": _px4}


def expected_readback(item: MissionItem, autopilot: str | None) -> MissionItem:
    """``item`` as ``autopilot`` returns it on download; unchanged for an unknown autopilot."""
    model = _MODELS.get(autopilot or "")
    return model(item) if model is not None else item


def plain_frame(frame: int) -> int:
    """The frame without its _INT suffix (both mean the same position reference)."""
    return _PLAIN_FRAME.get(frame, frame)
