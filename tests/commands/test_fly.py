"""`habc-mission fly` end to end against the bundled emulator over real sockets: three paper cases
with both backends, PX4, a deliberately bad mission (exit 4), no vehicle (exit 5), home checks,
and the report / rerun / PNG outputs."""
from __future__ import annotations

import json
import re
import socket
from dataclasses import replace

import numpy as np
import pytest

from habc_mission import cli
from habc_mission.commands.fly import FlyOptions, fly_plan
from habc_mission.commands.upload import LinkOptions
from habc_mission.errors import ClearanceViolation
from habc_mission.frames import local_to_geodetic
from habc_mission.link.connection import mavlink2
from habc_mission.mission.items import plan_to_mission, renumber
from habc_mission.planning.plan import plan, require_feasible
from habc_mission.popup import point_at
from habc_mission.scenario import resolve
from habc_mission.viz import recording_entities

pytestmark = pytest.mark.timeout(120)

SPEEDUP = "40"


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


# Three maps on pymavlink, and MAVSDK on one of them: the backend does not see the map (it uploads
# and flies items), and tests/link/test_client_contract.py flies case1 over MAVSDK on both personalities.
@pytest.mark.parametrize("case, backend", [("case1", "pymavlink"), ("case5", "pymavlink"), ("case9", "pymavlink"),
                                           ("case1", "mavsdk")])
def test_fly_passes_verification(tmp_path, capsys, case, backend):
    report_path = tmp_path / "report.json"
    code = cli.main(["fly", "--scenario", case, "--seed", "1", "--speedup", SPEEDUP, "--backend", backend,
                     "--report", str(report_path)])
    out = capsys.readouterr().out
    assert code == 0, out
    assert "verified" in out and "PASS" in out
    assert re.search(r"item \d+ of \d+, [\d.]+ m to go", out)  # progress
    report = json.loads(report_path.read_text())
    assert report["passed"] is True and report["case"] == case
    assert report["samples"] > 100  # 10 Hz of vehicle time over a ~30 s flight
    assert report["min_clearance_m"] >= report["verify_margin_m"]
    assert report["flown_length_m"] == pytest.approx(report["planned_length_m"], rel=0.1)


def test_fly_end_rtl_flies_back_along_the_path_and_passes(tmp_path, capsys):
    # RTL straight from the goal crosses 'u-block' on case1 (this exited 4): the mission flies back first.
    report_path = tmp_path / "report.json"
    code = cli.main(["fly", "--scenario", "case1", "--seed", "1", "--speedup", SPEEDUP, "--end", "rtl",
                     "--report", str(report_path)])
    out = capsys.readouterr().out
    assert code == 0, out
    assert "flight ended (landed)" in out and "PASS" in out
    report = json.loads(report_path.read_text())
    assert report["passed"] is True and report["min_clearance_m"] >= report["verify_margin_m"]
    # The whole track is verified: out and back, about twice the planned length.
    assert report["flown_length_m"] == pytest.approx(2 * report["planned_length_m"], rel=0.1)


def test_fly_px4_with_fence_and_outputs(tmp_path, capsys):
    rrd, out_dir = tmp_path / "flight.rrd", tmp_path / "out"
    code = cli.main(["fly", "--scenario", "case2", "--seed", "1", "--speedup", SPEEDUP, "--autopilot", "px4",
                     "--fence", "--rrd", str(rrd), "--out", str(out_dir)])
    out = capsys.readouterr().out
    assert code == 0, out
    assert "fence items, verified" in out
    entities = recording_entities(rrd)
    assert any("plan" in e for e in entities) and any("track" in e for e in entities)
    assert (out_dir / "flight.png").stat().st_size > 1000
    assert (out_dir / "mission.plan").exists() and (out_dir / "mission.waypoints").exists()


def _straight_line_mission(scenario, p):
    """A mission flying straight from start to goal, through an obstacle (bypasses the planner)."""
    good = plan_to_mission(p, scenario, autopilot="ardupilot")
    goal = good.items[good.waypoint_seqs[-1]]
    items = [it for it in good.items if it.command != mavlink2.MAV_CMD_NAV_WAYPOINT or it.seq == 0]
    land = items.pop()
    items += [replace(goal, param1=0.0), land]
    return replace(good, items=renumber(items), waypoint_seqs=(len(items) - 2,))


def test_straight_line_through_an_obstacle_fails_with_exit_4(tmp_path):
    scenario, case = resolve("case1", None)
    p = require_feasible(plan(scenario, case.id, seed=1))
    options = FlyOptions(link=LinkOptions(connect=None, backend="pymavlink", signing_key=None,
                                          connect_timeout_s=5.0),
                         speedup=float(SPEEDUP), report=str(tmp_path / "report.json"))
    with pytest.raises(ClearanceViolation, match=r"obstacle 'pentagon'.*commanded brake, then RTL") as info:
        fly_plan(scenario, p, options, mission=_straight_line_mission(scenario, p), say=lambda text: None)
    assert info.value.exit_code == 4
    report = json.loads((tmp_path / "report.json").read_text())
    assert report["passed"] is False and "pentagon" in report["violations"]


def test_no_vehicle_is_a_clear_timeout_with_exit_5(capsys):
    url = f"udpin:127.0.0.1:{_free_udp_port()}"
    code = cli.main(["fly", "--scenario", "case1", "--seed", "1", "--connect", url, "--connect-timeout", "0.5"])
    err = capsys.readouterr().err
    assert code == 5
    assert err.strip() == f"habc-mission: error: no heartbeat from {url} within 0.5 s"


def test_external_vehicle_home_must_be_at_the_start_unless_anchored(make_emulator, capsys):
    emu = make_emulator(autopilot="ardupilot", speedup=float(SPEEDUP))  # home: ArduPilot's SITL default
    conn = f"tcp:127.0.0.1:{emu.tcp_port}"
    code = cli.main(["fly", "--scenario", "case3", "--seed", "1", "--connect", conn])
    assert code == 2
    assert "m from the start of case3" in capsys.readouterr().err
    code = cli.main(["fly", "--scenario", "case3", "--seed", "1", "--connect", conn, "--anchor-at-home"])
    out = capsys.readouterr().out
    assert code == 0, out
    assert "anchored the map" in out and "PASS" in out


def test_vehicle_fence_stops_a_bad_mission_and_fly_reports_the_failsafe():
    from habc_mission.errors import VehicleFailsafe
    scenario, case = resolve("case1", None)
    p = require_feasible(plan(scenario, case.id, seed=1))
    bad = replace(_straight_line_mission(scenario, p),
                  fence_items=plan_to_mission(p, scenario, fence=True).fence_items)
    options = FlyOptions(link=LinkOptions(connect=None, backend="pymavlink", signing_key=None,
                                          connect_timeout_s=5.0), speedup=float(SPEEDUP))
    lines = []
    with pytest.raises(VehicleFailsafe, match=r"vehicle failsafe: .*[Ff]ence") as info:
        fly_plan(scenario, p, options, mission=bad, say=lines.append)
    assert info.value.exit_code == 5
    assert "fence enabled" in lines


def test_px4_that_answers_temporarily_rejected_after_the_upload_still_flies(make_emulator, capsys):
    scenario, case = resolve("case10", None)
    lat, lon, _ = local_to_geodetic(*case.start, scenario.origin)
    emu = make_emulator(autopilot="px4", speedup=float(SPEEDUP), busy_after_change_s=40.0,
                        home=(float(lat), float(lon), scenario.origin.alt_m, 0.0))
    code = cli.main(["fly", "--scenario", "case10", "--seed", "1", "--connect", f"tcp:127.0.0.1:{emu.tcp_port}"])
    out = capsys.readouterr().out
    assert code == 0, out
    assert "PASS" in out
    with emu.lock:
        assert emu.vehicle.landed and not emu.vehicle.armed


def test_loiter_ending_stops_on_arrival_at_the_goal(capsys):
    code = cli.main(["fly", "--scenario", "case2", "--seed", "1", "--speedup", SPEEDUP, "--end", "loiter"])
    out = capsys.readouterr().out
    assert code == 0, out
    assert "flight ended (loitering)" in out and "PASS" in out


def test_fly_signed_with_the_bundled_emulator(tmp_path, capsys):
    key_file = tmp_path / "key.txt"
    key_file.write_text("a passphrase both sides know\n")
    code = cli.main(["fly", "--scenario", "case11", "--seed", "1", "--speedup", SPEEDUP,
                     "--signing-key-file", str(key_file)])
    out = capsys.readouterr().out
    assert code == 0, out
    assert "PASS" in out


def test_flight_timeout_is_a_link_error_with_exit_5(capsys):
    code = cli.main(["fly", "--scenario", "case4", "--seed", "1", "--speedup", "4", "--timeout", "1"])
    assert code == 5
    assert "flight did not finish within 1 s" in capsys.readouterr().err


def _events_file(tmp_path, tables: str):
    path = tmp_path / "events.toml"
    path.write_text(tables)
    return path


@pytest.mark.serial  # an in-flight swap at speed-up: tests/test_inflight.py
def test_fly_events_replans_in_flight_and_reports_the_zone(tmp_path, capsys):
    scenario = resolve("case1")[0]
    planned = require_feasible(plan(scenario, "case1", seed=1))
    x, y = point_at(np.asarray(planned.waypoints), 0.6 * planned.length_m)
    events = _events_file(tmp_path, f'[[events]]\nat_fraction = 0.2\naction = "add"\n[events.zone]\n'
                                    f'name = "popup"\ncircle = {{ center = [{x:.3f}, {y:.3f}], radius = 0.3 }}\n')
    report_path, rrd = tmp_path / "report.json", tmp_path / "flight.rrd"
    code = cli.main(["fly", "--scenario", "case1", "--seed", "1", "--speedup", "4", "--events", str(events),
                     "--report", str(report_path), "--rrd", str(rrd)])
    out = capsys.readouterr().out
    assert code == 0, out
    assert "upload: warm-started HABC" in out and "new mission on the vehicle" in out
    report = json.loads(report_path.read_text())
    (entry,) = report["events"]
    assert entry["zone"] == "popup" and entry["action"] == "add" and entry["passed"] is True
    assert entry["clearance_after_m"] >= report["verify_margin_m"] and entry["replan_s"] > 0
    # the swap time may come before the upload is confirmed: a new leg within swap.ON_LEG_DEG of the
    # course already flown counts as joined at once (swap.py); it is measured all the same
    assert entry["upload_s"] > 0 and entry["swap_s"] is not None and entry["swap_s"] >= 0
    entities = recording_entities(rrd)
    assert "/world/zones/popup" in entities and "/world/replanned" in entities and "/world/track" in entities


@pytest.mark.parametrize("text, expected", [
    ('[[events]]\nat_fraction = 1.5\naction = "add"\n[events.zone]\nname = "z"\ncircle = { center = [4.0, 2.0], '
     'radius = 0.3 }\n', "events[0].at_fraction"),
    ('[[events]]\nat_s = 3.0\naction = "remove"\n[events.zone]\nname = "nowhere"\n', "remove of unknown zone"),
])
def test_fly_with_a_bad_events_file_is_one_line_and_exit_2(tmp_path, capsys, text, expected):
    code = cli.main(["fly", "--scenario", "case1", "--seed", "1", "--events", str(_events_file(tmp_path, text))])
    err = capsys.readouterr().err
    assert code == 2 and expected in err and len(err.strip().splitlines()) == 1, err


def test_fly_events_with_end_rtl_is_refused_before_the_flight(tmp_path, capsys):
    events = _events_file(tmp_path, '[[events]]\nat_s = 3.0\naction = "add"\n[events.zone]\nname = "z"\n'
                                    'circle = { center = [4.0, 2.0], radius = 0.3 }\n')
    code = cli.main(["fly", "--scenario", "case1", "--seed", "1", "--end", "rtl", "--events", str(events)])
    captured = capsys.readouterr()
    assert code == 2 and "--events with --end rtl" in captured.err
    assert "uploaded" not in captured.out
