"""Mission Planner's .poly / .fen / .rally and KML / KMZ polygons: the fence and rally items they
give, and one-line errors naming file and line for bad ones."""
from __future__ import annotations

import zipfile
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from habc_mission import formats as F
from habc_mission.errors import InputError
from habc_mission.link.items import FENCE, RALLY
from habc_mission.missionfiles.zones import fence_zones

CORPUS = Path(__file__).parents[1] / "data" / "missions"
C = mavlink2


def test_poly_is_an_inclusion_polygon_without_its_closing_vertex():
    m = F.read_mission_file(CORPUS / "area.poly")
    assert not m.items and not m.rally_items
    assert [it.command for it in m.fence_items] == [C.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION] * 4
    assert [it.param1 for it in m.fence_items] == [4.0] * 4 and [it.seq for it in m.fence_items] == [0, 1, 2, 3]
    assert (m.fence_items[0].x, m.fence_items[0].y) == (-353628000, 1491648000)
    assert all(it.mission_type == FENCE for it in m.fence_items)


def test_fen_starts_with_the_return_point():
    m = F.read_mission_file(CORPUS / "fence.fen")
    zones = fence_zones(m.fence_items)
    assert [z.kind for z in zones] == ["polygon", "return"]
    assert len(zones[0].vertices_deg) == 4 and zones[1].center_deg == (-35.3634, 149.165)


def test_rally_lines_are_rally_points():
    m = F.read_mission_file(CORPUS / "points.rally")
    assert [(it.command, it.z, it.mission_type) for it in m.rally_items] == [(C.MAV_CMD_NAV_RALLY_POINT, 20.0, RALLY),
                                                                              (C.MAV_CMD_NAV_RALLY_POINT, 25.0, RALLY)]
    assert (m.rally_items[1].x, m.rally_items[1].y) == (-353636000, 1491657000)


def test_kml_polygons_in_folders_too_lines_ignored():
    m = F.read_mission_file(CORPUS / "zones.kml")
    zones = {len(z.vertices_deg): z for z in fence_zones(m.fence_items)}
    assert sorted(zones) == [3, 4] and all(z.inclusion for z in zones.values())
    assert zones[4].vertices_deg[0] == (-35.3625, 149.1645)  # KML is lon,lat: swapped


def test_kmz_reads_its_kml(tmp_path):
    path = tmp_path / "zones.kmz"
    with zipfile.ZipFile(path, "w") as archive:
        archive.write(CORPUS / "zones.kml", "doc.kml")
    assert F.read_mission_file(path).fence_items == F.read_mission_file(CORPUS / "zones.kml").fence_items


KML_POLYGON = ('<kml xmlns="http://www.opengis.net/kml/2.2"><Placemark><name>P</name><Polygon><outerBoundaryIs>'
               '<LinearRing><coordinates>{}</coordinates></LinearRing></outerBoundaryIs></Polygon></Placemark></kml>')


@pytest.mark.parametrize("name, text, where", [
    ("a.poly", "-35.1 149.1\n-35.2 149.2\n-35.1 149.1\n", ": a fence polygon needs at least 3 vertices, got 2"),
    ("b.poly", "-35.1 149.1\n-35.2\n", ":2: expected 'lat lon', got 1 fields"),
    ("c.poly", "-35.1 149.1\n-35.2 east\n", ":2: field lon must be a finite number, got 'east'"),
    ("d.poly", "-95.1 149.1\n", ":1: latitude/longitude -95.1, 149.1 out of range"),
    ("e.fen", "", ": no fence points"),
    ("f.rally", "RALLY -35.1 149.1 20 0 0\n", ":1: expected 'RALLY lat lon alt break_alt land_dir flags'"),
    ("g.rally", "RALLY -35.1 149.1 nan 0 0 0\n", ":1: field alt must be a finite number"),
    ("h.rally", "# nothing\n", ": no RALLY lines"),
    ("i.kml", "<kml><Document>", ": not a readable KML document"),
    ("j.kml", KML_POLYGON.format("149.1,-35.1 149.2,-35.1 149.1,-35.1"), ": placemark 'P': a polygon needs at least 3"),
    ("k.kml", '<kml xmlns="http://www.opengis.net/kml/2.2"><Document/></kml>', ": no Polygon placemark"),
    ("l.kmz", "not a zip", ": not a KMZ (zip) archive"),
])
def test_bad_zone_files_are_one_line_naming_file_and_line(tmp_path, name, text, where):
    path = tmp_path / name
    path.write_text(text)
    with pytest.raises(InputError) as error:
        F.read_mission_file(path)
    message = str(error.value)
    assert message.startswith(str(path)) and where in message and "\n" not in message
