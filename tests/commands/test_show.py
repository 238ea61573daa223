"""`habc-mission show FILE [--out PNG]`: the expanded items, zones and rally points, and a picture."""
from __future__ import annotations

from pathlib import Path

import pytest

from habc_mission import cli
from habc_mission.commands.show import item_rows, table, zone_rows
from habc_mission.formats import read_mission_file

CORPUS = Path(__file__).parents[1] / "data" / "missions"


def test_show_lists_every_expanded_item_with_its_source(capsys):
    assert cli.main(["show", str(CORPUS / "structure_scan.plan")]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].endswith("20 mission items, 0 fence zones (0 items), 0 rally points")
    rows = [line.split() for line in out[2:]]
    assert [r[0] for r in rows] == [str(n) for n in range(20)]
    assert rows[2][1] == "DO_SET_ROI_WPNEXT_OFFSET" and rows[2][-1] == "StructureScan"
    assert rows[1][6] == "NaN"  # the yaw QGroundControl leaves unchanged


def test_show_lists_zones_and_rally_points(capsys):
    assert cli.main(["show", str(CORPUS / "fence_rally_v2.plan")]) == 0
    out = capsys.readouterr().out
    assert "4 mission items, 5 fence zones (10 items), 1 rally points" in out
    mission = read_mission_file(CORPUS / "fence_rally_v2.plan")
    assert [r[1:3] for r in zone_rows(mission)] == [["polygon", "inclusion"], ["polygon", "exclusion"],
                                                    ["circle", "inclusion"], ["circle", "exclusion"],
                                                    ["return", "return point"]]
    assert zone_rows(mission)[3][3] == "radius 4.5 m"
    assert len(item_rows(mission)) == 4


@pytest.mark.parametrize("name", ["survey_triggers.plan", "zones.kml", "points.rally", "fence_rally_v1.plan"])
def test_show_out_writes_a_png(tmp_path, capsys, name):
    png = tmp_path / "mission.png"
    assert cli.main(["show", str(CORPUS / name), "--out", str(png)]) == 0
    assert f"wrote {png}" in capsys.readouterr().out
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 5000


def test_table_aligns_columns():
    text = table(["a", "name"], [["1", "x"], ["100", "longer"]])
    assert text.splitlines() == ["  a  name", "  1  x", "100  longer"]


def test_show_of_a_bad_file_is_one_line_and_exit_2(tmp_path, capsys):
    bad = tmp_path / "bad.poly"
    bad.write_text("-35.1 149.1\n")
    assert cli.main(["show", str(bad)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "a fence polygon needs at least 3 vertices, got 1" in err
