"""`habc-mission upload FILE` and `habc-mission plan --upload CONN` against the emulator."""
from __future__ import annotations

import json
from pathlib import Path

import pytest

from habc_mission import cli
from habc_mission.formats import read_mission_file, read_plan, write_mission_files
from habc_mission.link import connection, mission_protocol
from habc_mission.link.items import FENCE, RALLY
from habc_mission.mission.items import plan_to_mission
from habc_mission.missionfiles.qtjson import dumps_qt
from habc_mission.planning.plan import plan, require_feasible
from habc_mission.scenario import resolve

pytestmark = pytest.mark.timeout(120)


@pytest.fixture
def vehicle(make_emulator):
    emu = make_emulator(autopilot="ardupilot", speedup=20.0)
    return f"tcp:127.0.0.1:{emu.tcp_port}"


def _read_back(conn: str, mission_type: int = 0):
    with connection.connect(conn, timeout_s=5) as client:
        return mission_protocol.download(client, mission_type=mission_type)


def test_plan_upload_with_fence_is_verified(vehicle, capsys):
    code = cli.main(["plan", "--scenario", "case2", "--seed", "1", "--upload", vehicle, "--fence", "--end", "rtl"])
    captured = capsys.readouterr()
    out = captured.out
    assert code == 0, out
    assert "warning: vehicle home is" in captured.err  # the emulator sits at ArduPilot's SITL home
    scenario, case = resolve("case2", None)
    expected = plan_to_mission(require_feasible(plan(scenario, case.id, seed=1)), scenario, end="rtl", fence=True)
    assert f"uploaded {len(expected.items)} items, verified" in out
    assert f"uploaded {len(expected.fence_items)} fence items, verified" in out
    back = _read_back(vehicle)
    assert not mission_protocol.compare_items(list(expected.items), back, home_at_zero=True, autopilot="ardupilot")
    assert len(_read_back(vehicle, FENCE)) == len(expected.fence_items)


@pytest.mark.parametrize("name,backend", [("mission.plan", "pymavlink"), ("mission.waypoints", "pymavlink"),
                                          ("mission.plan", "mavsdk")])
def test_saved_files_upload_and_equal_the_mission(vehicle, tmp_path, capsys, name, backend):
    scenario, case = resolve("case8", None)
    mission = plan_to_mission(require_feasible(plan(scenario, case.id, seed=1)), scenario)
    write_mission_files(tmp_path, mission)
    code = cli.main(["upload", str(tmp_path / name), "--connect", vehicle, "--backend", backend])
    assert code == 0
    assert f"uploaded {len(mission.items)} items, verified" in capsys.readouterr().out
    assert not mission_protocol.compare_items(list(mission.items), _read_back(vehicle), home_at_zero=True,
                                             autopilot="ardupilot")


def test_refused_item_gives_its_result_name_and_exit_5(vehicle, tmp_path, capsys):
    path = tmp_path / "bad.waypoints"
    path.write_text("QGC WPL 110\n"
                    "0\t1\t0\t16\t0\t0\t0\t0\t-35.3632610\t149.1652300\t584\t1\n"
                    "1\t0\t3\t22\t0\t0\t0\t0\t-35.3632610\t149.1652300\t2\t1\n"
                    "2\t0\t1\t16\t0\t0\t0\t0\t1.0\t2.0\t-2\t1\n")
    code = cli.main(["upload", str(path), "--connect", vehicle])
    err = capsys.readouterr().err
    assert code == 5
    assert "vehicle rejected mission item 2: MAV_MISSION_UNSUPPORTED_FRAME" in err


def test_upload_needs_a_valid_connection_string(tmp_path, capsys):
    path = tmp_path / "m.waypoints"
    path.write_text("QGC WPL 110\n0\t1\t0\t16\t0\t0\t0\t0\t-35.3632610\t149.1652300\t584\t1\n")
    assert cli.main(["upload", str(path), "--connect", "udpin://0.0.0.0:14550"]) == 2
    assert "not a URL" in capsys.readouterr().err


# --------------------------------------------------------------------------- the mission-file corpus

CORPUS = Path(__file__).parents[1] / "data" / "missions"
PLANS = sorted(p.name for p in CORPUS.glob("*.plan")) + ["old_format.mission"]


def _emulator_for(make_emulator, autopilot: str) -> str:
    return f"tcp:127.0.0.1:{make_emulator(autopilot=autopilot, speedup=20.0).tcp_port}"


@pytest.mark.parametrize("name", PLANS)
def test_corpus_plans_upload_and_read_back_equal_to_the_expanded_items(make_emulator, capsys, name):
    mission = read_plan(CORPUS / name)
    conn = _emulator_for(make_emulator, mission.autopilot)
    assert cli.main(["upload", str(CORPUS / name), "--connect", conn, "--fence"]) == 0
    out = capsys.readouterr().out
    assert f"uploaded {len(mission.items)} items, verified" in out
    ardupilot = mission.autopilot == "ardupilot"
    back = _read_back(conn)
    assert [it.command for it in back[1 if ardupilot else 0:]] == \
           [it.command for it in mission.items[1 if ardupilot else 0:]]
    assert not mission_protocol.compare_items(list(mission.items), back, home_at_zero=ardupilot,
                                              autopilot=mission.autopilot)
    for kind, items in ((FENCE, mission.fence_items), (RALLY, mission.rally_items)):
        assert not mission_protocol.compare_items(list(items), _read_back(conn, kind), autopilot=mission.autopilot)


def test_section_test_plan_uploads_its_five_items_in_order(make_emulator, capsys):
    conn = _emulator_for(make_emulator, "px4")
    assert cli.main(["upload", str(CORPUS / "section_test.plan"), "--connect", conn]) == 0
    assert "uploaded 5 items, verified" in capsys.readouterr().out
    assert [it.command for it in _read_back(conn)] == [22, 16, 16, 205, 16]


@pytest.mark.parametrize("name", ["area.poly", "fence.fen", "zones.kml"])
def test_fence_files_upload_with_fence_and_leave_the_mission_alone(make_emulator, capsys, name):
    conn = _emulator_for(make_emulator, "ardupilot")
    expected = read_mission_file(CORPUS / name).fence_items
    assert cli.main(["upload", str(CORPUS / name), "--connect", conn, "--fence"]) == 0
    assert f"uploaded {len(expected)} fence items, verified" in capsys.readouterr().out
    assert not mission_protocol.compare_items(list(expected), _read_back(conn, FENCE), autopilot="ardupilot")
    assert cli.main(["upload", str(CORPUS / name), "--connect", conn]) == 2  # nothing left without --fence
    assert "nothing to upload (its fence needs --fence)" in capsys.readouterr().err


def test_rally_file_uploads_always(make_emulator, capsys):
    conn = _emulator_for(make_emulator, "ardupilot")
    assert cli.main(["upload", str(CORPUS / "points.rally"), "--connect", conn]) == 0
    assert "uploaded 2 rally items, verified" in capsys.readouterr().out
    assert len(_read_back(conn, RALLY)) == 2 and len(_read_back(conn)) <= 1  # mission untouched (home only)


def test_fence_in_a_plan_stays_down_without_fence_and_says_so(make_emulator, capsys):
    conn = _emulator_for(make_emulator, "ardupilot")
    assert cli.main(["upload", str(CORPUS / "fence_rally_v2.plan"), "--connect", conn]) == 0
    captured = capsys.readouterr()
    assert "has 10 fence items, not uploaded without --fence" in captured.err
    assert "uploaded 1 rally item, verified" in captured.out
    assert _read_back(conn, FENCE) == []


def test_plan_for_another_firmware_is_warned_about(make_emulator, capsys):
    conn = _emulator_for(make_emulator, "px4")
    assert cli.main(["upload", str(CORPUS / "simple_null_params_jump.plan"), "--connect", conn]) == 0
    err = capsys.readouterr().err
    assert "warning:" in err and "made for ArduPilot firmware (firmwareType 3)" in err
    jump = next(it for it in _read_back(conn) if it.command == 177)
    assert jump.param1 == 2  # doJumpId 3 is seq 3 on ArduPilot, seq 2 once the home is dropped


BAD_PLANS = {
    "no_items.plan": ("survey_triggers.plan",
                      lambda d: d["mission"]["items"][1]["TransectStyleComplexItem"].pop("Items"),
                      "mission.items[1].TransectStyleComplexItem.Items: missing"),
    "unknown.plan": ("corridor_scan.plan", lambda d: d["mission"]["items"][1].update(complexItemType="spiral"),
                     "mission.items[1].complexItemType: unknown 'spiral'"),
    "two_vertices.plan": ("fence_rally_v2.plan",
                          lambda d: d["geoFence"]["polygons"][0].update(polygon=d["geoFence"]["polygons"][0]
                                                                        ["polygon"][:2]),
                          "geoFence.polygons[0].polygon: a polygon needs at least 3 vertices, got 2"),
}


def test_bad_files_are_one_line_exit_2_and_nothing_is_sent(make_emulator, tmp_path, capsys):
    conn = _emulator_for(make_emulator, "ardupilot")
    for name, (source, change, where) in BAD_PLANS.items():
        doc = json.loads((CORPUS / source).read_text())
        change(doc)
        (tmp_path / name).write_text(dumps_qt(doc))
        assert cli.main(["upload", str(tmp_path / name), "--connect", conn, "--fence"]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and where in err and str(tmp_path / name) in err
    assert len(_read_back(conn)) <= 1 and _read_back(conn, FENCE) == [] and _read_back(conn, RALLY) == []


def test_dry_run_prints_the_expanded_items_and_connects_to_nothing(capsys):
    assert cli.main(["upload", str(CORPUS / "survey_triggers.plan"), "--dry-run"]) == 0
    out = capsys.readouterr().out
    assert "19 mission items" in out and out.count("items[1] survey") == 16
    assert cli.main(["upload", str(CORPUS / "survey_triggers.plan")]) == 2
    assert "upload needs --connect CONN" in capsys.readouterr().err
