"""Plan -> mission items: layout per autopilot, endings, scale, refusal, degE7 merging."""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from habc_mission.errors import InputError, NoPathError
from habc_mission.frames import e7_to_local, local_to_e7
from habc_mission.geometry import path_is_clear
from habc_mission.link.items import MISSION, MissionItem
from habc_mission.mission.corner_cut import HOLD_S, predicted_clearance_m
from habc_mission.mission.items import (FRAME_POSITION, PX4_MIN_ACCEPTANCE_RADIUS_M, WIRE_TOLERANCE_M, Mission,
                                        acceptance_radius_m, for_autopilot, home_item,
                                        mission_path_m, plan_to_mission, renumber)

from .cases import PATH, make_plan, square_scenario


def test_ardupilot_items_for_a_known_plan():
    scenario = square_scenario(speed=1.5)
    # for_time=False: the layout of the items, the waypoints where the plan put them (no time polish)
    m = plan_to_mission(make_plan(PATH), scenario, autopilot="ardupilot", for_time=False)
    c = mavlink2
    assert [it.command for it in m.items] == [c.MAV_CMD_NAV_WAYPOINT, c.MAV_CMD_DO_CHANGE_SPEED, c.MAV_CMD_NAV_TAKEOFF,
                                              c.MAV_CMD_NAV_WAYPOINT, c.MAV_CMD_NAV_WAYPOINT, c.MAV_CMD_NAV_LAND]
    assert [it.seq for it in m.items] == list(range(6))
    assert [it.current for it in m.items] == [1, 0, 0, 0, 0, 0]
    # DO_CHANGE_SPEED has no position: MAV_FRAME_MISSION (PX4 refuses it in a global frame).
    assert [it.frame for it in m.items] == [c.MAV_FRAME_GLOBAL_INT, c.MAV_FRAME_MISSION] + \
        [c.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT] * 4
    assert all(it.mission_type == MISSION and it.autocontinue == 1 for it in m.items)
    home, speed, takeoff, wp1, wp2, land = m.items
    start = local_to_e7(*PATH[0], scenario.origin)
    assert (home.x, home.y) == start and home.z == pytest.approx(scenario.origin.alt_m)
    assert speed.param1 == 1 and speed.param2 == pytest.approx(1.5) and speed.param3 == -1
    assert (takeoff.x, takeoff.y) == start and takeoff.z == pytest.approx(3.0)
    for item, point in ((wp1, PATH[1]), (wp2, PATH[2])):
        assert (item.x, item.y) == local_to_e7(*point, scenario.origin)
        assert item.z == pytest.approx(3.0) and item.param2 == pytest.approx(0.2) and item.param1 == 0
    assert (land.x, land.y) == local_to_e7(*PATH[2], scenario.origin)
    assert m.waypoint_seqs == (3, 4) and m.holds == ()
    assert m.home[0] == pytest.approx(home.x / 1e7, abs=1e-7)


def test_px4_items_start_at_seq_0_without_home():
    scenario = square_scenario()
    ap = plan_to_mission(make_plan(PATH), scenario, autopilot="ardupilot")
    px4 = plan_to_mission(make_plan(PATH), scenario, autopilot="px4")
    assert [it.command for it in px4.items] == [it.command for it in ap.items[1:]]
    assert [it.seq for it in px4.items] == list(range(len(ap.items) - 1))
    assert sum(it.current for it in px4.items) == 1 and px4.items[0].current == 1
    assert px4.items[0].command == mavlink2.MAV_CMD_DO_CHANGE_SPEED
    assert px4.items[0].frame == mavlink2.MAV_FRAME_MISSION  # PX4 refuses DO_ commands in a global frame
    assert all(it.frame == mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT for it in px4.items[1:])
    # the layouts convert into each other; PX4's waypoints have its own acceptance radius (param2)
    waypoint = mavlink2.MAV_CMD_NAV_WAYPOINT
    assert {it.param2 for it in px4.items if it.command == waypoint} == {PX4_MIN_ACCEPTANCE_RADIUS_M}
    assert {it.param2 for it in ap.items[1:] if it.command == waypoint} == {0.2}

    def radius(items, r):
        return [replace(it, param2=r) if it.command == waypoint and it.seq > 0 else it for it in items]
    assert radius(for_autopilot(px4, "ardupilot").items, 0.2) == ap.items
    assert for_autopilot(ap, "px4").items == radius(px4.items, 0.2)
    assert for_autopilot(ap, "px4").waypoint_seqs == px4.waypoint_seqs


def test_px4s_acceptance_radius_is_the_maps_or_at_least_half_a_metre():
    # 0.2 m made PX4 1.15.4 SIH crawl near each waypoint (docs/px4-sih.md); ArduCopter ignores param2
    wide = replace(square_scenario(), flight=replace(square_scenario().flight, acceptance_radius_m=0.8))
    assert acceptance_radius_m("px4", square_scenario().flight) == PX4_MIN_ACCEPTANCE_RADIUS_M == 0.5
    assert acceptance_radius_m("px4", wide.flight) == 0.8
    assert acceptance_radius_m("ardupilot", square_scenario().flight) == 0.2


@pytest.mark.parametrize("end, command, z", [("rtl", mavlink2.MAV_CMD_NAV_RETURN_TO_LAUNCH, 0.0),
                                             ("loiter", mavlink2.MAV_CMD_NAV_LOITER_UNLIM, 3.0),
                                             ("land", mavlink2.MAV_CMD_NAV_LAND, 0.0)])
def test_mission_endings(end, command, z):
    m = plan_to_mission(make_plan(PATH), square_scenario(), end=end)
    assert m.items[-1].command == command and m.items[-1].z == pytest.approx(z)
    assert m.items[-2].command == mavlink2.MAV_CMD_NAV_WAYPOINT  # the goal (rtl: the start, flown back to)


def test_rtl_flies_the_planned_path_back_before_returning_to_launch(paper, paper_plan):
    m = plan_to_mission(paper_plan, paper, end="rtl")
    out = [(m.items[s].x, m.items[s].y) for s in m.waypoint_seqs]
    back = [(m.items[s].x, m.items[s].y) for s in m.return_seqs]
    start = (m.items[2].x, m.items[2].y)  # NAV_TAKEOFF at the start
    assert back == (out[:-1][::-1] + [start])  # every planned point in reverse, down to the start
    assert m.return_seqs[0] == m.waypoint_seqs[-1] + 1 and m.return_seqs[-1] == len(m.items) - 2
    assert m.items[-1].command == mavlink2.MAV_CMD_NAV_RETURN_TO_LAUNCH
    assert m.items[m.waypoint_seqs[-1]].param1 == HOLD_S  # stops at the goal before turning back
    # The way back gets the same corner treatment as the way out (the model is symmetric).
    assert {c.index for c in m.return_corners if c.mitigate} == set(m.holds)
    out_indices = (0,) + m.waypoint_indices  # the plan waypoint of each point of the way out
    for c in m.return_corners:
        held = m.items[m.return_seqs[len(m.return_seqs) - 1 - out_indices.index(c.index)]].param1 == HOLD_S
        assert held == c.mitigate
    # The predicted track out and back (RTL then starts at home: straight up and down) keeps clear.
    required = paper.margin_m - WIRE_TOLERANCE_M
    back_seqs = (m.waypoint_seqs[-1],) + m.return_seqs  # goal first, start last
    back_xy = np.column_stack(e7_to_local([m.items[q].x for q in back_seqs], [m.items[q].y for q in back_seqs],
                                            paper.origin))
    stops = [j for j, q in enumerate(back_seqs) if 0 < j < len(back_seqs) - 1 and m.items[q].param1 == HOLD_S]
    assert predicted_clearance_m(paper, back_xy, speed_m_s=paper.flight.speed_m_s, stops=stops) >= required
    assert m.predicted_clearance_m >= required
    # The straight RTL leg the old mission flew from the goal crosses obstacles on case1.
    assert not path_is_clear(paper, [paper_plan.waypoints[-1], paper_plan.waypoints[0]], paper.margin_m / 2)
    assert for_autopilot(m, "px4").return_seqs == tuple(s - 1 for s in m.return_seqs)


def test_scale_multiplies_positions_and_acceptance_radius_not_altitude_or_speed():
    scenario = square_scenario()
    m1 = plan_to_mission(make_plan(PATH), scenario, for_time=False)
    m10 = plan_to_mission(make_plan(PATH), scenario, scale=10, for_time=False)
    for a, b, point in zip(m1.items[3:5], m10.items[3:5], PATH[1:]):
        x1, y1 = e7_to_local(a.x, a.y, scenario.origin)
        x10, y10 = e7_to_local(b.x, b.y, scenario.origin)
        assert (float(x1), float(y1)) == pytest.approx(point, abs=0.01)
        assert (float(x10), float(y10)) == pytest.approx((10 * point[0], 10 * point[1]), abs=0.01)
        assert b.param2 == pytest.approx(10 * a.param2) and b.z == a.z
    assert m10.items[1].param2 == m1.items[1].param2
    assert m10.scale == 10.0
    with pytest.raises(InputError, match="scale"):
        plan_to_mission(make_plan(PATH), scenario, scale=0)


def test_infeasible_plans_are_refused():
    scenario = square_scenario()
    with pytest.raises(NoPathError, match="not feasible"):
        plan_to_mission(make_plan(PATH, feasible=False), scenario)
    through = make_plan([(-1.0, 1.0), (3.0, 1.0)])  # straight through the block, flagged feasible
    with pytest.raises(NoPathError, match="block"):
        plan_to_mission(through, scenario)
    grazing = make_plan([(-1.0, -0.1), (3.0, -0.1)])  # 0.1 m from the block, margin 0.2
    with pytest.raises(NoPathError):
        plan_to_mission(grazing, scenario)


def test_bad_options_are_input_errors():
    with pytest.raises(InputError, match="autopilot"):
        plan_to_mission(make_plan(PATH), square_scenario(), autopilot="inav")
    with pytest.raises(InputError, match="end"):
        plan_to_mission(make_plan(PATH), square_scenario(), end="crash")


def test_waypoints_on_the_same_degE7_position_fly_as_one():
    scenario = square_scenario()
    path = [(-1.0, -1.0), (5.0, -1.0), (5.0005, -1.0002), (5.0, 5.0)]
    m = plan_to_mission(make_plan(path), scenario)
    assert len(m.waypoint_seqs) == 2 and m.waypoint_indices == (1, 3)
    positions = [(it.x, it.y) for it in m.items if it.command == mavlink2.MAV_CMD_NAV_WAYPOINT][1:]
    assert len(set(positions)) == len(positions)


def test_for_autopilot_moves_do_jump_targets_with_their_items():
    home = home_item(-35.0, 149.0, 584.0)
    waypoint = MissionItem(seq=0, frame=FRAME_POSITION, command=mavlink2.MAV_CMD_NAV_WAYPOINT, x=-350000100,
                           y=1490000100, z=5.0)
    jump = MissionItem(seq=0, frame=mavlink2.MAV_FRAME_MISSION, command=mavlink2.MAV_CMD_DO_JUMP, param1=1.0,
                       param2=3.0)
    ap = Mission(items=renumber([home, waypoint, jump]), autopilot="ardupilot", home=(-35.0, 149.0, 584.0))
    px4 = for_autopilot(ap, "px4")
    assert px4.items[1].param1 == 0.0 and px4.items[int(px4.items[1].param1)].command == waypoint.command
    assert for_autopilot(px4, "ardupilot").items == ap.items


@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_the_path_told_starts_where_the_takeoff_item_is_on_the_wire(autopilot):
    # an in-flight escape flies its NAV_TAKEOFF as the first waypoint (inflight.InFlight.mission_items):
    # the path told must start there, not at the unrounded start up to half a degE7 (5.5 mm) off
    # (test_inflight's pop-up on PX4 under load: 4.6 mm, past its 1 mm check)
    scenario = square_scenario()
    off = [(PATH[0][0] + 0.0043, PATH[0][1] - 0.0037), *PATH[1:]]  # a start between degE7 steps
    m = plan_to_mission(make_plan(off), scenario, autopilot=autopilot, for_time=False)
    (takeoff,) = [it for it in m.items if it.command == mavlink2.MAV_CMD_NAV_TAKEOFF]
    told = mission_path_m(m, scenario)
    assert np.allclose(told[0], e7_to_local(takeoff.x, takeoff.y, scenario.origin), atol=1e-6)
