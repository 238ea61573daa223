"""The emulator's PX4 mission items (sitl/modes.py AutoMode with PX4's trajectory, Px4Fly): what
ends an item and when, and where the trajectory starts again after a pause."""
from __future__ import annotations

import math
from dataclasses import replace

import pytest

from sitl.server import Emulator, SitlConfig
from sitl.testing import M, mission_items


@pytest.fixture
def emu():
    emulator = Emulator(SitlConfig(autopilot="px4", listen=None, speedup=0, prearm_delay_s=0.5, seed=3))
    with emulator:
        emulator.step(1.0)
        yield emulator


def start(emu, items) -> None:
    v = emu.vehicle
    items = [it.with_seq(i) for i, it in enumerate(items)]
    with emu.lock:
        v.store.replace(M.MAV_MISSION_TYPE_MISSION, items, current_seq=0)
        v.arm()
        v.mission_start()


def test_resume_after_a_pause_starts_the_trajectory_where_the_vehicle_is(emu):
    # PX4's trajectory runs on through the hold (one PositionSmoothing): on DO_PAUSE_CONTINUE 1 it
    # starts from the held vehicle, not from where it was when the pause began
    v = emu.vehicle
    start(emu, mission_items(emu, [(60, 0)], alt_m=10.0, speed_m_s=5.0))
    assert emu.run_until(lambda v: v.state.n_m > 20.0, 60)
    mode = v.mode
    with emu.lock:
        assert mode.pause()
    emu.step(11.0)
    with emu.lock:
        assert mode.resume()
    s = mode.piece.smoother
    assert math.dist(s.pos, v.state.pos) < 0.5
    assert math.hypot(s.vel[0], s.vel[1]) < 0.5  # at rest, as the vehicle is


def test_a_loiter_unlim_is_never_reached_and_held_on_its_point(emu):
    # mission_block.cpp:105-107: NAV_CMD_LOITER_UNLIMITED is never reached, the mission stays on it
    v = emu.vehicle
    items = mission_items(emu, [(30, 0), (30, 20)], alt_m=10.0, land=False)
    items[-1] = replace(items[-1], command=M.MAV_CMD_NAV_LOITER_UNLIM, param1=0.0, param2=0.0)
    start(emu, items)
    loiter = len(items) - 1
    emu.run_until(lambda v: v.now() > 80.0, 200)
    assert type(v.mode).__name__ == "AutoMode" and v.mode.running and not v.mode.complete
    assert v.store.current_seq == loiter and loiter not in v.reached
    assert math.hypot(v.state.n_m - 30.0, v.state.e_m - 20.0) < 0.1


@pytest.mark.parametrize("command", [M.MAV_CMD_NAV_WAYPOINT, M.MAV_CMD_NAV_LOITER_TIME])
def test_a_hold_counts_from_entering_the_acceptance_radius(emu, command):
    # mission_block.cpp:395-402, 443-448: _time_wp_reached is set on entering the radius; the item
    # is reached (and reported, mission_base.cpp:309-313) once the hold time has passed since then
    v = emu.vehicle
    items = mission_items(emu, [(30, 0), (30, 20)], alt_m=10.0, land=True)
    seq = len(items) - 3  # the (30, 0) waypoint
    radius_m = 0.5 if command == M.MAV_CMD_NAV_WAYPOINT else v.limits.wp_radius_m
    items[seq] = replace(items[seq], command=command, param1=4.0, param2=0.5)
    start(emu, items)
    entered_s = reached_s = None
    while v.now() < 120.0 and reached_s is None:
        emu.step(0.02)
        inside = math.hypot(v.state.n_m - 30.0, v.state.e_m) <= radius_m and abs(v.alt_rel_m - 10.0) <= 0.8
        if entered_s is None and inside:
            entered_s = v.now()
        if seq in v.reached:
            reached_s = v.now()
    assert entered_s is not None and reached_s is not None
    assert reached_s - entered_s == pytest.approx(4.0, abs=0.1)
    assert v.store.current_seq == seq + 1


def test_the_takeoff_ramp_limits_the_climb_only_below_mpc_land_alt1(emu):
    # FlightTaskAuto.cpp:828-834: MPC_TKO_SPEED and its ramp apply while _dist_to_ground <
    # MPC_LAND_ALT1 (10 m); above it the takeoff climbs as any climb, at MPC_Z_V_AUTO_UP
    v = emu.vehicle
    with emu.lock:
        v.arm()
        v.takeoff(25.0)
    climb_m_s = {"low": 0.0, "high": 0.0}
    while v.now() < 60.0 and v.alt_rel_m < 20.0:
        emu.step(0.02)
        band = "low" if v.alt_rel_m < 9.0 else "high" if v.alt_rel_m > 12.0 else None
        if band:
            climb_m_s[band] = max(climb_m_s[band], -v.state.vd_m_s)
    takeoff = v.limits.takeoff_speed_m_s
    assert climb_m_s["low"] < takeoff + 0.1
    assert climb_m_s["high"] > takeoff + 0.5


def test_the_rtl_altitudes_are_the_multicopter_airframes():
    # PX4 SIH's airframe 10040 sources rc.mc_defaults, which sets RTL_RETURN_ALT 30 and RTL_DESCEND_ALT
    # 10 (ROMFS/px4fmu_common/init.d/rc.mc_defaults:20-21; rtl_params.c's 60 and 30 are the generic
    # defaults it overrides): a PX4 RTL from the paper's 2 m climbs to 30 m, not 60 m
    emulator = Emulator(SitlConfig(autopilot="px4", listen=None, speedup=0))
    params = emulator.vehicle.params
    assert (params.get("RTL_RETURN_ALT"), params.get("RTL_DESCEND_ALT")) == (30.0, 10.0)
    assert (emulator.vehicle.limits.rtl_alt_m, emulator.vehicle.limits.rtl_descend_alt_m) == (30.0, 10.0)


def test_auto_takeoff_hands_over_to_loiter_within_nav_mc_alt_rad_and_climbs_on(emu):
    # takeoff.cpp:68-83: AUTO.TAKEOFF ends once navigator's takeoff test passes (mission_block.cpp:214-226:
    # above the altitude less NAV_MC_ALT_RAD, 0.8 m) and loiters at the takeoff's setpoint, so the
    # climb carries on to the altitude in AUTO.LOITER. The emulator had waited in AUTO.TAKEOFF for its
    # trajectory's last centimetres (2.49 m of 2.5 m, seconds later).
    v = emu.vehicle
    with emu.lock:
        v.arm()
        v.takeoff(2.5)
    assert v.mode_name == "AUTO.TAKEOFF"
    assert emu.run_until(lambda v: v.mode_name != "AUTO.TAKEOFF", 60)
    assert v.mode_name == "AUTO.LOITER"
    assert 2.5 - 0.8 < v.alt_rel_m < 2.5 - 0.6
    emu.step(10.0)
    assert v.alt_rel_m == pytest.approx(2.5, abs=0.03)
    assert math.hypot(v.state.n_m, v.state.e_m) < 0.05


def test_a_mission_landing_carries_the_trajectory_on_to_the_land_point(emu):
    # FlightTaskAuto.cpp:229-305 then :166-184: NAV_LAND hands the land point to the same
    # PositionSmoothing, which ends its stop slowly: the setpoint moves on smoothly from where the
    # trajectory was (on noise-free SIH still 0.3 m short of the point 1 s after the switch, paper case 5);
    # the emulator's setpoint had jumped to the point, which pulled the vehicle on past it (0.30 m where
    # the real vehicle came to rest 0.22 m past it: tests/sitl/test_replay.py)
    v = emu.vehicle
    items = mission_items(emu, [(10, 0)], alt_m=2.0, land=True)
    last = len(items) - 2  # the waypoint before NAV_LAND, switched at 0.5 m as the paper's missions' last
    items[last] = replace(items[last], param2=0.5)
    start(emu, items)
    assert emu.run_until(lambda v: type(v.mode.piece).__name__ == "Land", 120)
    land = v.mode.piece
    assert 10.0 - land.tick(v, 0.0).pos[0] > 0.2  # where the trajectory was, short of the point
    emu.step(1.0)
    assert 0.1 < 10.0 - land.tick(v, 0.0).pos[0] < 0.4  # and 1 s on still closing in, slowly
    assert emu.run_until(lambda v: v.landed, 60)
    assert abs(land.tick(v, 0.0).pos[0] - 10.0) < 0.05


def test_a_landing_crawls_below_mpc_land_alt3(emu):
    # FlightTaskAuto.cpp:233-242: MPC_LAND_SPEED (0.7 m/s) below MPC_LAND_ALT2, MPC_LAND_CRWL (0.3) below
    # MPC_LAND_ALT3 (1 m) with a distance sensor, which SIH's airframe has (noise-free SIH, paper case 5:
    # 0.62-0.69 m/s down to ~1 m, then 0.30-0.37); the emulator had kept 0.7 m/s to the ground
    v = emu.vehicle
    start(emu, mission_items(emu, [(20, 0)], alt_m=3.0, land=True, speed_m_s=1.0))
    assert emu.run_until(lambda v: v.alt_rel_m > 2.9, 60)
    sink = {"high": 0.0, "low": 0.0}
    while not v.landed and v.now() < 200.0:
        emu.step(0.02)
        band = "high" if 1.3 < v.alt_rel_m < 2.0 else "low" if 0.1 < v.alt_rel_m < 0.8 else None
        if band:
            sink[band] = max(sink[band], v.state.vd_m_s)
    assert sink["high"] == pytest.approx(0.7, abs=0.05)
    assert sink["low"] == pytest.approx(0.3, abs=0.05)
