"""plan(): choose the optimiser, run it, validate with exact geometry, shortcut, return a Plan.

INTERFACE (fixed by the lead; the body is filled in by the planning-core work):
    plan(scenario, case_id, settings=PlannerSettings(), seed=None) -> Plan
    require_feasible(plan) -> Plan   (raises NoPathError)
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, field

Point2 = tuple[float, float]


@dataclass(frozen=True)
class PlannerSettings:
    """What the user chose; validated on construction (errors name the field and its range)."""

    algorithm: str = "habc"  # habc | abc | lahc | exact
    bees: int = 20  # food sources
    cycles: int = 500
    waypoints: int | None = None  # intermediate waypoints; None = the documented default
    shortcut: bool = True
    margin_m: float | None = None  # None = the scenario's margin
    lp: float = 0.03  # HABC: probability per cycle of refining the best food source with LAHC


@dataclass(frozen=True)
class Plan:
    """A planned path and how it was obtained. ``waypoints`` are local metres, start first, goal last."""

    scenario: str
    case: str
    algorithm: str
    seed: int | None
    waypoints: tuple[Point2, ...]
    length_m: float
    min_clearance_m: float  # to the nearest obstacle, not inflated
    feasible: bool  # exact geometry: clear of every obstacle inflated by margin_m, inside bounds
    runtime_s: float
    convergence: tuple[float, ...]  # best cost per cycle
    margin_m: float
    shortcut: bool
    unshortened_length_m: float  # length before the shortcut pass (== length_m without it)

    def to_json(self) -> dict:
        data = asdict(self)
        data["waypoints"] = [list(p) for p in self.waypoints]
        data["convergence"] = list(self.convergence)
        return data
