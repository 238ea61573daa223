"""Interop proof with a stock ground station: a real MAVProxy process (PyPI MAVProxy) connected to
the bundled emulator over TCP, driven line by line as a user types at its prompt.

- `module load habc_mission.mavproxy_habc`, `habc plan case1`, `habc upload`, then MAVProxy's own
  `wp list` / `wp save` read the mission back and it equals ours item by item;
- MAVProxy's own `wp load` of the .waypoints file habc-mission writes puts on the vehicle exactly
  our mission (downloaded back with habc-mission's client);
- `habc fly` flies case1 and reports a verified clear track.
"""
from __future__ import annotations

import re

import pytest

from habc_mission import api
from habc_mission.formats import read_waypoint_items, write_waypoints
from habc_mission.frames import local_to_geodetic
from habc_mission.link.connection import connect
from habc_mission.link.mission_protocol import compare_items, download
from habc_mission.link.readback import expected_readback, plain_frame
from habc_mission.mission.items import plan_to_mission

from mavproxy_session import MavproxySession

pytestmark = pytest.mark.timeout(120)

# MAVProxy spends ~0.5 ms of CPU on each message it reads (0.3 core for the 600-700 messages a
# second of the emulator at speedup 20). Over TCP nothing is dropped: once a busy machine gives
# MAVProxy less CPU than that, its backlog grows without bound (its tlog at load 17: reading the
# vehicle 10 s late after 35 s; at load 20, 190 s late), every exchange waits behind it and the
# vehicle's own timeout cancels the upload (PX4: 5 s, MAVLINK_MISSION_PROTOCOL_TIMEOUT_DEFAULT),
# as a real PX4 would. Speedup 10 halves the message rate MAVProxy has to keep up with.
SPEEDUP = 10.0
# The PX4 personality streams its GCS set unasked, ~70 messages per vehicle second (ATTITUDE 20 Hz,
# LOCAL_POSITION_NED 30 Hz, ...): 700 a second at speedup 10 kept MAVProxy 5-15 s behind at load
# 20 (its tlog). Speedup 5, with the pre-arm wait cut to 1 vehicle second (as tests/conftest.py
# does) so that the 38 s of PX4's boot do not cost 8 s of wall time.
PX4_SPEEDUP = 5.0


@pytest.fixture(scope="module")
def scenario():
    return api.load("paper")


@pytest.fixture(scope="module")
def case1_plan(scenario):
    """The plan `habc plan case1` must print. Planned here first, before any MAVProxy starts: on a
    fresh checkout this compiles the planner's numba kernels into their on-disk cache, which
    MAVProxy's `habc plan` then loads. Compiled inside MAVProxy instead (beside its ~1000 messages
    a second at speedup 20), the first `habc plan` missed its 60 s wait in both fresh-checkout
    runs at load 7."""
    return api.plan_case(scenario, "case1", seed=1)


@pytest.fixture(scope="module")
def emulator(scenario, case1_plan):
    from sitl.server import Emulator, SitlConfig

    start = scenario.case("case1").start
    lat, lon, alt = local_to_geodetic(*start, scenario.origin)
    config = SitlConfig(autopilot="ardupilot", home=(float(lat), float(lon), float(alt), 0.0),
                        speedup=SPEEDUP, listen="tcp:127.0.0.1:0")
    with Emulator(config) as running:
        yield running


@pytest.fixture(scope="module")
def mavproxy(emulator, tmp_path_factory):
    with MavproxySession(f"tcp:127.0.0.1:{emulator.tcp_port}", tmp_path_factory.mktemp("mavproxy")) as session:
        session.expect(r"Detected vehicle 1:1", timeout_s=30)
        session.run("module load habc_mission.mavproxy_habc", r"^Loaded module habc_mission\.mavproxy_habc$")
        yield session


def eventually(session: MavproxySession, command: str, pattern: str, tries: int = 20) -> bool:
    for _ in range(tries):
        try:
            session.run(command, pattern, timeout_s=0.5)
            return True
        except AssertionError:
            continue
    return False


def test_habc_plan_prints_the_planners_length_and_clearance(mavproxy, case1_plan):
    match = mavproxy.run("habc plan case1",
                         r"^habc: planned case1 with habc \(seed 1\): length ([\d.]+) m, "
                         r"min clearance ([\d.]+) m", timeout_s=60)
    assert float(match.group(1)) == pytest.approx(case1_plan.length_m, abs=0.005)
    assert float(match.group(2)) == pytest.approx(case1_plan.min_clearance_m, abs=0.005)


WP_LIST_LINE = re.compile(r"^(\d+) (\d+) (-?[\d.]+) (-?[\d.]+) (-?[\d.]+) p1=(-?[\d.]+) p2=(-?[\d.]+) "
                          r"p3=(-?[\d.]+) p4=(-?[\d.]+) cur=(\d) auto=(\d)$")
FRAME_WITHOUT_INT = {6: 3, 5: 0, 11: 10}
# pymavlink's mavwp.save (MAVProxy's `wp save`) writes lat/lon with "%f": 6 decimals, so a saved
# file holds positions only to 0.5e-6 degrees (5 degE7, about 5.6 cm).
WPL_SAVE_TOLERANCE_E7 = 5


def test_habc_upload_then_mavproxys_own_wp_list_and_wp_save_read_back_our_mission(
        mavproxy, scenario, case1_plan, tmp_path):
    count = int(mavproxy.run("habc upload", r"^habc: uploaded (\d+) items, verified$", timeout_s=30).group(1))
    planned = plan_to_mission(case1_plan, scenario, autopilot="ardupilot").items
    ours = [expected_readback(item, "ardupilot") for item in planned]  # what ArduPilot keeps of each
    assert count == len(ours)
    # The module has MAVProxy's own wp module fetch the new mission (its map and editor show it).
    assert eventually(mavproxy, "wp status", rf"^Have {count} of {count} waypoints$")

    mark = mavproxy.send("wp list")
    mavproxy.expect(rf"^Saved {count} waypoints to ", since=mark, timeout_s=30)
    listed = [WP_LIST_LINE.match(line) for line in mavproxy.transcript(mark)]
    listed = [m for m in listed if m]
    assert len(listed) == count
    for item, line in list(zip(ours, listed))[1:]:  # item 0 is the vehicle's home on ArduPilot
        command, frame, lat, lon, z = int(line[1]), int(line[2]), line[3], line[4], float(line[5])
        assert (command, frame) == (item.command, FRAME_WITHOUT_INT.get(item.frame, item.frame))
        assert (round(float(lat) * 1e7), round(float(lon) * 1e7)) == (item.x, item.y)  # exact
        assert z == pytest.approx(item.z, abs=1e-6)
        assert [float(line[i]) for i in range(6, 10)] == pytest.approx(
            [item.param1, item.param2, item.param3, item.param4], abs=0.05)  # printed with 1 decimal

    saved = tmp_path / "saved.waypoints"
    mavproxy.run(f"wp save {saved}", rf"^Saved {count} waypoints to {re.escape(str(saved))}$", timeout_s=30)
    theirs = read_waypoint_items(saved)
    assert len(theirs) == count
    for a, b in list(zip(ours, theirs))[1:]:
        assert (a.command, plain_frame(a.frame), a.autocontinue) == (b.command, plain_frame(b.frame), b.autocontinue)
        assert abs(a.x - b.x) <= WPL_SAVE_TOLERANCE_E7 and abs(a.y - b.y) <= WPL_SAVE_TOLERANCE_E7
        assert (a.z, a.param1, a.param2) == pytest.approx((b.z, b.param1, b.param2), abs=1e-6)


def test_mavproxys_wp_load_of_our_waypoints_file_puts_our_mission_on_the_vehicle(
        mavproxy, emulator, scenario, tmp_path):
    mission = plan_to_mission(api.plan_case(scenario, "case7", seed=1), scenario, autopilot="ardupilot")
    path = write_waypoints(tmp_path / "case7.waypoints", mission)
    n = len(mission.items)
    mavproxy.run(f"wp load {path}", rf"^Sent all {n} waypoints$", timeout_s=30)
    with connect(f"tcp:127.0.0.1:{emulator.tcp_port}", timeout_s=10) as client:
        on_vehicle = download(client)
    assert compare_items(list(mission.items), on_vehicle, home_at_zero=True, autopilot="ardupilot") == []


def test_habc_upload_fence_then_mavproxys_fence_list_shows_our_fence(mavproxy, scenario, case1_plan):
    mission = plan_to_mission(case1_plan, scenario, autopilot="ardupilot", fence=True)
    n = len(mission.fence_items)
    mark = mavproxy.send("habc upload --fence")
    mavproxy.expect(rf"^habc: uploaded {n} fence items, verified$", since=mark, timeout_s=30)
    mavproxy.expect(r"^habc: fence enabled$", since=mark, timeout_s=10)

    mark = mavproxy.send("fence list")
    mavproxy.expect(rf"^Saved {n} fence items to ", since=mark, timeout_s=30)
    listed = [m for m in map(WP_LIST_LINE.match, mavproxy.transcript(mark)) if m]
    assert len(listed) == n
    for item, line in zip(mission.fence_items, listed):
        assert (int(line[1]), int(line[2])) == (item.command, FRAME_WITHOUT_INT.get(item.frame, item.frame))
        assert (round(float(line[3]) * 1e7), round(float(line[4]) * 1e7)) == (item.x, item.y)
        assert float(line[6]) == pytest.approx(item.param1, abs=0.05)  # vertex count or radius
    mavproxy.run("fence disable", r"fence disabled|Got COMMAND_ACK: DO_FENCE_ENABLE: ACCEPTED", timeout_s=10)


def test_habc_fly_flies_case1_and_reports_a_clear_track(mavproxy, case1_plan):
    mavproxy.run("habc upload", r"^habc: uploaded \d+ items, verified$", timeout_s=30)
    mark = mavproxy.send("habc fly --timeout 60")
    verdict = mavproxy.expect(r"^habc: (PASS|FAIL).*min clearance ([\d.]+) m", since=mark, timeout_s=90)
    assert verdict.group(1) == "PASS", "\n".join(mavproxy.transcript(mark))
    assert float(verdict.group(2)) >= api.verify_margin(case1_plan)
    lines = mavproxy.transcript(mark)
    assert any(line.startswith("habc: item ") for line in lines)  # progress from the vehicle
    status = mavproxy.send("habc status")
    mavproxy.expect(r"^habc: last flight: PASS", since=status)


def test_upload_away_from_the_start_is_refused_unless_anchored_at_the_vehicle(mavproxy, scenario):
    """After case1 the vehicle stands at case1's goal, not at case2's start."""
    mavproxy.run("habc plan case2", r"^habc: planned case2", timeout_s=60)
    case1_goal, case2_start = scenario.case("case1").goal, scenario.case("case2").start
    off = ((case1_goal[0] - case2_start[0]) ** 2 + (case1_goal[1] - case2_start[1]) ** 2) ** 0.5
    match = mavproxy.run("habc upload", r"^habc: error: the vehicle is ([\d.]+) m from the start of case2 "
                                        r".*habc upload --anchor-at-vehicle$")
    assert float(match.group(1)) == pytest.approx(off, abs=0.5)
    mavproxy.run("habc upload --anchor-at-vehicle", r"^habc: uploaded \d+ items, verified$", timeout_s=30)


def test_errors_are_console_lines_and_the_module_keeps_working(mavproxy):
    mavproxy.run("habc plan case99", r"^habc: error: .*unknown case 'case99'")
    mavproxy.run("habc plan case1 --bees 1", r"^habc: error: bees \(--bees\) must be an integer")
    mavproxy.run("habc status", r"^habc: vehicle: ardupilot mode \w+ (armed|disarmed)$")


def test_the_same_commands_fly_the_px4_personality_on_a_scaled_map(scenario, case1_plan, tmp_path):
    """As PX4 on GPS is flown (its real SIH needs the paper map at --scale 5): `habc upload --scale K
    --anchor-at-vehicle`, then `habc fly` with its default timeout; the verdict is on the scaled map."""
    from sitl.server import Emulator, SitlConfig

    scale = 2.0

    lat, lon, alt = local_to_geodetic(*scenario.case("case1").start, scenario.origin)
    config = SitlConfig(autopilot="px4", home=(float(lat), float(lon), float(alt), 0.0), speedup=PX4_SPEEDUP,
                        prearm_delay_s=1.0, listen="tcp:127.0.0.1:0")
    with Emulator(config) as px4, MavproxySession(f"tcp:127.0.0.1:{px4.tcp_port}", tmp_path) as session:
        session.expect(r"Detected vehicle 1:1", timeout_s=30)
        session.run("module load habc_mission.mavproxy_habc", r"^Loaded module habc_mission\.mavproxy_habc$")
        session.run("habc plan case1", r"^habc: planned case1", timeout_s=60)
        session.run(f"habc upload --scale {scale:g} --anchor-at-vehicle", r"^habc: uploaded \d+ items, verified$",
                    timeout_s=30)
        mark = session.send("habc fly")
        verdict = session.expect(r"^habc: (PASS|FAIL).*min clearance ([\d.]+) m", since=mark, timeout_s=90)
        assert verdict.group(1) == "PASS", "\n".join(session.transcript(mark))
        assert float(verdict.group(2)) >= scale * api.verify_margin(case1_plan)  # flown on the scaled map
        session.run("habc status", r"^habc: vehicle: px4 mode ")


def test_the_module_loads_from_mavproxys_cmd_option(tmp_path):
    from sitl.server import Emulator, SitlConfig

    with Emulator(SitlConfig(speedup=SPEEDUP, listen="tcp:127.0.0.1:0")) as vehicle:
        with MavproxySession(f"tcp:127.0.0.1:{vehicle.tcp_port}", tmp_path, extra_args=(
                "--cmd", "module load habc_mission.mavproxy_habc; habc scenario warehouse")) as session:
            session.expect(r"^habc: scenario warehouse: \d+ obstacles, cases ", timeout_s=30)
            session.expect(r"Detected vehicle 1:1", timeout_s=30)
            session.run("habc status", r"^habc: scenario: warehouse$")


def test_habc_zone_typed_while_flying_is_replanned_round_in_flight(scenario, case1_plan, tmp_path):
    """`habc zone add` at the MAVProxy prompt while `habc fly` runs: the same in-flight replanning as
    `fly --events` (the zone known from that moment, the mission swapped, the report's zone verdict)."""
    from sitl.server import Emulator, SitlConfig

    x, y = zone_centre(case1_plan, 0.7)
    lat, lon, alt = local_to_geodetic(*scenario.case("case1").start, scenario.origin)
    config = SitlConfig(autopilot="ardupilot", home=(float(lat), float(lon), float(alt), 0.0), speedup=2.0,
                        listen="tcp:127.0.0.1:0")
    with Emulator(config) as vehicle, MavproxySession(f"tcp:127.0.0.1:{vehicle.tcp_port}", tmp_path) as session:
        session.expect(r"Detected vehicle 1:1", timeout_s=30)
        session.run("module load habc_mission.mavproxy_habc", r"^Loaded module habc_mission\.mavproxy_habc$")
        session.run("habc zone add early circle 1 1 0.3", r"^habc: error: habc zone: only while a flight runs")
        session.run("habc plan case1", r"^habc: planned case1", timeout_s=60)
        session.run("habc upload", r"^habc: uploaded \d+ items, verified$", timeout_s=30)
        mark = session.send("habc fly --timeout 120")
        session.expect(r"^habc: item 3 of", since=mark, timeout_s=90)  # on the first leg
        session.run("habc zone add popup circle banana 1 2", r"^habc: error: habc zone add: .*expected numbers")
        session.run(f"habc zone add popup circle {x:.3f} {y:.3f} 0.3", r"^habc: zone 'popup' added")
        session.expect(r"^habc: +new mission on the vehicle at t=", since=mark, timeout_s=30)
        verdict = session.expect(r"^habc: (PASS|FAIL)", since=mark, timeout_s=120)
        zone = session.expect(r"^habc: zone 'popup': add at t=[\d.]+ s, .*clearance after [\d.]+ m: (PASS|FAIL)$",
                              since=mark, timeout_s=10)
        lines = "\n".join(session.transcript(mark))
        assert verdict.group(1) == "PASS" and zone.group(1) == "PASS", lines


def zone_centre(plan, fraction: float) -> tuple[float, float]:
    from habc_mission.popup import point_at
    import numpy as np

    c = point_at(np.asarray(plan.waypoints), fraction * plan.length_m)
    return float(c[0]), float(c[1])
