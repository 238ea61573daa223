"""The vehicle's stored plans: one item list per mission type (MISSION, FENCE, RALLY).

Only complete, validated lists ever land here (``replace`` is all or nothing), as the mission
protocol requires: "A new mission should be fully uploaded and accepted before the old mission is
replaced/removed" (https://mavlink.io/en/services/mission.html#uploading_mission).
Thread-safe: the emulator thread writes, tests and modes read from anywhere.
"""
from __future__ import annotations

import math
import threading
from typing import Iterable, Mapping

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

# The item record and the mission types are the link's too (mavwire); the emulator's modules
# import them from here.
from mavwire.items import FENCE, MISSION, RALLY, MissionItem
from sitl import fence as fence_module

MISSION_TYPES = (MISSION, FENCE, RALLY)

# ArduPilot SITL reports 724 mission items; fence and rally are sized so that a 700-item plan fits.
DEFAULT_CAPACITY = {MISSION: 724, FENCE: 1000, RALLY: 1000}

# Frames a stored item may use: global (float and _INT variants, terrain) and MISSION (no position).
# Local and body frames are refused by both ArduPilot and PX4 in missions.
GLOBAL_FRAMES = frozenset({
    mavlink2.MAV_FRAME_GLOBAL, mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT,
    mavlink2.MAV_FRAME_GLOBAL_INT, mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
    mavlink2.MAV_FRAME_GLOBAL_TERRAIN_ALT, mavlink2.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT,
})
SUPPORTED_FRAMES = GLOBAL_FRAMES | {mavlink2.MAV_FRAME_MISSION}

_C = mavlink2
# Commands that carry a position in x / y / z (checked for range when the frame is global).
POSITIONAL_COMMANDS = frozenset({
    _C.MAV_CMD_NAV_WAYPOINT, _C.MAV_CMD_NAV_LOITER_UNLIM, _C.MAV_CMD_NAV_LOITER_TURNS,
    _C.MAV_CMD_NAV_LOITER_TIME, _C.MAV_CMD_NAV_LAND, _C.MAV_CMD_NAV_TAKEOFF,
    _C.MAV_CMD_NAV_LOITER_TO_ALT, _C.MAV_CMD_NAV_SPLINE_WAYPOINT, _C.MAV_CMD_NAV_PAYLOAD_PLACE,
    _C.MAV_CMD_DO_SET_ROI_LOCATION, _C.MAV_CMD_DO_SET_HOME, _C.MAV_CMD_DO_LAND_START,
    _C.MAV_CMD_DO_REPOSITION, _C.MAV_CMD_NAV_RALLY_POINT,
}) | fence_module.FENCE_COMMANDS

# Fence vertices and circles and rally points are positions: MAV_FRAME_MISSION is refused for them.
# (MISSION items are checked per autopilot in sitl/storage.py: ArduPilot takes a NAV_WAYPOINT in
# MAV_FRAME_MISSION as an absolute altitude, recorded on 4.5.7 SITL; PX4 refuses it.)
GEOFENCE_COMMANDS = frozenset({_C.MAV_CMD_NAV_RALLY_POINT}) | fence_module.FENCE_COMMANDS

MISSION_COMMANDS = frozenset({
    _C.MAV_CMD_NAV_WAYPOINT, _C.MAV_CMD_NAV_LOITER_UNLIM, _C.MAV_CMD_NAV_LOITER_TURNS,
    _C.MAV_CMD_NAV_LOITER_TIME, _C.MAV_CMD_NAV_RETURN_TO_LAUNCH, _C.MAV_CMD_NAV_LAND,
    _C.MAV_CMD_NAV_TAKEOFF, _C.MAV_CMD_NAV_LOITER_TO_ALT, _C.MAV_CMD_NAV_SPLINE_WAYPOINT,
    _C.MAV_CMD_NAV_DELAY, _C.MAV_CMD_NAV_PAYLOAD_PLACE,
    _C.MAV_CMD_CONDITION_DELAY, _C.MAV_CMD_CONDITION_DISTANCE, _C.MAV_CMD_CONDITION_YAW,
    _C.MAV_CMD_DO_JUMP, _C.MAV_CMD_DO_CHANGE_SPEED, _C.MAV_CMD_DO_SET_HOME,
    _C.MAV_CMD_DO_SET_RELAY, _C.MAV_CMD_DO_REPEAT_RELAY, _C.MAV_CMD_DO_SET_SERVO,
    _C.MAV_CMD_DO_REPEAT_SERVO, _C.MAV_CMD_DO_LAND_START, _C.MAV_CMD_DO_SET_ROI_LOCATION,
    _C.MAV_CMD_DO_SET_ROI_NONE, _C.MAV_CMD_DO_SET_ROI, _C.MAV_CMD_DO_DIGICAM_CONTROL,
    _C.MAV_CMD_DO_SET_ROI_WPNEXT_OFFSET,  # PX4 flies it; QGroundControl's structure scan sends it
    _C.MAV_CMD_DO_MOUNT_CONTROL, _C.MAV_CMD_DO_SET_CAM_TRIGG_DIST, _C.MAV_CMD_DO_GRIPPER,
    _C.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW, _C.MAV_CMD_DO_FENCE_ENABLE,
    _C.MAV_CMD_IMAGE_START_CAPTURE, _C.MAV_CMD_IMAGE_STOP_CAPTURE,
    _C.MAV_CMD_VIDEO_START_CAPTURE, _C.MAV_CMD_VIDEO_STOP_CAPTURE,
})
SUPPORTED_COMMANDS = {
    MISSION: MISSION_COMMANDS,
    FENCE: fence_module.FENCE_COMMANDS,
    RALLY: frozenset({_C.MAV_CMD_NAV_RALLY_POINT}),
}


class StoreError(ValueError):
    """A list the store refused; ``result`` is the MAV_MISSION_RESULT to answer with."""

    def __init__(self, result: int, reason: str, seq: int | None = None) -> None:
        super().__init__(reason)
        self.result = result
        self.seq = seq


def validate_item(item: MissionItem) -> tuple[int, str]:
    """(MAV_MISSION_RESULT, reason) for one item on its own; (MAV_MISSION_ACCEPTED, "") if fine."""
    if item.mission_type not in MISSION_TYPES:
        return _C.MAV_MISSION_UNSUPPORTED, f"mission type {item.mission_type} is not supported"
    if item.command not in SUPPORTED_COMMANDS[item.mission_type]:
        return _C.MAV_MISSION_UNSUPPORTED, (
            f"command {item.command} is not supported in mission type {item.mission_type}")
    if item.frame not in SUPPORTED_FRAMES:
        return _C.MAV_MISSION_UNSUPPORTED_FRAME, f"frame {item.frame} is not supported"
    if item.frame == _C.MAV_FRAME_MISSION and item.command in GEOFENCE_COMMANDS:
        return _C.MAV_MISSION_UNSUPPORTED_FRAME, f"command {item.command} needs a global frame, not MAV_FRAME_MISSION"
    for index, value in enumerate((item.param1, item.param2, item.param3, item.param4), start=1):
        # NaN is a legal "no change / default" in params 1..4 (e.g. yaw), infinity never is.
        if math.isinf(value):
            return getattr(_C, f"MAV_MISSION_INVALID_PARAM{index}"), f"param{index} is infinite"
    if item.command in POSITIONAL_COMMANDS and item.frame in GLOBAL_FRAMES:
        if not -900_000_000 <= item.x <= 900_000_000:
            return _C.MAV_MISSION_INVALID_PARAM5_X, f"latitude {item.x / 1e7} deg out of range"
        if not -1_800_000_000 <= item.y <= 1_800_000_000:
            return _C.MAV_MISSION_INVALID_PARAM6_Y, f"longitude {item.y / 1e7} deg out of range"
        if not math.isfinite(item.z):
            return _C.MAV_MISSION_INVALID_PARAM7, "altitude is not a finite number"
    if item.command == _C.MAV_CMD_DO_JUMP and not (math.isfinite(item.param1) and item.param1 >= 0):
        return _C.MAV_MISSION_INVALID_PARAM1, f"DO_JUMP target {item.param1} is not a sequence number"
    if item.command == _C.MAV_CMD_NAV_LOITER_TIME and not (math.isfinite(item.param1) and item.param1 >= 0):
        return _C.MAV_MISSION_INVALID_PARAM1, f"loiter time {item.param1} s is not a duration"
    if item.command == _C.MAV_CMD_DO_CHANGE_SPEED and not math.isfinite(item.param2):
        return _C.MAV_MISSION_INVALID_PARAM2, "speed is not a finite number"
    return _C.MAV_MISSION_ACCEPTED, ""


def validate_list(mission_type: int, items: Iterable[MissionItem], capacity: int) -> tuple[MissionItem, ...]:
    """The items as a tuple when they form a complete valid list; StoreError otherwise."""
    items = tuple(items)
    if mission_type not in MISSION_TYPES:
        raise StoreError(_C.MAV_MISSION_UNSUPPORTED, f"mission type {mission_type} is not supported")
    if len(items) > capacity:
        raise StoreError(_C.MAV_MISSION_NO_SPACE, f"{len(items)} items, only {capacity} supported")
    for expected_seq, item in enumerate(items):
        if item.seq != expected_seq:
            raise StoreError(_C.MAV_MISSION_INVALID_SEQUENCE,
                             f"item {expected_seq} has seq {item.seq}", expected_seq)
        if item.mission_type != mission_type:
            raise StoreError(_C.MAV_MISSION_INVALID,
                             f"item {item.seq} has mission type {item.mission_type}, list is {mission_type}",
                             item.seq)
        result, reason = validate_item(item)
        if result != _C.MAV_MISSION_ACCEPTED:
            raise StoreError(result, f"item {item.seq}: {reason}", item.seq)
        if item.command == _C.MAV_CMD_DO_JUMP and int(item.param1) >= len(items):
            raise StoreError(_C.MAV_MISSION_INVALID_PARAM1,
                             f"item {item.seq}: DO_JUMP to {int(item.param1)} beyond the list", item.seq)
    if mission_type == FENCE:
        try:
            fence_module.Fence.from_items(items)
        except fence_module.FenceError as error:
            raise StoreError(error.result, str(error), error.seq) from None
    return items


class MissionStore:
    """Per-type item lists with capacity limits, the current MISSION item and a change counter."""

    def __init__(self, capacity: Mapping[int, int] | None = None) -> None:
        self._capacity = dict(DEFAULT_CAPACITY)
        self._capacity.update(capacity or {})
        self._lists: dict[int, tuple[MissionItem, ...]] = {t: () for t in MISSION_TYPES}
        self._current_seq = 0
        self._current_requests = 0
        self._version = 0
        self._type_versions = {t: 0 for t in MISSION_TYPES}
        self._lock = threading.Lock()

    def capacity(self, mission_type: int) -> int:
        return self._capacity.get(mission_type, 0)

    def items(self, mission_type: int = MISSION) -> tuple[MissionItem, ...]:
        return self._lists.get(mission_type, ())

    def count(self, mission_type: int = MISSION) -> int:
        return len(self.items(mission_type))

    def replace(self, mission_type: int, items: Iterable[MissionItem], *, current_seq: int = 0) -> None:
        """Swap in a complete list (all or nothing); StoreError (with its result) if it is invalid."""
        checked = validate_list(mission_type, items, self.capacity(mission_type))
        with self._lock:
            self._lists[mission_type] = checked
            self._type_versions[mission_type] += 1
            if mission_type == MISSION:
                self._current_seq = current_seq if 0 <= current_seq < max(len(checked), 1) else 0
                self._version += 1

    def clear(self, mission_type: int) -> None:
        if mission_type not in MISSION_TYPES:
            raise StoreError(_C.MAV_MISSION_UNSUPPORTED, f"mission type {mission_type} is not supported")
        self.replace(mission_type, ())

    @property
    def current_seq(self) -> int:
        return self._current_seq

    def set_current(self, seq: int, *, requested: bool = False) -> None:
        """Make ``seq`` the current MISSION item; StoreError(INVALID_SEQUENCE) if it does not exist.
        ``requested``: a ground station asked (MISSION_SET_CURRENT, DO_SET_MISSION_CURRENT), which
        ``current_requests`` counts: on ArduPilot a request for the item being flown restarts it."""
        with self._lock:
            if not 0 <= seq < len(self._lists[MISSION]):
                raise StoreError(_C.MAV_MISSION_INVALID_SEQUENCE,
                                 f"no mission item {seq} (mission has {len(self._lists[MISSION])})", seq)
            self._current_seq = seq
            self._current_requests += requested

    @property
    def current_requests(self) -> int:
        """Bumps on every ground-station request for the current item, even for the same seq."""
        return self._current_requests

    @property
    def version(self) -> int:
        """Bumps on every replace/clear of the MISSION list (AUTO restarts from it)."""
        return self._version

    def type_version(self, mission_type: int) -> int:
        """Bumps on every replace/clear of that type (e.g. rebuild the fence on a FENCE change)."""
        return self._type_versions.get(mission_type, 0)

    def fence(self, *, alt_max_m: float | None = None) -> fence_module.Fence:
        """The stored FENCE list as a Fence (always valid: replace() checked it)."""
        return fence_module.Fence.from_items(self.items(FENCE), alt_max_m=alt_max_m)
