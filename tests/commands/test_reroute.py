"""``habc-mission reroute``: files out, exit codes, and the survey rerouted, uploaded, flown on the
bundled emulator and verified against the zones."""
from __future__ import annotations

import json
from pathlib import Path

import pytest

from habc_mission import cli, pipeline
from habc_mission.airspace.geojson_zones import read_geojson
from habc_mission.airspace.reroute import reroute_mission
from habc_mission.formats import read_mission_file
from habc_mission.link.client import open_client
from habc_mission.planning.plan import PlannerSettings

DATA = Path(__file__).resolve().parents[1] / "data" / "airspace"
SPEEDUP = 50.0


def test_reroute_writes_both_files_and_says_what_changed(tmp_path, capsys):
    code = cli.main(["reroute", str(DATA / "survey.plan"), "--zones", str(DATA / "zones.geojson"), "--seed", "1",
                     "--out", str(tmp_path)])
    out = capsys.readouterr().out
    assert code == 0
    assert out.count("  leg item") == 3 and "optimum" in out and "kept 8 clear legs" in out
    assert "largest conversion error" in out
    written = json.loads((tmp_path / "mission.plan").read_text())
    assert written["geoFence"]["circles"] and (tmp_path / "mission.waypoints").read_text().startswith("QGC WPL 110")


@pytest.mark.parametrize("mission, zones, message", [
    ("jump_across.plan", "zones.geojson", "DO_JUMP to item 2"),
    ("survey.plan", "missing.geojson", "cannot read"),
    ("survey.plan", "survey.plan", "no geofence polygon or circle"),
])
def test_reroute_mistakes_are_one_line_exit_2(capsys, mission, zones, message):
    code = cli.main(["reroute", str(DATA / mission), "--zones", str(DATA / zones)])
    err = capsys.readouterr().err
    assert code == 2 and message in err and err.count("\n") == 1


def test_the_rerouted_survey_uploads_flies_and_passes_verification(make_emulator, tmp_path, capsys):
    mission = read_mission_file(DATA / "survey.plan")
    lat, lon, alt = mission.home
    emu = make_emulator(autopilot="ardupilot", speedup=SPEEDUP, home=(lat, lon, alt, 0.0))
    code = cli.main(["reroute", str(DATA / "survey.plan"), "--zones", str(DATA / "zones.geojson"), "--seed", "1",
                     "--out", str(tmp_path), "--upload", f"tcp:127.0.0.1:{emu.tcp_port}"])
    out = capsys.readouterr().out
    assert code == 0 and "verified" in out.lower()
    result = reroute_mission(mission, read_geojson(DATA / "zones.geojson"), margin_m=3.0,
                             settings=PlannerSettings(), seed=1)
    uploaded = read_mission_file(tmp_path / "mission.plan")
    assert [(it.command, it.x, it.y) for it in uploaded.items] == [(it.command, it.x, it.y)
                                                                  for it in result.mission.items]
    with open_client(f"tcp:127.0.0.1:{emu.tcp_port}") as client:  # the flight pipeline, the zones as the map
        _, report = pipeline.fly_uploaded(client, result.verify_scenario(), result.as_plan(), uploaded,
                                          timeout_s=240.0, end="rtl")
    assert report.passed, report.summary()
    assert set(report.clearance_by_obstacle_m) == {"block", "mast"}
    assert report.verify_margin_m == 1.5  # half the 3 m planning margin
    assert report.min_clearance_m >= report.verify_margin_m

