"""`habc-mission upload FILE` and `habc-mission plan --upload CONN` against the emulator."""
from __future__ import annotations

import pytest

from habc_mission import cli
from habc_mission import mission as M
from habc_mission.formats import write_mission_files
from habc_mission.link import connection, mission_protocol
from habc_mission.link.items import FENCE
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
    expected = M.plan_to_mission(require_feasible(plan(scenario, case.id, seed=1)), scenario, end="rtl", fence=True)
    assert f"uploaded {len(expected.items)} items, verified" in out
    assert f"uploaded {len(expected.fence_items)} fence items, verified" in out
    back = _read_back(vehicle)
    assert not mission_protocol.compare_items(list(expected.items), back, home_at_zero=True, autopilot="ardupilot")
    assert len(_read_back(vehicle, FENCE)) == len(expected.fence_items)


@pytest.mark.parametrize("name,backend", [("mission.plan", "pymavlink"), ("mission.waypoints", "pymavlink"),
                                          ("mission.plan", "mavsdk")])
def test_saved_files_upload_and_equal_the_mission(vehicle, tmp_path, capsys, name, backend):
    scenario, case = resolve("case8", None)
    mission = M.plan_to_mission(require_feasible(plan(scenario, case.id, seed=1)), scenario)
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
