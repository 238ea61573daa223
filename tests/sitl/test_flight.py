"""Flying the emulator over a real socket (pymavlink ground station, lockstep time): takeoff and
land, RTL, a parameter that changes the flown speed, a full AUTO mission, and the geofence."""
from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import pytest
from pymavlink import mavutil

from sitl.mission_store import MissionItem
from sitl.personality import PX4_MODES, ARDUPILOT_MODES
from sitl.server import Emulator, SitlConfig
from sitl.testing import LockstepGcs as Gcs, M, mission_items, of_type

pytestmark = pytest.mark.timeout(120)
AUTOPILOTS = ["ardupilot", "px4"]


@pytest.fixture(params=AUTOPILOTS)
def gcs(request):
    emu = Emulator(SitlConfig(autopilot=request.param, listen="tcp:127.0.0.1:0", speedup=0,
                              prearm_delay_s=1.0, seed=3)).start()
    gcs = Gcs(emu)
    gcs.step(1.5)
    yield gcs
    gcs.close()
    emu.stop()


def mode_number(gcs, name):
    return (ARDUPILOT_MODES if gcs.emu.config.autopilot == "ardupilot" else PX4_MODES)[name]


def arm_and_takeoff(gcs, alt_m=10.0):
    ap = gcs.emu.config.autopilot == "ardupilot"
    if ap:
        assert gcs.set_mode(ARDUPILOT_MODES["GUIDED"]).result == M.MAV_RESULT_ACCEPTED
    assert gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED
    alt = alt_m if ap else gcs.emu.vehicle.home[2] + alt_m  # PX4 takes AMSL
    assert gcs.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan,
                       alt).result == M.MAV_RESULT_ACCEPTED
    gcs.fly_until(lambda v: v.alt_rel_m > alt_m - 0.3, 40)


def goto(gcs, n_m, e_m, alt_m):
    """DO_REPOSITION (COMMAND_INT, relative altitude) to a local north/east point."""
    from sitl.physics import ned_to_geodetic
    lat, lon, _ = ned_to_geodetic(n_m, e_m, 0.0, gcs.emu.vehicle.origin)
    ack = gcs.command(M.MAV_CMD_DO_REPOSITION, -1, M.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE, 0,
                      math.nan, round(lat * 1e7), round(lon * 1e7), alt_m, use_int=True,
                      frame=M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)
    assert ack.result == M.MAV_RESULT_ACCEPTED


def test_takeoff_then_land_disarms(gcs):
    arm_and_takeoff(gcs, 8.0)
    heartbeat = of_type(gcs.step(3.0), "HEARTBEAT")[-1]
    assert heartbeat.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
    assert heartbeat.system_status == M.MAV_STATE_ACTIVE
    assert abs(gcs.emu.vehicle.alt_rel_m - 8.0) < 0.3
    assert gcs.command(M.MAV_CMD_NAV_LAND).result == M.MAV_RESULT_ACCEPTED
    gcs.fly_until(lambda v: not v.armed, 60)
    heartbeat = of_type(gcs.step(1.1), "HEARTBEAT")[-1]
    assert not heartbeat.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
    assert gcs.emu.vehicle.landed and gcs.emu.vehicle.state.d_m == 0.0


def test_rtl_climbs_returns_and_lands(gcs):
    ap = gcs.emu.config.autopilot == "ardupilot"
    rtl_alt_m = 20.0
    name = "RTL_ALT" if ap else "RTL_RETURN_ALT"
    gcs.conn.mav.param_set_send(1, 1, name.encode(), rtl_alt_m * (100 if ap else 1),
                                M.MAV_PARAM_TYPE_INT32 if ap else M.MAV_PARAM_TYPE_REAL32)
    gcs.wait("PARAM_VALUE", f"PARAM_VALUE.param_id == '{name}'")
    if not ap:
        gcs.emu.vehicle.params.set("RTL_DESCEND_ALT", 10.0)
    arm_and_takeoff(gcs, 10.0)
    goto(gcs, 40.0, 30.0, 10.0)
    gcs.fly_until(lambda v: math.hypot(v.state.n_m - 40, v.state.e_m - 30) < 0.5, 60)
    assert gcs.command(M.MAV_CMD_NAV_RETURN_TO_LAUNCH).result == M.MAV_RESULT_ACCEPTED
    gcs.fly_until(lambda v: not v.armed, 200)
    track = gcs.emu.vehicle.truth_track
    peak = max(-row[6] for row in track)
    assert rtl_alt_m - 0.5 < peak < rtl_alt_m + 0.5
    n, e = track[-1][4], track[-1][5]
    assert math.hypot(n, e) < 0.5 and track[-1][6] == 0.0


@pytest.mark.parametrize("speed_m_s", [3.0, 7.0])
def test_speed_parameter_changes_flown_speed(gcs, speed_m_s):
    ap = gcs.emu.config.autopilot == "ardupilot"
    name = "WPNAV_SPEED" if ap else "MPC_XY_CRUISE"
    value = speed_m_s * 100 if ap else speed_m_s
    gcs.conn.mav.param_set_send(1, 1, name.encode(), value, M.MAV_PARAM_TYPE_REAL32)
    echo = gcs.wait("PARAM_VALUE", f"PARAM_VALUE.param_id == '{name}'")
    assert echo.param_value == pytest.approx(value)
    gcs.conn.mav.param_request_read_send(1, 1, name.encode(), -1)
    assert gcs.wait("PARAM_VALUE").param_value == pytest.approx(value)
    arm_and_takeoff(gcs, 10.0)
    goto(gcs, 120.0, 0.0, 10.0)
    gcs.fly_until(lambda v: v.state.n_m > 119.5, 120)
    top = max(math.hypot(r[7], r[8]) for r in gcs.emu.vehicle.truth_track)
    assert top == pytest.approx(speed_m_s, rel=0.03)


def test_auto_mission_reports_every_item_lands_and_disarms(gcs):
    emu = gcs.emu
    ap = emu.config.autopilot == "ardupilot"
    wps = [(30, 0), (30, 30), (0, 30), (-20, 10), (-20, -20)]
    items = mission_items(emu, wps, alt_m=12.0, speed_m_s=6.0)
    assert gcs.upload(items) == M.MAV_MISSION_ACCEPTED
    gcs.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, 200_000)
    if ap:
        assert gcs.set_mode(ARDUPILOT_MODES["AUTO"]).result == M.MAV_RESULT_ACCEPTED
        refused = gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        assert refused.result == M.MAV_RESULT_FAILED  # ArduPilot: not armable in AUTO
        gcs.set_mode(ARDUPILOT_MODES["GUIDED"])
    assert gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED
    if ap:
        assert gcs.set_mode(ARDUPILOT_MODES["AUTO"]).result == M.MAV_RESULT_ACCEPTED
    assert gcs.command(M.MAV_CMD_MISSION_START).result == M.MAV_RESULT_ACCEPTED
    msgs = gcs.fly_until(lambda v: not v.armed, 200)
    msgs += gcs.step(2.0)
    reached = [m.seq for m in of_type(msgs, "MISSION_ITEM_REACHED")]
    if ap:
        # takeoff and the five waypoints; the DO_CHANGE_SPEED and the final land are not reported
        assert reached == [1, 3, 4, 5, 6, 7]
        assert of_type(msgs, "MISSION_CURRENT")[-1].seq == 1  # reset after disarm
        assert "Reached command #7" in [t.text for t in of_type(msgs, "STATUSTEXT")]
    else:
        assert reached == list(range(len(items)))  # every item, the land item included
        assert of_type(msgs, "HEARTBEAT")[-1].custom_mode == PX4_MODES["AUTO.MISSION"]
    landed = [m.landed_state for m in of_type(msgs, "EXTENDED_SYS_STATE")]
    assert M.MAV_LANDED_STATE_IN_AIR in landed and landed[-1] == M.MAV_LANDED_STATE_ON_GROUND
    track = emu.vehicle.truth_track
    n_end, e_end = wps[-1]
    assert math.hypot(track[-1][4] - n_end, track[-1][5] - e_end) < 1.0


def test_fence_breach_triggers_rtl_statustext_and_fence_status(gcs):
    emu = gcs.emu
    ap = emu.config.autopilot == "ardupilot"
    lat, lon, _ = emu.vehicle.home
    circle = [M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION]
    from sitl.mission_store import MissionItem
    fence = [MissionItem(0, M.MAV_FRAME_GLOBAL, circle[0], param1=40.0, x=round(lat * 1e7),
                         y=round(lon * 1e7), mission_type=M.MAV_MISSION_TYPE_FENCE)]
    assert gcs.upload(fence, M.MAV_MISSION_TYPE_FENCE) == M.MAV_MISSION_ACCEPTED
    if ap:
        gcs.conn.mav.param_set_send(1, 1, b"FENCE_ENABLE", 1, M.MAV_PARAM_TYPE_INT8)
        gcs.wait("PARAM_VALUE")
    else:
        emu.vehicle.params.set("GF_ACTION", 3)
        emu.vehicle.params.set("RTL_RETURN_ALT", 15.0)
        emu.vehicle.params.set("RTL_DESCEND_ALT", 10.0)
    arm_and_takeoff(gcs, 10.0)
    goto(gcs, 100.0, 0.0, 10.0)
    msgs = gcs.fly_until(lambda v: v.failsafes.fence_breach is not None, 60)
    msgs += gcs.step(1.0)
    texts = [t.text for t in of_type(msgs, "STATUSTEXT")]
    assert any(t.startswith("Fence Breached" if ap else "Geofence violation") for t in texts)
    status = of_type(msgs, "FENCE_STATUS")
    assert status and status[-1].breach_status == 1 and status[-1].breach_count == 1
    assert emu.vehicle.mode_name == ("RTL" if ap else "AUTO.RTL")
    gcs.fly_until(lambda v: not v.armed, 200)
    assert max(r[4] for r in emu.vehicle.truth_track) < 60.0  # turned back near the 40 m circle


def test_set_mission_current_and_set_mode_message(gcs):
    emu = gcs.emu
    ap = emu.config.autopilot == "ardupilot"
    items = mission_items(emu, [(20, 0), (20, 20), (0, 20)])
    assert gcs.upload(items) == M.MAV_MISSION_ACCEPTED
    ack = gcs.command(M.MAV_CMD_DO_SET_MISSION_CURRENT, 3)
    if ap:
        assert ack.result == M.MAV_RESULT_ACCEPTED
        assert 3 in [m.seq for m in of_type(gcs.log + gcs.step(0.1), "MISSION_CURRENT")]
        assert gcs.command(M.MAV_CMD_DO_SET_MISSION_CURRENT, 99).result == M.MAV_RESULT_DENIED
    else:  # PX4 1.15.4 has no handler for it (recorded on SIH: UNSUPPORTED)
        assert ack.result == M.MAV_RESULT_UNSUPPORTED
    target = mode_number(gcs, "LOITER" if ap else "POSCTL")
    gcs.conn.mav.set_mode_send(1, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, target)
    heartbeat = of_type(gcs.step(1.1), "HEARTBEAT")[-1]
    assert heartbeat.custom_mode == target


def test_guided_position_target_global_int(gcs):
    from sitl.physics import ned_to_geodetic
    arm_and_takeoff(gcs, 10.0)
    emu = gcs.emu
    if emu.config.autopilot == "px4":
        gcs.step(2.0)  # AUTO.TAKEOFF hands over to AUTO.LOITER
        gcs.set_mode(PX4_MODES["OFFBOARD"] >> 16)
    lat, lon, _ = ned_to_geodetic(-25.0, 15.0, 0.0, emu.vehicle.origin)
    mask = 0b0000_1111_1111_1000  # position only
    gcs.conn.mav.set_position_target_global_int_send(
        0, 1, 1, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mask, round(lat * 1e7), round(lon * 1e7),
        14.0, 0, 0, 0, 0, 0, 0, 0, 0)
    gcs.fly_until(lambda v: math.hypot(v.state.n_m + 25, v.state.e_m - 15) < 0.3
                  and abs(v.alt_rel_m - 14.0) < 0.3, 60)


def test_gcs_heartbeat_loss_triggers_the_failsafe(gcs):
    emu = gcs.emu
    ap = emu.config.autopilot == "ardupilot"
    with emu.lock:
        if ap:
            emu.vehicle.params.set("FS_GCS_ENABLE", 1)
        else:
            emu.vehicle.params.set("NAV_DLL_ACT", 2)
    gcs.conn.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    arm_and_takeoff(gcs, 10.0)  # no more ground-station heartbeats from here on
    gcs.fly_until(lambda v: v.failsafes.gcs is not None, 30)
    assert emu.vehicle.mode_name == ("RTL" if ap else "AUTO.RTL")
    gcs.step(0.5)
    texts = [m.text for m in of_type(gcs.log, "STATUSTEXT")]
    assert ("GCS Failsafe" if ap else "Connection to ground station lost") in texts


def test_seeded_wind_and_gps_noise_are_repeatable_and_disturb_the_track():
    def fly(seed):
        cfg = SitlConfig(listen=None, speedup=0, prearm_delay_s=0.5, seed=seed, wind_m_s=6.0,
                         wind_from_deg=90.0, gust_m_s=2.0, gps_noise_m=0.5)
        with Emulator(cfg) as emu:
            emu.step(1.0)
            v = emu.vehicle
            v.set_mode("GUIDED")
            v.arm()
            v.takeoff(10.0)
            emu.run_until(lambda v: v.alt_rel_m > 9.5, 30)
            v.mode.goto((80.0, 0.0, -10.0))
            emu.run_until(lambda v: v.mode.piece.done, 60)
            emu.step(5.0)
            return [r[4:7] for r in v.truth_track]

    a, b, c = fly(1), fly(1), fly(2)
    assert a == b and a != c
    cross_track = max(abs(e) for _, e, _ in a)
    assert 0.2 < cross_track < 5.0  # the wind pushes the vehicle off the line, it recovers


@pytest.mark.parametrize("autopilot", AUTOPILOTS)
def test_mission_with_hold_time_loiter_and_rtl_items(autopilot):
    """A waypoint with a 4 s hold, a 3 s NAV_LOITER_TIME, then NAV_RETURN_TO_LAUNCH."""
    from sitl.mission_store import MissionItem
    cfg = SitlConfig(autopilot=autopilot, listen=None, speedup=0, prearm_delay_s=0.5,
                     params={"RTL_ALT": 1200} if autopilot == "ardupilot" else
                     {"RTL_RETURN_ALT": 12.0, "RTL_DESCEND_ALT": 12.0})
    with Emulator(cfg) as emu:
        emu.step(1.0)
        items = mission_items(emu, [(30, 0)], alt_m=12.0, land=False)
        hold = items[-1].__class__(**{**items[-1].__dict__, "param1": 4.0})
        loiter = MissionItem(0, hold.frame, M.MAV_CMD_NAV_LOITER_TIME, param1=3.0, x=hold.x,
                             y=hold.y + 2000, z=12.0)
        rtl = MissionItem(0, M.MAV_FRAME_MISSION, M.MAV_CMD_NAV_RETURN_TO_LAUNCH)
        items = [it.with_seq(i) for i, it in enumerate(items[:-1] + [hold, loiter, rtl])]
        v = emu.vehicle
        with emu.lock:
            v.store.replace(M.MAV_MISSION_TYPE_MISSION, items, current_seq=0)
            if autopilot == "ardupilot":
                v.set_mode("GUIDED")
            assert v.arm() == M.MAV_RESULT_ACCEPTED
            assert v.mission_start() == M.MAV_RESULT_ACCEPTED
        hold_seq = len(items) - 3
        assert emu.run_until(lambda v: hold_seq in v.reached, 60)
        t_reached = v.now()
        assert emu.run_until(lambda v: (hold_seq + 1) in v.reached, 60)
        assert v.now() - t_reached > 4.0  # held 4 s, then flew to the loiter point
        assert emu.run_until(lambda v: v.landed, 200)
        assert emu.run_until(lambda v: not v.armed, 2.5)  # disarms on landing, no 10 s wait
        last = v.truth_track[-1]
        assert math.hypot(last[4], last[5]) < 0.5 and last[6] == 0.0  # back home, landed


def test_low_battery_failsafe(gcs):
    emu = gcs.emu
    ap = emu.config.autopilot == "ardupilot"
    v = emu.vehicle
    with emu.lock:
        if ap:
            v.params.set("BATT_FS_LOW_ACT", 2)  # RTL
            v.params.set("BATT_LOW_MAH", 500)
        else:
            v.params.set("COM_LOW_BAT_ACT", 3)  # return at the critical level
    gcs.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_BATTERY_STATUS, 1_000_000)
    arm_and_takeoff(gcs, 10.0)
    with emu.lock:
        v.battery.consumed_mah = v.battery.capacity_mah * 0.95  # nearly flat
    gcs.fly_until(lambda v: v.mode_name == ("RTL" if ap else "AUTO.RTL"), 30)
    battery = of_type(gcs.step(1.1), "BATTERY_STATUS")[-1]
    assert battery.battery_remaining <= 5
    assert battery.charge_state in (M.MAV_BATTERY_CHARGE_STATE_LOW, M.MAV_BATTERY_CHARGE_STATE_CRITICAL)
    texts = [m.text for m in of_type(gcs.log, "STATUSTEXT")]
    assert any(t.startswith("Battery 1 is low" if ap else "Critical battery level") for t in texts)


@pytest.mark.parametrize("climb_m_s", [1.0, 2.0])
def test_climb_rate_parameter_limits_the_takeoff(gcs, climb_m_s):
    ap = gcs.emu.config.autopilot == "ardupilot"
    name, value = ("WPNAV_SPEED_UP", climb_m_s * 100) if ap else ("MPC_TKO_SPEED", climb_m_s)
    gcs.conn.mav.param_set_send(1, 1, name.encode(), value, M.MAV_PARAM_TYPE_REAL32)
    gcs.wait("PARAM_VALUE", f"PARAM_VALUE.param_id == '{name}'")
    arm_and_takeoff(gcs, 12.0 if ap else 9.0)  # PX4: MPC_TKO_SPEED only below MPC_LAND_ALT1 (10 m)
    top = max(-r[9] for r in gcs.emu.vehicle.truth_track)
    assert top == pytest.approx(climb_m_s, rel=0.05)


@pytest.mark.parametrize("autopilot", AUTOPILOTS)
def test_do_jump_repeats_and_set_current_jumps_in_flight(autopilot):
    from sitl.mission_store import MissionItem
    cfg = SitlConfig(autopilot=autopilot, listen=None, speedup=0, prearm_delay_s=0.5)
    with Emulator(cfg) as emu:
        emu.step(1.0)
        items = mission_items(emu, [(15, 0), (15, 15)], land=True)
        first_wp = len(items) - 3
        jump = MissionItem(0, M.MAV_FRAME_MISSION, M.MAV_CMD_DO_JUMP, param1=first_wp, param2=1)
        items = [it.with_seq(i) for i, it in enumerate(items[:-1] + [jump] + items[-1:])]
        v = emu.vehicle
        with emu.lock:
            v.store.replace(M.MAV_MISSION_TYPE_MISSION, items, current_seq=0)
            if autopilot == "ardupilot":
                v.set_mode("GUIDED")
            v.arm()
            v.mission_start()
        assert emu.run_until(lambda v: not v.armed and v.now() > 3, 200)
        wps = [s for s in v.reached if s in (first_wp, first_wp + 1)]
        assert wps == [first_wp, first_wp + 1] * 2  # flown twice: DO_JUMP repeated once


@pytest.mark.parametrize("autopilot", AUTOPILOTS)
def test_mission_set_current_in_flight_jumps_to_that_item(autopilot):
    cfg = SitlConfig(autopilot=autopilot, listen=None, speedup=0, prearm_delay_s=0.5)
    with Emulator(cfg) as emu:
        emu.step(1.0)
        items = mission_items(emu, [(40, 0), (40, 40)], land=True)
        takeoff_seq, land_seq = len(items) - 4, len(items) - 1
        v = emu.vehicle
        with emu.lock:
            v.store.replace(M.MAV_MISSION_TYPE_MISSION, items, current_seq=0)
            if autopilot == "ardupilot":
                v.set_mode("GUIDED")
            v.arm()
            v.mission_start()
        assert emu.run_until(lambda v: takeoff_seq in v.reached, 60)
        emu.step(2.0)
        with emu.lock:
            assert v.mission.set_current(land_seq)  # what MISSION_SET_CURRENT does
        assert emu.run_until(lambda v: not v.armed, 60)
        assert v.reached[:1] == [takeoff_seq] and land_seq - 1 not in v.reached
        # it turned towards the land point (40, 40) before reaching the first waypoint (40, 0)
        assert min(math.hypot(r[4] - 40, r[5]) for r in v.truth_track) > 10.0


def test_pause_and_continue_the_mission(gcs):
    emu = gcs.emu
    ap = emu.config.autopilot == "ardupilot"
    items = mission_items(emu, [(60, 0)], alt_m=10.0, speed_m_s=5.0)
    assert gcs.upload(items) == M.MAV_MISSION_ACCEPTED
    if ap:
        gcs.set_mode(ARDUPILOT_MODES["GUIDED"])
    gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    if ap:
        gcs.set_mode(ARDUPILOT_MODES["AUTO"])
    gcs.command(M.MAV_CMD_MISSION_START)
    gcs.fly_until(lambda v: v.state.n_m > 20.0, 60)
    assert gcs.command(M.MAV_CMD_DO_PAUSE_CONTINUE, 0).result == M.MAV_RESULT_ACCEPTED
    gcs.step(8.0)
    n_paused = emu.vehicle.state.n_m
    gcs.step(3.0)
    # PX4's velocity integrator (MPC_XY_VEL_I_ACC), wound up against SIH's drag at 5 m/s, unwinds
    # over seconds (sitl/personality.py PX4_GAINS): it creeps back a little while it holds
    creep_m = 0.1 if ap else 0.3
    assert abs(emu.vehicle.state.n_m - n_paused) < creep_m and emu.vehicle.state.ground_speed_m_s < 0.1
    assert gcs.command(M.MAV_CMD_DO_PAUSE_CONTINUE, 1).result == M.MAV_RESULT_ACCEPTED
    gcs.fly_until(lambda v: not v.armed, 120)
    assert emu.vehicle.state.n_m == pytest.approx(60.0, abs=1.0)


def test_nan_mission_parameters_mean_defaults():
    """MAVSDK and QGC send NaN for "unchanged" parameters (hold time, radius, yaw)."""
    cfg = SitlConfig(autopilot="px4", listen=None, speedup=0, prearm_delay_s=0.5)
    with Emulator(cfg) as emu:
        emu.step(1.0)
        items = mission_items(emu, [(20, 0), (20, 20)])
        items = [it.__class__(**{**it.__dict__, "param1": math.nan, "param2": math.nan,
                                 "param4": math.nan}) if it.command == M.MAV_CMD_NAV_WAYPOINT else it
                 for it in items]
        v = emu.vehicle
        with emu.lock:
            v.store.replace(M.MAV_MISSION_TYPE_MISSION, items, current_seq=0)
            v.arm()
            v.mission_start()
        assert emu.run_until(lambda v: not v.armed and v.now() > 3, 120)
        emu.step(0.5)
        assert v.reached == list(range(len(items)))


def test_a_steady_wind_pushes_with_the_airframes_drag():
    # the wind's push is the airframe's drag on the air's velocity (PX4's airframe: SIH's drag, 1/s),
    # which the hovering vehicle's velocity integrator holds against
    cfg = SitlConfig(autopilot="px4", listen=None, speedup=0, prearm_delay_s=0.5, seed=1, wind_m_s=2.0,
                     wind_from_deg=0.0)
    with Emulator(cfg) as emu:
        emu.step(1.0)
        v = emu.vehicle
        with emu.lock:
            v.arm()
            v.takeoff(5.0)
        emu.step(40.0)
        assert v.state.int_n_m_s2 == pytest.approx(2.0 * v.gains.drag_per_s, rel=0.1)  # the wind blows south


SECOND_MISSION = Path(__file__).resolve().parent.parent / "data" / "traces" / "ardupilot-second-mission.tlog"


def _speed_first_mission(emu, legs_ne, speed_m_s, alt_m=10.0):
    """Home, DO_CHANGE_SPEED, takeoff, waypoints, land: habc-mission's order (its item 1 the speed)."""
    items = mission_items(emu, legs_ne, alt_m=alt_m)
    speed = MissionItem(seq=1, current=0, frame=M.MAV_FRAME_MISSION, command=M.MAV_CMD_DO_CHANGE_SPEED,
                        param1=1, param2=speed_m_s)
    return [replace(it, seq=i) for i, it in enumerate([items[0], speed, *items[1:]])]


def _fly_in_auto(gcs, legs_ne, alt_m=10.0):
    """GUIDED, arm, take off, AUTO: habc-mission's start on ArduPilot (link/steps.py start_flight)."""
    arm_and_takeoff(gcs, alt_m)
    assert gcs.set_mode(ARDUPILOT_MODES["AUTO"]).result == M.MAV_RESULT_ACCEPTED
    return gcs.fly_until(lambda v: not v.armed, 300)


def test_the_recording_a_second_mission_on_one_arducopter_skips_its_speed_item():
    # Real ArduCopter 4.5.7 SITL (session 11): after a mission's land disarmed it in AUTO, the reset
    # mission restarted at once ("Mission: 1 ChangeSpeed", "Mission: 2 Takeoff"); the next upload kept
    # item 2 current, and the next AUTO resumed there: the new mission's speed item never ran.
    log = mavutil.mavlink_connection(str(SECOND_MISSION))
    current, texts = [], []
    while (msg := log.recv_match(type=["MISSION_CURRENT", "STATUSTEXT", "MISSION_ACK"])) is not None:
        if msg.get_type() == "MISSION_CURRENT" and msg.get_srcSystem() == 1:
            current.append(msg.seq)
        elif msg.get_type() == "STATUSTEXT" and msg.text.startswith("Mission:"):
            texts.append(msg.text)
    assert current[0] == 2 and texts[0] == "Mission: 2 Takeoff"
    before_disarm = texts[:texts.index("Mission: 9 Land") + 1]
    assert not any("ChangeSpeed" in text for text in before_disarm)


@pytest.mark.parametrize("set_current_first", [False, True])
def test_a_second_mission_on_one_arducopter_runs_its_speed_item_only_if_set_current(set_current_first):
    emu = Emulator(SitlConfig(autopilot="ardupilot", listen="tcp:127.0.0.1:0", speedup=0,
                              prearm_delay_s=1.0, seed=3)).start()
    gcs = Gcs(emu)
    try:
        gcs.step(1.5)
        assert gcs.upload(_speed_first_mission(emu, [(20, 0)], 2.0)) == M.MAV_MISSION_ACCEPTED
        msgs = _fly_in_auto(gcs, [(20, 0)]) + gcs.step(1.0)
        assert of_type(msgs, "MISSION_CURRENT")[-1].seq == 2  # the restart stopped at the takeoff
        assert gcs.upload(_speed_first_mission(emu, [(0, 60)], 2.0)) == M.MAV_MISSION_ACCEPTED
        assert emu.vehicle.store.current_seq == 2  # kept by the upload
        if set_current_first:
            gcs.conn.mav.mission_set_current_send(1, 1, 1)
            gcs.wait("MISSION_CURRENT", "MISSION_CURRENT.seq == 1")
        start = len(emu.vehicle.truth_track)
        _fly_in_auto(gcs, [(0, 60)])
        top = max(math.hypot(r[7], r[8]) for r in emu.vehicle.truth_track[start:])
        if set_current_first:
            assert top == pytest.approx(2.0, rel=0.05)
        else:
            assert top > 4.0  # WPNAV_SPEED: the speed item was skipped, as on the real one
    finally:
        gcs.close()
        emu.stop()
