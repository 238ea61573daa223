"""The wire-level mission item both the planner side and the link side speak.

Planning code produces these (habc_mission/mission/items.py); link code uploads, downloads and compares
them. Neither side needs the other's internals: they meet here.
INTERFACE (fixed by the lead).
"""
from __future__ import annotations

from dataclasses import dataclass, replace

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

MISSION = mavlink2.MAV_MISSION_TYPE_MISSION
FENCE = mavlink2.MAV_MISSION_TYPE_FENCE
RALLY = mavlink2.MAV_MISSION_TYPE_RALLY


@dataclass(frozen=True)
class MissionItem:
    """One MISSION_ITEM_INT. ``x``/``y`` are latitude/longitude in degE7 for global frames."""

    seq: int
    frame: int
    command: int
    current: int = 0
    autocontinue: int = 1
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0
    x: int = 0
    y: int = 0
    z: float = 0.0
    mission_type: int = MISSION

    def with_seq(self, seq: int) -> "MissionItem":
        return replace(self, seq=seq)
