"""Mission files a ground station opens: QGroundControl's .plan (JSON), QGC WPL 110 (.waypoints),
Mission Planner's fence (.fen, .poly) and rally (.rally) files, KML / KMZ polygons.

    write_plan(path, mission)          read_plan(path) -> Mission
    write_waypoints(path, mission)     read_waypoints(path) -> Mission
    read_mission_file(path) -> Mission (any format below, by content or extension)
    write_mission_files(out_dir, mission) -> (plan_path, waypoints_path)
    plan_text_to_mission(text, source), waypoint_items_from_text(text, source)   (no file; the fuzzer's)

Both formats store lat/lon as float degrees and frames without the _INT suffix (QGroundControl,
MAVProxy and Mission Planner write MAV_FRAME_GLOBAL_RELATIVE_ALT = 3); on reading, the global frames
map back to their _INT variants (3 -> 6, 0 -> 5, 10 -> 11) and lat/lon to integer degE7, so a
Mission written and read back equals the original item by item (degE7 survive the float round
trip exactly).

.plan (and QGroundControl's older .mission): habc_mission.missionfiles.qgc_plan (SimpleItems in
both forms, survey, corridor and structure scans, fences and rally points of both versions);
Mission Planner's fence and rally files: missionfiles.mp_fence; KML / KMZ polygons:
missionfiles.kml. ``read_mission_file`` picks the reader.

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

import math
from pathlib import Path

from . import validate
from .errors import InputError
from .link.items import MissionItem
from .mission.items import Mission, for_autopilot
from .missionfiles.common import (GLOBAL_FRAMES, first_speed_m_s, frame_to_float, frame_to_int, read_text,
                                  waypoint_seqs, xy_from_file, xy_to_file)
from .missionfiles.kml import read_kml
from .missionfiles.mp_fence import read_fen, read_poly, read_rally
from .missionfiles.qgc_plan import (FIRMWARE_TYPES, GROUND_STATION, VEHICLE_TYPE, mission_to_plan_json,
                                    parse_plan_text, plan_json_to_mission, read_plan, write_plan)

__all__ = ["FIRMWARE_TYPES", "GROUND_STATION", "VEHICLE_TYPE", "WPL_HEADER", "frame_to_float", "frame_to_int",
           "mission_to_plan_json", "plan_json_to_mission", "read_mission_file", "read_plan", "read_waypoint_items",
           "read_waypoints", "write_mission_files", "write_plan", "write_waypoints"]

WPL_HEADER = "QGC WPL 110"

# The WPL reader below still uses its historical private names for the shared helpers.
_GLOBAL_FRAMES = GLOBAL_FRAMES
_xy_to_file, _xy_from_file, _read_text = xy_to_file, xy_from_file, read_text
_waypoint_seqs, _first_speed = waypoint_seqs, first_speed_m_s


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


def plan_text_to_mission(text: str, source: str = "<plan>") -> Mission:
    """read_plan of a .plan file's text (``source`` names it in errors): the fuzzer's entry."""
    return plan_json_to_mission(parse_plan_text(text, source), source=source)


# --------------------------------------------------------------------------- either

# Formats whose content does not say what they are: told apart by the file's extension.
ZONE_READERS = {".fen": read_fen, ".poly": read_poly, ".rally": read_rally, ".kml": read_kml, ".kmz": read_kml}


def read_mission_file(path: str | Path) -> Mission:
    """A saved mission: .plan (JSON) or QGC WPL 110 by content; .fen, .poly, .rally, .kml, .kmz by
    extension (their Missions hold only fence or rally items)."""
    path = Path(path)
    reader = ZONE_READERS.get(path.suffix.lower())
    if reader is not None:
        return reader(path)
    head = read_text(path).lstrip()  # read_text: the one place that maps read errors to lines
    if head.startswith("QGC WPL"):
        return read_waypoints(path)
    if head.startswith("{"):
        return read_plan(path)
    raise InputError(f"{path}:1: neither a QGroundControl .plan (JSON) nor a '{WPL_HEADER}' file "
                     f"(by extension: {', '.join(ZONE_READERS)})")


def write_mission_files(out_dir: str | Path, mission: Mission) -> tuple[Path, Path]:
    """Write ``mission.plan`` and ``mission.waypoints`` into ``out_dir`` (created if needed)."""
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise InputError(f"{out}: cannot create the output directory: {error.strerror or error}") from None
    return write_plan(out / "mission.plan", mission), write_waypoints(out / "mission.waypoints", mission)
