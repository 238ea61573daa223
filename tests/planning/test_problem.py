"""The path problem: Eq. (1)-(2) against hand-computed values, the exact crossing term, Eq. (6)-(7),
incremental scoring against scoring from scratch."""
from __future__ import annotations

import math

import numpy as np
import pytest

from habc_mission.errors import InputError
from habc_mission.geometry import segments_clear
from habc_mission.planning.problem import (CLEARANCE_EPSILON_M, PathProblem, fitness,
                                           onlooker_probabilities)
from habc_mission.scenario import CURVE_VERTICES, Case, load_scenario, bundled_scenarios, scenario_from_dict


def make_scenario(obstacles, cases=None, margin=0.0, bounds=((-3.0, -3.0), (3.0, 3.0))):
    return scenario_from_dict({
        "name": "t", "origin": {"lat": 0.0, "lon": 0.0, "alt": 0.0},
        "bounds": {"min": list(bounds[0]), "max": list(bounds[1])},
        "flight": {"margin": margin},
        "obstacles": obstacles,
        "cases": cases or [{"id": "c", "start": [-2.0, 0.0], "goal": [2.0, 0.0]}],
    })


@pytest.fixture(scope="module")
def paper():
    return load_scenario(bundled_scenarios()["paper"])


def test_straight_path_without_obstacles_costs_its_length():
    scenario = make_scenario([], cases=[{"id": "c", "start": [-2.0, -1.0], "goal": [2.0, 2.0]}])
    problem = PathProblem.from_scenario(scenario, scenario.case("c"), waypoints=3)
    on_line = np.array([[-1.0, -0.25, 0.0, 0.5, 1.0, 1.25]])
    assert problem.cost(on_line)[0] == pytest.approx(5.0, abs=1e-12)
    bent = np.array([[-2.0, 2.0, 2.0, 2.0, 2.0, 2.0]])  # start -> (-2, 2) -> goal: 3 + 4
    assert problem.cost(bent)[0] == pytest.approx(7.0, abs=1e-12)


def test_cost_of_a_path_through_a_circle_matches_the_hand_computation():
    # Circle centre (0, 0.1), radius 0.8, k = 100, margin 0. Path (-2,0) -> (0,0) -> (2,0), 4 samples
    # per segment at x = -2, -1.5, -1, -0.5 | 0, 0.5, 1, 1.5 (cell centres of the 2 cm raster).
    # Inside: x = -0.5 (d = sqrt(0.26)), 0 (d = 0.1), 0.5 (d = sqrt(0.26)).
    scenario = make_scenario([{"name": "c", "circle": {"center": [0.0, 0.1], "radius": 0.8}}])
    problem = PathProblem.from_scenario(scenario, scenario.case("c"), waypoints=1, margin_m=0.0,
                                        samples_per_segment=4)
    length, sampled, exact = problem.terms(np.array([[0.0, 0.0]]))
    assert length[0] == pytest.approx(4.0)
    assert sampled[0] == pytest.approx(100 / math.sqrt(0.26) + 100 / 0.1 + 100 / math.sqrt(0.26), rel=1e-9)
    # Both segments touch the circle; each adds k / rho, rho = circumscribed radius + epsilon.
    rho = 0.8 / math.cos(math.pi / CURVE_VERTICES) + CLEARANCE_EPSILON_M
    assert exact[0] == pytest.approx(2 * 100 / rho, rel=1e-9)
    assert problem.cost(np.array([[0.0, 0.0]]))[0] == pytest.approx((1 + sampled[0] + exact[0]) * 4.0)


def test_a_thin_crossing_the_samples_miss_still_costs_more_than_a_clear_detour():
    # A 2 cm wall across the straight line; one sample per segment cannot land in it.
    wall = {"name": "wall", "polygon": [[-0.01, -1.0], [0.01, -1.0], [0.01, 1.0], [-0.01, 1.0]]}
    scenario = make_scenario([wall])
    problem = PathProblem.from_scenario(scenario, scenario.case("c"), waypoints=1, margin_m=0.0,
                                        samples_per_segment=1)
    crossing = np.array([[-1.0, 0.0]])  # samples at (-2, 0) and (-1, 0): both clear
    detour = np.array([[0.0, 1.2]])
    length, sampled, exact = problem.terms(crossing)
    assert sampled[0] == 0.0 and exact[0] > 0.0
    assert problem.cost(crossing)[0] > 10 * problem.cost(detour)[0]
    assert problem.cost(detour)[0] == pytest.approx(2 * math.hypot(2.0, 1.2))


def test_clipping_a_corner_inside_the_margin_is_penalised():
    square = {"name": "sq", "polygon": [[-0.5, -0.5], [0.5, -0.5], [0.5, 0.5], [-0.5, 0.5]]}
    scenario = make_scenario([square], margin=0.3)
    problem = PathProblem.from_scenario(scenario, scenario.case("c"), waypoints=1)
    # Passes 0.2 m from the corner (0.5, 0.5): clear of the square, not of its 0.3 m margin.
    near = 0.5 + 0.2 / math.sqrt(2)
    corner = np.array([[near, near]])
    z = problem.points(corner)[0]
    assert problem.segment_crossing(z[:-1], z[1:]).sum() > 0
    assert not segments_clear(scenario, problem.path(corner[0])[:-1], problem.path(corner[0])[1:], 0.3).all()


def test_exact_term_catches_every_segment_shapely_finds_blocked(paper):
    rng = np.random.default_rng(3)
    a = rng.uniform(paper.bounds_min, paper.bounds_max, (4000, 2))
    b = np.clip(a + rng.normal(0, 1.5, a.shape), paper.bounds_min, paper.bounds_max)
    for margin in (0.0, 0.2):
        problem = PathProblem.from_scenario(paper, paper.cases[0], margin_m=margin)
        crossing = problem.segment_crossing(a[:, 0] + 1j * a[:, 1], b[:, 0] + 1j * b[:, 1])
        blocked = ~segments_clear(paper, a, b, margin)
        # Segments lying wholly inside an obstacle are the sampled term's job (a path reaches
        # them only through a segment that touches an edge); the exact term covers the rest.
        from shapely import contains, linestrings
        lines = linestrings(np.stack([a, b], axis=1))
        inside = np.zeros(len(a), dtype=bool)
        for obstacle in paper.obstacles:
            inside |= contains(obstacle.inflated(margin), lines)
        assert np.all(crossing[blocked & ~inside] > 0)
        assert blocked.sum() > 500  # the test does exercise blocked segments


def test_compiled_moves_agree_with_scoring_from_scratch(paper):
    """greedy_moves scores moves incrementally (compiled); every kept move must leave the source
    scored exactly as problem.score would, and every refused move must really not be cheaper."""
    problem = PathProblem.from_scenario(paper, paper.case("case1"), waypoints=4)
    rng = np.random.default_rng(0)
    colony = problem.score(problem.spread_colony(12, rng))
    for _ in range(30):
        before = colony.take(np.arange(12))
        rows = rng.integers(0, 12, 12)
        dims = rng.integers(0, problem.dimension, 12)
        partners = (rows + rng.integers(1, 12, 12)) % 12
        phi = rng.uniform(-1, 1, 12)
        trials = np.zeros(12, dtype=np.int64)
        problem.greedy_moves(colony, rows, dims, partners, phi, trials)
        fresh = problem.score(colony.x)
        assert colony.cost == pytest.approx(fresh.cost, rel=1e-12)
        assert colony.seg_penalty == pytest.approx(fresh.seg_penalty, rel=1e-12, abs=1e-12)
        assert np.all(colony.cost <= before.cost)
    # A move the kernel refused, scored from scratch, is not cheaper than its source.
    rows = np.array([0])
    x = colony.x[0].copy()
    problem.greedy_moves(colony, rows, np.array([1]), np.array([5]), np.array([0.7]), np.zeros(12, dtype=np.int64))
    if np.array_equal(colony.x[0], x):
        moved = x.copy()
        moved[1] = np.clip(x[1] + 0.7 * (x[1] - colony.x[5][1]), problem.lower[1], problem.upper[1])
        assert problem.cost(moved[None])[0] >= colony.cost[0]


def test_fitness_eq6_both_branches_and_probabilities_eq7():
    assert fitness(np.array([0.0, 3.0]))[1] == pytest.approx(0.25)
    assert fitness(np.array([0.0]))[0] == 1.0
    assert fitness(np.array([-2.0]))[0] == pytest.approx(3.0)
    p = onlooker_probabilities(fitness(np.array([1.0, 3.0, 9.0, 0.5])))
    assert p.sum() == pytest.approx(1.0)
    assert p[0] > p[1] > p[2] and p[3] == p.max()


def test_paths_start_and_goal_and_colonies_inside_the_bounds(paper):
    problem = PathProblem.from_scenario(paper, paper.case("case4"), waypoints=5)
    rng = np.random.default_rng(2)
    for colony in (problem.uniform_colony(50, rng), problem.spread_colony(50, rng)):
        assert colony.shape == (50, problem.dimension)
        assert np.all(colony >= problem.lower) and np.all(colony <= problem.upper)
    path = problem.path(colony[0])
    assert path.shape == (7, 2)
    assert tuple(path[0]) == paper.case("case4").start and tuple(path[-1]) == paper.case("case4").goal
    assert problem.lower[:2] == pytest.approx(paper.bounds_min) and problem.upper[1::2].max() == paper.bounds_max[1]


@pytest.mark.parametrize("kwargs, field", [({"waypoints": 0}, "waypoints"), ({"margin_m": -1.0}, "margin_m"),
                                           ({"samples_per_segment": 0}, "samples_per_segment")])
def test_bad_problem_settings_name_the_field(paper, kwargs, field):
    with pytest.raises(InputError, match=field):
        PathProblem.from_scenario(paper, paper.cases[0], **kwargs)


def test_spread_paths_pass_through_their_via_points_in_order():
    scenario = make_scenario([], cases=[{"id": "c", "start": [-2.0, 0.0], "goal": [2.0, 0.0]}])
    problem = PathProblem.from_scenario(scenario, scenario.case("c"), waypoints=7)
    colony = problem.spread_colony(40, np.random.default_rng(9), vias=3)
    for row in colony:
        path = problem.path(row)
        legs = np.linalg.norm(np.diff(path, axis=0), axis=1)
        # evenly spaced along the polyline through the vias: no leg much longer than the mean
        assert legs.max() < 2.5 * legs.mean() + 0.2
    assert np.all(colony >= problem.lower) and np.all(colony <= problem.upper)


@pytest.mark.parametrize("margin", [0.2, 1.5, 4.0])
def test_collision_model_covers_what_validation_rejects_at_any_margin(margin):
    # Every vertex of every obstacle as validation inflates it (Obstacle.inflated: margin x 1.0012)
    # must touch the optimiser's capsules, or a path could be "clear" for the optimiser (cost = L)
    # and rejected by validation. With capsules of margin + 1 mm this failed above ~0.8 m.
    scenario = make_scenario([
        {"name": "box", "polygon": [[-8.0, -1.0], [-6.0, -1.0], [-6.0, 1.0], [-8.0, 1.0]]},
        {"name": "ring", "circle": {"center": [0.0, 6.0], "radius": 1.0}},
        {"name": "egg", "ellipse": {"center": [6.0, 0.0], "semi_axes": [1.5, 0.7], "angle_deg": 30.0}},
        {"name": "vee", "polygon": [[-1.0, -8.0], [1.0, -8.0], [0.0, -7.0], [1.0, -6.0], [-1.0, -6.0]]},
    ], cases=[{"id": "c", "start": [-14.0, 14.0], "goal": [14.0, 14.0]}], margin=margin,
        bounds=((-15.0, -15.0), (15.0, 15.0)))
    problem = PathProblem.from_scenario(scenario, scenario.case("c"), waypoints=1)
    for obstacle in scenario.obstacles:
        ring = np.asarray(obstacle.inflated(margin).exterior.coords)
        z = ring[:, 0] + 1j * ring[:, 1]
        assert (problem.segment_crossing(z, z) > 0).all(), obstacle.name
        assert not segments_clear(scenario, ring, ring, margin).any()  # validation agrees: touching


def _numpy_spread(problem, count, rng, vias):
    """spread_colony as numpy arrays (the reference the compiled version must match to the bit)."""
    lo, hi = problem.lower[:2], problem.upper[:2]
    via = lo + rng.random((count, vias, 2)) * (hi - lo)
    used = 1 + (rng.random(count) * vias).astype(np.intp) if vias > 1 else np.ones(count, np.intp)
    via = np.where((np.arange(vias)[None, :] < used[:, None])[..., None], via, problem.goal)
    corners = np.concatenate([np.broadcast_to(problem.start, (count, 1, 2)), via,
                              np.broadcast_to(problem.goal, (count, 1, 2))], axis=1)
    legs = np.linalg.norm(np.diff(corners, axis=1), axis=2)
    along = np.concatenate([np.zeros((count, 1)), np.cumsum(legs, axis=1)], axis=1)
    s = (np.arange(1, problem.waypoints + 1) / (problem.waypoints + 1))[None, :] * along[:, -1:]
    leg = np.minimum((s[:, :, None] >= along[:, None, 1:]).sum(axis=2), vias)
    rows = np.arange(count)[:, None]
    f = (s - along[rows, leg]) / np.maximum(legs[rows, leg], 1e-12)
    pts = corners[rows, leg] + f[..., None] * (corners[rows, leg + 1] - corners[rows, leg])
    jitter = 0.01 * (hi - lo) * rng.standard_normal(pts.shape)
    return problem.clip((pts + jitter).reshape(count, problem.dimension))


@pytest.mark.parametrize("waypoints, vias", [(1, 1), (10, 1), (10, 3), (17, 5)])
def test_compiled_spread_colony_is_the_numpy_one_to_the_bit(paper, waypoints, vias):
    problem = PathProblem.from_scenario(paper, paper.case("case7"), waypoints=waypoints)
    for seed in range(20):
        ours = problem.spread_colony(6, np.random.default_rng(seed), vias)
        assert np.array_equal(ours, _numpy_spread(problem, 6, np.random.default_rng(seed), vias))


def test_the_obstacle_grid_finds_what_the_full_scan_finds():
    """Above GRID_MIN_OBSTACLES obstacles the exact term looks obstacles up on a grid: over random
    segments (short and map-long) it must equal the dense numpy term over every capsule."""
    from dataclasses import replace

    from habc_mission.bench.generated import cluttered_field
    from habc_mission.planning import problem as module

    scenario = cluttered_field(np.random.default_rng(5), count=200)
    assert len(scenario.obstacles) > module.GRID_MIN_OBSTACLES
    problem = PathProblem.from_scenario(scenario, scenario.cases[0], margin_m=0.2)
    assert problem.obstacles.cap_grid[0] > 0
    rng = np.random.default_rng(1)
    a = rng.uniform(scenario.bounds_min, scenario.bounds_max, (3000, 2))
    b = np.where(rng.random((3000, 1)) < 0.8, a + rng.normal(0, 2.0, a.shape),
                 rng.uniform(scenario.bounds_min, scenario.bounds_max, (3000, 2)))
    p, q = a[:, 0] + 1j * a[:, 1], b[:, 0] + 1j * b[:, 1]
    with_grid = problem.segment_crossing(p, q)
    problem.obstacles = replace(problem.obstacles, cap_grid=np.zeros(1))
    dense = problem.segment_crossing(p, q)
    assert (dense > 0).sum() > 500
    assert with_grid == pytest.approx(dense, rel=1e-12, abs=0)


@pytest.mark.parametrize("name, margin, edges", [("paper", 0.0, 16), ("paper", 0.2, 48), ("warehouse", 0.2, 16),
                                                 ("slalom", 0.3, 48)])
def test_compiled_scratch_scores_are_numpys_to_the_bit(name, margin, edges):
    """score() scores in compiled code where it can; it must give numpy's numbers bit for bit (the
    paper's reproduced runs depend on them): random segments, segments grazing capsule vertices,
    points, and the segments of clear paths (the compiled exact term's own case)."""
    scenario = load_scenario(bundled_scenarios()[name])
    problem = PathProblem.from_scenario(scenario, scenario.cases[0], waypoints=3, margin_m=margin,
                                        ellipse_edges=edges)
    o = problem.obstacles
    rng = np.random.default_rng(7)
    lo, hi = np.array(scenario.bounds_min), np.array(scenario.bounds_max)
    clear_batches = 0
    for trial in range(300):
        n = 4 if trial % 3 == 2 else 30
        a = lo + rng.random((n, 2)) * (hi - lo)
        p = a[:, 0] + 1j * a[:, 1]
        if trial % 3 == 1:  # starting just outside or inside a capsule's vertex disc
            vertex = rng.integers(0, len(o.cap_a), n)
            p = o.cap_a[vertex] + o.cap_r[vertex] * (1 + rng.normal(0, 1e-9, n)) * np.exp(2j * math.pi * rng.random(n))
        q = p + rng.choice([0.0, 0.05, 1.0, 8.0], n) * np.exp(2j * math.pi * rng.random(n))
        if trial % 3 == 2:  # short segments anywhere: often all clear (the compiled branch)
            q = p + 0.01 * np.exp(2j * math.pi * rng.random(n))
        length, sampled = problem.segment_length_sampled(p, q)
        numpy_length, numpy_sampled = problem.segment_length_sampled_numpy(p, q)
        assert np.array_equal(length, numpy_length) and np.array_equal(sampled, numpy_sampled)
        expected = problem.segment_crossing_numpy(p, q)
        assert np.array_equal(problem.segment_crossing(p, q), expected)
        clear_batches += not expected.any()
    assert clear_batches > 10
