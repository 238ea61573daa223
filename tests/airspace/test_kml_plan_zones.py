import json

import pytest

from habc_mission.airspace.kml_zones import read_kml_zones
from habc_mission.airspace.plan_zones import read_plan_zones
from habc_mission.errors import InputError
from habc_mission.missionfiles.qtjson import dumps_qt

OUTER = "24.000,60.000,0 24.002,60.000,0 24.002,60.001,0 24.000,60.001,0 24.000,60.000,0"
INNER = "24.0005,60.0003,0 24.0015,60.0003,0 24.0015,60.0007,0 24.0005,60.0007,0 24.0005,60.0003,0"


def kml(body: str) -> str:
    return ('<?xml version="1.0" encoding="UTF-8"?>\n<kml xmlns="http://www.opengis.net/kml/2.2"><Document>'
            + body + "</Document></kml>\n")


def test_a_kml_polygon_keeps_its_inner_boundary_as_a_hole(tmp_path):
    path = tmp_path / "yard.kml"
    path.write_text(kml(f"<Placemark><name>yard</name><Polygon><outerBoundaryIs><LinearRing><coordinates>{OUTER}"
                        f"</coordinates></LinearRing></outerBoundaryIs><innerBoundaryIs><LinearRing><coordinates>"
                        f"{INNER}</coordinates></LinearRing></innerBoundaryIs></Polygon></Placemark>"))
    (zone,) = read_kml_zones(path)
    assert zone.name == "yard" and len(zone.shape_deg.interiors) == 1 and not zone.shape_deg.has_z


def test_a_self_intersecting_kml_ring_is_one_line(tmp_path):
    path = tmp_path / "bad.kml"
    bowtie = "24.0,60.0,0 24.001,60.001,0 24.001,60.0,0 24.0,60.001,0 24.0,60.0,0"
    path.write_text(kml(f"<Placemark><name>bow</name><Polygon><outerBoundaryIs><LinearRing><coordinates>{bowtie}"
                        "</coordinates></LinearRing></outerBoundaryIs></Polygon></Placemark>"))
    with pytest.raises(InputError, match=r"placemark 'bow': invalid polygon: Self-intersection") as error:
        read_kml_zones(path)
    assert "\n" not in str(error.value)


def test_a_plan_geofence_gives_exclusion_and_inclusion_zones(data, tmp_path):
    document = json.loads((data / "same_fence.plan").read_text())
    polygons = document["geoFence"]["polygons"]
    polygons.append({"inclusion": True, "polygon": [[-35.3645, 149.1640], [-35.3645, 149.1690],
                                                    [-35.3600, 149.1690], [-35.3600, 149.1640]], "version": 1})
    document["geoFence"]["circles"] = [{"circle": {"center": [-35.3620, 149.1675], "radius": 12.5},
                                        "inclusion": False, "version": 1}]
    path = tmp_path / "fence.plan"
    path.write_text(dumps_qt(document))
    zones = read_plan_zones(path)
    assert [(z.name, z.inclusion, z.is_circle) for z in zones] == [
        ("geoFence.polygons[0]", False, False), ("geoFence.polygons[1]", False, False),
        ("geoFence.polygons[2]", True, False), ("geoFence.circles[0]", False, True)]
    assert zones[3].radius_m == 12.5


def test_a_plan_without_a_geofence_has_no_zones(data):
    with pytest.raises(InputError, match="no geofence polygon or circle"):
        read_plan_zones(data / "survey.plan")
