import math

import pytest
from shapely import union_all
from shapely.geometry import Polygon

from habc_mission import validate
from habc_mission.airspace.zones import Zone, blocks_at, check_band, check_polygon, hole_free_parts
from habc_mission.errors import InputError

SQUARE = [(24.0, 60.0), (24.001, 60.0), (24.001, 60.001), (24.0, 60.001)]
HOLE = [(24.0003, 60.0003), (24.0007, 60.0003), (24.0007, 60.0007), (24.0003, 60.0007)]


def banded(floor, ceiling):
    return Zone(name="z", where="test", shape_deg=Polygon(SQUARE), floor_m=floor, ceiling_m=ceiling)


@pytest.mark.parametrize("floor, ceiling, low, high, margin, blocks", [
    (None, None, 30, 30, 3, True),
    (0, 20, 30, 30, 3, False),  # over the ceiling with more than the margin to spare
    (0, 28, 30, 30, 3, True),  # 2 m over it: within the margin
    (50, 100, 30, 30, 3, False),  # under the floor
    (50, 100, 30, 60, 3, True),  # a climbing leg through the band
    (0, 20, None, None, 3, True),  # unknown height (terrain frame): every zone blocks
])
def test_an_altitude_band_blocks_only_the_heights_it_holds(floor, ceiling, low, high, margin, blocks):
    assert blocks_at(banded(floor, ceiling), low, high, margin) is blocks


def test_a_band_needs_its_floor_below_its_ceiling():
    assert check_band(10, 20, "z") == (10.0, 20.0)
    with pytest.raises(InputError, match="floor_m 20 must be below ceiling_m 10"):
        check_band(20, 10, "z")
    with pytest.raises(InputError, match="ceiling"):
        check_band(0, math.nan, "z")


def test_check_polygon_keeps_holes_and_orients_the_outer_ring_counter_clockwise():
    polygon = check_polygon(Polygon(SQUARE[::-1], [HOLE]), "z")
    assert polygon.exterior.is_ccw and len(polygon.interiors) == 1


@pytest.mark.parametrize("shape, message", [
    (Polygon([(24.0, 60.0), (24.001, 60.001), (24.001, 60.0), (24.0, 60.001)]), "Self-intersection"),
    (Polygon([(24.0, 91.0), (24.001, 91.0), (24.001, 91.001)]), "latitude"),
    (Polygon([(24.0 + 1e-3 * math.cos(t / 20), 60 + 1e-3 * math.sin(t / 20))
              for t in range(validate.MAX_POLYGON_VERTICES + 1)]), "vertices"),
])
def test_check_polygon_refuses_with_one_line(shape, message):
    with pytest.raises(InputError, match=message) as error:
        check_polygon(shape, "file.geojson: features[0]")
    assert "\n" not in str(error.value) and str(error.value).startswith("file.geojson: features[0]")


def test_hole_free_parts_cover_the_polygon_without_holes():
    polygon = Polygon(SQUARE, [HOLE, [(24.0001, 60.0001), (24.0002, 60.0001), (24.0002, 60.0002)]])
    parts = hole_free_parts(polygon)
    assert len(parts) >= 2 and all(not p.interiors for p in parts)
    union = union_all(parts)
    assert union.symmetric_difference(polygon).area < 1e-12 * polygon.area + 1e-16
