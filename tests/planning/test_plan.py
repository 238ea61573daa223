"""plan(): settings validation, exact validation, the shortcut pass, infeasible results, determinism."""
from __future__ import annotations

import math

import numpy as np
import pytest

from habc_mission.errors import InputError, NoPathError, ScenarioError
from habc_mission.geometry import path_is_clear, path_length_m
from habc_mission.planning import plan as plan_module
from habc_mission.planning.exact import shortest_path
from habc_mission.planning.plan import PlannerSettings, plan, require_feasible, shortcut_path
from habc_mission.scenario import bundled_scenarios, load_scenario, scenario_from_dict


@pytest.fixture(scope="module")
def paper():
    return load_scenario(bundled_scenarios()["paper"])


@pytest.fixture(scope="module")
def open_square():
    """One square (0..2, 0..2); case 'beside' has a clear straight line, 'across' does not."""
    return scenario_from_dict({
        "name": "open", "origin": {"lat": 0.0, "lon": 0.0, "alt": 0.0},
        "bounds": {"min": [-4.0, -4.0], "max": [6.0, 6.0]}, "flight": {"margin": 0.3},
        "obstacles": [{"name": "square", "polygon": [[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [0.0, 2.0]]}],
        "cases": [{"id": "beside", "start": [-1.0, -1.0], "goal": [-1.0, 4.0]},
                  {"id": "across", "start": [-1.0, 1.0], "goal": [3.0, 1.0]}],
    }, source="open")


# ------------------------------------------------------------------ settings

@pytest.mark.parametrize("field, value, words", [
    ("algorithm", "pso", "algorithm (--algorithm) must be one of habc, abc, lahc, exact, got 'pso'"),
    ("bees", 1, "bees (--bees) must be an integer from 2 to 100000, got 1"),
    ("bees", 2.5, "bees (--bees) must be an integer"),
    ("bees", True, "bees (--bees) must be an integer"),
    ("cycles", 0, "cycles (--cycles) must be an integer from 1 to 1000000, got 0"),
    ("waypoints", 0, "waypoints (--waypoints) must be an integer from 1 to 64, got 0"),
    ("waypoints", 500, "waypoints (--waypoints) must be an integer from 1 to 64, got 500"),
    ("margin_m", -0.1, "margin_m (--margin) must be a finite number >= 0 metres, got -0.1"),
    ("margin_m", math.inf, "margin_m (--margin) must be a finite number >= 0"),
    ("margin_m", math.nan, "margin_m (--margin) must be a finite number >= 0"),
    ("lp", 1.5, "lp must be a probability from 0 to 1, got 1.5"),
    ("shortcut", "yes", "shortcut must be True or False"),
])
def test_settings_are_validated(field, value, words):
    with pytest.raises(InputError) as caught:
        PlannerSettings(**{field: value})
    assert str(caught.value) == words or str(caught.value).startswith(words)


def test_negative_seed_is_bad_input(paper):
    with pytest.raises(InputError, match=r"seed \(--seed\)"):
        plan(paper, "case1", PlannerSettings(algorithm="exact"), seed=-1)


# ------------------------------------------------------------------ the shortcut pass

def test_shortcut_keeps_clear_and_never_lengthens(paper):
    rng = np.random.default_rng(7)
    lo, hi = np.array(paper.bounds_min), np.array(paper.bounds_max)
    checked = 0
    for _ in range(600):  # random walks; the clear ones are shortened
        steps = rng.normal(scale=1.5, size=(int(rng.integers(3, 9)), 2))
        path = np.clip(rng.uniform(lo, hi) + np.cumsum(steps, axis=0), lo, hi)
        if not path_is_clear(paper, path, 0.2):
            continue
        short = shortcut_path(paper, path, 0.2)
        assert path_is_clear(paper, short, 0.2)
        assert path_length_m(short) <= path_length_m(path) + 1e-12
        assert np.array_equal(short[0], path[0]) and np.array_equal(short[-1], path[-1])
        assert all(any(np.array_equal(p, q) for q in path) for p in short)  # only drops waypoints
        checked += 1
    assert checked >= 50


def test_shortcut_drops_a_detour(open_square):
    detour = np.array([[-1.0, -1.0], [-3.0, 0.0], [-2.0, 3.0], [-1.0, 4.0]])
    assert np.array_equal(shortcut_path(open_square, detour, 0.3), detour[[0, -1]])
    # a waypoint needed to get around the square is kept
    around = np.array([[-1.0, 1.0], [-0.5, 2.5], [2.5, 2.5], [3.0, 1.0]])
    assert len(shortcut_path(open_square, around, 0.3)) == 4


# ------------------------------------------------------------------ exact through plan()

def test_exact_plans_on_every_paper_case(paper):
    for case in paper.cases:
        result = plan(paper, case.id, PlannerSettings(algorithm="exact"))
        assert result.feasible and result.reason == ""
        assert result.waypoints[0] == case.start and result.waypoints[-1] == case.goal
        assert result.length_m == pytest.approx(path_length_m(shortest_path(paper, case, 0.2)), abs=1e-9)
        assert result.length_m <= result.unshortened_length_m + 1e-12
        assert result.min_clearance_m >= 0.2
        assert result.margin_m == 0.2 and result.seed is None and result.convergence == ()
        assert result.runtime_s > 0
        assert require_feasible(result) is result


def test_margin_override(paper):
    result = plan(paper, "case6", PlannerSettings(algorithm="exact", margin_m=0.0))
    assert result.margin_m == 0.0 and result.length_m == pytest.approx(12.74, abs=2e-3)


def test_plan_json_fields(paper):
    data = plan(paper, "case3", PlannerSettings(algorithm="exact")).to_json()
    for key in ("scenario", "case", "algorithm", "seed", "waypoints", "length_m", "min_clearance_m",
                "feasible", "runtime_s", "convergence", "margin_m", "shortcut", "unshortened_length_m",
                "reason"):
        assert key in data
    assert data["waypoints"][0] == [5.0, 6.0] and data["waypoints"][-1] == [6.0, -4.0]


# ------------------------------------------------------------------ infeasible is reported, never repaired

def _fake_optimiser(path):
    def fake(scenario, case, settings, margin, seed):
        return np.asarray(path, dtype=float), (3.0, 2.0), 42, 0
    return fake


def test_infeasible_optimiser_path_is_reported_not_repaired(open_square, monkeypatch):
    # start -> a point inside the square -> goal: dropping the middle waypoint would be clear,
    # but plan() must report the path it was given as infeasible instead of "fixing" it.
    bad = [[-1.0, -1.0], [1.0, 1.0], [-1.0, 4.0]]
    monkeypatch.setattr(plan_module, "_optimise", _fake_optimiser(bad))
    result = plan(open_square, "beside", PlannerSettings(algorithm="habc"), seed=1)
    assert not result.feasible
    assert result.waypoints == tuple(map(tuple, bad)) and not result.shortcut
    assert result.reason == "segment 0 touches obstacle 'square' inflated by the margin 0.3 m"
    assert result.min_clearance_m == 0.0 and result.convergence == (3.0, 2.0)
    with pytest.raises(NoPathError, match=r"open beside: no collision-free path with habc .*square"):
        require_feasible(result)


def test_endpoint_inside_margin_is_bad_input_without_running(paper, monkeypatch):
    # Issue 12: the scenario file's rule for cases (exit 2), not an infeasible plan (exit 3).
    def boom(*args):
        raise AssertionError("the optimiser must not run")
    monkeypatch.setattr(plan_module, "_optimise", boom)
    expected = r"start: \[3.5, 5.0\] is 0.224 m from obstacle 'pentagon', closer than the margin \(--margin\) 0.3 m"
    with pytest.raises(ScenarioError, match=expected):
        plan(paper, "case11", PlannerSettings(margin_m=0.3), seed=0)
    with pytest.raises(ScenarioError, match=expected):
        plan(paper, "case11", PlannerSettings(algorithm="exact", margin_m=0.3))


def test_unknown_case_is_bad_input(paper):
    with pytest.raises(InputError, match=r"unknown case 'case12' \(valid: case1, case2"):
        plan(paper, "case12", PlannerSettings(algorithm="exact"))


# ------------------------------------------------------------------ with the optimisers

@pytest.mark.parametrize("algorithm", ["habc", "abc", "lahc"])
def test_same_seed_same_path(paper, algorithm):
    for settings in (PlannerSettings(algorithm=algorithm, cycles=60),
                     PlannerSettings(algorithm=algorithm, cycles=60, paper=True)):
        first = plan(paper, "case2", settings, seed=5)
        again = plan(paper, "case2", settings, seed=5)
        assert first.waypoints == again.waypoints and first.convergence == again.convergence
        assert first.seed == 5 and len(first.convergence) == 60
    # (a guided colony may keep its seeded best for 60 cycles whatever the seed; a random one not)
    assert plan(paper, "case2", settings, seed=6).convergence != first.convergence


def test_drawn_seed_is_recorded_and_repeats(paper):
    settings = PlannerSettings(cycles=30)
    first = plan(paper, "case3", settings)
    assert isinstance(first.seed, int)
    assert plan(paper, "case3", settings, seed=first.seed).waypoints == first.waypoints


def test_habc_feasible_on_every_paper_case(paper):
    for case in paper.cases:
        result = plan(paper, case.id, PlannerSettings(), seed=1)
        assert result.feasible, (case.id, result.reason)
        assert path_is_clear(paper, result.waypoints, 0.2) and result.min_clearance_m >= 0.2
        assert result.waypoints[0] == case.start and result.waypoints[-1] == case.goal
        assert result.length_m <= result.unshortened_length_m + 1e-12
        # no clear path is shorter than the exact optimum
        assert result.length_m >= path_length_m(shortest_path(paper, case, 0.2)) - 1e-4
        assert len(result.convergence) == 500
        assert all(b <= a for a, b in zip(result.convergence, result.convergence[1:]))


def test_no_shortcut_returns_the_optimiser_path(paper):
    result = plan(paper, "case1", PlannerSettings(shortcut=False), seed=2)
    assert result.feasible and not result.shortcut
    assert result.length_m == result.unshortened_length_m
    assert len(result.waypoints) == 2 + plan_module_default_waypoints()


def plan_module_default_waypoints() -> int:
    from habc_mission.planning.problem import DEFAULT_WAYPOINTS
    return DEFAULT_WAYPOINTS


# ------------------------------------------------------------------ bounded restarts

@pytest.fixture(scope="module")
def slalom():
    return load_scenario(bundled_scenarios()["slalom"])


def test_restart_runs_from_spawned_seeds_until_clear(slalom, monkeypatch):
    # zigzag seed 1: the first run of the paper's optimiser leaves a wall crossed; the restarts
    # find a clear path.
    calls = []
    real = plan_module._restart_parameters

    def spy(settings):
        calls.append(settings)
        return real(settings)
    monkeypatch.setattr(plan_module, "_restart_parameters", spy)
    result = plan(slalom, "zigzag", PlannerSettings(paper=True), seed=1)
    assert result.feasible and result.restarts == len(calls) >= 1
    assert path_is_clear(slalom, result.waypoints, slalom.margin_m)
    again = plan(slalom, "zigzag", PlannerSettings(paper=True), seed=1)
    assert again.waypoints == result.waypoints and again.restarts == result.restarts
    assert again.to_json()["restarts"] == result.restarts


def test_without_restarts_an_unclear_path_is_reported(slalom):
    result = plan(slalom, "zigzag", PlannerSettings(restarts=0, paper=True), seed=1)
    assert not result.feasible and result.restarts == 0 and "touches obstacle" in result.reason


def test_restarts_are_bounded_and_said(slalom):
    result = plan(slalom, "zigzag", PlannerSettings(cycles=2, restarts=3, paper=True), seed=1)
    assert not result.feasible and result.restarts == 3
    assert result.reason.endswith("(after 4 runs: the first and 3 restarts)")
    assert len(result.convergence) == 2


def test_a_clear_first_run_is_not_restarted(paper):
    with_restarts = plan(paper, "case4", PlannerSettings(), seed=3)
    without = plan(paper, "case4", PlannerSettings(restarts=0), seed=3)
    assert with_restarts.restarts == 0 and with_restarts.waypoints == without.waypoints


def test_restarts_setting_is_validated():
    with pytest.raises(InputError, match=r"restarts \(--restarts\) must be an integer from 0 to 1000, got -1"):
        PlannerSettings(restarts=-1)


def test_runtime_excludes_loading_the_kernels(paper, monkeypatch):
    # A fake clock that warm_up() advances by 100 s: plan() must warm up before its timer starts.
    clock = [0.0]

    class FakeTime:
        @staticmethod
        def perf_counter():
            clock[0] += 0.001
            return clock[0]

    def slow_warm_up():
        clock[0] += 100.0
    monkeypatch.setattr(plan_module, "time", FakeTime)
    monkeypatch.setattr(plan_module, "warm_up", slow_warm_up)
    result = plan(paper, "case1", PlannerSettings(cycles=5), seed=1)
    assert clock[0] > 100.0 and result.runtime_s < 1.0


def test_tightening_keeps_only_a_clear_shorter_path(open_square, monkeypatch):
    from habc_mission.planning import lahc
    from habc_mission.planning.problem import PathProblem

    problem = PathProblem.from_scenario(open_square, open_square.case("across"), waypoints=1)
    around = np.array([1.0, 5.0])  # (-1, 1) -> (1, 5) -> (3, 1): 0.45 m from the square
    through = np.array([1.0, 1.0])  # the straight line through the square: shorter, not clear

    def fake_refine(problem, solution, parameters, rng, iterations=None):
        return problem.score(through[None, :]), 7
    monkeypatch.setattr(lahc, "refine", fake_refine)
    path, used = plan_module._tighten(open_square, problem, around, 0.3, seed=1)
    assert used == 7 and path.tolist() == [[-1.0, 1.0], [1.0, 5.0], [3.0, 1.0]]
    monkeypatch.undo()
    path, used = plan_module._tighten(open_square, problem, around, 0.3, seed=1)
    assert path_length_m(path) < path_length_m(problem.path(around)) and path_is_clear(open_square, path, 0.3)


def test_shortcut_of_the_raw_plan_is_the_plan_with_restarts_too(slalom):
    # the bench derives its shortcut rows this way (tightening is part of a restart run)
    raw = plan(slalom, "zigzag", PlannerSettings(shortcut=False, paper=True), seed=1)
    full = plan(slalom, "zigzag", PlannerSettings(paper=True), seed=1)
    assert raw.restarts == full.restarts >= 1 and raw.feasible
    assert tuple(map(tuple, shortcut_path(slalom, raw.waypoints, slalom.margin_m))) == full.waypoints
    assert full.unshortened_length_m == raw.length_m


# ------------------------------------------------------------------ unreachable goals fail fast

@pytest.fixture(scope="module")
def split():
    """A wall across the map with a 0.4 m gap: passable at margin 0.1, closed at margin 0.3."""
    return scenario_from_dict({
        "name": "split", "origin": {"lat": 0.0, "lon": 0.0, "alt": 0.0},
        "bounds": {"min": [0.0, 0.0], "max": [10.0, 6.0]}, "flight": {"margin": 0.3},
        "obstacles": [{"name": "lower", "polygon": [[4.0, 0.0], [5.0, 0.0], [5.0, 3.0], [4.0, 3.0]]},
                      {"name": "upper", "polygon": [[4.0, 3.4], [5.0, 3.4], [5.0, 6.0], [4.0, 6.0]]}],
        "cases": [{"id": "across", "start": [1.0, 1.0], "goal": [9.0, 5.0]},
                  {"id": "same-side", "start": [1.0, 1.0], "goal": [2.0, 5.0]}],
    }, source="split")


@pytest.mark.parametrize("algorithm", ["habc", "abc", "lahc", "exact"])
def test_unreachable_goal_raises_before_any_optimiser_runs(split, monkeypatch, algorithm):
    def boom(*args):
        raise AssertionError("the optimiser must not run")
    monkeypatch.setattr(plan_module, "_optimise", boom)
    with pytest.raises(NoPathError, match=r"split across: .*goal cannot be reached from the start.*separate them"):
        plan(split, "across", PlannerSettings(algorithm=algorithm), seed=0)
    assert shortest_path(split, split.case("across"), 0.3) is None  # the exact planner agrees


def test_a_goal_reachable_through_the_gap_is_planned(split):
    result = plan(split, "across", PlannerSettings(margin_m=0.1), seed=0)
    assert result.feasible and path_is_clear(split, result.waypoints, 0.1)
    assert plan(split, "same-side", PlannerSettings(cycles=50), seed=0).feasible  # same piece: runs


def test_connectivity_is_exact_free_space(split):
    from habc_mission.planning.exact import connected

    assert not connected(split, split.case("across"), 0.3)
    assert connected(split, split.case("across"), 0.1)
    assert connected(split, split.case("same-side"), 0.3)


# ------------------------------------------------------------------ paper mode and the guided default

def test_paper_mode_reproduces_the_plans_from_before_it_existed():
    """Reference plans written by the commit before the paper mode (and the speed-ups): the same
    seeds must give the same waypoints, cost history end, evaluations and restarts."""
    import json
    from pathlib import Path

    reference = json.loads((Path(__file__).parent / "data" / "paper_mode_reference.json").read_text())
    for run in reference["runs"]:
        scenario = load_scenario(bundled_scenarios()[run["scenario"]])
        settings = PlannerSettings(algorithm=run["algorithm"], margin_m=run["margin_m"], shortcut=False, paper=True)
        result = plan(scenario, run["case"], settings, seed=run["seed"])
        assert [list(w) for w in result.waypoints] == run["waypoints"], run["case"]
        assert result.convergence[-1] == run["final_cost"]
        assert (result.evaluations, result.restarts) == (run["evaluations"], run["restarts"])


def test_default_mode_starts_from_the_roadmap_and_sizes_the_waypoints(slalom, monkeypatch):
    from habc_mission.planning import roadmap

    calls = []
    real = roadmap.distinct_routes

    def spy(*args, **kwargs):
        calls.append(args)
        return real(*args, **kwargs)
    monkeypatch.setattr(roadmap, "distinct_routes", spy)
    roadmap._guided_start.cache_clear()  # the guides are cached per map and case: build them here
    guided = plan(slalom, "zigzag", PlannerSettings(shortcut=False), seed=1)
    assert len(calls) == 1 and guided.feasible and guided.restarts == 0
    route = real(slalom, slalom.case("zigzag"), slalom.margin_m, 1)[0]
    assert len(guided.waypoints) - 2 == roadmap.waypoints_for(route, slalom.margin_m, plan_module_default_waypoints())
    calls.clear()
    paper_run = plan(slalom, "zigzag", PlannerSettings(shortcut=False, paper=True), seed=1)
    assert not calls and len(paper_run.waypoints) == 2 + plan_module_default_waypoints()
    fixed = plan(slalom, "zigzag", PlannerSettings(shortcut=False, waypoints=13, cycles=20), seed=1)
    assert len(fixed.waypoints) == 15  # an explicit count wins


def test_paper_setting_is_validated():
    with pytest.raises(InputError, match="paper must be True or False"):
        PlannerSettings(paper="yes")


@pytest.mark.parametrize("case_id, seed, length_m", [
    # plan() at --paper settings on main before the scaling work (5785ee3), to the last bit: the
    # spatial indexes, the compiled graph and the grid must leave the paper's experiment unchanged
    ("case1", 0, 11.182303977035055), ("case4", 1, 12.553309015552177),
    ("case8", 0, 10.570626442320776), ("case10", 1, 7.9932880587663355),
])
def test_paper_mode_plans_are_bit_identical_to_before_the_scaling_work(paper, case_id, seed, length_m):
    result = plan(paper, case_id, PlannerSettings(paper=True, margin_m=0.0, shortcut=False), seed=seed)
    assert result.length_m == length_m
