"""The structure-scan polygon offset: every edge moves outwards by the distance, either winding."""
from __future__ import annotations

import numpy as np
import pytest
import shapely

from habc_mission.missionfiles.structure_scan import offset_polygon_m


@pytest.mark.parametrize("seed", range(5))
@pytest.mark.parametrize("reverse", [False, True])
def test_offset_edges_lie_the_distance_outside(seed, reverse):
    rng = np.random.default_rng(seed)
    angles = np.sort(rng.uniform(0, 2 * np.pi, 7))
    convex = np.column_stack([np.cos(angles), np.sin(angles)]) * rng.uniform(10, 30)
    polygon = convex[::-1] if reverse else convex
    moved = offset_polygon_m(polygon, 4.0)
    original, grown = shapely.Polygon(polygon), shapely.Polygon(moved)
    assert grown.contains(original)
    for a, b in zip(moved, np.roll(moved, -1, axis=0)):  # each new edge is 4 m from the old outline
        assert shapely.LineString([a, b]).distance(original) == pytest.approx(4.0, abs=1e-6)
    assert len(moved) == len(polygon)


def test_offset_of_a_square_is_the_bigger_square():
    square = [(0, 0), (10, 0), (10, 10), (0, 10)]
    assert offset_polygon_m(square, 2.0) == pytest.approx(np.array([(-2, -2), (12, -2), (12, 12), (-2, 12)]))
