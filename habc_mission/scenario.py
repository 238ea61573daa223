"""Scenarios: the flyable map (bounds, obstacles), flight settings and start/goal cases.

Local frame: x east, y north, metres, (0, 0) at ``origin``.

Loading and validation of the TOML files under ``scenarios/`` live here too: every problem in a
file becomes one :class:`ScenarioError` line naming the file and the field (``cases[3].start``).

    load_scenario(path) -> Scenario
    bundled_scenarios() -> {name: path}        (the files installed as habc_mission.scenarios)
    resolve(scenario_arg, case_id) -> (Scenario, Case)

Circles and ellipses are stored as polygons with ``CURVE_VERTICES`` vertices that circumscribe the
true curve (vertex radius scaled by 1 / cos(pi / n)), so distances measured to them are never larger
than the distances to the real obstacle.
"""
from __future__ import annotations

import math
import tomllib
from collections.abc import Container
from dataclasses import dataclass, field, replace
from importlib import resources
from pathlib import Path

import numpy as np
import shapely
from shapely.geometry import Point, Polygon
from shapely.geometry.polygon import orient
from shapely.validation import explain_validity

from . import validate
from .errors import InputError, ScenarioError

CURVE_VERTICES = 64  # vertices of the polygon that circumscribes a circle or an ellipse
INFLATE_QUAD_SEGS = 32  # segments per quarter circle of an inflated obstacle's rounded corners
PAPER_SCENARIO = "paper"  # the bundled scenario whose cases "--scenario caseN" names

Point2 = tuple[float, float]


@dataclass(frozen=True)
class Origin:
    """Geodetic position of local (0, 0)."""

    lat_deg: float
    lon_deg: float
    alt_m: float  # above mean sea level


@dataclass(frozen=True)
class Flight:
    altitude_m: float = 2.0  # above home
    speed_m_s: float = 1.0
    margin_m: float = 0.3  # required clearance from every obstacle
    acceptance_radius_m: float = 0.2


@dataclass(frozen=True)
class Obstacle:
    """One obstacle. ``geometry`` is the exact shapely shape; circles and ellipses are polygons
    that *circumscribe* the true curve, so clearance measured against them is never optimistic."""

    name: str
    kind: str  # "polygon" | "circle" | "ellipse"
    geometry: Polygon
    k: float = 100.0  # penalty scaling factor of Eq. (2)
    vertices: tuple[Point2, ...] = ()  # polygon only, as given (counter-clockwise)
    center: Point2 | None = None  # circle and ellipse
    radius_m: float | None = None  # circle
    semi_axes_m: tuple[float, float] | None = None  # ellipse
    angle_deg: float = 0.0  # ellipse rotation, counter-clockwise from east

    @property
    def centroid(self) -> Point2:
        """The point d of Eq. (2) is measured to (the source code's obstacle centroid)."""
        if self.center is not None:
            return self.center
        c = self.geometry.centroid
        return (c.x, c.y)

    def inflated(self, margin_m: float) -> Polygon:
        """The obstacle grown by ``margin_m`` (round joins), as a polygon. The buffer distance is
        scaled so the chords of each rounded corner stay at least ``margin_m`` from the obstacle
        (GEOS splits a corner into equal steps of at most 1.5 times pi / (2 quad_segs); we allow 2),
        so a path clear of this polygon has clearance >= margin_m."""
        if margin_m <= 0:
            return self.geometry
        return self.geometry.buffer(inflation_reach_m(margin_m), quad_segs=INFLATE_QUAD_SEGS)


def inflation_reach_m(margin_m: float) -> float:
    """How far ``Obstacle.inflated(margin_m)`` reaches from the obstacle: the buffer distance, a
    little more than the margin (1.0012 times) so that the chords of its rounded corners keep the
    margin. Every point of the inflated polygon is within this distance of the obstacle; the
    optimisers' collision model (planning/problem.py) grows obstacles by at least this much so it
    always covers what validation rejects."""
    return max(0.0, float(margin_m)) / math.cos(math.pi / (2 * INFLATE_QUAD_SEGS))


@dataclass(frozen=True)
class Case:
    id: str
    start: Point2
    goal: Point2


@dataclass(frozen=True)
class Scenario:
    name: str
    description: str
    origin: Origin
    bounds_min: Point2
    bounds_max: Point2
    flight: Flight
    obstacles: tuple[Obstacle, ...]
    cases: tuple[Case, ...]
    source: str = ""  # file it was loaded from, for error messages

    def __post_init__(self):
        # The reader checks every field of a file; this keeps a Scenario built or changed in code
        # (the Python API, replace()) within the same limits: the local-frame map, the obstacle count.
        where = f"{self.source or self.name}: bounds"
        if not all(validate.is_number(v) for v in (*self.bounds_min, *self.bounds_max)):
            raise ScenarioError(f"{where}: expected numbers, got {list(self.bounds_min)}..{list(self.bounds_max)}")
        validate.map_extent(self.bounds_min, self.bounds_max, where, error=ScenarioError)
        if len(self.obstacles) > validate.MAX_OBSTACLES:
            raise ScenarioError(f"{self.source or self.name}: obstacles: {len(self.obstacles)} entries, "
                                f"at most {validate.MAX_OBSTACLES} are supported")

    def __hash__(self) -> int:
        # Cached: the planners' caches are keyed by the scenario and look it up on every call, and
        # hashing thousands of obstacle geometries each time would cost more than the lookup saves.
        cached = self.__dict__.get("_hash")
        if cached is None:
            cached = hash((self.name, self.description, self.origin, self.bounds_min, self.bounds_max,
                           self.flight, self.obstacles, self.cases, self.source))
            object.__setattr__(self, "_hash", cached)
        return cached

    def __getstate__(self) -> dict:
        state = dict(self.__dict__)
        state.pop("_hash", None)  # string hashes differ between processes
        return state

    @property
    def bounds(self) -> Polygon:
        return shapely.box(*self.bounds_min, *self.bounds_max)

    @property
    def margin_m(self) -> float:
        return self.flight.margin_m

    def case(self, case_id: str) -> Case:
        for case in self.cases:
            if case.id == case_id:
                return case
        valid = ", ".join(c.id for c in self.cases)
        raise ScenarioError(f"{self.source or self.name}: unknown case {case_id!r} (valid: {valid})")

    def with_margin(self, margin_m: float) -> "Scenario":
        return replace(self, flight=replace(self.flight, margin_m=margin_m))


# --------------------------------------------------------------------------- shapes

def circle_to_polygon(center: Point2, radius_m: float, n: int = CURVE_VERTICES) -> Polygon:
    """A regular n-gon whose edges are tangent to the circle (it circumscribes the circle)."""
    return ellipse_to_polygon(center, (radius_m, radius_m), 0.0, n)


def ellipse_to_polygon(center: Point2, semi_axes_m: tuple[float, float], angle_deg: float,
                       n: int = CURVE_VERTICES) -> Polygon:
    """An n-gon circumscribing the ellipse: the affine image of the n-gon circumscribing the
    unit circle (affine maps keep tangency and containment)."""
    t = 2.0 * math.pi * np.arange(n) / n
    scale = 1.0 / math.cos(math.pi / n)
    u = scale * semi_axes_m[0] * np.cos(t)
    v = scale * semi_axes_m[1] * np.sin(t)
    a = math.radians(angle_deg)
    x = center[0] + u * math.cos(a) - v * math.sin(a)
    y = center[1] + u * math.sin(a) + v * math.cos(a)
    return Polygon(np.column_stack([x, y]))


# --------------------------------------------------------------------------- loading

_TOP_REQUIRED = ("name", "origin", "bounds", "cases")
_TOP_OPTIONAL = ("description", "flight", "obstacles", "events", "zones")  # events: habc_mission.events reads them
_SHAPES = ("polygon", "circle", "ellipse")


class _Reader:
    """Checks one parsed TOML document; every failure is one ScenarioError naming source and field."""

    def __init__(self, source: str):
        self.source = source

    def fail(self, where: str, problem: str) -> ScenarioError:
        return ScenarioError(f"{self.source}: {where}: {problem}")

    def table(self, value, where: str, required: tuple[str, ...], optional: tuple[str, ...] = ()) -> dict:
        if not isinstance(value, dict):
            raise self.fail(where, f"expected a table, got {_type_name(value)}")
        allowed = required + optional
        for key in value:
            if key not in allowed:
                raise self.fail(_join(where, key), f"unknown key (allowed: {', '.join(allowed)})")
        for key in required:
            if key not in value:
                raise self.fail(_join(where, key), "missing")
        return value

    def string(self, value, where: str) -> str:
        if not isinstance(value, str) or not value.strip():
            raise self.fail(where, f"expected a non-empty string, got {_type_name(value)}")
        return value

    def number(self, value, where: str, *, positive: bool = False, non_negative: bool = False,
               low: float = -validate.MAX_MAP_EXTENT_M, high: float = validate.MAX_MAP_EXTENT_M) -> float:
        """A finite number; ``positive`` / ``non_negative``, and within [low, high] (by default
        the local-frame limit of habc_mission.validate: no coordinate or length beyond it)."""
        number = validate.as_float(value)  # inf for a TOML integer beyond the float range
        if number is None:
            raise self.fail(where, f"expected a number, got {_type_name(value)}")
        if not math.isfinite(number):
            raise self.fail(where, f"expected a finite number, got {_short(value)}")
        if positive and number <= 0:
            raise self.fail(where, f"must be positive, got {value}")
        if non_negative and number < 0:
            raise self.fail(where, f"must not be negative, got {value}")
        if not low <= number <= high:
            raise self.fail(where, f"must be within {low:g}..{high:g}, got {_short(value)}")
        return number

    def length(self, value, where: str) -> float:
        """A radius or semi-axis: positive, at least validate.MIN_SIZE_M, within the map limit."""
        return self.number(value, where, positive=True, low=validate.MIN_SIZE_M)

    def point(self, value, where: str) -> Point2:
        if not isinstance(value, list) or len(value) != 2:
            raise self.fail(where, f"expected a point [x, y], got {_short(value)}")
        return (self.number(value[0], f"{where}[0]"), self.number(value[1], f"{where}[1]"))

    def array(self, value, where: str, high: int) -> list:
        """An array of at most ``high`` entries (refused before any entry is read)."""
        if not isinstance(value, list):
            raise self.fail(where, f"expected an array, got {_type_name(value)}")
        if len(value) > high:
            raise self.fail(where, f"{len(value)} entries, at most {high} are supported")
        return value


def _join(where: str, key: str) -> str:
    return f"{where}.{key}" if where else key


def _type_name(value) -> str:
    names = {bool: "a boolean", int: "an integer", float: "a float", str: "a string",
             list: "an array", dict: "a table"}
    return names.get(type(value), type(value).__name__)


def _short(value) -> str:
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


def load_scenario(path: str | Path, *, zone_obstacles=None) -> Scenario:
    """Read and validate one scenario TOML file (raises ScenarioError naming file and field).
    ``zone_obstacles`` reads its ``[[zones]]`` (see _read_zones)."""
    return scenario_from_dict(read_toml(path), source=str(path), zone_obstacles=zone_obstacles)


def read_toml(path: str | Path) -> dict:
    """A TOML file's document; a file that cannot be read or parsed is one ScenarioError line."""
    source = str(path)
    try:
        with open(path, "rb") as handle:
            return tomllib.load(handle)
    except OSError as error:
        raise ScenarioError(f"{source}: cannot read: {error.strerror or error}") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as error:
        raise ScenarioError(f"{source}: invalid TOML: {error}") from None
    except ValueError:  # a NUL byte in the name
        raise ScenarioError(f"{source!r}: not a file name") from None


def scenario_from_dict(document: dict, *, source: str = "<scenario>", zone_obstacles=None) -> Scenario:
    """Validate a parsed scenario document (the TOML structure) and build the Scenario."""
    r = _Reader(source)
    doc = r.table(document, "", _TOP_REQUIRED, _TOP_OPTIONAL)
    name = r.string(doc["name"], "name")
    description = doc.get("description", "")
    if not isinstance(description, str):
        raise r.fail("description", f"expected a string, got {_type_name(description)}")

    o = r.table(doc["origin"], "origin", ("lat", "lon", "alt"))
    origin = Origin(lat_deg=r.number(o["lat"], "origin.lat", low=-90.0, high=90.0),
                    lon_deg=r.number(o["lon"], "origin.lon", low=-180.0, high=180.0),
                    alt_m=r.number(o["alt"], "origin.alt", low=validate.MIN_ALTITUDE_M, high=validate.MAX_ALTITUDE_M))

    b = r.table(doc["bounds"], "bounds", ("min", "max"))
    bounds_min, bounds_max = r.point(b["min"], "bounds.min"), r.point(b["max"], "bounds.max")
    validate.map_extent(bounds_min, bounds_max, f"{source}: bounds", error=ScenarioError)

    flight = _read_flight(r, doc.get("flight", {}))
    obstacles = _read_obstacles(r, doc.get("obstacles", []))
    if "zones" in doc:
        obstacles += _read_zones(r, doc["zones"], origin, bounds_min, bounds_max, flight, obstacles, zone_obstacles)
    scenario = Scenario(name=name, description=description, origin=origin, bounds_min=bounds_min,
                        bounds_max=bounds_max, flight=flight, obstacles=obstacles, cases=(),
                        source=source)
    cases = _read_cases(r, doc["cases"], scenario)
    return replace(scenario, cases=cases)


def _read_flight(r: _Reader, value) -> Flight:
    keys = ("altitude", "speed", "margin", "acceptance_radius")
    f = r.table(value, "flight", (), keys)
    default = Flight()
    return Flight(
        altitude_m=r.number(f.get("altitude", default.altitude_m), "flight.altitude", positive=True,
                            high=validate.MAX_ALTITUDE_M),
        speed_m_s=r.number(f.get("speed", default.speed_m_s), "flight.speed", positive=True,
                           high=validate.MAX_SPEED_M_S),
        margin_m=r.number(f.get("margin", default.margin_m), "flight.margin", non_negative=True),
        acceptance_radius_m=r.length(f.get("acceptance_radius", default.acceptance_radius_m),
                                     "flight.acceptance_radius"),
    )


def _read_obstacles(r: _Reader, value) -> tuple[Obstacle, ...]:
    obstacles: list[Obstacle] = []
    names: set[str] = set()  # a set, not a scan: maps have thousands of obstacles
    for i, item in enumerate(r.array(value, "obstacles", validate.MAX_OBSTACLES)):
        obstacle = _read_obstacle(r, item, f"obstacles[{i}]", names)
        names.add(obstacle.name)
        obstacles.append(obstacle)
    return tuple(obstacles)


def obstacle_from_dict(table, *, source: str, where: str, taken_names: tuple[str, ...] = ()) -> Obstacle:
    """One table with the keys of an [[obstacles]] entry, checked as the scenario reader checks
    one (ScenarioError naming ``source`` and ``where``); its name must not be in ``taken_names``.
    For tables outside [[obstacles]], such as the zone of an event (habc_mission.events)."""
    return _read_obstacle(_Reader(source), table, where, taken_names)


def _read_obstacle(r: _Reader, item, where: str, taken_names: Container[str]) -> Obstacle:
    t = r.table(item, where, ("name",), ("k",) + _SHAPES)
    name = r.string(t["name"], f"{where}.name")
    where = f"{where} ({name!r})"
    shapes = [key for key in _SHAPES if key in t]
    if len(shapes) != 1:
        given = ", ".join(shapes) if shapes else "none"
        raise r.fail(where, f"needs exactly one of polygon, circle, ellipse (given: {given})")
    if name in taken_names:
        raise r.fail(f"{where}.name", "duplicate obstacle name")
    k = r.number(t.get("k", 100.0), f"{where}.k", positive=True, high=validate.MAX_K)
    kind = shapes[0]
    if kind == "polygon":
        return _read_polygon(r, t["polygon"], f"{where}.polygon", name, k)
    if kind == "circle":
        c = r.table(t["circle"], f"{where}.circle", ("center", "radius"))
        center = r.point(c["center"], f"{where}.circle.center")
        radius = r.length(c["radius"], f"{where}.circle.radius")
        return Obstacle(name=name, kind="circle", geometry=circle_to_polygon(center, radius),
                        k=k, center=center, radius_m=radius)
    e = r.table(t["ellipse"], f"{where}.ellipse", ("center", "semi_axes"), ("angle_deg",))
    center = r.point(e["center"], f"{where}.ellipse.center")
    axes = e["semi_axes"]
    if not isinstance(axes, list) or len(axes) != 2:
        raise r.fail(f"{where}.ellipse.semi_axes", f"expected [a, b], got {_short(axes)}")
    semi_axes = (r.length(axes[0], f"{where}.ellipse.semi_axes[0]"),
                 r.length(axes[1], f"{where}.ellipse.semi_axes[1]"))
    angle = r.number(e.get("angle_deg", 0.0), f"{where}.ellipse.angle_deg",
                     low=-validate.MAX_ANGLE_DEG, high=validate.MAX_ANGLE_DEG)
    return Obstacle(name=name, kind="ellipse", geometry=ellipse_to_polygon(center, semi_axes, angle), k=k,
                    center=center, semi_axes_m=semi_axes, angle_deg=angle)


def _read_zones(r: _Reader, value, origin: Origin, bounds_min: Point2, bounds_max: Point2, flight: Flight,
                obstacles: tuple[Obstacle, ...], zone_obstacles) -> tuple[Obstacle, ...]:
    """``[[zones]]``: files of geodetic zones (``file``, relative to the scenario file; ``bbox``
    [min_lon, min_lat, max_lon, max_lat] for an .osm.pbf), converted at the origin; the zones that
    block at flight.altitude are added to the obstacles. The reading is habc_mission.airspace's
    (``airspace.local.zone_source_obstacles``), handed in by the caller: airspace builds its
    Obstacles from this module, so this module cannot import it."""
    if zone_obstacles is None:
        raise r.fail("zones", "zone files are read by habc_mission.airspace: load this scenario with "
                              "habc-mission plan / fly, or habc_mission.airspace.load_scenario")
    sources = []
    for i, item in enumerate(r.array(value, "zones", validate.MAX_OBSTACLES)):
        t = r.table(item, f"zones[{i}]", ("file",), ("bbox",))
        path = Path(r.string(t["file"], f"zones[{i}].file"))
        if not path.is_absolute() and r.source not in ("", "<scenario>"):
            path = Path(r.source).parent / path
        bbox = t.get("bbox")
        if bbox is not None:
            bbox = [r.number(v, f"zones[{i}].bbox[{j}]", low=-180.0, high=180.0)
                    for j, v in enumerate(r.array(bbox, f"zones[{i}].bbox", 4))]
        sources.append((path, bbox))
    try:
        added = zone_obstacles(sources, origin, bounds_min, bounds_max, altitude_m=flight.altitude_m,
                               margin_m=flight.margin_m, source=r.source)
    except InputError as error:
        raise r.fail("zones", str(error)) from None
    clash = next((o.name for o in added if any(o.name == p.name for p in obstacles)), None)
    if clash is not None:
        raise r.fail("zones", f"zone {clash!r} has the name of an obstacle")
    return added


def _read_polygon(r: _Reader, value, where: str, name: str, k: float) -> Obstacle:
    points = [r.point(p, f"{where}[{j}]") for j, p in enumerate(r.array(value, where, validate.MAX_POLYGON_VERTICES))]
    if len(points) > 1 and points[0] == points[-1]:
        points = points[:-1]  # an explicitly closed ring
    if len(points) < 3:
        raise r.fail(where, f"a polygon needs at least 3 vertices, got {len(points)}")
    polygon = Polygon(points)
    if not polygon.is_valid:
        raise r.fail(where, f"invalid polygon: {explain_validity(polygon)}")
    if polygon.area <= 0:
        raise r.fail(where, "invalid polygon: zero area")
    polygon = orient(polygon, sign=1.0)
    vertices = tuple((float(x), float(y)) for x, y in polygon.exterior.coords[:-1])
    return Obstacle(name=name, kind="polygon", geometry=polygon, k=k, vertices=vertices)


def _read_cases(r: _Reader, value, scenario: Scenario) -> tuple[Case, ...]:
    items = r.array(value, "cases", validate.MAX_CASES)
    if not items:
        raise r.fail("cases", "at least one case is needed")
    cases: list[Case] = []
    for i, item in enumerate(items):
        where = f"cases[{i}]"
        t = r.table(item, where, ("id", "start", "goal"))
        case_id = r.string(t["id"], f"{where}.id")
        if any(c.id == case_id for c in cases):
            raise r.fail(f"{where}.id", f"duplicate case id {case_id!r}")
        where = f"{where} ({case_id!r})"
        case = Case(id=case_id, start=r.point(t["start"], f"{where}.start"), goal=r.point(t["goal"], f"{where}.goal"))
        check_case(scenario, case, scenario.margin_m, where=f"{r.source}: {where}")
        cases.append(case)
    return tuple(cases)


def check_case(scenario: Scenario, case: Case, margin_m: float, *, where: str,
               margin_name: str = "flight.margin") -> None:
    """The one rule for a case's ends, whether the margin comes from the file or an option
    (ScenarioError, exit 2): start and goal differ, lie inside the bounds and outside every obstacle
    inflated by the margin (the polygon the planner must keep out of, so a case that passes can
    begin and end a clear path)."""
    if case.start == case.goal:
        raise ScenarioError(f"{where}: start and goal are the same point {list(case.start)}: nothing to plan")
    bounds = scenario.bounds
    for key, p in (("start", case.start), ("goal", case.goal)):
        point = Point(p)
        if not bounds.covers(point):
            raise ScenarioError(f"{where}.{key}: {list(p)} is outside the bounds "
                                f"{list(scenario.bounds_min)}..{list(scenario.bounds_max)}")
        # One vectorised distance to every obstacle; only those within the inflation's reach
        # are looked at (and inflated), in file order.
        distances = shapely.distance([o.geometry for o in scenario.obstacles], point)
        near = np.flatnonzero(distances <= inflation_reach_m(margin_m)).tolist()
        for obstacle in (scenario.obstacles[k] for k in near):
            if obstacle.geometry.intersects(point):
                raise ScenarioError(f"{where}.{key}: {list(p)} is inside obstacle {obstacle.name!r}")
            if margin_m > 0 and obstacle.inflated(margin_m).intersects(point):
                d = obstacle.geometry.distance(point)
                raise ScenarioError(f"{where}.{key}: {list(p)} is {d:.3f} m from obstacle {obstacle.name!r}, "
                                    f"closer than {margin_name} {margin_m:g} m")


# --------------------------------------------------------------------------- bundled files

def bundled_scenarios() -> dict[str, Path]:
    """The scenario files shipped in the package habc_mission.scenarios, by file stem."""
    folder = resources.files("habc_mission.scenarios")
    found = {}
    for entry in folder.iterdir():
        if entry.name.endswith(".toml") and entry.is_file():
            found[entry.name[: -len(".toml")]] = Path(str(entry))
    return dict(sorted(found.items()))


def resolve(scenario_arg: str, case_id: str | None = None, *, zone_obstacles=None) -> tuple[Scenario, Case]:
    """Turn the CLI's ``--scenario`` / ``--case`` into a scenario and one of its cases.

    ``"case1"`` alone is that case of the bundled paper scenario; ``"NAME"`` is a bundled scenario
    and ``"path/to/map.toml"`` a file, each with ``case_id`` (optional when the map has one case).
    """
    bundled = bundled_scenarios()
    if scenario_arg in bundled:
        scenario = load_scenario(bundled[scenario_arg])
    elif scenario_arg.endswith(".toml") or validate.is_file(scenario_arg):
        scenario = load_scenario(scenario_arg, zone_obstacles=zone_obstacles)
    elif PAPER_SCENARIO in bundled:
        paper = load_scenario(bundled[PAPER_SCENARIO])
        if scenario_arg not in {c.id for c in paper.cases}:
            names = ", ".join(bundled)
            raise ScenarioError(
                f"--scenario {scenario_arg!r}: not a bundled scenario ({names}), a paper case "
                f"({paper.cases[0].id}..{paper.cases[-1].id}) or a .toml file")
        if case_id is not None and case_id != scenario_arg:
            raise ScenarioError(f"--scenario {scenario_arg!r} is already a paper case; "
                                f"drop --case {case_id!r} or use --scenario {PAPER_SCENARIO}")
        return paper, paper.case(scenario_arg)
    else:
        raise ScenarioError(f"--scenario {scenario_arg!r}: no such bundled scenario or file")
    if case_id is None:
        if len(scenario.cases) == 1:
            return scenario, scenario.cases[0]
        valid = ", ".join(c.id for c in scenario.cases)
        raise ScenarioError(f"{scenario.source}: pick a case with --case (valid: {valid})")
    return scenario, scenario.case(case_id)
