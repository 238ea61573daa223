"""sitl.mission_swap against what the real autopilots did (docs/swap-measurements.md)."""
from __future__ import annotations

from dataclasses import replace

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sitl.mission_store import MissionItem
from sitl.mission_swap import (ARDUPILOT, PX4, RULES, ardupilot_submode, is_nav_command, mission_replaced,
                               set_current_restarts, stopping_distance_m, upcoming_nav)

M = mavlink2
REL = M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
HOME = (-353632610, 1491652300)
A = (HOME[0] + 3_600, HOME[1])  # about 40 m north
B = (HOME[0] + 1_800, HOME[1] - 4_400)  # about N20, E-40


def measured_mission(target=A, *, first: int = 1) -> list[MissionItem]:
    """The measurement's mission: takeoff 10 m, the A waypoint, back, land (ArduPilot: home at 0)."""
    items = [MissionItem(0, M.MAV_FRAME_GLOBAL_INT, M.MAV_CMD_NAV_WAYPOINT, x=HOME[0], y=HOME[1])] if first else []
    items += [MissionItem(0, REL, M.MAV_CMD_NAV_TAKEOFF, z=10.0),
              MissionItem(0, REL, M.MAV_CMD_NAV_WAYPOINT, x=target[0], y=target[1], z=10.0),
              MissionItem(0, REL, M.MAV_CMD_NAV_WAYPOINT, x=HOME[0], y=HOME[1], z=10.0),
              MissionItem(0, REL, M.MAV_CMD_NAV_LAND, x=HOME[0], y=HOME[1])]
    return [replace(item, seq=k) for k, item in enumerate(items)]


def test_ardupilot_restarts_the_current_waypoint_when_it_moved():
    # Measured: the upload alone turned the vehicle towards B; MISSION_CURRENT stayed 2; ArduCopter
    # sends STATUSTEXT CRITICAL "Auto mission changed, restarted command" (mode_auto.cpp).
    decision = mission_replaced(ARDUPILOT, measured_mission(A), measured_mission(B), seq=2, submode="wp")
    assert decision.restart and decision.seq == 2
    assert decision.statustext == (M.MAV_SEVERITY_CRITICAL, "Auto mission changed, restarted command")
    assert not decision.decelerate_first
    assert decision.from_stopping_point  # AC_WPNav re-initialises the interrupted leg there
    px4 = mission_replaced(PX4, measured_mission(A, first=0), measured_mission(B, first=0), seq=1, submode="wp")
    assert not px4.from_stopping_point


def test_ardupilot_stopping_distance_is_its_sqrt_controller_inverse():
    # AP_Math/control.cpp inv_sqrt_controller(v, p=1, accel=2.5 m/s^2): linear v / p below 2.5 m/s,
    # then accel / 2 + v^2 / (2 accel); at the measurement's 6.1 m/s 8.7 m (it flew on ~7-11 m)
    assert stopping_distance_m(2.0, 2.5) == pytest.approx(2.0)
    assert stopping_distance_m(6.1, 2.5) == pytest.approx(1.25 + 6.1 ** 2 / 5.0)
    assert 7.0 <= stopping_distance_m(6.1, 2.5) <= 11.0
    assert stopping_distance_m(0.0, 2.5) == 0.0


@pytest.mark.parametrize("submode", ["takeoff", "land", "loiter", "rtl"])
def test_ardupilot_keeps_flying_the_stale_item_outside_wp_submode(submode):
    decision = mission_replaced(ARDUPILOT, measured_mission(A), measured_mission(B), seq=2, submode=submode)
    assert not decision.restart and decision.statustext is None


def test_ardupilot_ignores_a_change_beyond_the_next_three_nav_commands():
    old = measured_mission(A) + [MissionItem(5, REL, M.MAV_CMD_NAV_WAYPOINT, x=A[0], y=A[1], z=10.0)]
    new = old[:5] + [replace(old[5], x=B[0], y=B[1])]
    # From seq 2 the next three nav items are 2, 3 and 4: item 5 lies beyond them.
    assert not mission_replaced(ARDUPILOT, old, new, seq=2, submode="wp").restart
    # From seq 3 it is among them.
    assert mission_replaced(ARDUPILOT, old, new, seq=3, submode="wp").restart


def test_a_new_list_that_ends_before_the_item_being_flown():
    # ArduPilot cannot restart an index past the end (AP_Mission.cpp:645) and flies on the loaded
    # command, saying so in WP submode (mode_auto.cpp:108); PX4's rule here still ends the mission.
    shorter = measured_mission(B)[:3]
    ap = mission_replaced(ARDUPILOT, measured_mission(A), shorter, seq=3, submode="wp")
    assert not ap.restart and not ap.ends
    assert ap.statustext == (M.MAV_SEVERITY_CRITICAL, "Auto mission changed but failed to restart command")
    assert mission_replaced(ARDUPILOT, measured_mission(A), shorter, seq=3, submode="land").statustext is None
    assert mission_replaced(PX4, measured_mission(A, first=0), shorter[1:], seq=2, submode="wp").ends


def test_ardupilot_an_identical_upload_changes_nothing():
    assert not mission_replaced(ARDUPILOT, measured_mission(A), measured_mission(A), seq=2, submode="wp").restart


def test_px4_switches_to_the_new_item_after_slowing_down():
    # Measured on PX4 1.15.4 SIH: the setpoint moved to B within 1 s, MISSION_CURRENT stayed 1,
    # no STATUSTEXT; the vehicle decelerated (4.0 -> 0.4 m/s) before heading for B.
    old, new = measured_mission(A, first=0), measured_mission(B, first=0)
    decision = mission_replaced(PX4, old, new, seq=1, submode="wp")
    assert decision.restart and decision.seq == 1
    assert decision.statustext is None and decision.decelerate_first


def test_px4_reacts_to_any_change_and_to_none_when_identical():
    old = measured_mission(A, first=0)
    later = old[:3] + [replace(old[3], param1=1.0)]  # the land item, three items ahead of seq 0
    assert mission_replaced(PX4, old, later, seq=0, submode="takeoff").restart
    assert not mission_replaced(PX4, old, list(old), seq=1, submode="wp").restart


def test_a_shorter_mission_than_the_current_seq_is_not_restarted():
    decision = mission_replaced(ARDUPILOT, measured_mission(A), measured_mission(B)[:2], seq=2, submode="wp")
    assert not decision.restart and decision.seq == 2


def test_nav_commands_follow_ardupilots_rule():
    assert is_nav_command(M.MAV_CMD_NAV_WAYPOINT) and is_nav_command(M.MAV_CMD_NAV_LAND)
    assert not is_nav_command(M.MAV_CMD_DO_CHANGE_SPEED) and not is_nav_command(M.MAV_CMD_DO_JUMP)
    items = measured_mission(A)[:2] + [MissionItem(2, M.MAV_FRAME_MISSION, M.MAV_CMD_DO_CHANGE_SPEED, param2=3.0)]
    assert [c[2] for c in upcoming_nav(items, 0, 3)] == [M.MAV_CMD_NAV_WAYPOINT, M.MAV_CMD_NAV_TAKEOFF]


def test_every_rule_is_registered_by_personality_name():
    assert RULES == {"ardupilot": ARDUPILOT, "px4": PX4}


def test_ardupilot_submodes_of_the_commands_it_restarts_or_not():
    assert ardupilot_submode(M.MAV_CMD_NAV_WAYPOINT) == "wp"
    assert ardupilot_submode(M.MAV_CMD_NAV_LOITER_UNLIM) == "wp"  # do_loiter_unlimited calls wp_start
    assert ardupilot_submode(M.MAV_CMD_NAV_TAKEOFF) == "takeoff"
    assert ardupilot_submode(M.MAV_CMD_NAV_LAND) == "wp"  # flying to the landing point
    assert ardupilot_submode(M.MAV_CMD_NAV_LAND, descending=True) == "land"
    assert ardupilot_submode(M.MAV_CMD_NAV_RETURN_TO_LAUNCH) == "rtl"


def test_set_current_to_the_seq_being_flown_restarts_it_on_ardupilot_only():
    # AP_Mission::set_current_cmd restarts the command while running; PX4's navigator sees no
    # change when current_seq is the same (mission_base.cpp checkMissionDataChanged).
    assert set_current_restarts(ARDUPILOT, 2, 2) and not set_current_restarts(PX4, 1, 1)
    assert set_current_restarts(ARDUPILOT, 2, 3) and set_current_restarts(PX4, 1, 2)
