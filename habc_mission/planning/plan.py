"""plan(): choose the optimiser, run it, validate with exact geometry, shortcut, return a Plan.

INTERFACE (fixed by the lead; the body is filled in by the planning-core work):
    plan(scenario, case_id, settings=PlannerSettings(), seed=None) -> Plan
    require_feasible(plan) -> Plan   (raises NoPathError)

Steps of plan():
1. The case must be plannable at this margin (``scenario.check_case``, the rule the scenario file's
   cases follow, whether the margin comes from the file or from ``settings``): start and goal differ,
   inside the bounds, clear of every obstacle inflated by the margin; else ScenarioError (exit 2).
   Start and goal must also lie in one connected piece of the free space (``exact.connected``: the
   bounds less the inflated obstacles, by shapely). If they do not, no planner can find a clear
   path, and plan() raises NoPathError at once instead of running the optimiser and its restarts.
2. The optimiser (``habc``, ``abc``, ``lahc`` via ``planning.registry.optimise``, or ``exact``,
   the visibility-graph optimum) returns a path, start first and goal last.
   Paper mode (``settings.paper``) poses the problem as the paper does: DEFAULT_WAYPOINTS
   waypoints, a random initial colony and the paper's ABC and HABC parameters, so seeded runs
   repeat the paper experiment's numbers. Otherwise (the default) ABC and HABC start guided
   (roadmap.py): up to half the colony on the case's distinct routes of the visibility graph (the
   shortest way around the obstacles in each homology class, the first being the optimum), the rest
   random; the problem carries as many waypoints as the optimum's bends need (at least
   DEFAULT_WAYPOINTS; ``settings.waypoints`` overrides); the scouts never abandon the cheapest
   source (``keep_best``), LAHC refinements stop after ``GUIDED_LAHC_PATIENCE`` iterations without
   progress and draw each move in the compiled loop as they make it (lahc's ``draws="per_move"``),
   the scores are those of the compiled moves rather than numpy's to the bit
   (``PathProblem(numpy_scores=False)``: the from-scratch score in one compiled call, a refined
   source keeps the terms LAHC computed), and the cost models an ellipse by a
   FINE_ELLIPSE_EDGES-gon, so paths along the optimum are not taken for crossings. The algorithm
   is the same HABC; what changes is where the colony starts and how many waypoints it carries.
   Why: on maze-like maps a random colony is often trapped on the wrong side of a wall (slalom: 6.9 % over the optimum on average with the
   restarts below, warehouse single runs up to 22 %); guided, no restart was needed there.
   Bounded restarts (optimisers only): if that path is not clear, the optimiser runs again, at most
   ``settings.restarts`` times, each from its own seed spawned from the plan's seed
   (``numpy.random.SeedSequence(seed).spawn``), with the same budget but ABC's constraint-handling
   options ``selection="feasibility"`` and ``vias=3`` (see abc.py; ``RESTART_SELECTION`` /
   ``RESTART_VIAS``), and stops at the first clear path. ``Plan.restarts`` says how many ran. The
   first run is the algorithm with its settings, so a case it solves (all 11 paper cases)
   gives the same plan as without restarts. Why (paper mode): on maze-like maps (slalom "zigzag") one HABC run
   finds a clear path for ~20 % of seeds (topological traps: a long segment across a wall that no
   one-waypoint move can free), a restart run for ~47 % (seeds 100-199: 82 needed restarts, 175
   restart runs; one seed needed 12), so 15 restarts leave ~0.01 % of seeds without a path, at a
   cost only where the first run fails (zigzag median ~100 ms).
   A restart run's clear path is then tightened: LAHC (``lahc.refine``, ``TIGHTEN_ITERATIONS``
   iterations, stopping after ``TIGHTEN_PATIENCE`` without progress, from the plan seed's child
   after every restart's) pulls the same waypoints taut, and the result is kept only if exact
   validation calls it clear and it is shorter. Why: those runs find their clear path late, with
   few LAHC refinements left (zigzag: mean excess over the optimum of restarted runs 9 % -> 4 %,
   ~2 ms). Being part of the run, it is in the raw path too (``shortcut=False``), so the shortcut
   pass applied to a raw plan gives the plan with the shortcut, as the bench relies on.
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

from .. import validate
from ..errors import InputError, NoPathError
from ..geometry import first_conflict, min_clearance_m, path_is_clear, path_length_m, segments_clear
from ..scenario import Scenario, check_case
from . import abc, habc, lahc, roadmap
from .exact import connected, shortest_path
from .problem import DEFAULT_WAYPOINTS, FINE_ELLIPSE_EDGES, MAX_PROBLEM_WAYPOINTS, PathProblem
from .registry import optimise, warm_up

Point2 = tuple[float, float]

ALGORITHMS = ("habc", "abc", "lahc", "exact")
MAX_BEES = 100_000
MAX_CYCLES = 1_000_000
MAX_WAYPOINTS = validate.MAX_WAYPOINTS
DEFAULT_RESTARTS = 15  # optimiser reruns when the best path is not clear (see step 2)
MAX_RESTARTS = 1000
RESTART_SELECTION = "feasibility"  # ABC options of the restart runs (abc.ABCParameters)
RESTART_VIAS = 3
TIGHTEN_ITERATIONS = 1000  # LAHC iterations tightening a restart run's clear path (step 2)
TIGHTEN_PATIENCE = 200
SHORTCUT_ALL_PAIRS = 1000  # shortcut_path tests at most this many segments in one call (a 45-point path)
GUIDED_LAHC_PATIENCE = 60  # outside paper mode: a refinement stops after this many iterations without progress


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
    restarts: int = DEFAULT_RESTARTS  # at most this many reruns when the path is not clear (0 = none)
    paper: bool = False  # the paper's optimiser: random initial colony, DEFAULT_WAYPOINTS (step 2)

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
        if self.margin_m is not None and not (_is_real(self.margin_m) and 0 <= self.margin_m <= validate.MAX_MAP_EXTENT_M):
            raise InputError(f"margin_m (--margin) must be a finite number >= 0 metres, got {self.margin_m!r} "
                             f"(at most {validate.MAX_MAP_EXTENT_M:g}, the local-frame limit)")
        if not (_is_real(self.lp) and 0 <= self.lp <= 1):
            raise InputError(f"lp must be a probability from 0 to 1, got {self.lp!r}")
        _integer("restarts", "--restarts", self.restarts, 0, MAX_RESTARTS)
        if not isinstance(self.paper, bool):
            raise InputError(f"paper must be True or False, got {self.paper!r}")


def _is_real(value) -> bool:
    number = validate.as_float(value)
    return number is not None and not math.isnan(number)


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
    evaluations: int = 0  # cost-function evaluations of the optimiser, all runs (0 for exact)
    restarts: int = 0  # optimiser reruns after a first run whose path was not clear (step 2)

    def to_json(self) -> dict:
        data = asdict(self)
        data["waypoints"] = [list(p) for p in self.waypoints]
        data["convergence"] = list(self.convergence)
        return data


def plan(scenario: Scenario, case_id: str, settings: PlannerSettings = PlannerSettings(),
         seed: int | None = None) -> Plan:
    """Plan one case of a scenario. Raises ScenarioError for a case that cannot be planned at its
    margin, NoPathError for a goal that exact geometry shows unreachable from the start (step 1,
    before any optimiser runs); any other infeasible result is returned with ``feasible=False`` and
    ``reason`` (see ``require_feasible``). ``seed=None`` draws a seed and
    records it in the Plan, so every run can be repeated."""
    case = scenario.case(case_id)
    if seed is not None:
        _integer("seed", "--seed", seed, 0, 2 ** 63 - 1)
    elif settings.algorithm != "exact":
        seed = secrets.randbits(32)
    margin = scenario.margin_m if settings.margin_m is None else float(settings.margin_m)
    # The same rule as the scenario file's cases (exit 2), whichever way the margin was given.
    check_case(scenario, case, margin, where=f"{scenario.source or scenario.name}: case {case.id!r}",
               margin_name="flight.margin" if settings.margin_m is None else "the margin (--margin)")
    if settings.algorithm != "exact":
        warm_up()  # load the compiled kernels now, so runtime_s is the plan's own
    began = time.perf_counter()
    ends = np.array([case.start, case.goal], dtype=float)
    convergence: tuple[float, ...] = ()
    evaluations = restarts = 0
    reason = ""
    _require_connected(scenario, case, settings, margin)
    if settings.algorithm == "exact":
        raw = shortest_path(scenario, case, margin)
        if raw is None:
            raw, reason = ends, "the goal cannot be reached from the start (exact visibility graph)"
    else:
        raw, convergence, evaluations, restarts = _optimise(scenario, case, settings, margin, seed)
    if not reason and not path_is_clear(scenario, raw, margin):
        reason = first_conflict(scenario, raw, margin) or "the path is not clear"
        if restarts:
            reason += f" (after {restarts + 1} runs: the first and {restarts} restarts)"
    feasible = not reason
    path = shortcut_path(scenario, raw, margin) if feasible and settings.shortcut else raw
    length = path_length_m(path)
    clearance = min_clearance_m(scenario, path)
    runtime = time.perf_counter() - began
    return Plan(scenario=scenario.name, case=case.id, algorithm=settings.algorithm, seed=seed,
                waypoints=tuple((float(x), float(y)) for x, y in path), length_m=length,
                min_clearance_m=float(clearance), feasible=feasible, runtime_s=runtime,
                convergence=convergence, margin_m=margin, shortcut=settings.shortcut and feasible,
                unshortened_length_m=path_length_m(raw), reason=reason, evaluations=evaluations,
                restarts=restarts)


def _require_connected(scenario: Scenario, case, settings: PlannerSettings, margin: float) -> None:
    """Step 1's connectivity test: NoPathError at once when the free space separates start and goal."""
    if not connected(scenario, case, margin):
        raise NoPathError(f"{scenario.name} {case.id}: no collision-free path with {settings.algorithm} "
                          f"(margin {margin:g} m): the goal cannot be reached from the start, the "
                          "obstacles inflated by the margin separate them (exact free-space connectivity)")


def _optimise(scenario, case, settings: PlannerSettings, margin: float, seed: int):
    """Run the optimiser, then restart it while its path is not clear and tighten a restart's clear
    path (step 2 of the module docstring); returns (path, convergence of the last run, evaluations
    of all runs and the tightening, restarts)."""
    problem = _problem(scenario, case, settings, margin)
    evaluations = 0
    for attempt in range(settings.restarts + 1):
        # Restart k's seed is child k of the plan seed's SeedSequence (its spawn(restarts)[k]),
        # made only when the restart runs.
        rng = np.random.default_rng(seed if attempt == 0 else np.random.SeedSequence(seed, spawn_key=(attempt - 1,)))
        parameters = _restart_parameters(settings) if attempt else _first_parameters(settings)
        result = optimise(settings.algorithm, problem, bees=settings.bees, cycles=settings.cycles,
                          lp=settings.lp, rng=rng, parameters=parameters)
        evaluations += int(result.evaluations)
        path = np.asarray(problem.path(result.best), dtype=float)
        if path_is_clear(scenario, path, margin):
            if attempt:
                path, used = _tighten(scenario, problem, result.best, margin, seed)
                evaluations += used
            break
    return path, tuple(float(c) for c in result.convergence), evaluations, attempt


def _problem(scenario, case, settings: PlannerSettings, margin: float):
    """The case's PathProblem (step 2): in paper mode DEFAULT_WAYPOINTS (or settings.waypoints)
    and no guides; else guided by the case's distinct routes (roadmap.py), with the waypoints
    the optimum's bends need (at least DEFAULT_WAYPOINTS) unless settings.waypoints says."""
    waypoints = DEFAULT_WAYPOINTS if settings.waypoints is None else settings.waypoints
    if settings.paper or settings.algorithm not in ("habc", "abc"):
        return PathProblem.from_scenario(scenario, case, waypoints=waypoints, margin_m=margin,
                                         numpy_scores=settings.paper)
    guides = roadmap.guided_start(scenario, case, margin, settings.bees, settings.waypoints,
                                  at_least=DEFAULT_WAYPOINTS, most=MAX_PROBLEM_WAYPOINTS)
    if guides is not None:
        waypoints = guides.shape[1] // 2
    return PathProblem.from_scenario(scenario, case, waypoints=waypoints, margin_m=margin, guides=guides,
                                     ellipse_edges=FINE_ELLIPSE_EDGES, numpy_scores=False)


def _tighten(scenario, problem, best: np.ndarray, margin: float, seed: int) -> tuple[np.ndarray, int]:
    """Step 2's tightening of a restart run's clear path: (the tightened path if clear and shorter,
    else the path; evaluations used). Its seed is the plan seed's child after every restart's."""
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(MAX_RESTARTS,)))
    parameters = lahc.LAHCParameters(patience=TIGHTEN_PATIENCE)
    refined, used = lahc.refine(problem, problem.score(best[None, :]), parameters, rng, TIGHTEN_ITERATIONS)
    path = np.asarray(problem.path(best), dtype=float)
    candidate = np.asarray(problem.path(refined.x[0]), dtype=float)
    if path_length_m(candidate) < path_length_m(path) and path_is_clear(scenario, candidate, margin):
        return candidate, used
    return path, used


def _first_parameters(settings: PlannerSettings):
    """The optimiser's parameters for the first run (None: the paper's, from bees and lp)."""
    if settings.paper or settings.algorithm == "lahc":
        return None
    bees = abc.ABCParameters(bees=settings.bees, keep_best=True)
    if settings.algorithm == "abc":
        return bees
    refiner = lahc.LAHCParameters(patience=GUIDED_LAHC_PATIENCE, draws="per_move")
    return habc.HABCParameters(abc=bees, lp=settings.lp, lahc=refiner)


def _restart_parameters(settings: PlannerSettings):
    """The optimiser's parameters for a restart run (None: its defaults, as for LAHC)."""
    bees = abc.ABCParameters(bees=settings.bees, selection=RESTART_SELECTION, vias=RESTART_VIAS)
    if settings.algorithm == "abc":
        return bees
    if settings.algorithm == "habc":
        return habc.HABCParameters(abc=bees, lp=settings.lp)
    return None


def shortcut_path(scenario: Scenario, waypoints, margin_m: float) -> np.ndarray:
    """Greedy farthest-visible simplification: from each kept waypoint, jump to the last later
    waypoint whose straight segment is clear. Keeps start and goal; never lengthens the path;
    a segment of the input that is not clear is kept as it is. A path of up to SHORTCUT_ALL_PAIRS
    segment pairs has all of them tested in one exact-geometry call (each call costs ~30 segment
    tests; the paper map's paths need ~10 calls one by one), a longer one row by row."""
    p = np.asarray(waypoints, dtype=float)
    n = len(p)
    clear = np.zeros((n, n), dtype=bool)
    if n * (n - 1) // 2 <= SHORTCUT_ALL_PAIRS:
        first, later = np.triu_indices(n, k=1)
        clear[first, later] = segments_clear(scenario, p[first], p[later], margin_m)
    kept = [0]
    i = 0
    while i < n - 1:
        if n * (n - 1) // 2 > SHORTCUT_ALL_PAIRS:
            clear[i, i + 1:] = segments_clear(scenario, np.repeat(p[i:i + 1], n - 1 - i, axis=0), p[i + 1:], margin_m)
        visible = np.flatnonzero(clear[i, i + 1:])
        i = i + 1 + int(visible[-1]) if len(visible) else i + 1
        kept.append(i)
    return p[kept]


def require_feasible(plan: Plan) -> Plan:
    """The plan itself when feasible; otherwise NoPathError saying why (exit code 3)."""
    if not plan.feasible:
        raise NoPathError(f"{plan.scenario} {plan.case}: no collision-free path with {plan.algorithm} "
                          f"(margin {plan.margin_m:g} m): {plan.reason}")
    return plan
