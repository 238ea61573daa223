"""problem.combine_obstacles: a map's prepared arrays plus a zone's equal the arrays of both."""
from __future__ import annotations

from dataclasses import fields

import numpy as np
import pytest

from habc_mission.errors import InputError
from habc_mission.planning.problem import FINE_ELLIPSE_EDGES, combine_obstacles, prepare_obstacles
from habc_mission.scenario import Obstacle, circle_to_polygon, resolve


@pytest.mark.parametrize("name", ["paper", "warehouse"])
def test_combined_arrays_are_the_arrays_of_all_obstacles(name):
    scenario = resolve(name, "case1" if name == "paper" else "dock-to-bay")[0]
    zones = (Obstacle(name="z", kind="circle", geometry=circle_to_polygon((5.0, 2.0), 0.4), center=(5.0, 2.0),
                      radius_m=0.4),)
    args = (scenario.margin_m, tuple(scenario.bounds_min), tuple(scenario.bounds_max), 0.1)
    together = prepare_obstacles(scenario.obstacles + zones, *args, ellipse_edges=FINE_ELLIPSE_EDGES)
    combined = combine_obstacles(prepare_obstacles(scenario.obstacles, *args, ellipse_edges=FINE_ELLIPSE_EDGES),
                                 prepare_obstacles(zones, *args, ellipse_edges=FINE_ELLIPSE_EDGES), args[1], args[2])
    assert_same_arrays(together, combined)


def assert_same_arrays(together, combined) -> None:
    for field in fields(together):
        a, b = getattr(together, field.name), getattr(combined, field.name)
        if isinstance(a, np.ndarray):
            assert a.dtype == b.dtype and np.array_equal(a, b), field.name
        else:
            assert a == b, field.name


def test_arrays_on_different_rasters_are_refused():
    scenario = resolve("paper", "case1")[0]
    a = prepare_obstacles(scenario.obstacles, 0.2, (-3.0, -6.0), (11.0, 8.0), 0.1)
    b = prepare_obstacles(scenario.obstacles, 0.2, (-3.0, -6.0), (11.0, 8.0), 0.2)
    with pytest.raises(InputError, match="different rasters"):
        combine_obstacles(a, b, (-3.0, -6.0), (11.0, 8.0))


def test_combined_arrays_match_on_a_map_large_enough_for_the_obstacle_grid():
    from habc_mission.planning.problem import GRID_MIN_OBSTACLES

    def circle(n: int) -> Obstacle:
        centre = (float(n % 10), float(n // 10))
        return Obstacle(name=f"c{n}", kind="circle", geometry=circle_to_polygon(centre, 0.2), center=centre,
                        radius_m=0.2)

    count = GRID_MIN_OBSTACLES + 6
    map_obstacles = tuple(circle(n) for n in range(count - 2))
    zones = (circle(count - 2), circle(count - 1))
    args = (0.1, (-1.0, -1.0), (11.0, 11.0), 0.1)
    together = prepare_obstacles(map_obstacles + zones, *args)
    combined = combine_obstacles(prepare_obstacles(map_obstacles, *args), prepare_obstacles(zones, *args),
                                 args[1], args[2])
    assert len(together.cap_grid) > 1  # the grid is in use on this map
    assert_same_arrays(together, combined)
