"""The bench's unit of work: one seeded planning run, and the rows it produces.

A :class:`Task` is one optimiser run on one case. Its seed comes from :func:`derive_seed` over
(base seed, scenario, case, algorithm, run, margin) and nothing else, so every executor and worker
count gives the same results, and runs that differ only in the shortcut pass or in a swept
setting share their random numbers (paired comparisons).

One task can yield two rows: the planner runs without the shortcut pass (the paper-faithful path)
and, when the shortcut variant is wanted too, the bench applies the planning core's own
``shortcut_path`` to that path, exactly as ``plan()`` does with ``shortcut=True`` (only a feasible
path is shortcut). The two rows are the same optimiser run seen with and without the pass.
"""
from __future__ import annotations

import hashlib
import time
from dataclasses import dataclass, field, replace
from typing import Callable

import numpy as np

from ..errors import NoPathError
from ..geometry import path_length_m
from ..planning.plan import Plan, PlannerSettings, shortcut_path
from ..scenario import Scenario

Planner = Callable  # (scenario, case_id, PlannerSettings, seed) -> Plan

CORE_ALGORITHMS = ("abc", "habc", "lahc", "exact")
CONVERGED_REL_TOL = 1e-3  # a cycle has converged when its best cost is within 0.1 % of the final best
TRACE_POINTS = 101  # convergence curves are kept at this many cycles for the figures

COLUMNS = ("scenario", "case", "algorithm", "variant", "run", "seed", "length_m", "feasible",
           "runtime_s", "cycles_to_converge", "unshortened_length_m", "margin_m", "shortcut",
           "bees", "cycles", "waypoints", "lp", "time_limit_s", "restarts", "max_restarts", "paper")


def derive_seed(base_seed: int, scenario: str, case: str, algorithm: str, run: int,
                margin_m: float) -> int:
    """A 63-bit seed from numpy's SeedSequence over a SHA-256 of the run's identity (stable across
    processes, machines and Python versions, unlike ``hash()``)."""
    identity = f"{scenario}|{case}|{algorithm}|{run}|{margin_m:.6g}".encode()
    words = np.frombuffer(hashlib.sha256(identity).digest(), dtype="<u4")
    state = np.random.SeedSequence([int(base_seed), *map(int, words)]).generate_state(1, np.uint64)
    return int(state[0] >> np.uint64(1))


@dataclass(frozen=True)
class Variant:
    """The settings a row was run with, apart from case, algorithm and run. ``overrides`` are the
    swept PlannerSettings fields, as (name, value) pairs in sweep order."""

    margin_m: float
    shortcut: bool
    overrides: tuple[tuple[str, float | int], ...] = ()

    @property
    def label(self) -> str:
        parts = [f"margin={self.margin_m:g}", f"shortcut={'on' if self.shortcut else 'off'}"]
        parts += [f"{name}={value:g}" for name, value in self.overrides]
        return " ".join(parts)

    @property
    def base(self) -> "Variant":
        """The same variant without sweep overrides (where the exact reference lives)."""
        return replace(self, overrides=())


@dataclass(frozen=True)
class Task:
    """One planning run; ``shortcuts`` lists the shortcut settings whose rows it must produce."""

    scenario: str
    case: str
    algorithm: str
    run: int
    seed: int
    margin_m: float
    shortcuts: tuple[bool, ...]
    bees: int
    cycles: int
    waypoints: int | None
    lp: float
    overrides: tuple[tuple[str, float | int], ...] = ()
    time_limit_s: float | None = None  # peers only: wall time per plan
    max_restarts: int | None = None  # plan()'s reruns after a path that is not clear; None = its default
    paper: bool = False  # PlannerSettings.paper: the paper's optimiser (random start, fixed waypoints)

    def variant(self, shortcut: bool) -> Variant:
        return Variant(self.margin_m, shortcut, self.overrides)

    def keys(self) -> list[tuple[str, str, str, int]]:
        return [(self.case, self.algorithm, self.variant(s).label, self.run) for s in self.shortcuts]


@dataclass
class RunResult:
    """The rows of one task and, per row, what the figures need (convergence, waypoints)."""

    rows: list[dict]
    traces: list[dict] = field(default_factory=list)


def run_chunk(planner: Planner, scenario: Scenario, tasks: list[Task]) -> list[RunResult]:
    """Run tasks one after the other (a worker's share); module-level so it pickles."""
    return [run_task(planner, scenario, task) for task in tasks]


def run_task(planner: Planner, scenario: Scenario, task: Task) -> RunResult:
    plan = _call_planner(planner, scenario, task)
    raw = np.asarray(plan.waypoints, dtype=float)
    converge = cycles_to_converge(plan.convergence)
    curve = _thin_curve(plan.convergence)
    result = RunResult(rows=[])
    for shortcut in task.shortcuts:
        path, extra_s = raw, 0.0
        if shortcut and plan.feasible:
            began = time.perf_counter()
            path = shortcut_path(scenario, raw, task.margin_m)
            extra_s = time.perf_counter() - began
        variant = task.variant(shortcut)
        row = {
            "scenario": task.scenario, "case": task.case, "algorithm": task.algorithm,
            "variant": variant.label, "run": task.run, "seed": task.seed,
            "length_m": path_length_m(path), "feasible": bool(plan.feasible),
            "runtime_s": plan.runtime_s + extra_s, "cycles_to_converge": converge,
            "unshortened_length_m": plan.unshortened_length_m, "margin_m": task.margin_m,
            "shortcut": shortcut, "bees": task.bees, "cycles": task.cycles,
            "waypoints": task.waypoints, "lp": task.lp, "time_limit_s": task.time_limit_s,
            "restarts": int(getattr(plan, "restarts", 0)), "max_restarts": task.max_restarts,
            "paper": task.paper,
        }
        result.rows.append(row)
        result.traces.append({"case": task.case, "algorithm": task.algorithm,
                              "variant": variant.label, "run": task.run,
                              "convergence": curve, "waypoints": path.round(6).tolist()})
    return result


def _call_planner(planner: Planner, scenario: Scenario, task: Task):
    """The planner's raw path (no shortcut pass) for the task's settings."""
    if task.algorithm not in CORE_ALGORITHMS:
        from .peers import plan_peer

        return plan_peer(scenario, task.case, task.algorithm, margin_m=task.margin_m,
                         time_limit_s=task.time_limit_s or 0.1, seed=task.seed)
    settings = PlannerSettings(algorithm=task.algorithm, bees=task.bees, cycles=task.cycles,
                               waypoints=task.waypoints, shortcut=False, margin_m=task.margin_m,
                               lp=task.lp, paper=task.paper, **({} if task.max_restarts is None
                                              else {"restarts": task.max_restarts}))
    try:
        return planner(scenario, task.case, settings, task.seed)
    except NoPathError as error:  # an unreachable goal: an infeasible row, the bench goes on
        case = scenario.case(task.case)
        ends = (tuple(map(float, case.start)), tuple(map(float, case.goal)))
        return Plan(scenario=scenario.name, case=task.case, algorithm=task.algorithm, seed=task.seed,
                    waypoints=ends, length_m=path_length_m(ends), min_clearance_m=0.0, feasible=False,
                    runtime_s=0.0, convergence=(), margin_m=task.margin_m, shortcut=False,
                    unshortened_length_m=path_length_m(ends), reason=str(error))


def cycles_to_converge(convergence) -> int | None:
    """The first cycle (1-based) whose best cost is within CONVERGED_REL_TOL of the final best."""
    curve = np.asarray(convergence, dtype=float)
    if curve.size == 0:
        return None
    final = curve[-1]
    close = curve <= final + CONVERGED_REL_TOL * abs(final)
    return int(np.argmax(close)) + 1


def _thin_curve(convergence) -> list[list[float]]:
    """The convergence curve at most TRACE_POINTS cycles, as [cycle, best] pairs (1-based)."""
    curve = np.asarray(convergence, dtype=float)
    if curve.size == 0:
        return []
    index = np.unique(np.linspace(0, curve.size - 1, min(TRACE_POINTS, curve.size)).round().astype(int))
    return [[int(i) + 1, float(f"{curve[i]:.7g}")] for i in index]
