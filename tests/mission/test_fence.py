"""Geofence items: supersets of the inflated obstacles, read back, accepted by the emulator."""
from __future__ import annotations


import pytest
import shapely
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from habc_mission.errors import InputError
from habc_mission.frames import local_to_geodetic
from habc_mission.link.items import FENCE
from habc_mission.mission.corner_cut import FLIGHT_MARGIN_FRACTION
from habc_mission.mission.fence import FENCE_MAX_VERTICES, fence_items_to_shapes, fence_polygon
from habc_mission.mission.items import plan_to_mission



def test_fence_items_contain_the_inflated_obstacles(paper, paper_plan):
    m = plan_to_mission(paper_plan, paper, fence=True)
    items = m.fence_items
    assert [it.seq for it in items] == list(range(len(items)))
    assert all(it.mission_type == FENCE and it.frame == mavlink2.MAV_FRAME_GLOBAL for it in items)
    shapes = fence_items_to_shapes(items, paper.origin)
    inclusions = [s for s in shapes if s.inclusion]
    assert len(inclusions) == 1 and inclusions[0].geometry.area == pytest.approx(paper.bounds.area, rel=1e-4)
    exclusions = [s for s in shapes if not s.inclusion]
    assert len(exclusions) == len(paper.obstacles)
    fence_margin = FLIGHT_MARGIN_FRACTION * paper.margin_m
    path = shapely.LineString(paper_plan.waypoints)
    for obstacle, shape in zip(paper.obstacles, exclusions):
        inflated = obstacle.inflated(fence_margin)
        if obstacle.kind == "circle":
            assert shape.kind == "circle" and shape.radius_m >= obstacle.radius_m + fence_margin
        else:
            assert shape.kind == "polygon" and len(shape.geometry.exterior.coords) - 1 <= FENCE_MAX_VERTICES
        assert shape.geometry.buffer(0.008).contains(inflated)  # superset, to the degE7 rounding
        assert obstacle.inflated(paper.margin_m).contains(shape.geometry)  # but inside the planning margin
        assert not shape.geometry.intersects(path)  # the planned path never breaches it
    polygon_items = [it for it in items if it.command == mavlink2.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION]
    first = polygon_items[0]
    assert first.param1 == len([it for it in polygon_items[:int(first.param1)]])


def test_fence_polygon_is_a_small_superset_for_every_kind(paper):
    for obstacle in paper.obstacles:
        polygon = fence_polygon(obstacle, 0.1)
        assert len(polygon.exterior.coords) - 1 <= FENCE_MAX_VERTICES
        assert polygon.contains(obstacle.inflated(0.1).buffer(-1e-7))
        assert polygon.area < obstacle.inflated(0.1).area * 1.1


def test_incomplete_fence_polygon_is_an_input_error(paper, paper_plan):
    items = plan_to_mission(paper_plan, paper, fence=True).fence_items
    with pytest.raises(InputError, match="incomplete"):
        fence_items_to_shapes(items[:2], paper.origin)


def test_the_emulators_fence_accepts_our_items_and_guards_the_obstacles(paper, paper_plan):
    from sitl.fence import Fence

    fence = Fence.from_items(plan_to_mission(paper_plan, paper, fence=True).fence_items)
    for x, y in paper_plan.waypoints:
        lat, lon, _ = local_to_geodetic(x, y, paper.origin)
        assert fence.breach(float(lat), float(lon), 2.0) is None
    for obstacle in paper.obstacles:
        c = obstacle.geometry.representative_point()
        lat, lon, _ = local_to_geodetic(c.x, c.y, paper.origin)
        assert "exclusion" in fence.breach(float(lat), float(lon), 2.0)
    lat, lon, _ = local_to_geodetic(paper.bounds_max[0] + 1.0, 0.0, paper.origin)
    assert "inclusion" in fence.breach(float(lat), float(lon), 2.0)
