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
