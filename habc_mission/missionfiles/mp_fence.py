"""Mission Planner's (and MAVProxy's) fence and rally files: plain text, one point a line.

    read_poly(path) -> Mission    ``.poly``: a polygon, "lat lon" a line (Mission Planner closes it
                                  by repeating the first vertex); an inclusion fence
    read_fen(path) -> Mission     ``.fen``: the old FENCE_POINT list: the breach return point, then
                                  the polygon, closed by repeating its first vertex; an inclusion fence
    read_rally(path) -> Mission   ``.rally``: "RALLY lat lon alt break_alt land_dir flags" a line

Lines starting with ``#`` and blank lines are skipped; fields are separated by spaces or tabs. The
Missions hold only FENCE or RALLY items (no MISSION items: uploading one leaves the vehicle's
mission alone). A rally point's break altitude, landing direction and flags belong to the old
RALLY_POINT message; the mission protocol's MAV_CMD_NAV_RALLY_POINT carries the position and
altitude only, so they are checked to be numbers and not uploaded.
"""
from __future__ import annotations

import math
from pathlib import Path

from ..errors import InputError
from ..mission.items import Mission
from .common import read_text
from .zones import (MIN_POLYGON_VERTICES, RETURN_POINT_NO_ALT_M, numbered, polygon_items, rally_item,
                    return_point_item)

RALLY_FIELDS = 7


def _rows(path: Path):
    """(line number, fields) of every line that is not blank or a comment."""
    for number, line in enumerate(read_text(path).splitlines(), start=1):
        if line.strip() and not line.lstrip().startswith("#"):
            yield number, line.split()


def _numbers(path: Path, number: int, fields, names) -> list[float]:
    out = []
    for name, text in zip(names, fields):
        try:
            value = float(text)
        except ValueError:
            value = math.nan
        if not math.isfinite(value):
            raise InputError(f"{path}:{number}: field {name} must be a finite number, got {text!r}")
        out.append(value)
    if abs(out[0]) > 90 or abs(out[1]) > 180:
        raise InputError(f"{path}:{number}: latitude/longitude {out[0]}, {out[1]} out of range")
    return out


def _points(path: Path) -> list[tuple[int, float, float]]:
    points = []
    for number, fields in _rows(path):
        if len(fields) != 2:
            raise InputError(f"{path}:{number}: expected 'lat lon', got {len(fields)} fields")
        lat, lon = _numbers(path, number, fields, ("lat", "lon"))
        points.append((number, lat, lon))
    return points


def _polygon(path: Path, points) -> list[tuple[float, float]]:
    vertices = [(lat, lon) for _, lat, lon in points]
    if len(vertices) > 1 and vertices[0] == vertices[-1]:
        vertices = vertices[:-1]  # closed by repeating the first vertex
    if len(vertices) < MIN_POLYGON_VERTICES:
        raise InputError(f"{path}: a fence polygon needs at least {MIN_POLYGON_VERTICES} vertices, got {len(vertices)}")
    return vertices


def _fence_mission(items) -> Mission:
    return Mission(items=[], fence_items=numbered(items))


def read_poly(path: str | Path) -> Mission:
    """A Mission Planner polygon file as an inclusion fence."""
    path = Path(path)
    return _fence_mission(polygon_items(_polygon(path, _points(path)), inclusion=True))


def read_fen(path: str | Path) -> Mission:
    """A Mission Planner / MAVProxy .fen file: return point, then an inclusion polygon."""
    path = Path(path)
    points = _points(path)
    if not points:
        raise InputError(f"{path}: no fence points")
    _, lat, lon = points[0]
    polygon = polygon_items(_polygon(path, points[1:]), inclusion=True)
    return _fence_mission(polygon + [return_point_item(lat, lon, RETURN_POINT_NO_ALT_M)])


def read_rally(path: str | Path) -> Mission:
    """A Mission Planner / MAVProxy .rally file as RALLY items."""
    path = Path(path)
    items = []
    for number, fields in _rows(path):
        if len(fields) != RALLY_FIELDS or fields[0].upper() != "RALLY":
            raise InputError(f"{path}:{number}: expected 'RALLY lat lon alt break_alt land_dir flags'")
        lat, lon, alt, *_ = _numbers(path, number, fields[1:],
                                     ("lat", "lon", "alt", "break_alt", "land_dir", "flags"))
        items.append(rally_item(lat, lon, alt))
    if not items:
        raise InputError(f"{path}: no RALLY lines")
    return Mission(items=[], rally_items=numbered(items))
