"""Mission files a ground station opens: QGroundControl's .plan (JSON), QGC WPL 110 (.waypoints),
Mission Planner's fence (.fen, .poly) and rally (.rally) files, KML / KMZ polygons.

    write_plan(path, mission)          read_plan(path) -> Mission
    write_waypoints(path, mission)     read_waypoints(path) -> Mission
    read_mission_file(path) -> Mission (any format below, by content or extension)
    write_mission_files(out_dir, mission) -> (plan_path, waypoints_path)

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

Every malformed file is one InputError naming the file and the line or field.
"""
from __future__ import annotations

import math
from pathlib import Path

from .errors import InputError
from .link.items import MissionItem
from .mission import Mission, for_autopilot
from .missionfiles.common import (GLOBAL_FRAMES, first_speed_m_s, frame_to_float, frame_to_int, read_text,
                                  waypoint_seqs, xy_from_file, xy_to_file)
from .missionfiles.kml import read_kml
from .missionfiles.mp_fence import read_fen, read_poly, read_rally
from .missionfiles.qgc_plan import (FIRMWARE_TYPES, GROUND_STATION, VEHICLE_TYPE, mission_to_plan_json,
                                    plan_json_to_mission, read_plan, write_plan)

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
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def read_waypoint_items(path: str | Path) -> list[MissionItem]:
    """The items of a QGC WPL 110 file, as they are (frames mapped to their _INT variants)."""
    path = Path(path)
    text = _read_text(path)
    lines = text.splitlines()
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
        names = ("seq", "current", "frame", "command")
        try:
            seq, current, frame, command = (int(fields[i]) for i in range(4))
        except ValueError:
            bad = next(n for n, f in zip(names, fields) if not _is_int(f))
            raise InputError(f"{path}:{number}: field {bad} must be an integer, got {fields[names.index(bad)]!r}") from None
        values = []
        for i, name in zip(range(4, 11), ("param1", "param2", "param3", "param4", "lat/x", "lon/y", "alt/z")):
            try:
                values.append(float(fields[i]))
            except ValueError:
                raise InputError(f"{path}:{number}: field {name} must be a number, got {fields[i]!r}") from None
        if not _is_int(fields[11]):
            raise InputError(f"{path}:{number}: field autocontinue must be an integer, got {fields[11]!r}")
        if seq != len(items):
            raise InputError(f"{path}:{number}: seq {seq} out of order (expected {len(items)})")
        frame = frame_to_int(frame)
        if frame in _GLOBAL_FRAMES and not (math.isfinite(values[4]) and math.isfinite(values[5])
                                            and abs(values[4]) <= 90 and abs(values[5]) <= 180):
            raise InputError(f"{path}:{number}: latitude/longitude {values[4]}, {values[5]} out of range")
        x, y = _xy_from_file(frame, values[4], values[5])
        items.append(MissionItem(seq=seq, frame=frame, command=command, current=current,
                                 autocontinue=int(fields[11]), param1=values[0], param2=values[1],
                                 param3=values[2], param4=values[3], x=x, y=y, z=values[6]))
    if not items:
        raise InputError(f"{path}: no mission items after the header")
    return items


def read_waypoints(path: str | Path) -> Mission:
    """A QGC WPL 110 file as a Mission in the ArduPilot layout (line 0 is the home)."""
    items = read_waypoint_items(path)
    home = items[0]
    out, back = _waypoint_seqs(items[1:])
    return Mission(items=items, autopilot="ardupilot", home=(home.x / 1e7, home.y / 1e7, home.z),
                   cruise_speed_m_s=_first_speed(items), waypoint_seqs=out, return_seqs=back)


def _is_int(text: str) -> bool:
    try:
        int(text)
    except ValueError:
        return False
    return True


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
    try:
        with open(path, "rb") as handle:
            head = handle.read(64).lstrip()
    except OSError as error:
        raise InputError(f"{path}: cannot read: {error.strerror or error}") from None
    if head.startswith(b"QGC WPL"):
        return read_waypoints(path)
    if head.startswith(b"{"):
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
