"""Fidelity against recordings of the real autopilots (tests/data/traces, made by
tools/record_traces.py on ArduPilot 4.5.7 SITL and PX4 1.15.4 SIH).

Every upload the ground station made in a recording is replayed against the emulator of the same
personality, over its TCP socket: the emulator must answer with the same MAV_MISSION_RESULT, and
where the real vehicle accepted, it must return on download what the real one returned (frame,
command, params, position). The flight recordings are flown again on the emulator and the tracks
compared at equal path progress."""
from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest
from pymavlink import mavutil

from habc_mission import api, cli
from habc_mission.frames import geodetic_to_local
from habc_mission.geometry import min_clearance_m
from sitl import fidelity, storage
from sitl.mission_store import MISSION
from sitl.physics import geodetic_to_ned
from sitl.server import Emulator, SitlConfig
from sitl.traces import Transfer, read_trace
from tests.conftest import gcs_connect

TRACES = Path(__file__).resolve().parent.parent / "data" / "traces"
CATALOGUES = sorted(TRACES.glob("*-catalogue.tlog")) + sorted(TRACES.glob("*-case1*.tlog"))
TIMEOUT_S = 5.0


def _dialect():
    from pymavlink.dialects.v20 import ardupilotmega
    return ardupilotmega


def replay_upload(conn, upload: Transfer) -> int:
    """Upload ``upload.items`` as the recorded ground station did; the vehicle's MISSION_ACK type."""
    mav = conn.mav
    mav.mission_count_send(1, 1, len(upload.items), upload.mission_type)
    while True:
        msg = conn.recv_match(type=["MISSION_REQUEST", "MISSION_REQUEST_INT", "MISSION_ACK"],
                              blocking=True, timeout=TIMEOUT_S)
        assert msg is not None, "the emulator stopped answering the upload"
        if msg.get_type() == "MISSION_ACK":
            return msg.type
        item = upload.items[msg.seq]
        mav.mission_item_int_send(1, 1, item.seq, item.frame, item.command, item.current, item.autocontinue,
                                  item.param1, item.param2, item.param3, item.param4, item.x, item.y,
                                  item.z, upload.mission_type)


def download(conn, mission_type: int) -> list:
    mav = conn.mav
    mav.mission_request_list_send(1, 1, mission_type)
    count = conn.recv_match(type="MISSION_COUNT", blocking=True, timeout=TIMEOUT_S)
    assert count is not None, "no MISSION_COUNT from the emulator"
    items = []
    for seq in range(count.count):
        mav.mission_request_int_send(1, 1, seq, mission_type)
        msg = conn.recv_match(type="MISSION_ITEM_INT", blocking=True, timeout=TIMEOUT_S)
        assert msg is not None and msg.seq == seq, f"no item {seq} from the emulator"
        items.append(msg)
    mav.mission_ack_send(1, 1, 0, mission_type)
    return items


def _same(a: float, b: float) -> bool:
    if math.isnan(a) or math.isnan(b):
        return math.isnan(a) and math.isnan(b)
    return abs(a - b) <= 1e-5 * max(1.0, abs(a), abs(b))


def differences(real_items, emulated) -> list[str]:
    problems = []
    if len(real_items) != len(emulated):
        return [f"real vehicle returned {len(real_items)} items, emulator {len(emulated)}"]
    for real, emu in zip(real_items, emulated):
        for name in ("frame", "command", "autocontinue"):
            if getattr(real, name) != getattr(emu, name):
                problems.append(f"item {real.seq}: {name} real {getattr(real, name)} emulator {getattr(emu, name)}")
        for n in (1, 2, 3, 4):
            r, e = getattr(real, f"param{n}"), getattr(emu, f"param{n}")
            if not _same(r, e):
                problems.append(f"item {real.seq}: param{n} real {r} emulator {e}")
        if abs(real.x - emu.x) > 1 or abs(real.y - emu.y) > 1 or abs(real.z - emu.z) > 0.011:
            problems.append(f"item {real.seq}: position real {real.x},{real.y},{real.z} "
                            f"emulator {emu.x},{emu.y},{emu.z}")
    return problems


@pytest.mark.skipif(not CATALOGUES, reason="no recorded traces under tests/data/traces")
@pytest.mark.parametrize("path", CATALOGUES, ids=[p.stem for p in CATALOGUES])
def test_emulator_answers_recorded_uploads_as_the_real_autopilot(make_emulator, path):
    trace = read_trace(path)
    assert trace.uploads, f"{path.name} holds no upload"
    home = trace.home or (0.0, 0.0, 0.0)
    emu = make_emulator(autopilot=trace.autopilot, home=(home[0], home[1], home[2], 0.0))
    conn = gcs_connect(emu.tcp_port)
    try:
        for k, upload in enumerate(trace.uploads):
            result = replay_upload(conn, upload)
            assert result == upload.result, (
                f"{path.name} upload {k}: real {trace.autopilot} answered {_name(upload.result)}, "
                f"emulator {_name(result)}")
            if result == 0 and upload.readback is not None:
                back = download(conn, upload.mission_type)
                real_items = upload.readback.items
                start = 1 if trace.autopilot == "ardupilot" and upload.mission_type == MISSION else 0
                problems = differences(real_items[start:], back[start:])
                assert not problems, f"{path.name} upload {k}: " + "; ".join(problems[:6])
    finally:
        conn.close()


def _name(result) -> str:
    entry = _dialect().enums["MAV_MISSION_RESULT"].get(result)
    return entry.name if entry is not None else str(result)


def test_trace_reader_splits_uploads_downloads_and_track(tmp_path):
    """read_trace on a tlog the client writes against the emulator (so it runs without recordings)."""
    path = tmp_path / "flight.tlog"
    assert cli.main(["fly", "--scenario", "case11", "--seed", "1", "--speedup", "40", "--tlog", str(path)]) == 0
    trace = read_trace(path)
    assert trace.autopilot == "ardupilot"
    assert [u.result for u in trace.uploads] == [0]
    upload = trace.uploads[0]
    assert upload.readback is not None and len(upload.readback.items) == len(upload.items) == upload.count
    assert trace.positions.shape[1] == 4 and len(trace.positions) > 100
    assert np.all(np.diff(trace.positions[:, 0]) >= 0)
    assert trace.home is not None


# -- flights: the recorded real flight's mission flown again on the emulator -----------------------
# ardupilot-case8: its slot entry, bends of 72 and 85 degrees between legs of 1.8-2.3 m (real 4.5.7 SITL,
# tools/fidelity.py --record, session 6), where the emulator without its acceleration lag cut 0.05 m more;
# ardupilot-case6 and -case7 (shortleg-B2, session 6): case7 was left out while this harness stored the
# items as recorded (its corners blended within their 0.2 m param2, not WPNAV_RADIUS)
# ardupilot-case5-nodrift (nodrift-B, session 8, SITL's gyro drift off): its largest cross-track error is
# the overshoot at the goal, 0.092 m on the emulator before it held the NAV_LAND point, real 0.052 m;
# px4-quiet-case3, -case5, -case7, -case10 (noise-free PX4 SIH: docs/px4-sih.md; 3 of the first set of
# session 7, the others of the planner's missions of session 8, /root/autopilots/flights-px4-quiet-s8):
# before PX4's airframe delay and D term, the per-cycle corner speed and the landing, the emulator flew
# case7 and case10 0.06 m RMS and 0.20-0.22 m at most from the real tracks (now 0.02-0.03 and 0.06-0.08 m)
FLIGHTS = sorted(TRACES.glob("*-case*.tlog"))
NAV_WAYPOINT, NAV_TAKEOFF, NAV_LAND = 16, 22, 21


def _flown_mission(trace):
    """The mission the real vehicle flew (the last upload it accepted), its takeoff point and the
    path of its waypoints (takeoff first), as (items, (lat, lon), [(lat, lon), ...])."""
    upload = [u for u in trace.uploads if u.result == 0 and u.mission_type == MISSION][-1]
    first = 1 if trace.autopilot == "ardupilot" else 0  # ArduPilot's seq 0 is home, not a waypoint
    nav = [it for it in upload.items[first:] if it.command in (NAV_TAKEOFF, NAV_WAYPOINT)]
    takeoff = next(it for it in nav if it.command == NAV_TAKEOFF)
    return upload.items, (takeoff.x / 1e7, takeoff.y / 1e7), [(it.x / 1e7, it.y / 1e7) for it in nav], takeoff.z


def start_recorded_mission(emu, items):
    """Store ``items`` on the lockstep emulator as an upload keeps them, arm and start the mission."""
    emu.step(1.0)
    v = emu.vehicle
    kept = [storage.store(v.personality.mission.storage_model, item)[2] for item in items]
    with emu.lock:
        v.store.replace(MISSION, kept, current_seq=v.personality.mission_first_seq)
        v.set_mode(v.personality.mode_names["guided"])
        v.arm()
        v.mission_start()
    return v


def _emulated_track(trace, items, home):
    """(t_s, lat, lon, alt above home) at 10 Hz of the emulator flying ``items`` from ``home``.

    The items are kept as an upload over the link keeps them (sitl/storage.py): ArduPilot has no
    per-waypoint acceptance radius and flies WPNAV_RADIUS; stored as recorded, the items' 0.2 m
    param2 made this emulator blend its corners within 0.2 m, unlike the real vehicle and unlike
    tools/fidelity.py's replay through the link (README, ArduPilot fidelity)."""
    cfg = SitlConfig(autopilot=trace.autopilot, home=home, listen=None, speedup=0, prearm_delay_s=0.5)
    with Emulator(cfg) as emu:
        v = start_recorded_mission(emu, items)
        assert emu.run_until(lambda v: not v.armed and v.now() > 5.0, 1200), "the emulator did not land"
        rows = np.array([row[:4] for row in v.truth_track], float)
    rows = rows[::5]  # the 50 Hz truth at the 10 Hz of the recorded GLOBAL_POSITION_INT
    rows[:, 3] -= home[2]
    return rows


def local_flights(path):
    """The path flown and the real and the emulated flight of the recording, from takeoff to
    touchdown, in local metres (east, north) from the takeoff point: (path, (t_s, xy) real,
    (t_s, xy) emulator)."""
    trace = read_trace(path)
    items, (lat0, lon0), nav, altitude_m = _flown_mission(trace)
    home = (lat0, lon0, trace.home[2] if trace.home else 0.0, 0.0)
    real = trace.positions[(trace.positions[:, 1] != 0) | (trace.positions[:, 2] != 0)]
    emulated = _emulated_track(trace, items, home)

    def local(rows):
        keep = fidelity.airborne(rows[:, 3], altitude_m)
        ne = np.array([geodetic_to_ned(lat, lon, 0.0, home[:3])[:2] for lat, lon in rows[keep, 1:3]])
        return rows[keep, 0], ne[:, ::-1]  # (east, north) like the planner's x, y

    path_xy = np.array([geodetic_to_ned(lat, lon, 0.0, home[:3])[:2] for lat, lon in nav])[:, ::-1]
    return path_xy, local(real), local(emulated)


def compare_flight(path):
    """The recording's real flight and the emulator's flight of the same mission, from takeoff to
    touchdown: (scale, rms, max, cross-track emulator, cross-track real, total time ratio, text),
    the scale from ``-scaleK`` in the file name (else 1)."""
    path_xy, (t_real, xy_real), (t_emu, xy_emu) = local_flights(path)
    scale = float(re.search(r"scale(\d+)", path.stem).group(1)) if "scale" in path.stem else 1.0
    rms, worst = fidelity.distance_at_equal_progress(path_xy, xy_emu, xy_real)
    xtrack_real, xtrack_emu = fidelity.cross_track_m(path_xy, xy_real), fidelity.cross_track_m(path_xy, xy_emu)
    reached_m = fidelity.REACHED_M * scale
    total = fidelity.total_duration_ratio(fidelity.leg_durations_s(path_xy, t_emu, xy_emu, reached_m=reached_m),
                                          fidelity.leg_durations_s(path_xy, t_real, xy_real, reached_m=reached_m))
    found = (f"{path.name}: rms {rms:.3f} max {worst:.3f} m, cross-track emulator {xtrack_emu:.3f} real "
             f"{xtrack_real:.3f} m, total time ratio {total:.3f} (scale {scale:.1f})")
    return scale, rms, worst, xtrack_emu, xtrack_real, total, found


@pytest.mark.skipif(not FLIGHTS, reason="no recorded flights under tests/data/traces")
@pytest.mark.parametrize("path", FLIGHTS, ids=[p.stem for p in FLIGHTS])
def test_emulator_flies_the_recorded_mission_as_the_real_autopilot(path):
    """Tracks within 0.05 s m RMS and 0.15 s m at equal path progress, the waypoint legs' total time
    within 10 % (s: the recording's map scale)."""
    scale, rms, worst, _, _, total, found = compare_flight(path)
    assert rms <= 0.05 * scale and worst <= 0.15 * scale, found
    assert abs(total - 1.0) <= 0.10, found


def clearances(path):
    """(emulator, real) minimum clearance to the paper map's obstacles of the recording's flight
    and the emulator's flight of its mission, from takeoff to touchdown (m)."""

    scenario = api.load("paper")
    trace = read_trace(path)
    items, (lat0, lon0), _, altitude_m = _flown_mission(trace)
    home = (lat0, lon0, trace.home[2] if trace.home else 0.0, 0.0)
    real = trace.positions[(trace.positions[:, 1] != 0) | (trace.positions[:, 2] != 0)]

    def clearance(rows):
        keep = fidelity.airborne(rows[:, 3], altitude_m)
        x, y = geodetic_to_local(rows[keep, 1], rows[keep, 2], scenario.origin)
        return min_clearance_m(scenario, np.column_stack([x, y]))

    return clearance(_emulated_track(trace, items, home)), clearance(real)


# ardupilot-case6 (shortleg-B2, session 6): there the emulator before its AC_PID_2D velocity controller
# and refitted drag kept 0.037 m further from the obstacles than the real vehicle (README, ArduPilot fidelity).
# px4-quiet-case7 (noise-free PX4 SIH, the planner's missions of session 8): the emulator's PX4 before its
# airframe delay and D term, its per-cycle corner speed and its landing came 0.036 m closer (0.160 against
# 0.196 m; README, PX4 fidelity)
PAPER_FLIGHTS = sorted(TRACES.glob("ardupilot-case*.tlog")) + sorted(TRACES.glob("px4-quiet-case*.tlog"))


@pytest.mark.skipif(not PAPER_FLIGHTS, reason="no recorded paper-map flights under tests/data/traces")
@pytest.mark.parametrize("path", PAPER_FLIGHTS, ids=[p.stem for p in PAPER_FLIGHTS])
def test_emulator_keeps_as_far_from_the_obstacles_as_the_real_autopilot(path):
    """The minimum clearance to the paper map's obstacles within 0.03 m of the real one (issue 10)."""
    emulated, real = clearances(path)
    assert abs(emulated - real) <= 0.03, f"{path.name}: min clearance emulator {emulated:.3f} real {real:.3f} m"


# Recordings whose cross-track the emulator is known to miss (none since the emulator's PX4 flies
# PX4's trajectory, which swings outside each bend as the real one does: docs/px4-sih.md).
WANDERS: dict[str, str] = {}


@pytest.mark.skipif(not FLIGHTS, reason="no recorded flights under tests/data/traces")
@pytest.mark.parametrize("path", [pytest.param(p, marks=pytest.mark.xfail(strict=True, reason=WANDERS[p.stem]))
                                  if p.stem in WANDERS else p for p in FLIGHTS], ids=[p.stem for p in FLIGHTS])
def test_emulator_strays_from_the_path_as_far_as_the_real_autopilot(path):
    """The largest cross-track error within 0.03 s m of the real one."""
    scale, _, _, xtrack_emu, xtrack_real, _, found = compare_flight(path)
    assert abs(xtrack_emu - xtrack_real) <= 0.03 * scale, found


# ardupilot-case5-nodrift (tools/fidelity.py --record --param SIM_DRIFT_SPEED=0, session 8): the stop
# at the goal and the landing there. ArduCopter holds the NAV_LAND point while it descends, so the
# vehicle that overshot the goal by 5 cm is pulled back to it; the emulator, holding its own stopping
# point instead, crept on to 0.09 m past the goal (the velocity integrator's drag share). Flights with
# SITL's gyro drift overshoot 0.07-0.08 m: EKF3's velocity then reads 0.02-0.03 m/s while the
# position stands still, which an emulator flying its true state has no counterpart for.
DRIFT_FREE_FLIGHTS = sorted(TRACES.glob("ardupilot-case*-nodrift.tlog"))
NEAR_GOAL_M = 0.5


def overshoot_past_goal_m(path_xy, xy) -> float:
    """How far the track gets past the goal along the last leg (samples within NEAR_GOAL_M of it)."""
    direction = (path_xy[-1] - path_xy[-2]) / np.linalg.norm(path_xy[-1] - path_xy[-2])
    rel = xy - path_xy[-1]
    near = np.linalg.norm(rel, axis=1) < NEAR_GOAL_M
    return float(np.max(rel[near] @ direction))


@pytest.mark.skipif(not DRIFT_FREE_FLIGHTS, reason="no drift-free ArduPilot flights under tests/data/traces")
@pytest.mark.parametrize("path", DRIFT_FREE_FLIGHTS, ids=[p.stem for p in DRIFT_FREE_FLIGHTS])
def test_emulator_lands_where_the_real_autopilot_lands(path):
    """Past the goal within 0.03 m of the real overshoot, from the stop through the landing (over
    the 11 cases of nodrift-B: within 0.027 m now, up to 0.039 m before; this one 0.039 before)."""
    path_xy, (_, xy_real), (_, xy_emu) = local_flights(path)
    emulated, real = overshoot_past_goal_m(path_xy, xy_emu), overshoot_past_goal_m(path_xy, xy_real)
    assert abs(emulated - real) <= 0.03, f"{path.name}: past the goal emulator {emulated:.3f} real {real:.3f} m"


# ardupilot-case5-nodrift: NAV_LAND at the goal first flies a leg to it at the current altitude,
# whole centimetres truncated, which for a vehicle hovering a few mm under its target is 1 cm long
# and takes the S-curve ~1.1 s (sitl/modes.py AutoMode._ardupilot_fly_to_land). Real: the descent
# (0.1 m/s) 1.40 s after "Mission: 5 Land"; the emulator had descended at once (0.05 s).
LAND_DESCENT_M_S = 0.1


def real_descent_delay_s(path) -> float:
    """Vehicle seconds from the STATUSTEXT that NAV_LAND began to GLOBAL_POSITION_INT descending at
    LAND_DESCENT_M_S (the text carries no vehicle time: placed by its arrival between two positions)."""
    log = mavutil.mavlink_connection(str(path))
    rows, began_wall = [], None
    while (msg := log.recv_match(type=["STATUSTEXT", "GLOBAL_POSITION_INT"])) is not None:
        if msg.get_type() == "STATUSTEXT":
            if began_wall is None and re.fullmatch(r"Mission: \d+ Land", msg.text):
                began_wall = msg._timestamp
        elif began_wall is not None:
            rows.append((msg.time_boot_ms / 1000.0, msg.vz / 100.0, msg._timestamp))
    t = np.array(rows)
    began_s = np.interp(began_wall, t[:, 2], t[:, 0])
    return float(t[np.argmax(t[:, 1] >= LAND_DESCENT_M_S), 0] - began_s)


def emulated_descent_delay_s(path) -> float:
    trace = read_trace(path)
    items, (lat0, lon0), _, _ = _flown_mission(trace)
    land_seq = next(it.seq for it in items if it.command == NAV_LAND)
    home = (lat0, lon0, trace.home[2] if trace.home else 0.0, 0.0)
    cfg = SitlConfig(autopilot=trace.autopilot, home=home, listen=None, speedup=0, prearm_delay_s=0.5)
    with Emulator(cfg) as emu:
        v = start_recorded_mission(emu, items)
        assert emu.run_until(lambda v: v.store.current_seq == land_seq, 600), "no NAV_LAND"
        began_s = v.now()
        assert emu.run_until(lambda v: v.state.vd_m_s >= LAND_DESCENT_M_S, 60), "no descent"
        return v.now() - began_s


@pytest.mark.skipif(not DRIFT_FREE_FLIGHTS, reason="no drift-free ArduPilot flights under tests/data/traces")
@pytest.mark.parametrize("path", DRIFT_FREE_FLIGHTS, ids=[p.stem for p in DRIFT_FREE_FLIGHTS])
def test_emulator_starts_the_descent_when_the_real_autopilot_does(path):
    """The descent begins within 0.3 s of when the real one began after NAV_LAND started (the text's
    arrival is placed within 0.1 s; real 1.31-1.45 s over the 11 cases of nodrift-B's dataflash logs)."""
    real, emulated = real_descent_delay_s(path), emulated_descent_delay_s(path)
    assert abs(emulated - real) <= 0.3, f"{path.name}: descent after NAV_LAND emulator {emulated:.2f} real {real:.2f} s"


# px4-quiet-case2 (noise-free PX4 SIH, flights-px4-quiet-s10, session 10): its first waypoint is taken at
# PX4's 0.5 m radius and the next has the paper's 0.2 m, so the switch leaves the vehicle behind the next
# line's start by more than that radius: FlightTaskAuto's "previous in front" (FlightTaskAuto.cpp:647-649,
# :674-678) has it head back for the corner first. Real PX4 slows to 0.07 m/s there; the emulator that
# knew only "offtrack" went on through it at 0.65 m/s (and came 0.054 m closer to the obstacles than the
# real vehicle in tools/fidelity.py's replay of that set).
def _slowest_near_m_s(t_s, xy, point, within_m: float = 0.5, window: int = 3) -> float:
    speed = np.linalg.norm(xy[window:] - xy[:-window], axis=1) / (t_s[window:] - t_s[:-window])
    return float(speed[np.linalg.norm(xy[window:] - point, axis=1) < within_m].min())


def test_px4_slows_to_a_crawl_where_the_next_lines_start_is_behind_it():
    path_xy, (t_real, xy_real), (t_emu, xy_emu) = local_flights(TRACES / "px4-quiet-case2.tlog")
    corner = path_xy[1]
    real, emulated = _slowest_near_m_s(t_real, xy_real, corner), _slowest_near_m_s(t_emu, xy_emu, corner)
    assert real < 0.2, real
    assert emulated < 0.2, f"emulator {emulated:.2f} m/s at the first bend, real {real:.2f} m/s"


# px4-quiet-case10-s10b (noise-free PX4 SIH, flights-px4-quiet-s10b, session 10): the first bend after the
# takeoff. PX4 passes the takeoff's altitude to its first leg ~0.1 s late (navigator at 20 Hz), so the leg
# starts ~0.1 m higher than it did on the emulator that switched at once; there the 3D velocity target
# near the first waypoint (PositionSmoothing.cpp:195-197) slowed the emulator to 0.38 m/s where the real
# vehicle went on at ~0.9 m/s, and it cut the bend 0.14 m more (0.20 m from the corner, real 0.06 m): paper
# case 10's track max 0.157-0.161 m in tools/fidelity.py's replays of both sets (issue 10's target 0.15 m).
FIRST_BEND_AFTER_TAKEOFF = TRACES / "px4-quiet-case10-s10b.tlog"


def test_px4_takes_the_first_bend_after_the_takeoff_as_close_as_the_real_one():
    path_xy, (_, xy_real), (_, xy_emu) = local_flights(FIRST_BEND_AFTER_TAKEOFF)
    emulated, real = fidelity.corner_cuts_m(path_xy, xy_emu)[0], fidelity.corner_cuts_m(path_xy, xy_real)[0]
    assert emulated - real <= 0.10, f"first bend: emulator {emulated:.3f} m from the corner, real {real:.3f} m"
