"""Contract tests run over every optimiser and every case of every bundled scenario (STYLE.md 10):
a path reported feasible never collides, the best cost never increases, the same seed gives the same
plan, the path runs from the case's start to its goal, and its length is the sum of its segments.
Small budgets keep it fast; feasibility is required of HABC with its defaults (two seeds a case)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from habc_mission.geometry import path_is_clear, path_length_m
from habc_mission.planning.plan import PlannerSettings, plan
from habc_mission.planning.problem import PathProblem
from habc_mission.planning.registry import ALGORITHMS, optimise
from habc_mission.scenario import bundled_scenarios, load_scenario

SCENARIOS = {name: load_scenario(path) for name, path in bundled_scenarios().items()}
CASES = [(name, case.id) for name, scenario in SCENARIOS.items() for case in scenario.cases]
SMALL = {"bees": 8, "cycles": 25}


def check_path(scenario, case_id, result):
    case = scenario.case(case_id)
    assert result.waypoints[0] == case.start and result.waypoints[-1] == case.goal
    points = np.asarray(result.waypoints)
    segments = sum(math.dist(a, b) for a, b in zip(points[:-1], points[1:]))
    assert result.length_m == pytest.approx(segments, rel=1e-12, abs=1e-12)
    assert result.length_m == pytest.approx(path_length_m(points), rel=1e-12)
    assert result.length_m <= result.unshortened_length_m + 1e-12
    if result.feasible:
        assert path_is_clear(scenario, points, result.margin_m)
        assert result.min_clearance_m >= result.margin_m - 1e-9
    else:
        assert result.reason
    assert all(b <= a for a, b in zip(result.convergence, result.convergence[1:]))


@pytest.mark.parametrize("algorithm", ALGORITHMS)
@pytest.mark.parametrize("name, case_id", CASES)
def test_optimiser_contract(name, case_id, algorithm):
    scenario = SCENARIOS[name]
    problem = PathProblem.from_scenario(scenario, scenario.case(case_id))
    runs = [optimise(algorithm, problem, rng=np.random.default_rng(7), **SMALL) for _ in range(2)]
    first, again = runs
    assert np.array_equal(first.best, again.best) and first.convergence == again.convergence
    assert len(first.convergence) == SMALL["cycles"]
    assert all(b <= a for a, b in zip(first.convergence, first.convergence[1:]))
    assert first.best_cost == pytest.approx(problem.cost(first.best[None])[0], rel=1e-9)
    assert first.best_cost == first.convergence[-1]
    path = problem.path(first.best)
    assert tuple(path[0]) == scenario.case(case_id).start and tuple(path[-1]) == scenario.case(case_id).goal
    if first.best_cost <= path_length_m(path) * (1 + 1e-12):  # the cost model calls it clear (E = 0)
        assert path_is_clear(scenario, path, scenario.margin_m)

    settings = PlannerSettings(algorithm=algorithm, restarts=1, **SMALL)
    planned = plan(scenario, case_id, settings, seed=3)
    check_path(scenario, case_id, planned)
    assert plan(scenario, case_id, settings, seed=3).waypoints == planned.waypoints


@pytest.mark.parametrize("name, case_id", CASES)
def test_habc_defaults_find_a_clear_path(name, case_id):
    scenario = SCENARIOS[name]
    for seed in (11, 12):
        result = plan(scenario, case_id, PlannerSettings(), seed=seed)
        assert result.feasible, (name, case_id, seed, result.reason)
        check_path(scenario, case_id, result)
        assert len(result.convergence) == PlannerSettings().cycles
