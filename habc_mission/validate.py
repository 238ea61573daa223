"""The front door: checks every number, count, option and path that enters habc-mission.

One validation layer for every input surface (scenario TOML, QGroundControl .plan, QGC WPL 110
.waypoints, CLI options, MAVProxy module commands, Python API arguments). Each check is a small
pure function that returns the checked value or raises one InputError line naming where the value
came from and the range it must lie in::

    mission.plan: mission.items[3].params[4]: latitude must be a finite number in -90..90, got null

Code behind the door assumes valid data. The limits below are the one place each is stated.

Why these limits:
- ``MAX_MAP_EXTENT_M``: the planner works on a flat local frame (x east, y north) tangent to the
  earth at the origin; 20 km across keeps every point within 10 km of it, where the tangent plane
  is 8 m above the ellipsoid, and keeps shapely's buffers and the planners' grids in a range where
  double precision resolves millimetres (near 1e308 ``buffer`` overflows and a path 1e-6 m from an
  obstacle passes as clear). Every coordinate and length in a scenario lies within it.
- ``MAX_OBSTACLES``, ``MAX_POLYGON_VERTICES``: planning time grows faster than linearly with the
  obstacles' vertices (the exact planner's bitangent scan is quadratic in their corners). 5,000
  obstacles is the largest map of the scaling benchmark (README Results, "Scale":
  ``python tools/bench_planner.py --scale 10,100,1000,5000``); above it the input is refused
  (exit 2) instead of a wait of unmeasured length. Before the spatial indexes of planning/exact.py
  the limit was 50 (the exact planner took 8.6 s at 50 obstacles, 51 s at 100).
- ``MAX_ITEMS``, ``MAX_COMMAND``: MISSION_COUNT.count and MISSION_ITEM_INT.command are uint16.
- Altitudes: from below the Dead Sea shore (-430 m) with room, to 10 km (no multicopter flies higher).
"""
from __future__ import annotations

import argparse
import json
import math
import os
import tempfile
from pathlib import Path

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from mavwire.endpoints import is_host

from .errors import InputError

MAX_MAP_EXTENT_M = 20_000.0  # bounds width and height; every scenario coordinate within +-this
MIN_SIZE_M = 1e-3  # smallest radius or semi-axis: a millimetre
MAX_OBSTACLES = 5_000
MAX_POLYGON_VERTICES = 100  # per polygon (a circle or an ellipse is a 64-gon)
MAX_CASES = 1_000
MIN_ALTITUDE_M = -1_000.0  # any altitude, AMSL or relative
MAX_ALTITUDE_M = 10_000.0
MAX_SPEED_M_S = 100.0
MAX_K = 1e6  # obstacle penalty factor of Eq. (2)
MAX_ANGLE_DEG = 3_600.0
MAX_SCALE = 1_000.0  # --scale; the scaled map must also stay within MAX_MAP_EXTENT_M
MAX_TIMEOUT_S = 86_400.0  # any timeout option: a day
MAX_SPEEDUP = 1_000.0  # the bundled emulator's simulated seconds per wall second
MAX_WAYPOINTS = 64  # intermediate waypoints of the planners' decision vector (--waypoints)
MAX_ITEMS = 65_535  # MISSION_COUNT.count is a uint16
MAX_COMMAND = 65_535  # MISSION_ITEM_INT.command is a uint16
MAX_FLOAT32 = 3.4028234663852886e38  # MISSION_ITEM_INT params are float32
INT32 = (-2 ** 31, 2 ** 31 - 1)  # MISSION_ITEM_INT x, y
MAX_FENCE_RADIUS_M = 100_000.0

FRAMES = frozenset(k for k, e in mavlink2.enums["MAV_FRAME"].items() if not e.name.endswith("ENUM_END"))
GLOBAL_FRAMES = frozenset({mavlink2.MAV_FRAME_GLOBAL, mavlink2.MAV_FRAME_GLOBAL_INT,
                           mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT, mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                           mavlink2.MAV_FRAME_GLOBAL_TERRAIN_ALT, mavlink2.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT})
# Commands whose x, y, z are a position (MAVLink's hasLocation): NAV_WAYPOINT, NAV_TAKEOFF,
# NAV_LAND, LOITER_*, fence vertices, rally points, ... A missing (NaN) position is never valid.
POSITION_COMMANDS = frozenset(k for k, e in mavlink2.enums["MAV_CMD"].items() if getattr(e, "has_location", False))


# --------------------------------------------------------------------------- values

def show(value) -> str:
    """A value as the user wrote it, short: null for None, nan, inf, a string in quotes."""
    if value is None:
        return "null"
    if isinstance(value, float):
        return repr(value) if math.isfinite(value) else str(value)
    try:
        text = json.dumps(value, ensure_ascii=False)
    except (TypeError, ValueError):
        text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


def _range(low: float, high: float, low_open: bool) -> str:
    if low_open:
        return f"> {low:g} and <= {high:g}"
    return f"in {low:g}..{high:g}"


def _fail(where: str, what: str, problem: str) -> InputError:
    subject = f"{what} " if what else ""
    return InputError(f"{where}: {subject}{problem}" if where else f"{subject}{problem}")


def is_number(value) -> bool:
    """A real number (int or float, numpy's scalars too), not a bool."""
    if isinstance(value, bool):
        return False
    return isinstance(value, (int, float)) or _numpy_scalar_kind(value) in ("i", "u", "f")


def _numpy_scalar_kind(value) -> str:
    """numpy's dtype kind of a 0-d value ("i", "u", "f", "b", ...), "" for anything else."""
    if getattr(value, "ndim", None) != 0:
        return ""
    return getattr(getattr(value, "dtype", None), "kind", "")


def number(value, where: str, low: float, high: float, *, what: str = "", low_open: bool = False) -> float:
    """``value`` as a finite float in [low, high] (or (low, high] with ``low_open``)."""
    x = as_float(value)
    if not _within(x, low, high, low_open):
        raise _fail(where, what, f"must be a finite number {_range(low, high, low_open)}, got {show(value)}")
    return x


def _within(x: float | None, low: float, high: float, low_open: bool) -> bool:
    return x is not None and math.isfinite(x) and (low < x if low_open else low <= x) and x <= high


def as_float(value) -> float | None:
    """A real number as a float (inf for an int beyond the float range), None for anything else."""
    if not is_number(value):
        return None
    try:
        return float(value)
    except OverflowError:  # an int beyond the float range
        return math.inf


def integer(value, where: str, low: int, high: int, *, what: str = "") -> int:
    """``value`` as an int in [low, high] (a bool or a float is not an integer)."""
    whole = isinstance(value, int) or _numpy_scalar_kind(value) in ("i", "u")
    if isinstance(value, bool) or not whole or not low <= value <= high:
        raise _fail(where, what, f"must be an integer in {low}..{high}, got {show(value)}")
    return int(value)


def latitude(value, where: str) -> float:
    return number(value, where, -90.0, 90.0, what="latitude")


def longitude(value, where: str) -> float:
    return number(value, where, -180.0, 180.0, what="longitude")


def altitude(value, where: str, *, what: str = "altitude") -> float:
    return number(value, where, MIN_ALTITUDE_M, MAX_ALTITUDE_M, what=what)


def length(value, where: str, *, low: float = MIN_SIZE_M, high: float = MAX_MAP_EXTENT_M) -> float:
    """A positive length in metres (a radius, a semi-axis, an acceptance radius)."""
    return number(value, where, low, high)


def sized(values, where: str, high: int, *, what: str = "items") -> list:
    """A list of at most ``high`` entries (refused before any entry is looked at)."""
    if not isinstance(values, list):
        raise _fail(where, "", f"expected an array, got {show(values)}")
    if len(values) > high:
        raise _fail(where, "", f"{len(values)} {what}, at most {high} are supported")
    return values


def map_extent(bounds_min, bounds_max, where: str, *, error: type[InputError] = InputError) -> None:
    """The flyable rectangle: min below max, at most MAX_MAP_EXTENT_M across in x and y (``error``:
    the InputError subclass to raise, ScenarioError for a scenario)."""
    if not (bounds_min[0] < bounds_max[0] and bounds_min[1] < bounds_max[1]):
        raise error(f"{where}: min {list(bounds_min)} must be below max {list(bounds_max)} in x and y")
    width, height = bounds_max[0] - bounds_min[0], bounds_max[1] - bounds_min[1]
    if max(width, height) > MAX_MAP_EXTENT_M:
        raise error(f"{where}: the map is {width:g} x {height:g} m, larger than the local-frame limit "
                    f"of {MAX_MAP_EXTENT_M / 1000:g} km across")


# --------------------------------------------------------------------------- options

def finite_float(low: float, high: float, *, low_open: bool = False):
    """An argparse ``type``: a finite float in [low, high] (``low_open``: above low). NaN and inf are
    refused (a check such as ``<= 0`` alone lets NaN through)."""
    def parse(text: str) -> float:
        try:
            value = float(text)
        except (TypeError, ValueError):  # TypeError: argparse hands "--margin=--" over as []
            value = None
        if not _within(value, low, high, low_open):
            raise argparse.ArgumentTypeError(f"must be a finite number {_range(low, high, low_open)}, got {text!r}")
        return value
    parse.__name__ = "finite number"
    return parse


SCALE = finite_float(0.0, MAX_SCALE, low_open=True)  # --scale K: the map K times larger (frames.scale_scenario)


def lat_lon(text: str) -> tuple[float, float]:
    """An argparse ``type``: "LAT,LON" in degrees (latitude first, as ground stations show it)."""
    parts = str(text).split(",")
    try:
        lat, lon = (float(p) for p in parts)
    except ValueError:  # not two numbers
        raise argparse.ArgumentTypeError(f"expected LAT,LON in degrees, got {text!r}") from None
    if not (_within(lat, -90.0, 90.0, False) and _within(lon, -180.0, 180.0, False)):
        raise argparse.ArgumentTypeError(f"latitude must be in -90..90 and longitude in -180..180, got {text!r}")
    return lat, lon


def lon_lat_box(text: str) -> tuple[float, float, float, float]:
    """An argparse ``type``: "MIN_LON,MIN_LAT,MAX_LON,MAX_LAT" in degrees (GeoJSON's bbox order)."""
    try:
        values = tuple(float(p) for p in str(text).split(","))
    except ValueError:
        values = ()
    if len(values) != 4 or not all(math.isfinite(v) for v in values):
        raise argparse.ArgumentTypeError(f"expected MIN_LON,MIN_LAT,MAX_LON,MAX_LAT in degrees, got {text!r}")
    west, south, east, north = values
    if not (-180 <= west < east <= 180 and -90 <= south < north <= 90):
        raise argparse.ArgumentTypeError(f"expected min below max, longitudes in -180..180 and latitudes "
                                         f"in -90..90, got {text!r}")
    return values


class OneValueParser(argparse.ArgumentParser):
    """argparse that refuses "--margin=--": argparse drops the "--" and hands the option [] without
    calling its type, so the value would bypass every checker."""

    def _get_values(self, action, arg_strings):
        value = super()._get_values(action, arg_strings)
        if action.nargs is None and action.option_strings and isinstance(value, list):
            self.error(f"argument {'/'.join(action.option_strings)}: expected one value, not '--'")
        return value


def host(text: str, where: str) -> str:
    """A network host: an IPv4 or IPv6 address that can exist (in brackets too), or a host name
    (RFC 1123) whose last label is not all digits (mavwire.is_host, which the emulator shares)."""
    candidate = text[1:-1] if text.startswith("[") and text.endswith("]") else text
    if not is_host(candidate):
        raise _fail(where, "", f"host {text!r} is neither an IP address nor a host name")
    return text


def is_file(path) -> bool:
    """Whether ``path`` names a file; False for a name no file can have (a NUL byte, too long)."""
    try:
        return Path(path).is_file()
    except (OSError, ValueError):
        return False


def writable_file(path: str | os.PathLike, option: str) -> Path:
    """``path`` can be written: its directory exists and takes a file now (a probe is written and
    removed, so a full device is found before the flight rather than after it)."""
    target = Path(path)
    if target.is_dir():
        raise InputError(f"{option} {path}: is a directory")
    parent = target.parent
    if not parent.is_dir():
        raise InputError(f"{option} {path}: directory {parent} does not exist")
    _probe(parent, f"{option} {path}")
    return target


def writable_dir(path: str | os.PathLike, option: str) -> Path:
    """``path`` is (or is created as) a directory that takes files now."""
    target = Path(path)
    try:
        target.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise InputError(f"{option} {path}: cannot create the directory: {error.strerror or error}") from None
    _probe(target, f"{option} {path}")
    return target


def _probe(directory: Path, where: str) -> None:
    try:
        with tempfile.TemporaryFile(dir=directory) as handle:
            handle.write(b"\0" * 4096)
            handle.flush()
            os.fsync(handle.fileno())
    except OSError as error:
        raise InputError(f"{where}: cannot write there: {error.strerror or error}") from None


# --------------------------------------------------------------------------- mission items

def nan_allowed(command: int, param: int) -> bool:
    """MAVLink lets param 1-4 of ``command`` be NaN ("use the current / default value") where its
    definition says so (NAV_WAYPOINT's yaw, param 4), and where the param has no meaning (empty,
    reserved, or a command this dialect does not define)."""
    entry = mavlink2.enums["MAV_CMD"].get(command)
    if entry is None:
        return True
    text = entry.param.get(param, "").strip().lower()
    return not text or "nan" in text or text.startswith(("empty", "reserved"))


def param(value, where: str, command: int, n: int) -> float:
    """Param ``n`` (1-4) of a mission item: a float32 number, or NaN (null) where MAVLink allows it."""
    if value is None or (isinstance(value, float) and math.isnan(value)):
        if nan_allowed(command, n):
            return math.nan
        raise _fail(where, f"param{n} of command {command}",
                    f"must be a finite number (MAVLink gives it no NaN meaning), got {show(value)}")
    return number(value, where, -MAX_FLOAT32, MAX_FLOAT32, what=f"param{n}")


def mission_position(command: int, frame: int, values, wheres) -> tuple[float, float, float]:
    """x, y, z (params 5-7) of an item as numbers. A position command needs a finite position (lat
    and lon in range in a global frame, altitude in the band); elsewhere a missing x or y is 0 (the
    int32 fields cannot carry NaN) and a missing z stays NaN."""
    x_raw, y_raw, z_raw = values
    if command in POSITION_COMMANDS:
        if frame in GLOBAL_FRAMES:
            x, y = latitude(x_raw, wheres[0]), longitude(y_raw, wheres[1])
        else:
            x = number(x_raw, wheres[0], -MAX_MAP_EXTENT_M, MAX_MAP_EXTENT_M, what="x")
            y = number(y_raw, wheres[1], -MAX_MAP_EXTENT_M, MAX_MAP_EXTENT_M, what="y")
        return x, y, altitude(z_raw, wheres[2])
    # what fits the int32 x, y once converted (degE7 in a global frame, as they are elsewhere)
    reach = INT32[1] / 1e7 if frame in GLOBAL_FRAMES else float(INT32[1])
    x = 0.0 if _missing(x_raw) else number(x_raw, wheres[0], -reach, reach, what="x")
    y = 0.0 if _missing(y_raw) else number(y_raw, wheres[1], -reach, reach, what="y")
    z = math.nan if _missing(z_raw) else number(z_raw, wheres[2], -MAX_FLOAT32, MAX_FLOAT32, what="z")
    return x, y, z


def _missing(value) -> bool:
    return value is None or (isinstance(value, float) and math.isnan(value))


def command(value, where: str, *, what: str = "command") -> int:
    """A MAV_CMD number: MISSION_ITEM_INT.command is a uint16."""
    return integer(value, where, 0, MAX_COMMAND, what=what)


def frame(value, where: str, *, what: str = "frame") -> int:
    """A MAV_FRAME number (0..21)."""
    if isinstance(value, bool) or not isinstance(value, int) or value not in FRAMES:
        raise _fail(where, what, f"must be a MAV_FRAME number in 0..{max(FRAMES)}, got {show(value)}")
    return value


def mission_item(item, where: str):
    """A MissionItem about to go on the wire: every field fits its MAVLink type and means something
    (the uploader's door, for items that did not come from a file: the Python API)."""
    command(item.command, where)
    frame(item.frame, where)
    integer(item.current, where, 0, 1, what="current")
    integer(item.autocontinue, where, 0, 1, what="autocontinue")
    integer(item.mission_type, where, 0, 255, what="mission_type")
    for n in (1, 2, 3, 4):
        param(_wire_number(getattr(item, f"param{n}"), where, f"param{n}"), where, item.command, n)
    x = integer(item.x, where, *INT32, what="x")
    y = integer(item.y, where, *INT32, what="y")
    z = _wire_number(item.z, where, "z")
    if item.command in POSITION_COMMANDS:
        if item.frame in GLOBAL_FRAMES:
            latitude(x / 1e7, where)
            longitude(y / 1e7, where)
        altitude(z, where)
    elif not math.isnan(z):
        number(z, where, -MAX_FLOAT32, MAX_FLOAT32, what="z")
    return item


def _wire_number(value, where: str, what: str):
    """A float field of an item: a number (NaN included); None is a file's null, not a wire value."""
    if not is_number(value):
        raise _fail(where, what, f"must be a number, got {show(value)}")
    return value


def mission_items(items, what: str = "mission") -> list:
    """Items checked by ``mission_item``, at most MAX_ITEMS of them (refused before any is sent)."""
    items = list(items)
    if len(items) > MAX_ITEMS:
        raise InputError(f"{what}: {len(items)} items, a MAVLink mission holds at most {MAX_ITEMS}")
    for i, item in enumerate(items):
        mission_item(item, f"{what} item {i}")
    return items
