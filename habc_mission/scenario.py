"""Scenarios: the flyable map (bounds, obstacles), flight settings and start/goal cases.

Local frame: x east, y north, metres, (0, 0) at ``origin``.
Loading and validation of the TOML files under ``scenarios/`` live here too.
INTERFACE (fixed by the lead; loading/validation is filled in by the planning-core work).
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace

import shapely
from shapely.geometry import Polygon

from .errors import ScenarioError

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
        """The obstacle grown by ``margin_m`` (round joins), as a polygon."""
        if margin_m <= 0:
            return self.geometry
        return self.geometry.buffer(margin_m, quad_segs=32)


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
