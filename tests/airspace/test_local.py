import json

import numpy as np
import pytest
from shapely.geometry import Point

from habc_mission.airspace.geojson_zones import read_geojson
from habc_mission.airspace.kml_zones import read_kml_zones
from habc_mission.airspace.local import MAP_PAD_M, choose_origin, zones_to_local
from habc_mission.airspace.plan_zones import read_plan_zones
from habc_mission.airspace.zones import Zone
from habc_mission.errors import InputError
from habc_mission.geometry import points_clear
from habc_mission.scenario import Origin


def obstacles(zones):
    local = zones_to_local(zones, origin=Origin(-35.363261, 149.165230, 584.0))
    return local.scenario(30, 30, margin_m=3.0, altitude_m=30).obstacles


def test_geojson_kml_and_plan_geofence_give_the_same_obstacles(data):
    readers = (read_geojson(data / "same.geojson"), read_kml_zones(data / "same.kml"),
               read_plan_zones(data / "same_fence.plan"))
    shapes = [obstacles(zones) for zones in readers]
    assert [len(s) for s in shapes] == [2, 2, 2]
    for other in shapes[1:]:
        for a, b in zip(shapes[0], other):
            assert a.kind == b.kind == "polygon"
            assert a.geometry.hausdorff_distance(b.geometry) < 1e-6  # metres
            assert len(a.vertices) == len(b.vertices)
    assert [o.name for o in shapes[0]] == [o.name for o in shapes[1]] == ["block", "yard"]


def test_the_origin_is_the_centre_of_the_data_and_the_error_is_reported(data):
    zones = read_geojson(data / "zones.geojson")
    local = zones_to_local(zones)
    lats = [p[0] for z in zones for p in z.points_deg()]
    lons = [p[1] for z in zones for p in z.points_deg()]
    assert local.origin.lat_deg == pytest.approx((min(lats) + max(lats)) / 2)
    assert local.origin.lon_deg == pytest.approx((min(lons) + max(lons)) / 2)
    assert 0 <= local.conversion_error_m < 1e-3  # a 300 m map: far below a millimetre
    assert choose_origin([(0.0, 10.0), (2.0, 12.0)]) == Origin(1.0, 11.0, 0.0)


def test_the_conversion_error_grows_with_the_map(tmp_path):
    near, far = square_zone(60.0, 24.0, "a"), square_zone(60.0, 24.3, "b")  # 16.7 km apart
    error = zones_to_local([near, far]).conversion_error_m
    assert 1e-3 < error < 0.05  # d^3 / (6 R^2) at 8 km from the origin: about 2 mm


def square_zone(lat, lon, name, size_deg=1e-4):
    from shapely.geometry import box
    return Zone(name=name, where=f"test: {name}", shape_deg=box(lon, lat, lon + size_deg, lat + size_deg))


def test_a_50_km_map_is_refused_in_one_line():
    with pytest.raises(InputError, match="more than the 20 km a local frame may span") as error:
        zones_to_local([square_zone(60.0, 24.0, "a"), square_zone(60.0, 24.9, "b")])
    assert "\n" not in str(error.value)


def test_lon_lat_swapped_is_named_with_a_hint(tmp_path):
    good = [[24.0, 60.0], [24.001, 60.0], [24.001, 60.001], [24.0, 60.0]]
    swapped = [[60.0, 24.0], [60.0, 24.001], [60.001, 24.001], [60.0, 24.0]]
    path = tmp_path / "zones.geojson"
    path.write_text(json.dumps({"type": "FeatureCollection", "features": [
        {"type": "Feature", "properties": {"name": f"z{n}"}, "geometry": {"type": "Polygon", "coordinates": [r]}}
        for n, r in enumerate([good, good, swapped])]}))
    with pytest.raises(InputError, match=r"features\[2\].*swapped\? GeoJSON writes \[longitude, latitude\]"):
        zones_to_local(read_geojson(path))


def test_a_courtyard_is_free_space(data):
    local = zones_to_local(read_geojson(data / "zones.geojson"))
    scenario = local.scenario(30, 30, margin_m=3.0, altitude_m=30)
    block = next(o for o in scenario.obstacles if o.name == "block")
    courtyard = Point(block.geometry.interiors[0].centroid)
    assert len(block.geometry.interiors) == 1
    assert points_clear(scenario, [courtyard.coords[0]], 3.0)[0]
    assert not points_clear(scenario, [block.geometry.representative_point().coords[0]], 3.0)[0]


def test_a_circle_is_circumscribed_and_a_zone_margin_grows_it(data):
    zones = read_geojson(data / "zones.geojson")
    local = zones_to_local(zones)
    mast = next(o for o in local.scenario(30, 30, margin_m=3.0, altitude_m=30).obstacles if o.name == "mast")
    assert mast.kind == "circle" and mast.radius_m == 25.0
    assert mast.geometry.exterior.distance(Point(mast.center)) >= 25.0 - 1e-9
    from dataclasses import replace
    wider = zones_to_local([replace(z, margin_m=10.0) if z.name == "mast" else z for z in zones])
    grown = next(o for o in wider.scenario(30, 30, margin_m=3.0, altitude_m=30).obstacles if o.name == "mast")
    assert grown.radius_m == pytest.approx(32.0)  # 25 + (10 - 3): the zone keeps 10 m once inflated by 3


def test_a_zone_above_the_flight_does_not_block(data):
    local = zones_to_local(read_geojson(data / "zones.geojson"))
    at_30 = {o.name for o in local.scenario(30, 30, margin_m=3.0, altitude_m=30).obstacles}
    at_15 = {o.name for o in local.scenario(15, 15, margin_m=3.0, altitude_m=15).obstacles}
    assert at_30 == {"block", "mast"} and at_15 == {"block", "mast", "low roof"}


def test_an_inclusion_zone_bounds_the_flyable_area():
    from shapely.geometry import box
    fence = Zone(name="fence", where="t", inclusion=True, shape_deg=box(24.0, 60.0, 24.002, 60.001))
    local = zones_to_local([fence, square_zone(60.0004, 24.0009, "inside")])
    scenario = local.scenario(30, 30, margin_m=1.0, altitude_m=30)
    outside = next(o for o in scenario.obstacles if o.name == "outside fence")
    assert len(outside.geometry.interiors) == 1
    x0, y0 = local.bounds_min
    x1, y1 = local.bounds_max
    assert x1 - x0 == pytest.approx(111.6, abs=1.0) and y1 - y0 == pytest.approx(111.4, abs=1.0)
    centre = ((x0 + x1) / 2, (y0 + y1) / 2 - 40)
    assert points_clear(scenario, [centre], 1.0)[0]
    assert not points_clear(scenario, [(x0 + 0.5, y0 + 0.5)], 1.0)[0]  # within the margin of the fence


def test_without_an_inclusion_zone_the_map_is_padded():
    local = zones_to_local([square_zone(60.0, 24.0, "a")])
    width = local.bounds_max[0] - local.bounds_min[0]
    assert width == pytest.approx(2 * MAP_PAD_M + 5.57, abs=0.1)
    assert np.isfinite(local.conversion_error_m)
