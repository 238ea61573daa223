"""plan(): choose the optimiser, run it, validate with exact geometry, shortcut, return a Plan.

INTERFACE (fixed by the lead; the body is filled in by the planning-core work):
    plan(scenario, case_id, settings=PlannerSettings(), seed=None) -> Plan
    require_feasible(plan) -> Plan   (raises NoPathError)

Steps of plan():
1. The start and goal must be clear of every obstacle inflated by the margin (else: infeasible).
2. The optimiser (``habc``, ``abc``, ``lahc`` via ``planning.optimizer.optimise``, or ``exact``,
   the visibility-graph optimum) returns a path, start first and goal last.
3. Exact validation (``geometry.path_is_clear``): every segment outside every obstacle inflated by
   the margin, every waypoint inside the bounds. A path that fails is returned as it is with
   ``feasible=False`` and the reason; it is never repaired into something else.
4. Only a feasible path gets the shortcut pass (on by default, ``shortcut=False`` for paper-faithful
   runs): from each kept waypoint jump to the farthest later waypoint whose segment is still clear.
   It keeps the path clear and never makes it longer (triangle inequality).
5. Length, minimum clearance to the obstacles (not inflated) and the runtime of steps 1-4.
"""
from __future__ import annotations

import math
import secrets
import time
from dataclasses import asdict, dataclass

import numpy as np

from ..errors import InputError, NoPathError
from ..geometry import first_conflict, min_clearance_m, nearest_obstacle, path_is_clear, \
    path_length_m, points_clear, points_in_bounds, segments_clear
from ..scenario import Scenario

Point2 = tuple[float, float]

ALGORITHMS = ("habc", "abc", "lahc", "exact")
MAX_BEES = 100_000
MAX_CYCLES = 1_000_000
MAX_WAYPOINTS = 200


def _integer(name: str, option: str, value, low: int, high: int) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not low <= value <= high:
        raise InputError(f"{name} ({option}) must be an integer from {low} to {high}, got {value!r}")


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

    def __post_init__(self):
        if self.algorithm not in ALGORITHMS:
            raise InputError(f"algorithm (--algorithm) must be one of {', '.join(ALGORITHMS)}, "
                             f"got {self.algorithm!r}")
        _integer("bees", "--bees", self.bees, 2, MAX_BEES)
        _integer("cycles", "--cycles", self.cycles, 1, MAX_CYCLES)
        if self.waypoints is not None:
            _integer("waypoints", "--waypoints", self.waypoints, 1, MAX_WAYPOINTS)
        if not isinstance(self.shortcut, bool):
            raise InputError(f"shortcut must be True or False, got {self.shortcut!r}")
        if self.margin_m is not None and not (_is_real(self.margin_m) and 0 <= self.margin_m < math.inf):
            raise InputError(f"margin_m (--margin) must be a finite number >= 0 metres, got {self.margin_m!r}")
        if not (_is_real(self.lp) and 0 <= self.lp <= 1):
            raise InputError(f"lp must be a probability from 0 to 1, got {self.lp!r}")


def _is_real(value) -> bool:
    return not isinstance(value, bool) and isinstance(value, (int, float, np.floating, np.integer)) \
        and not math.isnan(value)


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
    reason: str = ""  # why the path is not feasible ("" when it is)
    evaluations: int = 0  # cost-function evaluations of the optimiser (0 for exact)

    def to_json(self) -> dict:
        data = asdict(self)
        data["waypoints"] = [list(p) for p in self.waypoints]
        data["convergence"] = list(self.convergence)
        return data


def plan(scenario: Scenario, case_id: str, settings: PlannerSettings = PlannerSettings(),
         seed: int | None = None) -> Plan:
    """Plan one case of a scenario. Never raises for an infeasible result: it returns
    ``feasible=False`` with ``reason`` (see ``require_feasible``). ``seed=None`` draws a seed and
    records it in the Plan, so every run can be repeated."""
    case = scenario.case(case_id)
    if seed is not None:
        _integer("seed", "--seed", seed, 0, 2 ** 63 - 1)
    elif settings.algorithm != "exact":
        seed = secrets.randbits(32)
    margin = scenario.margin_m if settings.margin_m is None else float(settings.margin_m)
    began = time.perf_counter()
    ends = np.array([case.start, case.goal], dtype=float)
    convergence: tuple[float, ...] = ()
    evaluations = 0
    reason = _endpoint_problem(scenario, ends, margin)
    if reason:
        raw = ends
    elif settings.algorithm == "exact":
        from .exact import shortest_path

        raw = shortest_path(scenario, case, margin)
        if raw is None:
            raw, reason = ends, "the goal cannot be reached from the start (exact visibility graph)"
    else:
        raw, convergence, evaluations = _optimise(scenario, case, settings, margin, seed)
    if not reason and not path_is_clear(scenario, raw, margin):
        reason = first_conflict(scenario, raw, margin) or "the path is not clear"
    feasible = not reason
    path = shortcut_path(scenario, raw, margin) if feasible and settings.shortcut else raw
    length = path_length_m(path)
    clearance = min_clearance_m(scenario, path)
    runtime = time.perf_counter() - began
    return Plan(scenario=scenario.name, case=case.id, algorithm=settings.algorithm, seed=seed,
                waypoints=tuple((float(x), float(y)) for x, y in path), length_m=length,
                min_clearance_m=float(clearance), feasible=feasible, runtime_s=runtime,
                convergence=convergence, margin_m=margin, shortcut=settings.shortcut and feasible,
                unshortened_length_m=path_length_m(raw), reason=reason, evaluations=evaluations)


def _optimise(scenario, case, settings: PlannerSettings, margin: float, seed: int):
    from .optimizer import optimise
    from .problem import DEFAULT_WAYPOINTS, PathProblem

    waypoints = DEFAULT_WAYPOINTS if settings.waypoints is None else settings.waypoints
    problem = PathProblem.from_scenario(scenario, case, waypoints=waypoints, margin_m=margin)
    result = optimise(settings.algorithm, problem, bees=settings.bees, cycles=settings.cycles,
                      lp=settings.lp, rng=np.random.default_rng(seed))
    path = np.asarray(problem.path(result.best), dtype=float)
    return path, tuple(float(c) for c in result.convergence), int(result.evaluations)


def _endpoint_problem(scenario: Scenario, ends: np.ndarray, margin: float) -> str:
    """Why the start or goal cannot begin or end a clear path, or ""."""
    for name, point in zip(("start", "goal"), ends):
        where = f"{name} ({point[0]:g}, {point[1]:g})"
        if not points_in_bounds(scenario, point)[0]:
            return f"{where} is outside the bounds"
        if not points_clear(scenario, point, margin)[0]:
            obstacle, d = nearest_obstacle(scenario, point)
            return f"{where} is {d:.3f} m from obstacle {obstacle!r}, inside the margin {margin:g} m"
    return ""


def shortcut_path(scenario: Scenario, waypoints, margin_m: float) -> np.ndarray:
    """Greedy farthest-visible simplification: from each kept waypoint, jump to the last later
    waypoint whose straight segment is clear. Keeps start and goal; never lengthens the path;
    a segment of the input that is not clear is kept as it is."""
    p = np.asarray(waypoints, dtype=float)
    kept = [0]
    i = 0
    while i < len(p) - 1:
        later = np.arange(i + 1, len(p))
        clear = segments_clear(scenario, np.repeat(p[i:i + 1], len(later), axis=0), p[later], margin_m)
        visible = later[clear]
        i = int(visible[-1]) if len(visible) else i + 1
        kept.append(i)
    return p[kept]


def require_feasible(plan: Plan) -> Plan:
    """The plan itself when feasible; otherwise NoPathError saying why (exit code 3)."""
    if not plan.feasible:
        raise NoPathError(f"{plan.scenario} {plan.case}: no collision-free path with {plan.algorithm} "
                          f"(margin {plan.margin_m:g} m): {plan.reason}")
    return plan
