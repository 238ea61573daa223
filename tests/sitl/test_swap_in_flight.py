"""A mission replaced while AUTO flies it, over a real socket, against the measured behaviour
(docs/swap-measurements.md, sitl/mission_swap.py): the measurement's mission, takeoff 10 m,
A 40 m north, back, land; half-way to A the same mission with A moved to B (N20, E-40)."""
from __future__ import annotations

import math
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from pymavlink import mavutil

from sitl.mission_swap import stopping_distance_m
from sitl.personality import ARDUPILOT_MODES
from sitl.server import Emulator, SitlConfig
from sitl.testing import LockstepGcs as Gcs, M, mission_items, of_type

pytestmark = pytest.mark.timeout(120)
A, B = (40.0, 0.0), (20.0, -40.0)
RESTARTED = "Auto mission changed, restarted command"


def _lockstep_gcs(autopilot: str):
    emu = Emulator(SitlConfig(autopilot=autopilot, listen="tcp:127.0.0.1:0", speedup=0,
                              prearm_delay_s=1.0, seed=3)).start()
    gcs = Gcs(emu)
    gcs.step(1.5)
    return gcs


def _session(autopilot: str):
    gcs = _lockstep_gcs(autopilot)
    yield gcs
    gcs.close()
    gcs.emu.stop()


@pytest.fixture(params=["ardupilot", "px4"])
def gcs(request):
    yield from _session(request.param)


@pytest.fixture
def ardupilot_gcs():
    yield from _session("ardupilot")


@pytest.fixture
def px4_gcs():
    yield from _session("px4")


def start(gcs, items):
    ap = gcs.emu.config.autopilot == "ardupilot"
    assert gcs.upload(items) == M.MAV_MISSION_ACCEPTED
    if ap:
        gcs.set_mode(ARDUPILOT_MODES["GUIDED"])
    assert gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED
    if ap:
        gcs.set_mode(ARDUPILOT_MODES["AUTO"])
    gcs.command(M.MAV_CMD_MISSION_START)


def leg_seq(gcs) -> int:
    return 2 if gcs.emu.config.autopilot == "ardupilot" else 1


def no_current_flag(items):
    """The items as tools/measure_swap.py uploaded them: no item flagged current (PX4 would
    otherwise jump to the flagged item, as real PX4 does: mavlink_mission.cpp takes it as the
    new current_seq)."""
    return [replace(it, current=0) for it in items]


def texts(msgs) -> list[str]:
    return [m.text for m in of_type(msgs, "STATUSTEXT")]


def test_upload_half_way_turns_to_the_new_waypoint_as_measured(gcs):
    emu = gcs.emu
    px4 = emu.config.autopilot == "px4"
    start(gcs, mission_items(emu, [A, (0.0, 0.0)]))
    gcs.fly_until(lambda v: v.store.current_seq == leg_seq(gcs) and v.state.n_m > 20.0, 90)
    assert gcs.upload(no_current_flag(mission_items(emu, [B, (0.0, 0.0)]))) == M.MAV_MISSION_ACCEPTED
    n0 = emu.vehicle.state.n_m
    got = gcs.step(0.1, 0.1)
    track = []
    for _ in range(30):
        got += gcs.step(0.1, 0.1)
        track.append(emu.vehicle.state)
    if px4:  # PX4 goes on north slowing before it heads for B (measured: 4.0 -> 0.4 m/s in 3 s, on to N27;
        # the emulator's one PositionSmoothing carried on: 4.4 -> 0.1 m/s in 2.7 s, on to N28.4)
        assert track[-1].n_m > n0 + 3.0 and math.hypot(track[-1].vn_m_s, track[-1].ve_m_s) < 1.5, track[-1]
        # ... and its trajectory turns for B while it slows (measured at 0.88 m/s: the setpoint's
        # acceleration westwards 0.17 s after the upload, decelerating north from 0.27 s); the
        # emulator's S-curve stop along the old heading had kept it going due north until stopped (ve 0.0)
        at_2_s = track[19]
        assert at_2_s.vn_m_s > 0.5 and at_2_s.ve_m_s < -0.05, at_2_s  # emulator: -0.12 to -0.13 m/s, the old stop 0.0
    got += gcs.step(3.0)  # as long as the measurement printed
    v = emu.vehicle
    assert v.store.current_seq == leg_seq(gcs)  # MISSION_CURRENT stayed on both autopilots
    if px4:  # it stops, then comes back south to the line through where the upload found it and B
        # ("back SOUTH at 1.5-1.8 m/s ... to about N21, then west", docs/swap-measurements.md)
        assert v.state.vn_m_s < -0.5, v.state
        got += gcs.step(10.0)
    assert v.state.e_m < -10.0  # heading for B (40 m west)
    assert (RESTARTED in texts(got)) != px4  # ArduPilot says so (CRITICAL); PX4 says nothing


def swap_half_way(gcs, *, speed_m_s: float | None = None) -> tuple[float, float]:
    """ArduPilot flying to A; half-way there, the mission with B uploaded (a DO_CHANGE_SPEED to
    ``speed_m_s`` before it, seq 2): (north m, speed m/s) then."""
    emu = gcs.emu
    start(gcs, mission_items(emu, [A, (0.0, 0.0)]))
    gcs.fly_until(lambda v: v.store.current_seq == 2 and v.state.n_m > 20.0, 90)
    items = mission_items(emu, [B, (0.0, 0.0)], speed_m_s=speed_m_s)
    assert gcs.upload(no_current_flag(items)) == M.MAV_MISSION_ACCEPTED
    s = emu.vehicle.state
    return s.n_m, math.hypot(s.vn_m_s, s.ve_m_s)


def test_ardupilot_flies_on_to_its_stopping_point_before_it_turns(ardupilot_gcs):
    # Measured on 4.5.7 (docs/swap-measurements.md): t+1 s still heading 359 at 6.1 m/s, t+2 s
    # slowing further north, t+3 s bearing 278, then towards B: it flew on ~7-11 m first, because
    # the restarted leg starts at the stopping point (sitl/mission_swap.py stopping_distance_m).
    gcs = ardupilot_gcs
    emu = gcs.emu
    n0, speed0 = swap_half_way(gcs)
    track = []  # (seconds after the upload, north m, east m)
    for k in range(1, 61):
        gcs.step(0.1, 0.1)
        track.append((0.1 * k, emu.vehicle.state.n_m, emu.vehicle.state.e_m))
    flown_on_m = max(n for _, n, _ in track) - n0
    turned_s = next(t for t, _, e in track if e < -1.0)  # 1 m west of the leg: heading for B
    assert speed0 > 5.0  # fast, as in the measurement (6.1 m/s)
    assert 5.0 <= flown_on_m <= 1.6 * speed0 + 2.0, (flown_on_m, speed0)  # not a turn on the spot
    assert 2.0 <= turned_s <= 4.0, turned_s  # real: north at t+2 s, west from t+3 s
    assert track[-1][2] < -10.0  # then on to B


@pytest.mark.parametrize("speed_m_s", [None, 6.0], ids=["waypoint", "do-item-before-it"])
def test_ardupilot_set_current_after_the_upload_restarts_at_the_stopping_point_too(ardupilot_gcs, speed_m_s):
    # habc_mission.inflight's swap: the upload, then MISSION_SET_CURRENT of the same seq once it is
    # verified. The set-current restarts the leg again (AP_Mission::set_current_cmd -> do_nav_wp ->
    # AC_WPNav::set_wp_destination, AC_WPNav.cpp:294), from the stopping point of the motion then
    # (AC_PosControl.cpp:1083-1105): the vehicle still flies on to it before it turns, as after the
    # upload alone. The emulator had flown the restarted leg from where the vehicle was. A DO item
    # made current (seq 2, B at 3) is run and B started at once, the same restart
    # (set_current_cmd -> advance_current_nav_cmd, AP_Mission.cpp:624): the emulator had flown B
    # from where the vehicle was then (6.2 m on where the stopping point was 11.4 m on).
    gcs = ardupilot_gcs
    emu = gcs.emu
    n0, speed0 = swap_half_way(gcs, speed_m_s=speed_m_s)
    gcs.step(0.3, 0.1)  # the read-back before the set-current
    gcs.conn.mav.mission_set_current_send(1, 1, 2)
    track = []
    for k in range(1, 61):
        gcs.step(0.1, 0.1)
        track.append((emu.vehicle.state.n_m, emu.vehicle.state.e_m))
    flown_on_m = max(n for n, _ in track) - n0
    stopping_m = stopping_distance_m(speed0, emu.vehicle.limits.accel_xy_m_s2)
    assert speed0 > 5.0
    assert flown_on_m >= 0.9 * stopping_m, (flown_on_m, stopping_m)  # on to the stopping point, not turned earlier
    assert track[-1][1] < -10.0  # then on to B


def test_ardupilot_brakes_towards_the_stopping_point_after_a_restart(ardupilot_gcs):
    # After a restart the position target is the stopping point with no velocity
    # (AC_PosControl::init_xy_controller_stopping_point, AC_PosControl.cpp:470-476), and the position
    # error asks only for the speed that stops there at WPNAV_ACCEL (AC_P_2D::update_all ->
    # sqrt_controller): the vehicle slows all the way. Real 4.5.7 (tools/measure_swap.py --watch-s 0.2):
    # 6.76 -> 5.47 m/s 0.6 s after the set-current, on 10.7 m where the stopping distance was 10.4 m.
    # The emulator's plain P correction (1/s x 10 m) had sped it up to 9.5 m/s and on 16.8 m.
    gcs = ardupilot_gcs
    emu = gcs.emu
    n0, speed0 = swap_half_way(gcs)
    speeds, norths = [], []
    for _ in range(60):
        gcs.step(0.1, 0.1)
        s = emu.vehicle.state
        speeds.append(math.hypot(s.vn_m_s, s.ve_m_s))
        norths.append(s.n_m)
    stopping_m = stopping_distance_m(speed0, emu.vehicle.limits.accel_xy_m_s2)
    assert speed0 > 5.0
    assert max(speeds[:10]) <= speed0 + 0.05, (speed0, speeds[:10])  # it only slows
    assert max(norths) - n0 <= 1.1 * stopping_m, (max(norths) - n0, stopping_m)


# Real ArduPilot 4.5.7 SITL (session 9): `tools/measure_swap.py --autopilot ardupilot --speedup 2
# --watch-s 0.2 --every-s 0.1 --tlog`, trimmed to the mission exchanges, the texts and the positions
# from 1.5 s before the swap's upload to 7 s after its MISSION_SET_CURRENT. Home as measure_swap's.
SWAP_TLOG = Path(__file__).resolve().parent.parent / "data" / "traces" / "ardupilot-swap-restart.tlog"
SWAP_HOME = (-35.363262, 149.165237)
M_PER_DEG = 111_319.5


def real_restart() -> tuple[float, float, float]:
    """(speed m/s when the swap's upload was accepted, metres flown on north from there, seconds from
    the MISSION_SET_CURRENT to the turn) of the recorded swap; the vehicle time of a message placed
    by its arrival between two positions."""
    log = mavutil.mavlink_connection(str(SWAP_TLOG))
    rows, acked_wall, sent_wall = [], None, None
    while (msg := log.recv_match(type=["MISSION_ACK", "MISSION_SET_CURRENT", "GLOBAL_POSITION_INT"])) is not None:
        kind = msg.get_type()
        if kind == "MISSION_ACK" and msg.get_srcSystem() != 255 and sent_wall is None:
            acked_wall = msg._timestamp  # the vehicle's: the last before the set-current is the swap's
        elif kind == "MISSION_SET_CURRENT":
            sent_wall = msg._timestamp
        elif kind == "GLOBAL_POSITION_INT":
            rows.append((msg._timestamp, msg.time_boot_ms / 1000.0, (msg.lat / 1e7 - SWAP_HOME[0]) * M_PER_DEG,
                         math.hypot(msg.vx, msg.vy) / 100.0))
    t = np.array(rows)
    acked_s, sent_s = np.interp([acked_wall, sent_wall], t[:, 0], t[:, 1])
    at = int(np.argmax(t[:, 1] >= acked_s))
    peak = int(np.argmax(t[:, 2]))
    return float(t[at, 3]), float(t[peak, 2] - t[at, 2]), float(t[peak, 1] - sent_s)


def test_ardupilot_restart_flies_on_as_far_and_turns_as_late_as_the_recorded_one(ardupilot_gcs):
    # The real vehicle, at 6.75 m/s when the swap's upload was accepted, flew on 10.7 m (1.04 of its
    # stopping distance then) and turned 2.6 s after the set-current. The emulator before its
    # square-root correction and track scaler: on 1.5 stopping distances (16.8 m), speeding up.
    speed_r, on_r, turn_r = real_restart()
    gcs = ardupilot_gcs
    emu = gcs.emu
    n0, speed_e = swap_half_way(gcs)
    gcs.step(0.3, 0.1)  # the read-back before the set-current
    gcs.conn.mav.mission_set_current_send(1, 1, 2)
    track = []
    for k in range(1, 61):
        gcs.step(0.1, 0.1)
        track.append((0.1 * k, emu.vehicle.state.n_m))
    turn_e, peak_n = max(track, key=lambda row: row[1])
    accel = emu.vehicle.limits.accel_xy_m_s2
    share_r, share_e = on_r / stopping_distance_m(speed_r, accel), (peak_n - n0) / stopping_distance_m(speed_e, accel)
    assert abs(share_e - share_r) <= 0.1, (share_e, share_r, speed_e, speed_r)
    assert abs(turn_e - turn_r) <= 0.5, (turn_e, turn_r)


def test_ardupilot_keeps_the_stale_takeoff_until_set_current(ardupilot_gcs):
    gcs = ardupilot_gcs
    emu = gcs.emu
    items = mission_items(emu, [A, (0.0, 0.0)], alt_m=20.0)
    start(gcs, items)
    gcs.fly_until(lambda v: v.store.current_seq == 1 and v.alt_rel_m > 3.0, 60)
    lower = [replace(it, z=8.0) if it.command == M.MAV_CMD_NAV_TAKEOFF else it for it in items]
    assert gcs.upload(lower) == M.MAV_MISSION_ACCEPTED
    got = gcs.step(2.0)
    assert RESTARTED not in texts(got)  # TAKEOFF submode: no restart, still climbing to 20 m
    gcs.fly_until(lambda v: v.alt_rel_m > 12.0 or v.store.current_seq != 1, 30)
    assert emu.vehicle.store.current_seq == 1 and emu.vehicle.alt_rel_m > 12.0


def test_set_current_to_the_seq_being_flown(gcs):
    # ArduPilot restarts the command (AP_Mission::set_current_cmd); PX4 sees no change.
    emu = gcs.emu
    start(gcs, mission_items(emu, [A, (0.0, 0.0)]))
    gcs.fly_until(lambda v: v.store.current_seq == leg_seq(gcs) and v.state.n_m > 10.0, 90)
    mode = emu.vehicle.mode
    before = mode.item_start_s
    gcs.conn.mav.mission_set_current_send(1, 1, leg_seq(gcs))
    gcs.step(1.0)
    restarted = emu.vehicle.mode.item_start_s != before
    assert restarted == (emu.config.autopilot == "ardupilot")
    assert math.isfinite(emu.vehicle.state.n_m)


def test_set_current_right_after_an_upload_wins_over_the_uploads_restart(gcs):
    # The swap of habc_mission.inflight: upload, then MISSION_SET_CURRENT at once. When both are served
    # before the vehicle's next tick, the requested item must be flown, not the item at the old index
    # of the new list (which the upload's restart starts): on ArduPilot the set-current changes the
    # index, and the change detector then reports nothing (AP_Mission_ChangeDetector.cpp).
    emu = gcs.emu
    start(gcs, mission_items(emu, [A, (0.0, 0.0)]))
    gcs.fly_until(lambda v: v.store.current_seq == leg_seq(gcs) and v.state.n_m > 10.0, 90)
    moved = (40.0, 10.0)  # the item at the old index changes, so ArduPilot's upload restarts it
    assert gcs.upload(no_current_flag(mission_items(emu, [moved, B, (0.0, 0.0)]))) == M.MAV_MISSION_ACCEPTED
    gcs.conn.mav.mission_set_current_send(1, 1, leg_seq(gcs) + 1)  # B, before any tick
    if emu.config.autopilot == "ardupilot":  # answered at once; PX4 shows it in its next 1 Hz MISSION_CURRENT
        gcs.wait("MISSION_CURRENT", f"MISSION_CURRENT.seq == {leg_seq(gcs) + 1}")
    else:  # stored when served, before any tick (mission_protocol.MissionBehaviour.set_current_answered)
        deadline = time.monotonic() + 5.0
        while emu.vehicle.store.current_seq != leg_seq(gcs) + 1 and time.monotonic() < deadline:
            time.sleep(0.01)
    gcs.step(5.0)
    v = emu.vehicle
    assert v.store.current_seq == leg_seq(gcs) + 1
    # heading for B (40 m west), not for the moved item (10 m east); PX4 first stops from its
    # 5 m/s north (the upload resets its triplets: _px4_stop_for_swap) and rejoins the line to B
    # from where the upload found it (docs/swap-measurements.md: ~6 s)
    if emu.config.autopilot == "px4":
        gcs.step(8.0)
    assert v.state.e_m < -5.0 and v.state.ve_m_s < -2.0


def test_ardupilot_flies_on_past_the_end_of_a_shorter_mission_until_set_current(ardupilot_gcs):
    # The swap of a replan near the goal: the new mission (home, takeoff, B, land) has fewer items
    # than the index being flown. ArduPilot 4.5.7 cannot restart an index past the end
    # (AP_Mission.cpp:645; "failed to restart", mode_auto.cpp:108) and flies on the command it has
    # loaded; the MISSION_SET_CURRENT that follows starts B. The emulator had ended the mission at
    # once, and then ignored the set-current: the vehicle hovered in AUTO for good (issue 14,
    # warehouse rack-to-shelves seed 14 at 60 %).
    gcs = ardupilot_gcs
    emu = gcs.emu
    start(gcs, mission_items(emu, [(10.0, 0.0), (20.0, 0.0), (30.0, 0.0), (40.0, 0.0)]))
    gcs.fly_until(lambda v: v.store.current_seq == 5, 120)  # the leg to (40, 0): index 5 of 7
    shorter = mission_items(emu, [B])  # 4 items
    assert gcs.upload(no_current_flag(shorter)) == M.MAV_MISSION_ACCEPTED
    n0 = emu.vehicle.state.n_m
    got = gcs.step(1.0)
    assert "Auto mission changed but failed to restart command" in texts(got)
    assert emu.vehicle.mode.running and emu.vehicle.mode.item.seq == 5  # the stale leg, still flown
    assert emu.vehicle.state.n_m > n0 + 1.0
    gcs.conn.mav.mission_set_current_send(1, 1, 2)
    gcs.wait("MISSION_CURRENT", "MISSION_CURRENT.seq == 2")
    gcs.step(6.0)
    assert emu.vehicle.store.current_seq == 2
    assert emu.vehicle.state.e_m < -10.0  # heading for B (40 m west)


def test_px4_stops_then_rejoins_the_line_from_where_the_upload_landed(px4_gcs):
    # Measured on PX4 1.15.4 SIH at 1 m/s, radius 0.2 m (docs/swap-measurements.md, session 6): on
    # 0.50 m along the old velocity, back to the line through the position at the upload and B,
    # then along it (FlightTaskAuto.cpp:446-452: the triplet's previous is invalid after the
    # reset, the vehicle's position is the line's start). The emulator had flown straight from
    # where it stopped to B instead: 0.3-0.4 m off that line.
    gcs = px4_gcs
    emu = gcs.emu
    a, b = (10.0, 0.0), (5.0, -5.0)

    def radius(items):
        return [replace(it, param2=0.2) if it.command == M.MAV_CMD_NAV_WAYPOINT else it for it in items]

    start(gcs, radius(mission_items(emu, [a, (0.0, 0.0)], speed_m_s=1.0)))
    gcs.fly_until(lambda v: v.store.current_seq == 2 and v.state.n_m > 5.0, 90)
    assert gcs.upload(no_current_flag(radius(mission_items(emu, [b, (0.0, 0.0)], speed_m_s=1.0)))) \
        == M.MAV_MISSION_ACCEPTED
    s = emu.vehicle.state
    p0 = (s.n_m, s.e_m)
    track = []
    for _ in range(80):
        gcs.step(0.1, 0.1)
        track.append((emu.vehicle.state.n_m, emu.vehicle.state.e_m))
    on_m = max(n for n, _ in track) - p0[0]
    assert 0.3 <= on_m <= 0.7, on_m  # real: 0.50 m from 0.88 m/s

    def off_line_m(n, e):
        dn, de = b[0] - p0[0], b[1] - p0[1]
        return abs((n - p0[0]) * de - (e - p0[1]) * dn) / math.hypot(dn, de)

    west = [off_line_m(n, e) for n, e in track if -4.0 < e < -1.0]
    assert west and max(west) <= 0.25, max(west, default=None)  # along that line, within the radius and a little


def test_px4_stops_for_a_swap_whose_current_item_has_another_seq(px4_gcs):
    # The pipeline's swap flags the new path's first waypoint current (habc_mission/inflight.py):
    # its seq need not be the one being flown. Real PX4 restarts at the flagged item and still
    # stops first (mission_base.cpp:137-141); the emulator had begun the new item at once.
    gcs = px4_gcs
    emu = gcs.emu
    a, b = (10.0, 0.0), (5.0, -5.0)
    start(gcs, mission_items(emu, [a, (0.0, 0.0)], speed_m_s=1.0))
    gcs.fly_until(lambda v: v.store.current_seq == 2 and v.state.n_m > 5.0, 90)
    new = [replace(it, current=int(it.seq == 1)) for it in mission_items(emu, [b, (0.0, 0.0)])]
    assert new[1].command == M.MAV_CMD_NAV_WAYPOINT  # b, at seq 1: not the seq 2 being flown
    assert gcs.upload(new) == M.MAV_MISSION_ACCEPTED
    n0 = emu.vehicle.state.n_m
    track = []
    for _ in range(40):
        gcs.step(0.1, 0.1)
        track.append(emu.vehicle.state.n_m)
    assert emu.vehicle.store.current_seq == 1
    assert 0.4 <= max(track) - n0 <= 0.7, max(track) - n0  # on into the stop, as measured (0.50 m); was 0.29
