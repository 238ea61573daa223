"""Mission files a ground station opens: QGroundControl's .plan (JSON) and QGC WPL 110 (.waypoints).

    write_plan(path, mission)          read_plan(path) -> Mission
    write_waypoints(path, mission)     read_waypoints(path) -> Mission
    read_mission_file(path) -> Mission (either format, by content)
    write_mission_files(out_dir, mission) -> (plan_path, waypoints_path)
    plan_text_to_mission(text, source), waypoint_items_from_text(text, source)   (no file; the fuzzer's)

Both formats store lat/lon as float degrees and frames without the _INT suffix (QGroundControl,
MAVProxy and Mission Planner write MAV_FRAME_GLOBAL_RELATIVE_ALT = 3); on reading, the global frames
map back to their _INT variants (3 -> 6, 0 -> 5, 10 -> 11) and lat/lon to integer degE7, so a
Mission written and read back equals the original item by item (degE7 survive the float round
trip exactly).

.plan: ``mission.items`` holds SimpleItems without the home; on ArduPilot (firmwareType 3) the home
is ``plannedHomePosition`` and comes back as item 0 (MAV_FRAME_GLOBAL_INT, altitude AMSL), on PX4
(firmwareType 12) the first item is seq 0. ``geoFence`` holds the polygons (inclusion flag) then the
circles; ``rallyPoints`` the rally points. Reference: QGroundControl's dev guide, "Plan File
Format" (docs.qgroundcontrol.com, qgc-dev-guide/file_formats/plan.html).

.waypoints: ``QGC WPL 110`` then one line per item, tab-separated: seq, current, frame, command,
param1-4, lat, lon, alt, autocontinue (mavlink.io/en/file_formats). As MAVProxy's ``wp save``
and QGroundControl's export, line 0 is the home (ArduPilot layout): a PX4 mission gets one from
``mission.home`` on writing and reading gives the ArduPilot layout (``mission.for_autopilot``
converts). Fence and rally items are not part of this format.

Every malformed file is one InputError naming the file and the line or field; every number is
checked by habc_mission.validate (a position command needs a finite position, NaN params only where
MAVLink gives NaN a meaning), so nothing a file says can become a default on the vehicle.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from . import validate
from .errors import InputError
from .link.items import FENCE, RALLY, MissionItem
from .mission import Mission, for_autopilot, home_item, renumber

WPL_HEADER = "QGC WPL 110"
MAX_FILE_BYTES = 64 * 1024 * 1024  # 65535 items of an indented .plan take about 25 MB
GROUND_STATION = "habc-mission"
FIRMWARE_TYPES = {"ardupilot": mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA, "px4": mavlink2.MAV_AUTOPILOT_PX4}
VEHICLE_TYPE = mavlink2.MAV_TYPE_QUADROTOR

_TO_FLOAT_FRAME = {mavlink2.MAV_FRAME_GLOBAL_INT: mavlink2.MAV_FRAME_GLOBAL,
                   mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT: mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                   mavlink2.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT: mavlink2.MAV_FRAME_GLOBAL_TERRAIN_ALT}
_TO_INT_FRAME = {v: k for k, v in _TO_FLOAT_FRAME.items()}
_GLOBAL_FRAMES = set(_TO_FLOAT_FRAME) | set(_TO_INT_FRAME)
# QGroundControl's AltitudeMode: 1 relative to home, 2 AMSL, 4 terrain frame.
_ALTITUDE_MODES = {mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT: 1, mavlink2.MAV_FRAME_GLOBAL: 2,
                   mavlink2.MAV_FRAME_GLOBAL_TERRAIN_ALT: 4}
_POSITION_COMMANDS = {mavlink2.MAV_CMD_NAV_WAYPOINT, mavlink2.MAV_CMD_NAV_LOITER_UNLIM,
                      mavlink2.MAV_CMD_NAV_LOITER_TURNS, mavlink2.MAV_CMD_NAV_LOITER_TIME,
                      mavlink2.MAV_CMD_NAV_LAND, mavlink2.MAV_CMD_NAV_TAKEOFF,
                      mavlink2.MAV_CMD_NAV_SPLINE_WAYPOINT, mavlink2.MAV_CMD_NAV_LOITER_TO_ALT}
_POLYGON_COMMANDS = {mavlink2.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION: True,
                     mavlink2.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION: False}
_CIRCLE_COMMANDS = {mavlink2.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION: True,
                    mavlink2.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION: False}


def frame_to_float(frame: int) -> int:
    """MAV_FRAME_*_INT to the frame files store (6 -> 3, 5 -> 0, 11 -> 10); others unchanged."""
    return _TO_FLOAT_FRAME.get(frame, frame)


def frame_to_int(frame: int) -> int:
    """The inverse of frame_to_float (3 -> 6, 0 -> 5, 10 -> 11); others unchanged."""
    return _TO_INT_FRAME.get(frame, frame)


def _xy_to_file(item: MissionItem) -> tuple[float, float]:
    if item.frame in _GLOBAL_FRAMES:
        return item.x / 1e7, item.y / 1e7
    return float(item.x), float(item.y)


def _xy_from_file(frame: int, a: float, b: float) -> tuple[int, int]:
    if frame in _GLOBAL_FRAMES:
        return int(round(a * 1e7)), int(round(b * 1e7))
    return int(round(a)), int(round(b))


def _number(value: float) -> str:
    return repr(float(value))


# --------------------------------------------------------------------------- QGC WPL 110

def write_waypoints(path: str | Path, mission: Mission) -> Path:
    """Write ``mission``'s MISSION items as QGC WPL 110 (home at line 0, see the module docstring)."""
    path = Path(path)
    path.write_text(mission_to_waypoints_text(mission), encoding="utf-8")
    return path


def mission_to_waypoints_text(mission: Mission) -> str:
    """The QGC WPL 110 text of ``mission``'s MISSION items."""
    items = for_autopilot(mission, "ardupilot").items
    lines = [WPL_HEADER]
    for it in items:
        lat, lon = _xy_to_file(it)
        x = f"{lat:.7f}" if it.frame in _GLOBAL_FRAMES else _number(lat)
        y = f"{lon:.7f}" if it.frame in _GLOBAL_FRAMES else _number(lon)
        fields = [str(it.seq), str(it.current), str(frame_to_float(it.frame)), str(it.command),
                  _number(it.param1), _number(it.param2), _number(it.param3), _number(it.param4),
                  x, y, _number(it.z), str(it.autocontinue)]
        lines.append("\t".join(fields))
    return "\n".join(lines) + "\n"


def _read_text(path: Path) -> str:
    """A mission file's text, or an InputError naming the file."""
    try:
        if path.stat().st_size > MAX_FILE_BYTES:
            raise InputError(f"{path}: larger than {MAX_FILE_BYTES // 2 ** 20} MiB: not a mission file")
        return path.read_text(encoding="utf-8")
    except OSError as error:
        raise InputError(f"{path}: cannot read: {error.strerror or error}") from None
    except UnicodeDecodeError:
        raise InputError(f"{path}: not a text file") from None
    except ValueError:  # a NUL byte in the name
        raise InputError(f"{str(path)!r}: not a file name") from None


def read_waypoint_items(path: str | Path) -> list[MissionItem]:
    """The items of a QGC WPL 110 file, as they are (frames mapped to their _INT variants)."""
    path = Path(path)
    return waypoint_items_from_text(_read_text(path), str(path))


def waypoint_items_from_text(text: str, path: str = "<waypoints>") -> list[MissionItem]:
    """read_waypoint_items of the file's text (``path`` names it in errors)."""
    lines = text.splitlines()
    if len(lines) > validate.MAX_ITEMS + 1 and sum(1 for line in lines if line.strip()) > validate.MAX_ITEMS + 1:
        raise InputError(f"{path}: more than {validate.MAX_ITEMS} items (a MAVLink mission's limit)")
    if not lines or lines[0].strip() != WPL_HEADER:
        first = lines[0].strip()[:40] if lines else ""
        raise InputError(f"{path}:1: expected the header {WPL_HEADER!r}, got {first!r}")
    items = []
    for number, line in enumerate(lines[1:], start=2):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        fields = line.split()
        if len(fields) != 12:
            raise InputError(f"{path}:{number}: expected 12 tab-separated fields, got {len(fields)}")
        where = f"{path}:{number}: field"
        seq, current, frame, command, autocontinue = (
            _wpl_int(fields[i], f"{where} {name}") for i, name in ((0, "seq"), (1, "current"), (2, "frame"),
                                                                  (3, "command"), (11, "autocontinue")))
        if seq != len(items):
            raise InputError(f"{path}:{number}: seq {seq} out of order (expected {len(items)})")
        if len(items) == validate.MAX_ITEMS:
            raise InputError(f"{path}:{number}: more than {validate.MAX_ITEMS} items (a MAVLink mission's limit)")
        names = ("param1", "param2", "param3", "param4", "lat/x", "lon/y", "alt/z")
        values = [_wpl_float(fields[i], f"{where} {name}") for i, name in zip(range(4, 11), names)]
        line_at = f"{path}:{number}"
        items.append(_file_item(seq=seq, current=validate.integer(current, line_at, 0, 1, what="field current"),
                                frame=validate.frame(frame, line_at, what="field frame"),
                                command=validate.command(command, line_at, what="field command"),
                                autocontinue=validate.integer(autocontinue, line_at, 0, 1, what="field autocontinue"),
                                values=values, wheres=[f"{where} {name}" for name in names]))
    if not items:
        raise InputError(f"{path}: no mission items after the header")
    return items


def read_waypoints(path: str | Path) -> Mission:
    """A QGC WPL 110 file as a Mission in the ArduPilot layout (line 0 is the home)."""
    return waypoint_items_to_mission(read_waypoint_items(path))


def waypoint_items_to_mission(items: list[MissionItem]) -> Mission:
    """The items of a WPL 110 file as a Mission in the ArduPilot layout (item 0 is the home)."""
    home = items[0]
    out, back = _waypoint_seqs(items[1:])
    return Mission(items=items, autopilot="ardupilot", home=(home.x / 1e7, home.y / 1e7, home.z),
                   cruise_speed_m_s=_first_speed(items), waypoint_seqs=out, return_seqs=back)


def _waypoint_seqs(items) -> tuple[tuple[int, ...], tuple[int, ...]]:
    """(outbound, return) NAV_WAYPOINT seqs. A mission made with ``--end rtl`` flies its path back
    to the takeoff point before NAV_RETURN_TO_LAUNCH: its second half of waypoints is the first half
    reversed (without the goal) plus the takeoff point; anything else is all outbound."""
    seqs = [it.seq for it in items if it.command == mavlink2.MAV_CMD_NAV_WAYPOINT]
    where = {it.seq: (it.x, it.y) for it in items}
    takeoff = next(((it.x, it.y) for it in items if it.command == mavlink2.MAV_CMD_NAV_TAKEOFF), None)
    half = len(seqs) // 2
    if (items and items[-1].command == mavlink2.MAV_CMD_NAV_RETURN_TO_LAUNCH and half and len(seqs) == 2 * half
            and takeoff is not None):
        out, back = seqs[:half], seqs[half:]
        if [where[q] for q in back] == [where[q] for q in out[:-1]][::-1] + [takeoff]:
            return tuple(out), tuple(back)
    return tuple(seqs), ()


def _wpl_int(text: str, where: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise InputError(f"{where} must be an integer, got {text[:40]!r}") from None


def _wpl_float(text: str, where: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise InputError(f"{where} must be a number, got {text[:40]!r}") from None


def _file_item(*, command: int, frame: int, values, wheres, seq: int = 0, current: int = 0,
               autocontinue: int = 1) -> MissionItem:
    """One mission item from the seven numbers a file gives (``wheres`` names each as the file does):
    params 1-4 NaN only where MAVLink allows it, a position command with a finite position."""
    frame = frame_to_int(frame)
    params = [validate.param(v, wheres[i], command, i + 1) for i, v in enumerate(values[:4])]
    x, y, z = validate.mission_position(command, frame, values[4:], wheres[4:])
    x_int, y_int = _xy_from_file(frame, x, y)
    return MissionItem(seq=seq, frame=frame, command=command, current=current, autocontinue=autocontinue,
                       param1=params[0], param2=params[1], param3=params[2], param4=params[3],
                       x=x_int, y=y_int, z=z)


def _first_speed(items) -> float:
    for it in items:
        if it.command == mavlink2.MAV_CMD_DO_CHANGE_SPEED and it.param2 > 0:
            return float(it.param2)
    return 0.0


# --------------------------------------------------------------------------- QGroundControl .plan

def _json_number(value: float):
    value = float(value)
    return None if math.isnan(value) else value


def _simple_item(item: MissionItem, jump_id: int) -> dict:
    frame = frame_to_float(item.frame)
    lat, lon = _xy_to_file(item)
    data = {"autoContinue": bool(item.autocontinue), "command": item.command, "doJumpId": jump_id,
            "frame": frame, "params": [_json_number(v) for v in (item.param1, item.param2, item.param3,
                                                                   item.param4, lat, lon, item.z)],
            "type": "SimpleItem"}
    if item.command in _POSITION_COMMANDS and frame in _ALTITUDE_MODES:
        data.update({"AMSLAltAboveTerrain": None, "Altitude": float(item.z),
                     "AltitudeMode": _ALTITUDE_MODES[frame]})
    return data


def _fence_json(items) -> dict:
    polygons, circles = [], []
    items = list(items)
    i = 0
    while i < len(items):
        it = items[i]
        if it.command in _POLYGON_COMMANDS:
            count = max(int(round(it.param1)), 1)
            run = items[i:i + count]
            polygons.append({"inclusion": _POLYGON_COMMANDS[it.command],
                             "polygon": [[r.x / 1e7, r.y / 1e7] for r in run], "version": 1})
            i += count
        elif it.command in _CIRCLE_COMMANDS:
            circles.append({"circle": {"center": [it.x / 1e7, it.y / 1e7], "radius": float(it.param1)},
                            "inclusion": _CIRCLE_COMMANDS[it.command], "version": 1})
            i += 1
        else:
            i += 1  # a return point: .plan keeps it as breachReturn only on some firmwares; dropped
    return {"circles": circles, "polygons": polygons, "version": 2}


def mission_to_plan_json(mission: Mission) -> dict:
    """The QGroundControl .plan document of ``mission``."""
    items = list(mission.items)
    if mission.autopilot == "ardupilot" and items:
        items = items[1:]  # the home goes to plannedHomePosition
    return {
        "fileType": "Plan",
        "geoFence": _fence_json(mission.fence_items),
        "groundStation": GROUND_STATION,
        "mission": {
            "cruiseSpeed": float(mission.cruise_speed_m_s),
            "firmwareType": FIRMWARE_TYPES[mission.autopilot],
            "globalPlanAltitudeMode": 1,
            "hoverSpeed": float(mission.cruise_speed_m_s),
            "items": [_simple_item(it, n) for n, it in enumerate(items, start=1)],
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
    path.write_text(json.dumps(mission_to_plan_json(mission), indent=4) + "\n", encoding="utf-8")
    return path


class _PlanReader:
    """Field checks for one .plan document; every failure names the file and the JSON field."""

    def __init__(self, source: str):
        self.source = source

    def fail(self, where: str, what: str) -> InputError:
        return InputError(f"{self.source}: {where}: {what}")

    def get(self, table, key: str, where: str, kind, *, optional=False, default=None):
        if not isinstance(table, dict):
            raise self.fail(where or "top level", "expected an object")
        name = f"{where}.{key}" if where else key
        if key not in table:
            if optional:
                return default
            raise self.fail(name, "missing")
        value = table[key]
        if kind is float:
            ok = isinstance(value, (int, float)) and not isinstance(value, bool)
        elif kind is int:
            ok = isinstance(value, int) and not isinstance(value, bool)
        else:
            ok = isinstance(value, kind)
        if not ok:
            raise self.fail(name, f"expected {getattr(kind, '__name__', kind)}, got {json.dumps(value)[:40]}")
        return value

    def at(self, where: str) -> str:
        """The full place of a field, for the checks in habc_mission.validate."""
        return f"{self.source}: {where}"

    def numbers(self, value, where: str, n: int) -> list:
        """A JSON list of ``n`` entries, unchecked (the caller checks each for what it means)."""
        if not isinstance(value, list) or len(value) != n:
            raise self.fail(where, f"expected a list of {n} numbers, got {validate.show(value)}")
        return value

    def latlon(self, value, where: str, n: int = 2) -> list[float]:
        """[lat, lon] or [lat, lon, alt]: degrees in range, the altitude in the sane band."""
        raw = self.numbers(value, where, n)
        out = [validate.latitude(raw[0], self.at(f"{where}[0]")), validate.longitude(raw[1], self.at(f"{where}[1]"))]
        if n == 3:
            out.append(validate.altitude(raw[2], self.at(f"{where}[2]")))
        return out

    def array(self, table, key: str, where: str, high: int, *, optional: bool = False) -> list:
        """A list field of at most ``high`` entries."""
        value = self.get(table, key, where, list, optional=optional, default=[])
        return validate.sized(value, self.at(f"{where}.{key}"), high)


def plan_json_to_mission(document, source: str = "<plan>") -> Mission:
    """A parsed .plan document to a Mission (see the module docstring for the layout)."""
    r = _PlanReader(source)
    if r.get(document, "fileType", "", str) != "Plan":
        raise r.fail("fileType", f"expected \"Plan\", got {json.dumps(document['fileType'])}")
    version = r.get(document, "version", "", int)
    if version != 1:
        raise r.fail("version", f"expected 1, got {version}")
    m = r.get(document, "mission", "", dict)
    firmware = r.get(m, "firmwareType", "mission", int)
    autopilot = "ardupilot" if firmware == FIRMWARE_TYPES["ardupilot"] else "px4"
    speed = validate.number(r.get(m, "cruiseSpeed", "mission", float, optional=True, default=0.0),
                            r.at("mission.cruiseSpeed"), 0.0, validate.MAX_SPEED_M_S, what="cruise speed")
    home = r.latlon(r.get(m, "plannedHomePosition", "mission", list), "mission.plannedHomePosition", 3)
    raw_items = r.array(m, "items", "mission", validate.MAX_ITEMS - (autopilot == "ardupilot"))
    items = [home_item(*home)] if autopilot == "ardupilot" else []
    for n, raw in enumerate(raw_items):
        where = f"mission.items[{n}]"
        kind = r.get(raw, "type", where, str)
        if kind != "SimpleItem":
            raise r.fail(f"{where}.type", f"only SimpleItem is supported, got {validate.show(kind)}")
        command = validate.command(r.get(raw, "command", where, int), r.at(f"{where}.command"))
        frame = validate.frame(r.get(raw, "frame", where, int), r.at(f"{where}.frame"))
        params = r.numbers(r.get(raw, "params", where, list), f"{where}.params", 7)
        auto = r.get(raw, "autoContinue", where, bool, optional=True, default=True)
        items.append(_file_item(command=command, frame=frame, values=params, autocontinue=int(auto),
                                wheres=[r.at(f"{where}.params[{i}]") for i in range(7)]))
    items = renumber(items)

    fence_items: list[MissionItem] = []
    fence = r.get(document, "geoFence", "", dict, optional=True, default={})
    for n, polygon in enumerate(r.array(fence, "polygons", "geoFence", validate.MAX_ITEMS, optional=True)):
        where = f"geoFence.polygons[{n}]"
        inclusion = r.get(polygon, "inclusion", where, bool, optional=True, default=True)
        vertices = r.array(polygon, "polygon", where, validate.MAX_ITEMS - len(fence_items))
        if len(vertices) < 3:
            raise r.fail(f"{where}.polygon", f"needs at least 3 vertices, got {len(vertices)}")
        command = (mavlink2.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION if inclusion
                   else mavlink2.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION)
        for i, vertex in enumerate(vertices):
            lat, lon = r.latlon(vertex, f"{where}.polygon[{i}]")
            fence_items.append(MissionItem(seq=0, frame=mavlink2.MAV_FRAME_GLOBAL, command=command,
                                           param1=float(len(vertices)), x=int(round(lat * 1e7)),
                                           y=int(round(lon * 1e7)), mission_type=FENCE))
    for n, circle in enumerate(r.array(fence, "circles", "geoFence", validate.MAX_ITEMS, optional=True)):
        where = f"geoFence.circles[{n}]"
        inclusion = r.get(circle, "inclusion", where, bool, optional=True, default=True)
        shape = r.get(circle, "circle", where, dict)
        lat, lon = r.latlon(r.get(shape, "center", f"{where}.circle", list), f"{where}.circle.center")
        radius = validate.length(r.get(shape, "radius", f"{where}.circle", float), r.at(f"{where}.circle.radius"),
                                 high=validate.MAX_FENCE_RADIUS_M)
        command = (mavlink2.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION if inclusion
                   else mavlink2.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION)
        fence_items.append(MissionItem(seq=0, frame=mavlink2.MAV_FRAME_GLOBAL, command=command, param1=radius,
                                       x=int(round(lat * 1e7)), y=int(round(lon * 1e7)), mission_type=FENCE))
    if len(fence_items) > validate.MAX_ITEMS:
        raise r.fail("geoFence", f"{len(fence_items)} fence items, at most {validate.MAX_ITEMS} are supported")
    fence_items = [it.with_seq(s) for s, it in enumerate(fence_items)]

    rally = r.get(document, "rallyPoints", "", dict, optional=True, default={})
    rally_items = []
    for n, point in enumerate(r.array(rally, "points", "rallyPoints", validate.MAX_ITEMS, optional=True)):
        lat, lon, alt = r.latlon(point, f"rallyPoints.points[{n}]", 3)
        rally_items.append(MissionItem(seq=n, frame=mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                                       command=mavlink2.MAV_CMD_NAV_RALLY_POINT, x=int(round(lat * 1e7)),
                                       y=int(round(lon * 1e7)), z=alt, mission_type=RALLY))
    out, back = _waypoint_seqs(items[1 if autopilot == "ardupilot" else 0:])
    return Mission(items=items, fence_items=fence_items, rally_items=rally_items, autopilot=autopilot,
                   home=(home[0], home[1], home[2]), cruise_speed_m_s=speed, waypoint_seqs=out,
                   return_seqs=back)


def read_plan(path: str | Path) -> Mission:
    """A QGroundControl .plan file as a Mission."""
    path = Path(path)
    return plan_text_to_mission(_read_text(path), str(path))


def plan_text_to_mission(text: str, source: str = "<plan>") -> Mission:
    """read_plan of the file's text (``source`` names it in errors)."""
    try:
        document = json.loads(text)
    except json.JSONDecodeError as error:
        raise InputError(f"{source}:{error.lineno}: invalid JSON at column {error.colno}: {error.msg}") from None
    except RecursionError:
        raise InputError(f"{source}: JSON nested too deeply to be a mission") from None
    return plan_json_to_mission(document, source=source)


# --------------------------------------------------------------------------- either

def read_mission_file(path: str | Path) -> Mission:
    """A saved mission, .plan (JSON) or QGC WPL 110, told apart by the content."""
    path = Path(path)
    try:
        with open(path, "rb") as handle:
            head = handle.read(64).lstrip()
    except OSError as error:
        raise InputError(f"{path}: cannot read: {error.strerror or error}") from None
    except ValueError:  # a NUL byte in the name
        raise InputError(f"{str(path)!r}: not a file name") from None
    if head.startswith(b"QGC WPL"):
        return read_waypoints(path)
    if head.startswith(b"{"):
        return read_plan(path)
    raise InputError(f"{path}:1: neither a QGroundControl .plan (JSON) nor a '{WPL_HEADER}' file")


def write_mission_files(out_dir: str | Path, mission: Mission) -> tuple[Path, Path]:
    """Write ``mission.plan`` and ``mission.waypoints`` into ``out_dir`` (created if needed)."""
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise InputError(f"{out}: cannot create the output directory: {error.strerror or error}") from None
    return write_plan(out / "mission.plan", mission), write_waypoints(out / "mission.waypoints", mission)
