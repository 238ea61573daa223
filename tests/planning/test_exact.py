"""Exact reference planner: hand-computed optima on a one-obstacle map, the paper's 11 optima."""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from habc_mission.geometry import path_is_clear, path_length_m
from habc_mission.planning.exact import shortest_path
from habc_mission.scenario import Case, bundled_scenarios, load_scenario, scenario_from_dict

RECONSTRUCTION = Path("/work/shared/paper/fig3-reconstruction.json")


def one_square(margin_m: float, extra_obstacles=()):
    """The square (0..2, 0..2); start (-1, 1) and goal (3, 1) face its middle from both sides."""
    return scenario_from_dict({
        "name": "square", "origin": {"lat": 0.0, "lon": 0.0, "alt": 0.0},
        "bounds": {"min": [-4.0, -4.0], "max": [6.0, 6.0]}, "flight": {"margin": margin_m},
        "obstacles": [{"name": "square", "polygon": [[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [0.0, 2.0]]},
                      *extra_obstacles],
        "cases": [{"id": "across", "start": [-1.0, 1.0], "goal": [3.0, 1.0]}],
    }, source="square")


def test_around_two_corners_without_margin():
    s = one_square(0.0)
    path = shortest_path(s, s.case("across"))
    # by hand: (-1, 1) -> (0, 2) -> (2, 2) -> (3, 1) or its mirror below: 2 + 2 sqrt(2)
    assert path_length_m(path) == pytest.approx(2 + 2 * math.sqrt(2), abs=1e-5)
    assert len(path) == 4
    top = np.array([[-1, 1], [0, 2], [2, 2], [3, 1]])
    bottom = top * [1, -1] + [0, 2]
    assert np.allclose(path, top, atol=1e-5) or np.allclose(path, bottom, atol=1e-5)
    assert path_is_clear(s, path, 0.0)


def test_around_two_rounded_corners_with_margin():
    m = 0.5
    s = one_square(m)
    path = shortest_path(s, s.case("across"))
    # by hand: the square grown by m has quarter-circle corners of radius m around (0, 2), (2, 2).
    # From (-1, 1), at distance sqrt(2) from the corner, the tangent is sqrt(2 - m^2) long and the
    # path turns along the arc from heading 45 deg + asin(m / sqrt(2)) to heading 0, then the top
    # edge (2 m), then the mirror image.
    side = math.sqrt(2 - m * m) + m * (math.pi / 4 + math.asin(m / math.sqrt(2)))
    expected = 2 + 2 * side  # 5.79252
    assert expected == pytest.approx(5.79252, abs=1e-5)
    # polygonised arcs (chords kept outside the true margin) make it a little longer, never shorter
    assert expected - 1e-6 <= path_length_m(path) <= expected * 1.002
    assert path_is_clear(s, path, m)
    assert np.allclose(path[0], (-1, 1)) and np.allclose(path[-1], (3, 1))


def test_straight_line_when_visible():
    s = one_square(0.3)
    path = shortest_path(s, Case("up", (-1.0, -1.0), (-1.0, 4.0)))
    assert np.allclose(path, [[-1, -1], [-1, 4]])


def test_no_path_when_goal_is_walled_in():
    walls = [{"name": n, "polygon": p} for n, p in [
        ("w-south", [[3.5, -1.0], [5.5, -1.0], [5.5, -0.5], [3.5, -0.5]]),
        ("w-north", [[3.5, 2.5], [5.5, 2.5], [5.5, 3.0], [3.5, 3.0]]),
        ("w-west", [[3.5, -1.0], [4.0, -1.0], [4.0, 3.0], [3.5, 3.0]]),
        ("w-east", [[5.0, -1.0], [5.5, -1.0], [5.5, 3.0], [5.0, 3.0]]),
    ]]
    s = one_square(0.1, walls)
    assert shortest_path(s, Case("in", (-1.0, 1.0), (4.5, 1.0))) is None
    assert shortest_path(s, Case("in", (-1.0, 1.0), (4.5, 1.0)), margin_m=0.0) is None
    # an endpoint inside the margin: no path either
    assert shortest_path(s, Case("close", (-0.05, 1.0), (3.0, 1.0))) is None


@pytest.mark.parametrize("margin", ["0.0", "0.2"])
def test_paper_optima_match_the_reconstruction(margin):
    s = load_scenario(bundled_scenarios()["paper"])
    expected = json.loads(RECONSTRUCTION.read_text())["exact_shortest_length_m"][f"margin_{margin}"]
    for case in s.cases:
        path = shortest_path(s, case, float(margin))
        assert path_is_clear(s, path, float(margin)), case.id
        assert np.allclose(path[0], case.start) and np.allclose(path[-1], case.goal)
        # the json rounds to 1 mm; polygonised circles and arcs add at most ~0.04 %
        assert path_length_m(path) == pytest.approx(expected[case.id], rel=1e-3), case.id


@pytest.mark.parametrize("name", ["warehouse", "slalom"])
def test_every_bundled_case_has_a_clear_optimum(name):
    s = load_scenario(bundled_scenarios()[name])
    for case in s.cases:
        path = shortest_path(s, case)
        assert path is not None and path_is_clear(s, path, s.margin_m), case.id
        assert path_length_m(path) > math.dist(case.start, case.goal)  # the straight line is blocked


# ------------------------------------------------------------------ scale: the pruned graph against brute force

def brute_force_length(scenario, case, margin_m: float) -> float:
    """The shortest path over every pair of convex corners of the inflated obstacles (no tangency
    pruning, no raster, no compiled test: shapely per edge, Dijkstra by heapq)."""
    import heapq

    from habc_mission.geometry import obstacle_field, segments_clear
    from habc_mission.planning.exact import _convex_corners

    corners = _convex_corners(obstacle_field(scenario, margin_m).inflated)[0]
    nodes = np.vstack([case.start, case.goal, corners])
    n = len(nodes)
    i, j = np.triu_indices(n, k=1)
    clear = segments_clear(scenario, nodes[i], nodes[j], margin_m)
    neighbours = [[] for _ in range(n)]
    for a, b in zip(i[clear].tolist(), j[clear].tolist()):
        w = math.dist(nodes[a], nodes[b])
        neighbours[a].append((b, w))
        neighbours[b].append((a, w))
    distance = [math.inf] * n
    distance[0] = 0.0
    heap = [(0.0, 0)]
    while heap:
        d, v = heapq.heappop(heap)
        if d > distance[v]:
            continue
        for u, w in neighbours[v]:
            if d + w < distance[u]:
                distance[u] = d + w
                heapq.heappush(heap, (d + w, u))
    return distance[1]


def small_random_map(seed: int, count: int = 6):
    from habc_mission.bench.generated import cluttered_field

    return cluttered_field(np.random.default_rng(seed), count=count, size_m=(8.0, 6.0))


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("margin", [0.0, 0.2])
def test_the_pruned_graph_finds_the_brute_force_optimum(seed, margin):
    scenario = small_random_map(seed)
    for case in scenario.cases:
        expected = brute_force_length(scenario, case, margin)
        path = shortest_path(scenario, case, margin)
        if math.isinf(expected):
            assert path is None
            continue
        assert path is not None and path_is_clear(scenario, path, margin)
        # the brute force may also go along the obstacle boundary where the pruned graph's pushed
        # corners cannot: both agree to the push (a micrometre per corner)
        assert path_length_m(path) == pytest.approx(expected, abs=1e-4), case.id


@pytest.fixture
def tiny_node_budget(monkeypatch):
    from habc_mission.planning import exact

    monkeypatch.setattr(exact, "NODE_BUDGET", 1)
    exact._corner_graph.cache_clear()
    yield exact
    exact._corner_graph.cache_clear()


@pytest.mark.parametrize("seed", range(3))
def test_coarse_arcs_refined_keep_the_fine_optimum(seed, tiny_node_budget):
    exact = tiny_node_budget
    scenario = small_random_map(seed, count=10)
    margin = 0.2
    fine = {}
    for case in scenario.cases:
        exact.NODE_BUDGET = 10 ** 9
        exact._corner_graph.cache_clear()
        fine[case.id] = shortest_path(scenario, case, margin)
    exact.NODE_BUDGET = 1
    exact._corner_graph.cache_clear()
    assert exact.graph_arcs(scenario, margin) == exact.COARSE_QUAD_SEGS[-1]
    for case in scenario.cases:
        path = shortest_path(scenario, case, margin)
        assert path is not None and path_is_clear(scenario, path, margin)
        optimum = path_length_m(fine[case.id])
        # never shorter than the optimum; the bound of the module docstring per obstacle passed
        reach = margin / math.cos(math.pi / 64)
        bound = (reach / math.cos(math.pi / 4) - reach) * math.pi * len(scenario.obstacles)
        assert optimum - 1e-6 <= path_length_m(path) <= optimum + bound
        assert path_length_m(path) == pytest.approx(optimum, rel=1e-3), case.id


def test_the_compiled_edge_test_agrees_with_shapely():
    from habc_mission.geometry import segments_clear
    from habc_mission.planning.exact import _edges_hit

    scenario = small_random_map(7, count=12)
    rng = np.random.default_rng(0)
    a = rng.uniform((0, 0), (8, 6), (4000, 2))
    b = a + rng.normal(scale=1.5, size=a.shape)
    b = np.clip(b, (0, 0), (8, 6))
    free = points_clear_both(scenario, a, b, 0.2)
    a, b = a[free], b[free]
    assert len(a) > 1000
    assert np.array_equal(_edges_hit(scenario, 0.2, a, b), ~segments_clear(scenario, a, b, 0.2))


def points_clear_both(scenario, a, b, margin):
    from habc_mission.geometry import points_clear

    return points_clear(scenario, a, margin) & points_clear(scenario, b, margin)


@pytest.fixture(scope="module")
def thousand_buildings():
    from habc_mission.bench.generated import building_blocks

    return building_blocks(np.random.default_rng(1), 1000)


def test_exact_and_habc_at_a_thousand_obstacles_are_clear(thousand_buildings):
    import shapely

    from habc_mission.planning.plan import PlannerSettings, plan

    scenario = thousand_buildings
    case = scenario.case("diagonal")
    path = shortest_path(scenario, case)
    result = plan(scenario, case.id, PlannerSettings(cycles=100), seed=0)
    assert result.feasible and result.restarts == 0
    footprints = shapely.union_all([o.geometry for o in scenario.obstacles])
    for waypoints in (path, np.asarray(result.waypoints)):
        line = shapely.linestrings(waypoints)
        # shapely against the original footprints: at least the margin away
        assert shapely.distance(line, footprints) >= scenario.margin_m - 1e-9
    assert path_length_m(path) <= result.length_m <= 1.02 * path_length_m(path)



def test_each_thread_queries_its_own_prepared_free_space():
    """connected() queries prepared shapely polygons (the free space's pieces), which GEOS does not
    let two threads query at once (libgeos/geos#825; geometry.obstacle_field's crash): each thread
    gets its own, and one thread always the same."""
    import threading

    from habc_mission.geometry import same_map
    from habc_mission.planning import exact

    scenario = same_map(load_scenario(bundled_scenarios()["paper"]))
    seen = []
    thread = threading.Thread(target=lambda: seen.append(exact._free_pieces(scenario, 0.2, threading.get_ident())))
    thread.start()
    thread.join()
    here = exact._free_pieces(scenario, 0.2, threading.get_ident())
    assert here is exact._free_pieces(scenario, 0.2, threading.get_ident())
    assert seen[0][0][0] is not here[0][0] and seen[0][0][0].equals(here[0][0])
    assert exact.connected(scenario, scenario.case("case1"), 0.2)
