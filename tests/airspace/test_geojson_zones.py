import json

import pytest

from habc_mission.airspace.geojson_zones import read_geojson
from habc_mission.errors import InputError


def test_polygons_with_holes_circles_and_bands(data):
    zones = {z.name: z for z in read_geojson(data / "zones.geojson")}
    assert set(zones) == {"block", "mast", "low roof"}
    assert len(zones["block"].shape_deg.interiors) == 1  # the courtyard
    assert zones["mast"].is_circle and zones["mast"].radius_m == 25.0
    assert (zones["low roof"].floor_m, zones["low roof"].ceiling_m) == (0.0, 20.0)


def test_a_multipolygon_is_one_zone_per_part(tmp_path):
    square = [[24.0, 60.0], [24.001, 60.0], [24.001, 60.001], [24.0, 60.0]]
    far = [[24.01, 60.0], [24.011, 60.0], [24.011, 60.001], [24.01, 60.0]]
    path = tmp_path / "multi.geojson"
    path.write_text(json.dumps({"type": "Feature", "properties": {"name": "pair", "margin_m": 10},
                                "geometry": {"type": "MultiPolygon", "coordinates": [[square], [far]]}}))
    zones = read_geojson(path)
    assert [z.name for z in zones] == ["pair part 1", "pair part 2"] and zones[0].margin_m == 10.0


BOWTIE = [[24.0, 60.0], [24.001, 60.001], [24.001, 60.0], [24.0, 60.001], [24.0, 60.0]]


@pytest.mark.parametrize("text, message", [
    ("{not json", "not valid JSON"),
    ('{"type": "Polygon", "coordinates": [[[24, 60], [24.1, 60], [24, 60]]]}', "invalid GeoJSON: Each linear ring"),
    ('{"type": "FeatureCollection", "features": []}', "empty FeatureCollection"),
    (json.dumps({"type": "Polygon", "coordinates": [BOWTIE]}), "Self-intersection"),
    ('{"type": "Point", "coordinates": [24, 60]}', "needs a radius_m"),
    ('{"type": "LineString", "coordinates": [[24, 60], [24.1, 60]]}', "a LineString is not a zone"),
    ('{"type": "Feature", "properties": {"radius_m": -1}, "geometry": {"type": "Point", "coordinates": [24, 60]}}',
     "radius_m"),
    ('{"type": "Feature", "properties": {"radius_m": 5}, "geometry": {"type": "Point", "coordinates": [24, 95]}}',
     "latitude"),
    ('[1, 2]', "not GeoJSON"),
])
def test_bad_files_are_one_line(tmp_path, text, message):
    path = tmp_path / "bad.geojson"
    path.write_text(text)
    with pytest.raises(InputError, match=message) as error:
        read_geojson(path)
    assert "\n" not in str(error.value) and str(path) in str(error.value)
