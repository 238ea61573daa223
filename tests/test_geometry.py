"""Exact geometry: clear segments and paths, clearance to obstacles, nearest obstacle, length."""
from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest

from habc_mission.geometry import (clearances_m, cumulative_length_m, first_conflict, min_clearance_m,
                                   nearest_obstacle, path_is_clear, path_length_m, points_clear, segments_clear)
from habc_mission.scenario import scenario_from_dict


@pytest.fixture(scope="module")
def scenario():
    """A 2 x 2 square at (4..6, 4..6) and a circle of radius 1 at (2, 8), bounds 0..10."""
    return scenario_from_dict({
        "name": "geo", "origin": {"lat": 0.0, "lon": 0.0, "alt": 0.0},
        "bounds": {"min": [0.0, 0.0], "max": [10.0, 10.0]}, "flight": {"margin": 0.5},
        "obstacles": [
            {"name": "square", "polygon": [[4.0, 4.0], [6.0, 4.0], [6.0, 6.0], [4.0, 6.0]]},
            {"name": "disc", "circle": {"center": [2.0, 8.0], "radius": 1.0}},
        ],
        "cases": [{"id": "a", "start": [1.0, 1.0], "goal": [9.0, 9.0]}],
    }, source="geo")


def test_segments_clear_vectorised(scenario):
    starts = [[0.0, 5.0], [3.6, 6.6], [3.6, 6.4], [0.0, 3.0], [6.6, 0.0], [1.0, 1.0]]
    ends = [[10.0, 5.0], [10.0, 6.6], [10.0, 6.4], [3.0, 3.0], [6.6, 10.0], [11.0, 1.0]]
    clear = segments_clear(scenario, starts, ends, 0.5)
    # through the square / 0.6 above it / 0.4 above it (inside margin) / far / beside / leaves bounds
    assert clear.tolist() == [False, True, False, True, True, False]
    assert segments_clear(scenario, [[3.6, 6.4]], [[10.0, 6.4]], 0.3).tolist() == [True]
    assert segments_clear(scenario, [[3.6, 6.4]], [[10.0, 6.4]], 0.0).tolist() == [True]
    assert segments_clear(scenario, [[3.6, 6.0]], [[10.0, 6.0]], 0.0).tolist() == [False]  # touching


def test_path_is_clear_and_first_conflict(scenario):
    around = [[1.0, 1.0], [7.0, 3.0], [9.0, 9.0]]
    assert path_is_clear(scenario, around, 0.5)
    assert first_conflict(scenario, around, 0.5) is None
    through = [[1.0, 1.0], [3.0, 3.0], [7.0, 7.0], [9.0, 9.0]]
    assert not path_is_clear(scenario, through, 0.5)
    assert first_conflict(scenario, through, 0.5) == \
        "segment 1 touches obstacle 'square' inflated by the margin 0.5 m"
    outside = [[1.0, 1.0], [12.0, 1.0], [9.0, 9.0]]
    assert not path_is_clear(scenario, outside, 0.5)
    assert "waypoint 1 (12.000, 1.000) is outside the bounds" in first_conflict(scenario, outside, 0.5)


def test_points_clear(scenario):
    clear = points_clear(scenario, [[5.0, 5.0], [6.4, 5.0], [6.6, 5.0], [2.0, 9.4], [-0.1, 1.0]], 0.5)
    assert clear.tolist() == [False, False, True, False, False]


def test_clearance_not_inflated(scenario):
    d = clearances_m(scenario, [[5.0, 5.0], [7.0, 5.0], [7.0, 7.0], [2.0, 5.0]])
    assert d[0] == 0.0
    assert d[1] == pytest.approx(1.0)
    assert d[2] == pytest.approx(math.sqrt(2))
    # the disc is a circumscribing polygon: at most 1/cos(pi/64) - 1 closer than the true circle
    assert 2.0 - 1.0 / math.cos(math.pi / 64) <= d[3] <= 2.0
    path = [[0.0, 2.0], [8.0, 2.0], [8.0, 9.0]]
    assert min_clearance_m(scenario, path) == pytest.approx(2.0)
    assert nearest_obstacle(scenario, path) == ("square", pytest.approx(2.0))
    assert nearest_obstacle(scenario, [[2.0, 5.5]])[0] == "disc"
    assert min_clearance_m(scenario, [[0.0, 5.0], [10.0, 5.0]]) == 0.0


def test_path_length():
    assert path_length_m([[0, 0], [3, 4], [3, 10]]) == pytest.approx(11.0)
    assert path_length_m([[1, 1]]) == 0.0
    rng = np.random.default_rng(3)
    p = rng.normal(size=(20, 2))
    assert path_length_m(p) == pytest.approx(sum(np.linalg.norm(p[i + 1] - p[i]) for i in range(19)))


def test_cumulative_length_ends_at_the_path_length_and_steps_by_each_segment():
    rng = np.random.default_rng(4)
    p = rng.normal(size=(12, 2))
    along = cumulative_length_m(p)
    assert along.shape == (12,) and along[0] == 0.0 and along[-1] == pytest.approx(path_length_m(p))
    assert np.allclose(np.diff(along), np.linalg.norm(np.diff(p, axis=0), axis=1))
    assert cumulative_length_m([[1.0, 1.0]]).tolist() == [0.0] and len(cumulative_length_m(np.zeros((0, 2)))) == 0


def test_indexed_distances_and_conflicts_agree_with_a_scan_over_every_obstacle():
    import shapely

    from habc_mission.bench.generated import cluttered_field
    from habc_mission.geometry import clearances_m, first_conflict, nearest_obstacle

    scenario = cluttered_field(np.random.default_rng(2), count=120)
    rng = np.random.default_rng(0)
    points = rng.uniform(scenario.bounds_min, scenario.bounds_max, (500, 2))
    scan = np.min([shapely.distance(o.geometry, shapely.points(points)) for o in scenario.obstacles], axis=0)
    assert np.array_equal(clearances_m(scenario, points), scan)
    for k in range(0, 500, 50):
        path = points[k:k + 3]
        distances = [shapely.distance(o.geometry, shapely.linestrings(path)) for o in scenario.obstacles]
        assert nearest_obstacle(scenario, path) == (scenario.obstacles[int(np.argmin(distances))].name, min(distances))
        conflict = first_conflict(scenario, path, 0.2)
        touching = [o.name for o in scenario.obstacles if o.inflated(0.2).intersects(shapely.linestrings(path[:2]))]
        if touching:
            assert conflict == f"segment 0 touches obstacle {touching[0]!r} inflated by the margin 0.2 m"


# Four threads checking segments on one map at once, in a child process (a crash there is a failed
# test, not a dead test run). GEOS prepared geometry is not thread-safe (libgeos/geos#825): with
# one prepared field shared by every thread this script crashed with SIGSEGV in 4 runs of 4.
_THREADS_SCRIPT = """
import threading
import numpy as np
from habc_mission import api, geometry
scenario = api.load("paper")
low, high = np.array(scenario.bounds_min), np.array(scenario.bounds_max)
def work(seed):
    rng = np.random.default_rng(seed)
    for _ in range(2):
        a, b = (low + rng.random((500, 2)) * (high - low) for _ in range(2))
        geometry.segments_clear(scenario, a, b, 0.2)
for round_ in range(20):
    geometry._obstacle_field.cache_clear()
    threads = [threading.Thread(target=work, args=(round_ * 4 + i,)) for i in range(4)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
"""


def test_threads_checking_one_map_at_once_do_not_crash():
    done = subprocess.run([sys.executable, "-c", _THREADS_SCRIPT], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]
