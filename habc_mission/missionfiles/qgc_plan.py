"""QGroundControl's .plan (JSON): read everything QGroundControl writes and reads, write it back.

    read_plan(path) -> Mission               plan_json_to_mission(document, source) -> Mission
    write_plan(path, mission) -> Path        mission_to_plan_json(mission) -> document
    planned_for_warnings(mission, autopilot) -> [str]   (firmwareType / vehicleType vs the vehicle)

Layout (QGroundControl's MissionController, PlanMasterController; dev guide "Plan File Format"):
``mission.items`` holds the visual items without the home; the home is ``plannedHomePosition``.
On ArduPilot (``firmwareType`` 3) the home goes to the vehicle as item 0 (MAV_FRAME_GLOBAL_INT,
altitude AMSL); on PX4 (12) and generic firmware (0) the first item is seq 0.

- ``SimpleItem``: ``command``, ``frame``, ``autoContinue``, ``doJumpId``, and either 7 ``params``
  (x/y/z as params 5-7) or the older form QGroundControl still reads: 4 ``params`` and a
  ``coordinate`` [lat, lon, alt]. ``null`` is NaN ("unchanged / default") in params 1-4, except
  where the command needs a number (DO_JUMP's target and repeat count, a speed, a loiter time, a
  trigger distance); x/y/z of a command that goes somewhere can never be null.
- ``ComplexItem`` ``survey`` and ``CorridorScan`` carry their generated items in
  ``TransectStyleComplexItem.Items`` (SimpleItem objects), camera triggers included; they are
  uploaded as they are (the survey ``polygon`` / corridor ``polyline`` is checked and drawn only). ``StructureScan`` does not store its items: they are generated from its
  polygon as QGroundControl does (habc_mission.missionfiles.structure_scan).
- DO_JUMP's param1 in a file is the ``doJumpId`` of its target SimpleItem; on the wire it is the
  target's seq. QGroundControl numbers the home 0 and the items from 1, and drops the home (and
  subtracts one from every DO_JUMP target) for firmware without a home item.
- ``geoFence`` version 1: one inclusion ``polygon`` and an optional ``breachReturn`` [lat, lon(, alt)]
  (current QGroundControl ignores version 1 fences; we read them);
  version 2: ``polygons`` (each with ``inclusion``), ``circles`` (``circle.center``,
  ``circle.radius``, ``inclusion``), ``breachReturn`` [lat, lon, alt]. Uploaded as FENCE items:
  polygon vertices (param1 = vertex count), circles (param1 = radius), the return point.
- ``rallyPoints`` version 1 and 2: ``points`` [[lat, lon, alt], ...] (altitude above home).

A Mission read from a file keeps the document (``Mission.source_plan``): written back while its
items, fence, rally and home are still those the document expands to, the document itself is
written, complex items included, in Qt's own JSON layout, so the bytes do not change and
QGroundControl reopens a survey as a survey. Otherwise the items are written as SimpleItems.

The ``.mission`` files QGroundControl wrote before .plan (version 2: the ``mission`` object alone at
the top, no fence, no rally) are read the same way; their field paths have no ``mission.`` prefix.

Every malformed file is one InputError naming the file and the JSON field path.
"""
from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from .. import validate
from ..errors import InputError
from ..link.items import MissionItem
from ..mission.items import Mission, home_item, renumber
from . import structure_scan
from .common import (GLOBAL_FRAMES, first_speed_m_s, frame_to_float, frame_to_int,
                     read_text, waypoint_seqs, xy_from_file, xy_to_file)
from .qtjson import dumps_qt
from .zones import (MIN_POLYGON_VERTICES, RETURN_POINT_NO_ALT_M, circle_item, fence_zones, numbered,
                    polygon_items, rally_item, return_point_item)

GROUND_STATION = "habc-mission"
FIRMWARE_TYPES = {"ardupilot": mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA, "px4": mavlink2.MAV_AUTOPILOT_PX4}
# firmwareType -> (name, the item layout it gets: does the home go to the vehicle as item 0)
_FIRMWARES = {mavlink2.MAV_AUTOPILOT_GENERIC: ("generic", "px4"),
              mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA: ("ArduPilot", "ardupilot"),
              mavlink2.MAV_AUTOPILOT_PX4: ("PX4", "px4")}
VEHICLE_TYPE = mavlink2.MAV_TYPE_QUADROTOR
MULTICOPTER_TYPES = frozenset({mavlink2.MAV_TYPE_QUADROTOR, mavlink2.MAV_TYPE_HEXAROTOR, mavlink2.MAV_TYPE_OCTOROTOR,
                               mavlink2.MAV_TYPE_TRICOPTER, mavlink2.MAV_TYPE_DODECAROTOR,
                               mavlink2.MAV_TYPE_HELICOPTER, mavlink2.MAV_TYPE_COAXIAL})
TRANSECT_TYPES = ("survey", "CorridorScan")  # generated items in TransectStyleComplexItem.Items
COMPLEX_ITEM_TYPES = TRANSECT_TYPES + (structure_scan.COMPLEX_ITEM_TYPE,)
FENCE_VERSIONS = (1, 2)
MISSION_FILE_VERSION = 2  # of the .mission files QGroundControl wrote before .plan
RALLY_VERSIONS = (1, 2)

# Params that carry a number the command cannot do without: null (NaN) is refused there.
_NEEDS_NUMBER = {(mavlink2.MAV_CMD_DO_JUMP, 1): "the target", (mavlink2.MAV_CMD_DO_JUMP, 2): "the repeat count",
                 (mavlink2.MAV_CMD_DO_CHANGE_SPEED, 2): "the speed",
                 (mavlink2.MAV_CMD_NAV_LOITER_TIME, 1): "the loiter time",
                 (mavlink2.MAV_CMD_NAV_LOITER_TURNS, 1): "the number of turns",
                 (mavlink2.MAV_CMD_DO_SET_CAM_TRIGG_DIST, 1): "the trigger distance"}
# QGroundControl's AltitudeMode: 1 relative to home, 2 AMSL, 4 terrain frame.
_ALTITUDE_MODES = {mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT: 1, mavlink2.MAV_FRAME_GLOBAL: 2,
                   mavlink2.MAV_FRAME_GLOBAL_TERRAIN_ALT: 4}


def command_name(command: int) -> str:
    """``MAV_CMD_DO_JUMP`` -> ``DO_JUMP`` (the number if pymavlink does not know it)."""
    entry = mavlink2.enums["MAV_CMD"].get(command)
    return entry.name.removeprefix("MAV_CMD_") if entry is not None else str(command)


class _Constant:
    """A NaN / Infinity literal Python's json would accept: kept so the field check can refuse it."""

    def __init__(self, name: str):
        self.name = name


def _show(value) -> str:
    if isinstance(value, _Constant):
        return value.name
    try:
        return json.dumps(value)[:40]
    except (TypeError, ValueError):
        return type(value).__name__


class Fields:
    """Field checks on one .plan document; every failure names the file and the JSON field path."""

    def __init__(self, source: str):
        self.source = source

    def fail(self, where: str, what: str) -> InputError:
        return InputError(f"{self.source}: {where or 'top level'}: {what}")

    def at(self, where: str) -> str:
        """The full place of a field, for the checks in habc_mission.validate."""
        return f"{self.source}: {where}"

    def get(self, table, key: str, where: str, kind, *, optional: bool = False):
        """``table[key]`` checked to be of ``kind`` (float = any finite number); None if optional and absent."""
        if not isinstance(table, dict):
            raise self.fail(where, f"expected an object, got {_show(table)}")
        name = f"{where}.{key}" if where else key
        if key not in table:
            if optional:
                return None
            raise self.fail(name, "missing")
        value = table[key]
        if kind is float:
            return self.number(value, name)
        ok = (isinstance(value, int) and not isinstance(value, bool)) if kind is int else isinstance(value, kind)
        if not ok:
            raise self.fail(name, f"expected {getattr(kind, '__name__', kind)}, got {_show(value)}")
        return value

    def number(self, value, where: str) -> float:
        x = validate.as_float(value)  # an int beyond the float range is inf, not an OverflowError
        if x is None or not math.isfinite(x):
            raise self.fail(where, f"expected a finite number, got {_show(value)}")
        return x

    def numbers(self, value, where: str, n: int) -> list[float]:
        if not isinstance(value, list) or len(value) != n:
            raise self.fail(where, f"expected a list of {n} numbers, got {_show(value)}")
        return [self.number(v, f"{where}[{i}]") for i, v in enumerate(value)]

    def latlon(self, value, where: str, n: int = 2) -> list[float]:
        """[lat, lon] or [lat, lon, alt]: degrees in range, the altitude in the band every surface shares."""
        out = self.numbers(value, where, n)
        if abs(out[0]) > 90 or abs(out[1]) > 180:
            raise self.fail(where, f"latitude/longitude {out[0]}, {out[1]} out of range")
        if n == 3:
            out[2] = validate.altitude(out[2], self.at(f"{where}[2]"))
        return out

    def array(self, table, key: str, where: str, high: int, *, optional: bool = False) -> list | None:
        """A list field of at most ``high`` entries, refused before any entry is looked at."""
        value = self.get(table, key, where, list, optional=optional)
        return value if value is None else validate.sized(value, self.at(_join(where, key)), high)

    def positive(self, table, key: str, where: str, *, zero_ok: bool = False) -> float:
        value = self.get(table, key, where, float)
        if value < 0 or (value == 0 and not zero_ok):
            raise self.fail(f"{where}.{key}", f"must be {'>= 0' if zero_ok else 'positive'}, got {value:g}")
        return value

    def polygon(self, value, where: str) -> list[tuple[float, float]]:
        if not isinstance(value, list):
            raise self.fail(where, f"expected a list of [lat, lon] vertices, got {_show(value)}")
        if len(value) < MIN_POLYGON_VERTICES:
            raise self.fail(where, f"a polygon needs at least {MIN_POLYGON_VERTICES} vertices, got {len(value)}")
        return [tuple(self.latlon(v, f"{where}[{i}]")) for i, v in enumerate(value)]


# --------------------------------------------------------------------------- reading

def _param(f: Fields, value, where: str, command: int, n: int) -> float:
    """Param ``n`` (1-4): a finite number, or null meaning NaN where the command allows it (a
    command's number it cannot do without, or a param MAVLink gives no NaN meaning, is refused)."""
    if value is None:
        need = _NEEDS_NUMBER.get((command, n))
        if need is not None:
            raise f.fail(where, f"null, but param{n} of {command_name(command)} is {need}")
        return validate.param(None, f.at(where), command, n)
    return validate.param(f.number(value, where), f.at(where), command, n)


def _position(f: Fields, values: list, where: str, first_index: int, command: int, frame: int) -> list[float]:
    """x, y, z of an item: x/y are integers on the wire (never NaN); z may be null unless the
    command goes somewhere."""
    out = []
    for k, value in enumerate(values):
        at = f"{where}[{first_index + k}]"
        if value is None:
            if k < 2 or command in validate.POSITION_COMMANDS:
                raise f.fail(at, f"null {('latitude/x', 'longitude/y', 'altitude/z')[k]} of "
                                 f"{command_name(command)}: a position cannot be missing")
            out.append(math.nan)
        else:
            out.append(f.number(value, at))
    # the ranges every input surface shares (an altitude in the band, x / y that fit the wire)
    out = list(validate.mission_position(command, frame, out, [f.at(f"{where}[{first_index + k}]") for k in range(3)]))
    if frame not in GLOBAL_FRAMES:
        for k in (0, 1):
            if not out[k].is_integer():
                raise f.fail(f"{where}[{first_index + k}]", f"{out[k]:g} in frame {frame}: MISSION_ITEM_INT carries "
                                                            "x/y of a non-global frame as integers (a position "
                                                            "needs a global frame)")
    return out


def simple_item(f: Fields, raw, where: str) -> tuple[MissionItem, int | None]:
    """A SimpleItem (either form) to a MissionItem (seq 0) and its doJumpId (None if absent)."""
    kind = f.get(raw, "type", where, str)
    if kind != "SimpleItem":
        raise f.fail(f"{where}.type", f"expected \"SimpleItem\", got {_show(kind)}")
    command = validate.command(f.get(raw, "command", where, int), f.at(f"{where}.command"))
    frame = frame_to_int(validate.frame(f.get(raw, "frame", where, int), f.at(f"{where}.frame")))
    auto = f.get(raw, "autoContinue", where, bool)
    jump_id = f.get(raw, "doJumpId", where, int, optional=True)
    params = f.get(raw, "params", where, list)
    if "coordinate" in raw:
        if len(params) != 4:
            raise f.fail(f"{where}.params", f"with a coordinate: expected a list of 4 params, got {len(params)}")
        coordinate = f.get(raw, "coordinate", where, list)
        if len(coordinate) != 3:
            raise f.fail(f"{where}.coordinate", f"expected [lat, lon, alt], got {_show(coordinate)}")
        xyz = _position(f, coordinate, f"{where}.coordinate", 0, command, frame)
    else:
        if len(params) != 7:
            raise f.fail(f"{where}.params", f"expected a list of 7 params (or 4 and a coordinate), got {len(params)}")
        xyz = _position(f, params[4:], f"{where}.params", 4, command, frame)
    p = [_param(f, params[i], f"{where}.params[{i}]", command, i + 1) for i in range(4)]
    x, y = xy_from_file(frame, xyz[0], xyz[1])
    item = MissionItem(seq=0, frame=frame, command=command, autocontinue=int(auto), param1=p[0], param2=p[1],
                       param3=p[2], param4=p[3], x=x, y=y, z=xyz[2])
    return item, jump_id


def _transect_items(f: Fields, raw, where: str) -> list[MissionItem]:
    if "TransectStyleComplexItem" not in raw:
        raise f.fail(f"{where}.TransectStyleComplexItem", f"missing: this {raw['complexItemType']} (version "
                     f"{_show(raw.get('version'))}) stores no generated items; open and save it in a current "
                     "QGroundControl")
    inner = f.get(raw, "TransectStyleComplexItem", where, dict)
    where = f"{where}.TransectStyleComplexItem"
    generated = f.get(inner, "Items", where, list)
    if not generated:
        raise f.fail(f"{where}.Items", "empty: no generated mission items (QGroundControl generates them when "
                                       "it opens the file: open and save it there)")
    return [simple_item(f, one, f"{where}.Items[{k}]")[0] for k, one in enumerate(generated)]


# The area each complex item covers (drawn by `show --out`): its key, and whether it is closed.
AREA_KEYS = {"survey": ("polygon", True), "CorridorScan": ("polyline", False), "StructureScan": ("polygon", True)}
_MIN_POLYLINE_VERTICES = 2


def complex_area(f: Fields, raw, where: str) -> list[tuple[float, float]]:
    """The survey polygon, corridor polyline or structure outline of a complex item, checked."""
    key, closed = AREA_KEYS[raw["complexItemType"]]
    at = f"{where}.{key}"
    if closed:
        return f.polygon(f.get(raw, key, where, list), at)
    line = f.get(raw, key, where, list)
    if len(line) < _MIN_POLYLINE_VERTICES:
        raise f.fail(at, f"a corridor needs at least {_MIN_POLYLINE_VERTICES} points, got {len(line)}")
    return [tuple(f.latlon(v, f"{at}[{i}]")) for i, v in enumerate(line)]


def complex_items(f: Fields, raw, where: str) -> list[MissionItem]:
    """The mission items a ComplexItem flies, in order (camera triggers included)."""
    kind = f.get(raw, "complexItemType", where, str)
    if kind in TRANSECT_TYPES:
        complex_area(f, raw, where)
        return _transect_items(f, raw, where)
    if kind == structure_scan.COMPLEX_ITEM_TYPE:
        return structure_scan.structure_scan_items(f, raw, where)
    raise f.fail(f"{where}.complexItemType", f"unknown {kind!r}: expected one of {', '.join(COMPLEX_ITEM_TYPES)}")


def _join(at: str, key: str) -> str:
    return f"{at}.{key}" if at else key


def mission_table(document) -> tuple[dict, str]:
    """The mission object and its field path: ``mission`` of a .plan, or the whole document of a
    .mission file (QGroundControl's format before .plan: no fileType, the mission at the top)."""
    if _is_mission_file(document):
        return document, ""
    return document.get("mission"), "mission"


def _is_mission_file(document) -> bool:
    return isinstance(document, dict) and "fileType" not in document and "items" in document


def _mission_items(f: Fields, raw_items: list, home_offset: int, at: str) -> list[MissionItem]:
    """Every visual item expanded, in order, DO_JUMP targets turned from doJumpId to seq.
    ``home_offset`` is 0 when the home is item 0 on the vehicle, 1 when it is not sent."""
    items, jump_ids, jumps = [], {}, []
    for n, raw in enumerate(raw_items):
        where = _join(at, f"items[{n}]")
        kind = f.get(raw, "type", where, str)
        qgc_seq = len(items) + 1  # QGroundControl numbers the home 0
        if kind == "SimpleItem":
            item, jump_id = simple_item(f, raw, where)
            if jump_id is not None:
                jump_ids.setdefault(jump_id, qgc_seq)
            if item.command == mavlink2.MAV_CMD_DO_JUMP:
                jumps.append((len(items), where))
            items.append(item)
        elif kind == "ComplexItem":
            items.extend(complex_items(f, raw, where))
        else:
            raise f.fail(f"{where}.type", f"expected \"SimpleItem\" or \"ComplexItem\", got {_show(kind)}")
    for index, where in jumps:
        target = items[index].param1
        if not target.is_integer() or int(target) not in jump_ids:
            raise f.fail(f"{where}.params[0]", f"DO_JUMP to doJumpId {target:g}, which no SimpleItem has")
        items[index] = replace(items[index], param1=float(jump_ids[int(target)] - home_offset))
    return items


def _fence_v1(f: Fields, fence: dict) -> list[MissionItem]:
    vertices = f.get(fence, "polygon", "geoFence", list)
    items = polygon_items(f.polygon(vertices, "geoFence.polygon"), inclusion=True) if vertices else []
    back = f.get(fence, "breachReturn", "geoFence", list, optional=True)
    if back is not None:  # version 1 wrote it without an altitude, which ArduPilot does not store
        lat, lon, *alt = f.latlon(back, "geoFence.breachReturn", 3 if len(back) == 3 else 2)
        items.append(return_point_item(lat, lon, alt[0] if alt else RETURN_POINT_NO_ALT_M))
    return items


def _fence_v2(f: Fields, fence: dict) -> list[MissionItem]:
    items = []
    for n, polygon in enumerate(f.array(fence, "polygons", "geoFence", validate.MAX_ITEMS)):
        where = f"geoFence.polygons[{n}]"
        inclusion = f.get(polygon, "inclusion", where, bool)
        items += polygon_items(f.polygon(f.get(polygon, "polygon", where, list), f"{where}.polygon"),
                               inclusion=inclusion)
    for n, circle in enumerate(f.array(fence, "circles", "geoFence", validate.MAX_ITEMS)):
        where = f"geoFence.circles[{n}]"
        inclusion = f.get(circle, "inclusion", where, bool)
        shape = f.get(circle, "circle", where, dict)
        center = f.latlon(f.get(shape, "center", f"{where}.circle", list), f"{where}.circle.center")
        radius = f.positive(shape, "radius", f"{where}.circle")
        validate.length(radius, f.at(f"{where}.circle.radius"), high=validate.MAX_FENCE_RADIUS_M)
        items.append(circle_item(center, radius, inclusion=inclusion))
    back = f.get(fence, "breachReturn", "geoFence", list, optional=True)
    if back is not None:
        items.append(return_point_item(*f.latlon(back, "geoFence.breachReturn", 3)))
    return items


def _section(f: Fields, document: dict, key: str, versions: tuple[int, ...]) -> tuple[dict | None, int]:
    """An optional top-level section and its (checked) version; (None, 0) when absent."""
    section = f.get(document, key, "", dict, optional=True)
    if section is None:
        return None, 0
    version = f.get(section, "version", key, int)
    if version not in versions:
        raise f.fail(f"{key}.version", f"expected one of {versions}, got {version}")
    return section, version


def fence_items(f: Fields, document: dict) -> list[MissionItem]:
    """``geoFence`` (version 1 or 2) as FENCE items: polygons, then circles, then the return point."""
    fence, version = _section(f, document, "geoFence", FENCE_VERSIONS)
    if fence is None:
        return []
    items = _fence_v1(f, fence) if version == 1 else _fence_v2(f, fence)
    if len(items) > validate.MAX_ITEMS:
        raise f.fail("geoFence", f"{len(items)} fence items, at most {validate.MAX_ITEMS} are supported")
    return numbered(items)


def rally_items(f: Fields, document: dict) -> list[MissionItem]:
    """``rallyPoints`` (version 1 or 2, the same layout) as RALLY items."""
    rally, _ = _section(f, document, "rallyPoints", RALLY_VERSIONS)
    if rally is None:
        return []
    points = f.array(rally, "points", "rallyPoints", validate.MAX_ITEMS)
    return numbered(rally_item(*f.latlon(p, f"rallyPoints.points[{n}]", 3)) for n, p in enumerate(points))


def _check_header(f: Fields, document) -> None:
    """fileType and version of a .plan, or the version of a .mission file."""
    if _is_mission_file(document):
        version = f.get(document, "version", "", int)
        if version != MISSION_FILE_VERSION:
            raise f.fail("version", f"a .mission file of version {version}: only version {MISSION_FILE_VERSION} "
                                    "is read; open and save it in QGroundControl")
        return
    if f.get(document, "fileType", "", str) != "Plan":
        raise f.fail("fileType", f"expected \"Plan\", got {_show(document['fileType'])}")
    version = f.get(document, "version", "", int)
    if version != 1:
        raise f.fail("version", f"expected 1, got {version}")
    f.get(document, "mission", "", dict)


def plan_json_to_mission(document, source: str = "<plan>") -> Mission:
    """A parsed .plan (or .mission) document to a Mission (see the module docstring for the layout)."""
    f = Fields(source)
    _check_header(f, document)
    m, at = mission_table(document)
    firmware = f.get(m, "firmwareType", at, int)
    if firmware not in _FIRMWARES:
        known = ", ".join(f"{k} ({name})" for k, (name, _) in _FIRMWARES.items())
        raise f.fail(_join(at, "firmwareType"), f"expected one of {known}, got {firmware}")
    vehicle_type = f.get(m, "vehicleType", at, int, optional=True)
    autopilot = _FIRMWARES[firmware][1]
    speeds = {key: f.get(m, key, at, float, optional=True) for key in ("cruiseSpeed", "hoverSpeed")}
    for key, value in speeds.items():
        if value is not None:
            validate.number(value, f.at(_join(at, key)), 0.0, validate.MAX_SPEED_M_S, what="speed")
    speed = speeds["hoverSpeed" if vehicle_type in MULTICOPTER_TYPES else "cruiseSpeed"]  # as QGroundControl flies
    home = f.latlon(f.get(m, "plannedHomePosition", at, list), _join(at, "plannedHomePosition"), 3)
    home_offset = 0 if autopilot == "ardupilot" else 1
    # the home, when it is sent, is one of the MAX_ITEMS a MAVLink mission holds
    raw_items = f.array(m, "items", at, validate.MAX_ITEMS - (1 - home_offset))
    flown = _mission_items(f, raw_items, home_offset, at)
    if len(flown) + 1 - home_offset > validate.MAX_ITEMS:
        raise f.fail(_join(at, "items"), f"{len(flown) + 1 - home_offset} mission items once the complex items are "
                                         f"expanded, at most {validate.MAX_ITEMS} are supported")
    items = renumber(([home_item(*home)] if autopilot == "ardupilot" else []) + flown)
    out, back = waypoint_seqs(items[1 - home_offset:])
    return Mission(items=items, fence_items=fence_items(f, document), rally_items=rally_items(f, document),
                   autopilot=autopilot, home=(home[0], home[1], home[2]),
                   cruise_speed_m_s=first_speed_m_s(items) if speed is None else speed,
                   waypoint_seqs=out, return_seqs=back, source_plan=document)


def read_plan(path: str | Path) -> Mission:
    """A QGroundControl .plan file as a Mission (``source_plan`` keeps the document)."""
    path = Path(path)
    return plan_json_to_mission(parse_plan_text(read_text(path), str(path)), source=str(path))


def parse_plan_text(text: str, source: str):
    """The JSON document of a .plan text, or one InputError naming ``source`` and the place."""
    try:
        return json.loads(text, parse_constant=_Constant)
    except json.JSONDecodeError as error:
        raise InputError(f"{source}:{error.lineno}: invalid JSON at column {error.colno}: {error.msg}") from None
    except RecursionError:
        raise InputError(f"{source}: JSON nested too deeply to be a mission") from None


def planned_for_warnings(mission: Mission, autopilot: str) -> list[str]:
    """What the file says it was planned for that the vehicle is not: another firmware (the items
    are laid out for the vehicle, but commands and params differ between autopilots) or a vehicle
    type that is not a multicopter."""
    document = mission.source_plan
    if not isinstance(document, dict):
        return []
    m = mission_table(document)[0]
    name = _FIRMWARES[m["firmwareType"]][0]
    warnings = []
    if _FIRMWARES[m["firmwareType"]][1] != autopilot or name == "generic":
        warnings.append(f"the plan was made for {name} firmware (firmwareType {m['firmwareType']}) and the "
                        f"vehicle runs {'ArduPilot' if autopilot == 'ardupilot' else 'PX4'}: the items are laid "
                        "out for the vehicle, check that it supports each command")
    vehicle_type = m.get("vehicleType")
    if vehicle_type is not None and vehicle_type not in MULTICOPTER_TYPES:
        entry = mavlink2.enums["MAV_TYPE"].get(vehicle_type)
        kind = entry.name.removeprefix("MAV_TYPE_") if entry is not None else str(vehicle_type)
        warnings.append(f"the plan was made for vehicleType {vehicle_type} ({kind}), not a multicopter")
    return warnings


# --------------------------------------------------------------------------- writing

def _item_key(item: MissionItem) -> tuple:
    """An item's fields with NaN made comparable (NaN != NaN would make every copy differ)."""
    return tuple("nan" if isinstance(v, float) and math.isnan(v) else v for v in vars(item).values())


def _same_items(a, b) -> bool:
    return len(a) == len(b) and all(_item_key(x) == _item_key(y) for x, y in zip(a, b))


def source_is_unchanged(mission: Mission) -> bool:
    """Whether ``mission`` still holds exactly what its source document expands to."""
    if not isinstance(mission.source_plan, dict):
        return False
    try:
        again = plan_json_to_mission(mission.source_plan)
    except InputError:
        return False
    return (again.autopilot == mission.autopilot and tuple(again.home) == tuple(mission.home)
            and _same_items(again.items, mission.items) and _same_items(again.fence_items, mission.fence_items)
            and _same_items(again.rally_items, mission.rally_items))


def _json_number(value: float):
    value = float(value)
    return None if math.isnan(value) else value


def simple_item_json(item: MissionItem, jump_id: int, home_offset: int) -> dict:
    """One MISSION item as a SimpleItem of ``mission.items`` (DO_JUMP's target from seq to doJumpId)."""
    frame = frame_to_float(item.frame)
    lat, lon = xy_to_file(item)
    p1 = item.param1 + home_offset if item.command == mavlink2.MAV_CMD_DO_JUMP else item.param1
    data = {"autoContinue": bool(item.autocontinue), "command": item.command, "doJumpId": jump_id,
            "frame": frame, "params": [_json_number(v) for v in (p1, item.param2, item.param3, item.param4,
                                                                   lat, lon, item.z)],
            "type": "SimpleItem"}
    if item.command in validate.POSITION_COMMANDS and frame in _ALTITUDE_MODES:
        data.update({"AMSLAltAboveTerrain": None, "Altitude": float(item.z), "AltitudeMode": _ALTITUDE_MODES[frame]})
    return data


def fence_json(items) -> dict:
    """FENCE items as a version 2 ``geoFence`` section."""
    polygons, circles, back = [], [], None
    for zone in fence_zones(items):
        if zone.kind == "polygon":
            polygons.append({"inclusion": zone.inclusion, "polygon": [list(v) for v in zone.vertices_deg],
                             "version": 1})
        elif zone.kind == "circle":
            circles.append({"circle": {"center": list(zone.center_deg), "radius": zone.radius_m},
                            "inclusion": zone.inclusion, "version": 1})
        else:
            back = [zone.center_deg[0], zone.center_deg[1], zone.alt_m]
    fence = {"circles": circles, "polygons": polygons, "version": 2}
    if back is not None:
        fence["breachReturn"] = back
    return fence


def mission_to_plan_json(mission: Mission) -> dict:
    """The QGroundControl .plan document of ``mission``: its source document if unchanged."""
    if source_is_unchanged(mission):
        return mission.source_plan
    items = list(mission.items)
    home_offset = 1 if mission.autopilot != "ardupilot" else 0
    if not home_offset and items:
        items = items[1:]  # the home goes to plannedHomePosition
    return {
        "fileType": "Plan",
        "geoFence": fence_json(mission.fence_items),
        "groundStation": GROUND_STATION,
        "mission": {
            "cruiseSpeed": float(mission.cruise_speed_m_s),
            "firmwareType": FIRMWARE_TYPES[mission.autopilot],
            "globalPlanAltitudeMode": 1,
            "hoverSpeed": float(mission.cruise_speed_m_s),
            "items": [simple_item_json(it, n, home_offset) for n, it in enumerate(items, start=1)],
            "plannedHomePosition": [float(mission.home[0]), float(mission.home[1]), float(mission.home[2])],
            "vehicleType": VEHICLE_TYPE,
            "version": 2,
        },
        "rallyPoints": {"points": [[it.x / 1e7, it.y / 1e7, float(it.z)] for it in mission.rally_items],
                        "version": 2},
        "version": 1,
    }


def write_plan(path: str | Path, mission: Mission) -> Path:
    """Write ``mission`` (MISSION, FENCE and RALLY items) as a QGroundControl .plan file."""
    path = Path(path)
    path.write_text(dumps_qt(mission_to_plan_json(mission)), encoding="utf-8")
    return path


def complex_areas(mission: Mission) -> list[tuple[str, list[tuple[float, float]], bool]]:
    """(complexItemType, [(lat, lon), ...], closed) of each complex item of a Mission read from a
    .plan and unchanged since: what a survey covers, a corridor follows, a structure scan circles."""
    if not source_is_unchanged(mission):
        return []
    f = Fields("<plan>")
    return [(raw["complexItemType"], complex_area(f, raw, f"items[{n}]"), AREA_KEYS[raw["complexItemType"]][1])
            for n, raw in enumerate(mission_table(mission.source_plan)[0]["items"]) if raw["type"] == "ComplexItem"]


def item_sources(mission: Mission) -> list[str]:
    """Where each MISSION item of a Mission read from a .plan comes from: ``home``,
    ``items[3]`` (a SimpleItem) or ``items[4] survey`` (one of a complex item's); [] otherwise."""
    if not source_is_unchanged(mission):
        return []
    f = Fields("<plan>")
    sources = ["home"] if mission.autopilot == "ardupilot" else []
    for n, raw in enumerate(mission_table(mission.source_plan)[0]["items"]):
        if raw["type"] == "SimpleItem":
            sources.append(f"items[{n}]")
        else:
            count = len(complex_items(f, raw, f"items[{n}]"))
            sources += [f"items[{n}] {raw['complexItemType']}"] * count
    return sources
