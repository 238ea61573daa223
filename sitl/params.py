"""The parameter table and its MAVLink encoding.

A parameter is a name, a value and a MAV_PARAM_TYPE. ArduPilot sends integer parameters as the
float value (``C_CAST``); PX4 sends the integer's bytes reinterpreted as a float (``BYTEWISE``).
"""
from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from typing import Iterable

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

REAL32 = mavlink2.MAV_PARAM_TYPE_REAL32
INT32 = mavlink2.MAV_PARAM_TYPE_INT32
INT8 = mavlink2.MAV_PARAM_TYPE_INT8
INT16 = mavlink2.MAV_PARAM_TYPE_INT16
_INT_TYPES = {INT8, INT16, INT32, mavlink2.MAV_PARAM_TYPE_UINT8, mavlink2.MAV_PARAM_TYPE_UINT16,
              mavlink2.MAV_PARAM_TYPE_UINT32}

_INT_RANGE = {INT8: (-128, 127), INT16: (-32768, 32767), INT32: (-2 ** 31, 2 ** 31 - 1),
              mavlink2.MAV_PARAM_TYPE_UINT8: (0, 255), mavlink2.MAV_PARAM_TYPE_UINT16: (0, 65535),
              mavlink2.MAV_PARAM_TYPE_UINT32: (0, 2 ** 31 - 1)}
FLOAT32_MAX = 3.4028234e38


@dataclass(frozen=True)
class ParamSpec:
    name: str
    default: float
    type: int = REAL32
    min: float = -math.inf
    max: float = math.inf


class ParamTable:
    """Ordered parameters; ``index`` is the position in the PARAM_REQUEST_LIST order."""

    def __init__(self, specs: Iterable[ParamSpec], *, bytewise: bool) -> None:
        self._specs = list(specs)
        self._index = {s.name: i for i, s in enumerate(self._specs)}
        self._values = {s.name: float(s.default) for s in self._specs}
        self.bytewise = bytewise
        self.version = 0  # bumps on every change, so consumers can re-read cheaply

    def __len__(self) -> int:
        return len(self._specs)

    def __contains__(self, name: str) -> bool:
        return name in self._index

    def __getitem__(self, name: str) -> float:
        return self._values[name]

    def get(self, name: str, default: float = 0.0) -> float:
        return self._values.get(name, default)

    def names(self) -> list[str]:
        return [s.name for s in self._specs]

    def index_of(self, name: str) -> int:
        return self._index[name]

    def spec(self, name: str) -> ParamSpec:
        return self._specs[self._index[name]]

    def name_at(self, index: int) -> str | None:
        return self._specs[index].name if 0 <= index < len(self._specs) else None

    def set(self, name: str, value: float) -> bool:
        """Set ``name`` (rounded for integer types); False for an unknown name or a non-finite value.
        Like the real autopilots, the documented range is not enforced."""
        if name not in self._index or not math.isfinite(value):
            return False
        spec = self.spec(name)
        if spec.type in _INT_TYPES:
            lo, hi = _INT_RANGE[spec.type]
            value = float(min(max(int(round(value)), lo), hi))
        else:
            value = min(max(value, -FLOAT32_MAX), FLOAT32_MAX)
        self._values[name] = value
        self.version += 1
        return True

    # -- wire encoding -----------------------------------------------------------------------------
    def encode(self, name: str) -> float:
        value = self._values[name]
        if self.bytewise and self.spec(name).type in _INT_TYPES:
            return struct.unpack("<f", struct.pack("<i", int(value)))[0]
        return value

    def decode(self, name: str, wire_value: float, wire_type: int) -> float:
        if self.bytewise and wire_type in _INT_TYPES:
            return float(struct.unpack("<i", struct.pack("<f", wire_value))[0])
        return float(wire_value)

    def param_value_msg(self, name: str) -> mavlink2.MAVLink_param_value_message:
        return mavlink2.MAVLink_param_value_message(
            name.encode("ascii"), self.encode(name), self.spec(name).type,
            len(self._specs), self._index[name])
