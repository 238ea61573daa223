"""Contract tests over every optimiser (abc, lahc, habc) and their parameters."""
from __future__ import annotations

import numpy as np
import pytest

from habc_mission.errors import InputError
from habc_mission.geometry import path_is_clear
from habc_mission.planning import habc, lahc
from habc_mission.planning.abc import ABCParameters
from habc_mission.planning.habc import HABC, HABCParameters
from habc_mission.planning.lahc import LAHCParameters
from habc_mission.planning.optimizer import run
from habc_mission.planning.problem import PathProblem
from habc_mission.planning.registry import ALGORITHMS, optimise
from habc_mission.scenario import scenario_from_dict

CYCLES = 60


@pytest.fixture(scope="module")
def simple():
    """One block between start and goal: the straight line is blocked, both detours are short."""
    scenario = scenario_from_dict({
        "name": "simple", "origin": {"lat": 0.0, "lon": 0.0, "alt": 0.0},
        "bounds": {"min": [-4.0, -4.0], "max": [4.0, 4.0]}, "flight": {"margin": 0.2},
        "obstacles": [{"name": "block", "polygon": [[-0.5, -1.0], [0.5, -1.0], [0.5, 1.0], [-0.5, 1.0]]},
                      {"name": "post", "circle": {"center": [2.0, 2.5], "radius": 0.5}}],
        "cases": [{"id": "c", "start": [-3.0, 0.2], "goal": [3.0, -0.1]}],
    })
    return scenario, PathProblem.from_scenario(scenario, scenario.case("c"), waypoints=3)


@pytest.mark.parametrize("name", ALGORITHMS)
def test_each_optimiser_beats_random_search_with_the_same_budget(simple, name):
    scenario, problem = simple
    for seed in range(3):
        result = optimise(name, problem, cycles=CYCLES, rng=np.random.default_rng(seed))
        random = problem.cost(problem.uniform_colony(result.evaluations, np.random.default_rng(100 + seed))).min()
        assert result.best_cost < random
        assert path_is_clear(scenario, problem.path(result.best), 0.2)


@pytest.mark.parametrize("name", ALGORITHMS)
def test_same_seed_same_result_and_history_never_increases(simple, name):
    _, problem = simple
    a = optimise(name, problem, cycles=CYCLES, rng=np.random.default_rng(7))
    b = optimise(name, problem, cycles=CYCLES, rng=np.random.default_rng(7))
    c = optimise(name, problem, cycles=CYCLES, rng=np.random.default_rng(8))
    assert np.array_equal(a.best, b.best) and a.convergence == b.convergence and a.evaluations == b.evaluations
    assert not np.array_equal(a.best, c.best)
    history = np.array(a.convergence)
    assert len(history) == CYCLES and np.all(np.diff(history) <= 0)
    assert history[-1] == a.best_cost
    assert problem.cost(a.best[None, :])[0] == pytest.approx(a.best_cost, rel=1e-9)


def test_habc_refines_with_lahc_every_cycle_when_lp_is_one(simple, monkeypatch):
    _, problem = simple
    calls = []
    real = lahc.refine

    def counting(*args, **kwargs):
        calls.append(1)
        return real(*args, **kwargs)

    monkeypatch.setattr(habc.lahc, "refine", counting)
    optimiser = HABC(HABCParameters(lp=1.0, lahc=LAHCParameters(refine_iterations=3)))
    state = optimiser.init(problem, np.random.default_rng(0))
    for _ in range(10):
        optimiser.step(state)
    assert len(calls) == 10 and state.refinements == 10
    never = HABC(HABCParameters(lp=0.0))
    state = never.init(problem, np.random.default_rng(0))
    for _ in range(10):
        never.step(state)
    assert state.refinements == 0


def test_lahc_refinement_never_returns_a_worse_solution(simple):
    _, problem = simple
    rng = np.random.default_rng(4)
    for _ in range(5):
        start = problem.score(problem.spread_colony(1, rng))
        refined, used = lahc.refine(problem, start, LAHCParameters(), rng, iterations=20)
        assert refined.cost[0] <= start.cost[0] and used == 20 * LAHCParameters().neighbours


def test_run_loop_owns_the_cycles(simple):
    _, problem = simple
    result = run(HABC(), problem, cycles=5, rng=np.random.default_rng(0))
    assert len(result.convergence) == 5 and result.evaluations > 5 * 2 * 20


@pytest.mark.parametrize("make, field", [
    (lambda: ABCParameters(bees=1), "bees"),
    (lambda: ABCParameters(limit=0), "limit"),
    (lambda: ABCParameters(initialisation="grid"), "initialisation"),
    (lambda: ABCParameters(selection="best"), "selection"),
    (lambda: ABCParameters(vias=0), "vias"),
    (lambda: LAHCParameters(history=0), "history"),
    (lambda: LAHCParameters(neighbours=0), "neighbours"),
    (lambda: LAHCParameters(pull=1.5), "pull"),
    (lambda: LAHCParameters(step_min_m=0.0), "step_min_m"),
    (lambda: HABCParameters(lp=1.5), "lp"),
])
def test_parameters_are_checked_on_construction(make, field):
    with pytest.raises(InputError, match=field):
        make()


def test_optimise_rejects_unknown_names_and_bad_budgets(simple):
    _, problem = simple
    with pytest.raises(InputError, match="unknown algorithm"):
        optimise("pso", problem, rng=np.random.default_rng(0))
    with pytest.raises(InputError, match="cycles"):
        optimise("abc", problem, cycles=0, rng=np.random.default_rng(0))
    with pytest.raises(InputError, match="rng"):
        optimise("abc", problem, rng=42)


def test_compiled_phases_keep_every_source_scored_as_from_scratch(simple):
    """The ABC and LAHC kernels update per-segment terms in place; they must match a fresh score."""
    _, problem = simple
    optimiser = HABC(HABCParameters(lp=0.5, lahc=LAHCParameters(refine_iterations=20)))
    state = optimiser.init(problem, np.random.default_rng(5))
    for _ in range(40):
        optimiser.step(state)
    colony = state.abc.colony
    fresh = problem.score(colony.x)
    assert colony.cost == pytest.approx(fresh.cost, rel=1e-9)
    assert colony.seg_length == pytest.approx(fresh.seg_length, rel=1e-9)
    assert colony.seg_penalty == pytest.approx(fresh.seg_penalty, rel=1e-9, abs=1e-9)


def test_feasibility_first_selection_finds_a_clear_path(simple):
    """Deb's rules (lower E first, then shorter) instead of the paper's greedy selection on f."""
    scenario, problem = simple
    parameters = HABCParameters(abc=ABCParameters(selection="feasibility", vias=3))
    result = optimise("habc", problem, cycles=CYCLES, rng=np.random.default_rng(1), parameters=parameters)
    assert path_is_clear(scenario, problem.path(result.best), 0.2)
    assert np.all(np.diff(result.convergence) <= 0)


def test_lahc_patience_stops_a_refinement_early(simple):
    _, problem = simple
    start = problem.score(problem.spread_colony(1, np.random.default_rng(6)))
    full, used_full = lahc.refine(problem, start, LAHCParameters(), np.random.default_rng(0), iterations=400)
    short, used_short = lahc.refine(problem, start, LAHCParameters(patience=5), np.random.default_rng(0),
                                    iterations=400)
    assert used_short < used_full == 400 * LAHCParameters().neighbours
    assert full.cost[0] <= start.cost[0] and short.cost[0] <= start.cost[0]


def test_warm_up_changes_no_result(simple):
    from habc_mission.planning.registry import warm_up

    _, problem = simple
    before = optimise("habc", problem, cycles=10, rng=np.random.default_rng(3))
    warm_up()
    warm_up()
    after = optimise("habc", problem, cycles=10, rng=np.random.default_rng(3))
    assert np.array_equal(before.best, after.best) and before.convergence == after.convergence


def _numpy_cycle(problem, colony, trials, rng, feasibility_first):
    """ABC's employed and onlooker phases written with numpy draws, phase by phase (the reference
    the compiled cycle must reproduce bit for bit, so seeded paper runs keep their numbers)."""
    from habc_mission.planning.problem import fitness, onlooker_probabilities

    sn = colony.cost.shape[0]

    def search(rows):
        u = rng.random((3, rows.shape[0]))
        dims = (u[0] * problem.dimension).astype(np.intp)
        partners = ((u[1] * (sn - 1)).astype(np.intp) + rows + 1) % sn
        problem.greedy_moves(colony, rows, dims, partners, 2.0 * u[2] - 1.0, trials, feasibility_first)

    search(np.arange(sn))
    cumulative = np.cumsum(onlooker_probabilities(fitness(colony.cost)))
    search(np.minimum(np.searchsorted(cumulative, rng.random(sn) * cumulative[-1]), sn - 1))


@pytest.mark.parametrize("feasibility_first", [False, True])
def test_compiled_abc_cycle_draws_and_moves_as_the_numpy_phases(simple, feasibility_first):
    _, problem = simple
    for seed in range(3):
        start = problem.score(problem.spread_colony(9, np.random.default_rng(seed)))
        ours, theirs = start.take(np.arange(9)), start.take(np.arange(9))
        trials_ours, trials_theirs = np.zeros(9, np.int64), np.zeros(9, np.int64)
        rng_ours, rng_theirs = np.random.default_rng(seed + 10), np.random.default_rng(seed + 10)
        for _ in range(30):
            cheapest, most = problem.abc_cycle(ours, trials_ours, rng_ours, feasibility_first)
            _numpy_cycle(problem, theirs, trials_theirs, rng_theirs, feasibility_first)
            assert np.array_equal(ours.z, theirs.z) and np.array_equal(ours.cost, theirs.cost)
            assert np.array_equal(trials_ours, trials_theirs)
            assert cheapest == np.argmin(theirs.cost) and most == np.argmax(trials_theirs)
        assert rng_ours.random() == rng_theirs.random()  # the same numbers were drawn
        assert not np.array_equal(ours.z, start.z)  # the cycles moved something


def test_pairwise_sum_is_numpys_sum_bit_for_bit():
    from habc_mission.planning.problem import _pairwise_sum

    rng = np.random.default_rng(4)
    for n in [1, 7, 8, 9, 20, 127, 128, 129, 300, 1000]:
        values = rng.random(n) * 10.0 ** rng.uniform(-6, 6, n)
        assert _pairwise_sum(values) == values.sum()


def test_lahc_draw_blocks_change_only_how_the_moves_are_drawn():
    """One block as long as the call is the all-at-once draw; blocks stop with the patience, and
    the draw block is validated."""
    from habc_mission.planning import lahc
    from habc_mission.scenario import bundled_scenarios, load_scenario

    scenario = load_scenario(bundled_scenarios()["paper"])
    problem = PathProblem.from_scenario(scenario, scenario.case("case8"), waypoints=6)
    start = problem.score(problem.spread_colony(1, np.random.default_rng(0)))
    runs = {}
    for block in (None, 300, 1000):
        parameters = lahc.LAHCParameters(draw_block=block)
        runs[block] = lahc.refine(problem, start, parameters, np.random.default_rng(1), 300)
    assert np.array_equal(runs[None][0].z, runs[300][0].z) and np.array_equal(runs[None][0].z, runs[1000][0].z)
    state = lahc.iterate(lahc.start(problem, start, lahc.LAHCParameters(patience=5, draw_block=5),
                                    np.random.default_rng(2)), 10_000)
    assert state.iteration < 10_000 and state.evaluations == state.iteration * 12
    with pytest.raises(InputError, match="draw_block"):
        lahc.LAHCParameters(draw_block=0)


def test_lahc_draws_per_move_in_the_kernel():
    """draws="per_move" (the default plan mode's): the same seed gives the same refinement, X* is no
    worse than the start, the patience stops it, and on a problem without numpy's scores the
    refined source keeps LAHC's own terms, which agree with a fresh score."""
    from habc_mission.scenario import bundled_scenarios, load_scenario

    scenario = load_scenario(bundled_scenarios()["paper"])
    problem = PathProblem.from_scenario(scenario, scenario.case("case8"), waypoints=6, numpy_scores=False)
    start = problem.score(problem.spread_colony(1, np.random.default_rng(0)))
    parameters = lahc.LAHCParameters(draws="per_move")
    first, used = lahc.refine(problem, start, parameters, np.random.default_rng(1), 300)
    again, _ = lahc.refine(problem, start, parameters, np.random.default_rng(1), 300)
    assert np.array_equal(first.z, again.z) and first.cost[0] == again.cost[0]
    assert first.cost[0] < start.cost[0] and used == 300 * parameters.neighbours
    fresh = problem.score(first.x)
    assert first.cost == pytest.approx(fresh.cost, rel=1e-12)
    assert first.seg_penalty == pytest.approx(fresh.seg_penalty, rel=1e-12, abs=1e-12)
    state = lahc.iterate(lahc.start(problem, start, lahc.LAHCParameters(patience=5, draws="per_move"),
                                    np.random.default_rng(2)), 10_000)
    assert state.iteration < 10_000 and state.evaluations == state.iteration * 12
    with pytest.raises(InputError, match="draws"):
        lahc.LAHCParameters(draws="later")


def test_compiled_scores_agree_with_numpys(simple):
    """numpy_scores=False scores from scratch in one compiled call with the moves' own terms: the
    numbers of numpy's scoring up to rounding, and HABC keeps every source scored as from scratch."""
    scenario, paper_problem = simple
    problem = PathProblem.from_scenario(scenario, scenario.case("c"), waypoints=3, numpy_scores=False)
    colony = problem.uniform_colony(200, np.random.default_rng(3))
    ours, theirs = problem.score(colony), paper_problem.score(colony)
    assert (ours.penalty > 0).sum() > 50 and (ours.penalty == 0).sum() > 0
    for field in ("seg_length", "seg_penalty", "length", "penalty", "cost"):
        assert getattr(ours, field) == pytest.approx(getattr(theirs, field), rel=1e-12, abs=1e-12), field
    optimiser = HABC(HABCParameters(lp=0.5, lahc=LAHCParameters(refine_iterations=20, draws="per_move")))
    state = optimiser.init(problem, np.random.default_rng(4))
    for _ in range(30):
        optimiser.step(state)
    fresh = problem.score(state.abc.colony.x)
    assert state.abc.colony.cost == pytest.approx(fresh.cost, rel=1e-9)
    assert state.refinements > 0


@pytest.mark.parametrize("name, vias", [("abc", 1), ("habc", 1), ("abc", 3)])
def test_compiled_scouts_are_the_python_scouts(simple, name, vias):
    """On a problem without numpy's scores the scouts run inside the compiled cycles (abc.ABC.cycles):
    the run must be the one of step() after step(), whose scouts run in Python (scout_phase)."""
    from habc_mission.planning import abc

    scenario, _ = simple
    problem = PathProblem.from_scenario(scenario, scenario.case("c"), waypoints=3, numpy_scores=False)
    bees = abc.ABCParameters(bees=8, limit=5, vias=vias)
    make = (lambda: abc.ABC(bees)) if name == "abc" else \
        (lambda: HABC(HABCParameters(abc=bees, lp=0.1, lahc=LAHCParameters(refine_iterations=10, draws="per_move"))))
    compiled = run(make(), problem, cycles=80, rng=np.random.default_rng(5))
    optimiser, rng = make(), np.random.default_rng(5)
    state = optimiser.init(problem, rng)
    history = []
    for _ in range(80):
        state = optimiser.step(state)
        history.append(state.best_cost)
    assert np.array_equal(compiled.best, state.best) and compiled.convergence == tuple(history)
    assert compiled.evaluations == state.evaluations > 80 * 16


@pytest.mark.parametrize("keep_best, vias, patience", [(True, 1, 4), (False, 3, 1_000_000_000)])
def test_habc_in_one_compiled_call_is_step_after_step(simple, monkeypatch, keep_best, vias, patience):
    """plan()'s default HABC (compiled scouts, per-move LAHC draws) runs every cycle and refinement in
    one compiled call (PathProblem.habc_cycles): the run, its evaluations and refinements must be
    those of step() after step(), whose refinements run lahc.refine from Python."""
    from habc_mission.planning import abc

    scenario, _ = simple
    problem = PathProblem.from_scenario(scenario, scenario.case("c"), waypoints=4, numpy_scores=False)
    parameters = HABCParameters(abc=abc.ABCParameters(bees=6, limit=8, vias=vias, keep_best=keep_best), lp=0.2,
                                lahc=LAHCParameters(refine_iterations=15, patience=patience, draws="per_move"))
    calls = []
    fused = PathProblem.habc_cycles
    monkeypatch.setattr(PathProblem, "habc_cycles", lambda *a, **k: calls.append(1) or fused(*a, **k))
    optimiser = HABC(parameters)
    state = optimiser.init(problem, np.random.default_rng(9))
    history = np.empty(120)
    state, ran = optimiser.steps(state, history)
    assert ran == 120 and calls == [1] and state.refinements > 10
    stepped = HABC(parameters)
    other = stepped.init(problem, np.random.default_rng(9))
    expected = []
    for _ in range(120):
        other = stepped.step(other)
        expected.append(other.best_cost)
    assert np.array_equal(state.best, other.best) and history.tolist() == expected
    assert (state.evaluations, state.refinements) == (other.evaluations, other.refinements)
    assert np.array_equal(state.abc.colony.cost, other.abc.colony.cost)
    assert np.array_equal(state.abc.trials, other.abc.trials)
