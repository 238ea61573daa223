"""roadmap: distinct routes of the visibility graph, bends, and initial paths resampled from them."""
from __future__ import annotations

import numpy as np
import pytest

from habc_mission.geometry import path_is_clear, path_length_m
from habc_mission.planning import roadmap
from habc_mission.planning.abc import ABC, ABCParameters
from habc_mission.planning.exact import shortest_path
from habc_mission.planning.problem import PathProblem
from habc_mission.scenario import bundled_scenarios, load_scenario

MAPS = [("paper", 0.0), ("paper", 0.2), ("slalom", 0.25), ("warehouse", 0.3)]


@pytest.fixture(scope="module")
def scenarios():
    return {name: load_scenario(path) for name, path in bundled_scenarios().items()}


@pytest.mark.parametrize("name, margin", MAPS)
def test_routes_start_with_the_optimum_and_differ_in_homology(scenarios, name, margin):
    scenario = scenarios[name]
    anchors = roadmap._obstacle_points(scenario)
    for case in scenario.cases:
        routes = roadmap.distinct_routes(scenario, case, margin, 6)
        assert 1 <= len(routes) <= 6
        assert path_length_m(routes[0]) == pytest.approx(path_length_m(shortest_path(scenario, case, margin)))
        lengths = [path_length_m(r) for r in routes]
        assert lengths == sorted(lengths)
        signatures = {tuple(roadmap.homology_signature(r, anchors)) for r in routes}
        assert len(signatures) == len(routes)
        for route in routes:
            assert np.array_equal(route[0], case.start) and np.array_equal(route[-1], case.goal)
            assert path_is_clear(scenario, route, margin)


def test_signature_tells_the_two_sides_of_an_obstacle_apart():
    anchors = np.array([[0.0, 0.0]])
    above = np.array([[-1.0, 0.0], [0.0, 1.0], [1.0, 0.0]])
    below = np.array([[-1.0, 0.0], [0.0, -1.0], [1.0, 0.0]])
    assert roadmap.homology_signature(above, anchors).tolist() == [1]
    assert roadmap.homology_signature(below, anchors).tolist() == [0]
    there_and_back = np.array([[-1.0, 0.0], [0.0, 1.0], [1.0, 0.0], [0.0, 1.0], [1.0, 0.0]])
    assert roadmap.homology_signature(there_and_back, anchors).tolist() == [1]


@pytest.mark.parametrize("name, margin", MAPS)
def test_initial_paths_follow_the_routes_closely_and_clear(scenarios, name, margin):
    scenario = scenarios[name]
    for case in scenario.cases:
        routes = roadmap.distinct_routes(scenario, case, margin, 4)
        waypoints = roadmap.waypoints_for(routes[0], margin, 10)
        assert waypoints >= max(10, len(roadmap.bends(routes[0], margin)))
        paths = roadmap.initial_paths(routes, margin, waypoints)
        assert paths.shape == (len(routes), 2 * waypoints)
        first = np.vstack([case.start, paths[0].reshape(-1, 2), case.goal])
        # the optimum's seed: clear, and a bend polyline only a little longer than the route
        assert path_is_clear(scenario, first, margin)
        assert path_length_m(routes[0]) <= path_length_m(first) <= 1.01 * path_length_m(routes[0])


def test_bend_points_stay_outside_a_rounded_corner():
    # a quarter circle of radius 1 around the origin, walked from (0, 1)-ish to (1, 0)-ish
    t = np.linspace(np.pi / 2, 0.0, 17)
    arc = np.column_stack([np.cos(t), np.sin(t)])
    before, after = np.array([-3.0, 1.0]), np.array([1.0, -3.0])
    for count in (1, 2, 3):
        points = roadmap.bend_points(before, arc, after, count)
        assert len(points) == count
        assert np.all(np.hypot(points[:, 0], points[:, 1]) > 1.0)
        polyline = np.vstack([before, points, after])
        # the edges around the corner pass OFFSET_M from its vertices; those to the fixed ends clear them
        for k, (p, q) in enumerate(zip(polyline[:-1], polyline[1:])):
            d = q - p
            s = np.clip(((arc - p) @ d) / (d @ d), 0.0, 1.0)
            inner = 0 < k < count
            assert np.hypot(*(p + s[:, None] * d - arc).T).min() >= (roadmap.OFFSET_M - 1e-9 if inner else 1e-3)
    lengths = [path_length_m(np.vstack([before, roadmap.bend_points(before, arc, after, c), after]))
               for c in (1, 2, 3)]
    assert lengths[0] > lengths[1] > lengths[2]  # more points hug the corner closer


def test_resample_keeps_the_vertices_and_spreads_the_rest_by_length():
    polyline = np.array([[0.0, 0.0], [3.0, 0.0], [3.0, 1.0]])
    vector = roadmap.resample(polyline, 4).reshape(-1, 2)
    assert any(np.allclose(p, [3.0, 0.0]) for p in vector)
    assert sum(p[1] == 0.0 and p[0] < 3.0 for p in vector) == 2  # the long leg gets the spare points
    assert path_length_m(np.vstack([polyline[0], vector, polyline[-1]])) == pytest.approx(4.0)
    few = roadmap.resample(np.array([[0.0, 0.0], [1.0, 1.0], [2.0, 0.0], [3.0, 1.0], [4.0, 0.0]]), 2)
    assert few.shape == (4,)


def _guided_zigzag(scenarios, routes: int) -> PathProblem:
    scenario = scenarios["slalom"]
    case = scenario.case("zigzag")
    guides = roadmap.initial_paths(roadmap.distinct_routes(scenario, case, scenario.margin_m, routes),
                                   scenario.margin_m, 12)
    return PathProblem.from_scenario(scenario, case, waypoints=12, guides=guides)


def test_abc_starts_part_of_the_colony_on_the_guides(scenarios):
    problem = _guided_zigzag(scenarios, 20)
    guides = problem.guides
    state = ABC(ABCParameters(bees=6, guided_share=0.5)).init(problem, np.random.default_rng(0))
    used = min(len(guides), 3)
    assert np.array_equal(state.colony.x[:used], problem.guides[:used])
    assert not any(np.array_equal(row, g) for row in state.colony.x[used:] for g in problem.guides)


def test_keep_best_never_abandons_the_cheapest_source(scenarios):
    problem = _guided_zigzag(scenarios, 1)
    for keep, survives in ((True, True), (False, False)):
        optimiser = ABC(ABCParameters(bees=6, limit=5, keep_best=keep))
        state = optimiser.init(problem, np.random.default_rng(1))
        seeded_cost = state.colony.cost[0]
        for _ in range(60):
            optimiser.step(state)
        assert (state.colony.cost.min() <= seeded_cost) == survives


def test_per_route_signatures_choose_the_routes_the_tree_signatures_choose(monkeypatch):
    """Large maps sum signatures over the candidate routes instead of both trees' every node;
    both must pick the same routes."""
    from habc_mission.bench.generated import cluttered_field

    scenario = cluttered_field(np.random.default_rng(3), count=120)
    for case in scenario.cases[:2]:
        monkeypatch.setattr(roadmap, "MAX_TREE_SIGNATURES", 10 ** 12)
        trees = roadmap.distinct_routes(scenario, case, scenario.margin_m, 20)
        monkeypatch.setattr(roadmap, "MAX_TREE_SIGNATURES", 0)
        routes = roadmap.distinct_routes(scenario, case, scenario.margin_m, 20)
        assert len(trees) >= 5 and len(routes) == len(trees)
        assert all(np.array_equal(a, b) for a, b in zip(trees, routes))
