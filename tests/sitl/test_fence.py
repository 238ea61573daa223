"""Geofence from FENCE items: parsing, validation result codes, breach decisions."""
from __future__ import annotations

import math

import pytest
from hypothesis import given, settings, strategies as st
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sitl.fence import Fence, FenceError, lat_lon_to_local_m
from sitl.mission_store import FENCE, MissionItem

C = mavlink2
LAT0, LON0 = -35.363261, 149.165230
M_PER_DEG_LAT = 111_319.49  # on the projection's sphere
M_PER_DEG_LON = M_PER_DEG_LAT * math.cos(math.radians(LAT0))


def offset(east_m: float, north_m: float) -> tuple[float, float]:
    return LAT0 + north_m / M_PER_DEG_LAT, LON0 + east_m / M_PER_DEG_LON


def vertex(seq, lat, lon, n, command=C.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, group=0.0):
    return MissionItem(seq=seq, frame=C.MAV_FRAME_GLOBAL_INT, command=command, param1=float(n),
                       param2=group, x=round(lat * 1e7), y=round(lon * 1e7), mission_type=FENCE)


def polygon(first_seq, corners_m, command=C.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, group=0.0):
    return [vertex(first_seq + i, *offset(e, n), len(corners_m), command, group)
            for i, (e, n) in enumerate(corners_m)]


def circle(seq, east_m, north_m, radius_m, command=C.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, group=0.0):
    lat, lon = offset(east_m, north_m)
    return MissionItem(seq=seq, frame=C.MAV_FRAME_GLOBAL_INT, command=command, param1=radius_m,
                       param2=group, x=round(lat * 1e7), y=round(lon * 1e7), mission_type=FENCE)


def square(half_m, cx=0.0, cy=0.0):
    return [(cx - half_m, cy - half_m), (cx + half_m, cy - half_m), (cx + half_m, cy + half_m),
            (cx - half_m, cy + half_m)]


def at(fence: Fence, east_m, north_m, alt_m=10.0):
    return fence.breach(*offset(east_m, north_m), alt_m)


def test_projection_round_numbers():
    east, north = lat_lon_to_local_m(*offset(100.0, -50.0), (LAT0, LON0))
    assert (east, north) == (pytest.approx(100.0, abs=0.05), pytest.approx(-50.0, abs=0.05))


def test_inclusion_polygon():
    fence = Fence.from_items(polygon(0, square(100)))
    assert at(fence, 0, 0) is None
    assert at(fence, 99, -99) is None
    reason = at(fence, 101, 0)
    assert reason is not None and "outside inclusion polygon" in reason


def test_exclusion_polygon_inside_inclusion():
    items = polygon(0, square(200)) + polygon(4, square(20, cx=50), C.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION)
    fence = Fence.from_items(items)
    assert at(fence, 0, 0) is None
    assert "inside exclusion polygon at item 4" == at(fence, 50, 5)


def test_circles():
    items = [circle(0, 0, 0, 100.0), circle(1, 30, 0, 10.0, C.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION)]
    fence = Fence.from_items(items)
    assert at(fence, 0, 0) is None
    assert at(fence, 0, 99) is None
    assert "outside inclusion circle" in at(fence, 0, 101)
    assert "inside exclusion circle at item 1" == at(fence, 32, 0)


def test_inclusion_groups_need_all_zones_of_one_group():
    # group 0: two overlapping squares (must be in both); group 1: a far circle
    items = (polygon(0, square(100)) + polygon(4, square(100, cx=150), group=0.0)
             + [circle(8, 1000, 0, 50.0, group=1.0)])
    fence = Fence.from_items(items)
    assert at(fence, 75, 0) is None       # in both squares of group 0
    assert at(fence, 0, 0) is not None     # only in the first square, not in group 1's circle
    assert at(fence, 1000, 10) is None     # in group 1
    assert at(fence, 500, 0) is not None


def test_altitude_cap():
    fence = Fence.from_items(polygon(0, square(100)), alt_max_m=50.0)
    assert at(fence, 0, 0, alt_m=49.0) is None
    assert "altitude" in at(fence, 0, 0, alt_m=51.0)


def test_no_fence_never_breaches():
    fence = Fence.from_items([])
    assert fence.empty and at(fence, 1e5, 1e5) is None


def test_return_point_kept():
    rp = MissionItem(seq=4, frame=C.MAV_FRAME_GLOBAL_INT, command=C.MAV_CMD_NAV_FENCE_RETURN_POINT,
                     x=round(LAT0 * 1e7), y=round(LON0 * 1e7), mission_type=FENCE)
    fence = Fence.from_items(polygon(0, square(100)) + [rp])
    assert fence.return_point_deg == pytest.approx((LAT0, LON0))


def test_many_polygons_of_many_vertices():
    ring = [(100 * math.cos(a), 100 * math.sin(a)) for a in [2 * math.pi * k / 100 for k in range(100)]]
    items = []
    for p in range(7):
        items += polygon(len(items), [(e + p * 1000, n) for e, n in ring],
                         C.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION)
    fence = Fence.from_items(items)
    assert len(fence.polygons) == 7 and len(items) == 700
    assert at(fence, 6000, 0) is not None and at(fence, 500, 0) is None


@pytest.mark.parametrize("items, result, seq", [
    (lambda: polygon(0, square(100))[:3], C.MAV_MISSION_INVALID_PARAM1, 0),          # count 4, 3 given
    (lambda: polygon(0, square(100)[:2]), C.MAV_MISSION_INVALID_PARAM1, 0),          # 2 vertices
    (lambda: [vertex(0, LAT0, LON0, 3.5)] * 3, C.MAV_MISSION_INVALID_PARAM1, 0),     # non-integer count
    (lambda: [vertex(0, LAT0, LON0, math.nan)], C.MAV_MISSION_INVALID_PARAM1, 0),
    # two 4-vertex polygons cut short run together: the error shows where the count runs out
    (lambda: polygon(0, square(100))[:2] + polygon(2, square(50)), C.MAV_MISSION_INVALID_PARAM1, 4),
    (lambda: polygon(0, square(100))[:3] + [vertex(3, LAT0, LON0, 5)], C.MAV_MISSION_INVALID_PARAM1, 3),
    (lambda: [circle(0, 0, 0, 0.0)], C.MAV_MISSION_INVALID_PARAM1, 0),
    (lambda: [circle(0, 0, 0, math.inf)], C.MAV_MISSION_INVALID_PARAM1, 0),
    (lambda: [circle(0, 0, 0, 10.0, group=-1.0)], C.MAV_MISSION_INVALID_PARAM2, 0),
    (lambda: [vertex(0, 95.0, LON0, 3)] * 3, C.MAV_MISSION_INVALID_PARAM5_X, 0),
    (lambda: [circle(0, 0, 0, 10.0), MissionItem(seq=1, frame=0, command=C.MAV_CMD_NAV_WAYPOINT,
                                                 mission_type=FENCE)], C.MAV_MISSION_UNSUPPORTED, 1),
])
def test_invalid_fences_name_item_and_result(items, result, seq):
    with pytest.raises(FenceError) as error:
        Fence.from_items(items())
    assert (error.value.result, error.value.seq) == (result, seq)
    assert f"fence item {seq}" in str(error.value)


@settings(max_examples=60, deadline=None)
@given(radius_m=st.floats(20.0, 2000.0), sides=st.integers(3, 40), bearing=st.floats(0.0, 2 * math.pi),
       fraction=st.floats(0.0, 3.0))
def test_regular_polygon_matches_its_inscribed_and_circumscribed_circles(radius_m, sides, bearing, fraction):
    """Inside the inscribed circle: no breach; outside the circumscribed one: a breach."""
    corners = [(radius_m * math.cos(2 * math.pi * k / sides), radius_m * math.sin(2 * math.pi * k / sides))
               for k in range(sides)]
    fence = Fence.from_items(polygon(0, corners))
    inscribed_m = radius_m * math.cos(math.pi / sides)
    distance_m = fraction * radius_m
    east, north = distance_m * math.cos(bearing), distance_m * math.sin(bearing)
    if distance_m < 0.99 * inscribed_m:
        assert at(fence, east, north) is None
    elif distance_m > 1.01 * radius_m:
        assert at(fence, east, north) is not None
    # the same geometry as an exclusion zone gives the opposite answers
    exclusion = Fence.from_items(polygon(0, corners, C.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION))
    if distance_m < 0.99 * inscribed_m:
        assert at(exclusion, east, north) is not None
    elif distance_m > 1.01 * radius_m:
        assert at(exclusion, east, north) is None
