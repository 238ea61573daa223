"""Plan -> mission items: geodesy round trips, item layout per autopilot, scale, refusal, corner-cut
mitigation and geofence items."""
from __future__ import annotations

import math

import numpy as np
import pytest
import shapely
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from habc_mission import mission as M
from habc_mission.errors import InputError, NoPathError
from habc_mission.geometry import path_is_clear
from habc_mission.link.items import FENCE, MISSION
from habc_mission.planning.exact import shortest_path
from habc_mission.planning.plan import Plan
from habc_mission.scenario import Origin, bundled_scenarios, load_scenario, scenario_from_dict

CMAC = Origin(-35.363261, 149.165230, 584.0)


def square_scenario(*, speed=1.0, margin=0.2, acceptance=0.2):
    """One 2 m square obstacle at x, y in [0, 2]; bounds -5..10."""
    return scenario_from_dict({
        "name": "square", "origin": {"lat": CMAC.lat_deg, "lon": CMAC.lon_deg, "alt": CMAC.alt_m},
        "bounds": {"min": [-5.0, -5.0], "max": [10.0, 10.0]},
        "flight": {"altitude": 3.0, "speed": speed, "margin": margin, "acceptance_radius": acceptance},
        "obstacles": [{"name": "block", "polygon": [[0, 0], [2, 0], [2, 2], [0, 2]]}],
        "cases": [{"id": "a", "start": [-1.0, -1.0], "goal": [5.0, 5.0]}],
    })


def make_plan(waypoints, *, scenario="square", case="a", margin=0.2, feasible=True) -> Plan:
    p = np.asarray(waypoints, float)
    length = float(np.sum(np.hypot(*np.diff(p, axis=0).T)))
    return Plan(scenario=scenario, case=case, algorithm="test", seed=0,
                waypoints=tuple(map(tuple, p)), length_m=length, min_clearance_m=margin,
                feasible=feasible, runtime_s=0.0, convergence=(), margin_m=margin, shortcut=False,
                unshortened_length_m=length)


@pytest.fixture(scope="module")
def paper():
    return load_scenario(bundled_scenarios()["paper"])


@pytest.fixture(scope="module")
def paper_plan(paper):
    case = paper.case("case1")
    return make_plan(shortest_path(paper, case, paper.margin_m), scenario="paper", case="case1",
                     margin=paper.margin_m)


# --------------------------------------------------------------------------- geodesy

@pytest.mark.parametrize("origin", [CMAC, Origin(47.397742, 8.545594, 488.0), Origin(69.65, 18.95, 10.0)])
@pytest.mark.parametrize("extent_m", [14.0, 1400.0])
def test_degE7_round_trip_within_1_cm_across_the_map(origin, extent_m):
    x, y = np.meshgrid(np.linspace(-extent_m, extent_m, 41), np.linspace(-extent_m, extent_m, 37))
    lat_e7, lon_e7 = M.deg_to_e7(M.local_to_geodetic(x, y, origin)[0]), M.deg_to_e7(M.local_to_geodetic(x, y, origin)[1])
    assert lat_e7.dtype == np.int64 and lat_e7.shape == x.shape
    back_x, back_y = M.e7_to_local(lat_e7, lon_e7, origin)
    error = np.hypot(back_x - x, back_y - y)
    assert error.max() < 0.01
    assert back_x == pytest.approx(x, abs=0.01) and back_y == pytest.approx(y, abs=0.01)


def test_float_geodesy_round_trip_is_exact_to_the_micrometre():
    x, y = np.array([0.0, 3.5, -2.25, 11.0]), np.array([0.0, -6.0, 7.5, 8.0])
    _, _, h = M.local_to_geodetic(x, y, CMAC, alt_m=2.0)
    assert h == pytest.approx(CMAC.alt_m + 2.0, abs=1e-3)
    lat, lon, _ = M.local_to_geodetic(x, y, CMAC)
    bx, by = M.geodetic_to_local(lat, lon, CMAC)
    assert bx == pytest.approx(x, abs=1e-6) and by == pytest.approx(y, abs=1e-6)


def test_origin_maps_to_itself_and_north_is_north():
    lat, lon, _ = M.local_to_geodetic(0.0, 0.0, CMAC)
    assert float(lat) == pytest.approx(CMAC.lat_deg, abs=1e-12)
    assert float(lon) == pytest.approx(CMAC.lon_deg, abs=1e-12)
    lat_n, lon_n, _ = M.local_to_geodetic(0.0, 100.0, CMAC)
    assert float(lat_n) > CMAC.lat_deg and float(lon_n) == pytest.approx(CMAC.lon_deg, abs=1e-9)
    lat_e, lon_e, _ = M.local_to_geodetic(100.0, 0.0, CMAC)
    assert float(lon_e) > CMAC.lon_deg


# --------------------------------------------------------------------------- items

PATH = [(-1.0, -1.0), (5.0, -1.0), (5.0, 5.0)]  # far enough from the block: no holds


def test_ardupilot_items_for_a_known_plan():
    scenario = square_scenario(speed=1.5)
    m = M.plan_to_mission(make_plan(PATH), scenario, autopilot="ardupilot")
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
    start = M.local_to_e7(*PATH[0], scenario.origin)
    assert (home.x, home.y) == start and home.z == pytest.approx(scenario.origin.alt_m)
    assert speed.param1 == 1 and speed.param2 == pytest.approx(1.5) and speed.param3 == -1
    assert (takeoff.x, takeoff.y) == start and takeoff.z == pytest.approx(3.0)
    for item, point in ((wp1, PATH[1]), (wp2, PATH[2])):
        assert (item.x, item.y) == M.local_to_e7(*point, scenario.origin)
        assert item.z == pytest.approx(3.0) and item.param2 == pytest.approx(0.2) and item.param1 == 0
    assert (land.x, land.y) == M.local_to_e7(*PATH[2], scenario.origin)
    assert m.waypoint_seqs == (3, 4) and m.holds == ()
    assert m.home[0] == pytest.approx(home.x / 1e7, abs=1e-7)


def test_px4_items_start_at_seq_0_without_home():
    scenario = square_scenario()
    ap = M.plan_to_mission(make_plan(PATH), scenario, autopilot="ardupilot")
    px4 = M.plan_to_mission(make_plan(PATH), scenario, autopilot="px4")
    assert [it.command for it in px4.items] == [it.command for it in ap.items[1:]]
    assert [it.seq for it in px4.items] == list(range(len(ap.items) - 1))
    assert sum(it.current for it in px4.items) == 1 and px4.items[0].current == 1
    assert px4.items[0].command == mavlink2.MAV_CMD_DO_CHANGE_SPEED
    assert px4.items[0].frame == mavlink2.MAV_FRAME_MISSION  # PX4 refuses DO_ commands in a global frame
    assert all(it.frame == mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT for it in px4.items[1:])
    assert M.for_autopilot(px4, "ardupilot").items == ap.items
    assert M.for_autopilot(ap, "px4").items == px4.items
    assert M.for_autopilot(ap, "px4").waypoint_seqs == px4.waypoint_seqs


@pytest.mark.parametrize("end, command, z", [("rtl", mavlink2.MAV_CMD_NAV_RETURN_TO_LAUNCH, 0.0),
                                             ("loiter", mavlink2.MAV_CMD_NAV_LOITER_UNLIM, 3.0),
                                             ("land", mavlink2.MAV_CMD_NAV_LAND, 0.0)])
def test_mission_endings(end, command, z):
    m = M.plan_to_mission(make_plan(PATH), square_scenario(), end=end)
    assert m.items[-1].command == command and m.items[-1].z == pytest.approx(z)
    assert m.items[-2].command == mavlink2.MAV_CMD_NAV_WAYPOINT  # the goal (rtl: the start, flown back to)


def test_rtl_flies_the_planned_path_back_before_returning_to_launch(paper, paper_plan):
    m = M.plan_to_mission(paper_plan, paper, end="rtl")
    out = [(m.items[s].x, m.items[s].y) for s in m.waypoint_seqs]
    back = [(m.items[s].x, m.items[s].y) for s in m.return_seqs]
    start = (m.items[2].x, m.items[2].y)  # NAV_TAKEOFF at the start
    assert back == (out[:-1][::-1] + [start])  # every planned point in reverse, down to the start
    assert m.return_seqs[0] == m.waypoint_seqs[-1] + 1 and m.return_seqs[-1] == len(m.items) - 2
    assert m.items[-1].command == mavlink2.MAV_CMD_NAV_RETURN_TO_LAUNCH
    assert m.items[m.waypoint_seqs[-1]].param1 == M.HOLD_S  # stops at the goal before turning back
    # The way back gets the same corner treatment as the way out (the model is symmetric).
    assert {c.index for c in m.return_corners if c.mitigate} == set(m.holds)
    for c in m.return_corners:
        held = m.items[m.return_seqs[len(m.return_seqs) - 1 - c.index]].param1 == M.HOLD_S
        assert held == c.mitigate
    # The predicted track out and back (RTL then starts at home: straight up and down) keeps clear.
    required = M.CORNER_KEEP_FRACTION * paper.margin_m
    back_seqs = (m.waypoint_seqs[-1],) + m.return_seqs  # goal first, start last
    back_xy = np.column_stack(M.e7_to_local([m.items[q].x for q in back_seqs], [m.items[q].y for q in back_seqs],
                                            paper.origin))
    stops = [j for j, q in enumerate(back_seqs) if 0 < j < len(back_seqs) - 1 and m.items[q].param1 == M.HOLD_S]
    assert M.predicted_clearance_m(paper, back_xy, speed_m_s=paper.flight.speed_m_s, stops=stops) >= required
    assert m.predicted_clearance_m >= required
    # The straight RTL leg the old mission flew from the goal crosses obstacles on case1.
    assert not path_is_clear(paper, [paper_plan.waypoints[-1], paper_plan.waypoints[0]], paper.margin_m / 2)
    assert M.for_autopilot(m, "px4").return_seqs == tuple(s - 1 for s in m.return_seqs)


def test_scale_multiplies_positions_and_acceptance_radius_not_altitude_or_speed():
    scenario = square_scenario()
    m1 = M.plan_to_mission(make_plan(PATH), scenario)
    m10 = M.plan_to_mission(make_plan(PATH), scenario, scale=10)
    for a, b, point in zip(m1.items[3:5], m10.items[3:5], PATH[1:]):
        x1, y1 = M.e7_to_local(a.x, a.y, scenario.origin)
        x10, y10 = M.e7_to_local(b.x, b.y, scenario.origin)
        assert (float(x1), float(y1)) == pytest.approx(point, abs=0.01)
        assert (float(x10), float(y10)) == pytest.approx((10 * point[0], 10 * point[1]), abs=0.01)
        assert b.param2 == pytest.approx(10 * a.param2) and b.z == a.z
    assert m10.items[1].param2 == m1.items[1].param2
    assert m10.scale == 10.0
    with pytest.raises(InputError, match="scale"):
        M.plan_to_mission(make_plan(PATH), scenario, scale=0)


def test_scale_scenario_scales_every_shape(paper):
    big = M.scale_scenario(paper, 3.0)
    for small, large in zip(paper.obstacles, big.obstacles):
        assert large.geometry.area == pytest.approx(9 * small.geometry.area)
    assert big.margin_m == pytest.approx(3 * paper.margin_m)
    assert big.case("case1").start == pytest.approx(tuple(3 * v for v in paper.case("case1").start))


def test_infeasible_plans_are_refused():
    scenario = square_scenario()
    with pytest.raises(NoPathError, match="not feasible"):
        M.plan_to_mission(make_plan(PATH, feasible=False), scenario)
    through = make_plan([(-1.0, 1.0), (3.0, 1.0)])  # straight through the block, flagged feasible
    with pytest.raises(NoPathError, match="block"):
        M.plan_to_mission(through, scenario)
    grazing = make_plan([(-1.0, -0.1), (3.0, -0.1)])  # 0.1 m from the block, margin 0.2
    with pytest.raises(NoPathError):
        M.plan_to_mission(grazing, scenario)


def test_bad_options_are_input_errors():
    with pytest.raises(InputError, match="autopilot"):
        M.plan_to_mission(make_plan(PATH), square_scenario(), autopilot="inav")
    with pytest.raises(InputError, match="end"):
        M.plan_to_mission(make_plan(PATH), square_scenario(), end="crash")


# --------------------------------------------------------------------------- corner cutting

def test_cut_model_reproduces_the_ardupilot_figures():
    for speed, measured in ((1.0, 0.17), (3.0, 1.05), (8.0, 1.57)):
        assert float(M.corner_cut_m(speed, math.pi / 2)) == pytest.approx(measured, rel=0.02)
    speeds = np.linspace(0.1, 10, 50)
    assert np.all(np.diff(M.corner_cut_m(speeds, math.pi / 2)) > 0)  # grows with speed
    angles = np.linspace(0.0, math.pi, 50)
    assert np.all(np.diff(M.corner_cut_m(2.0, angles)) > 0)  # and with the turn
    assert float(M.corner_cut_m(2.0, 0.0)) == 0.0


def test_smoothing_model_matches_the_corner_formula_at_an_isolated_corner():
    for theta in (math.radians(30), math.pi / 2, math.radians(150)):
        corner = np.array([10.0, 0.0])
        after = corner + 10 * np.array([math.cos(theta), math.sin(theta)])
        _, track = M.predicted_track([(0.0, 0.0), corner, after], 1.0, safety_factor=1.0)
        cut = np.min(np.hypot(*(track - corner).T))
        assert cut == pytest.approx(float(M.corner_cut_m(1.0, theta)), rel=0.03)
        # the cut lies on the inside of the turn
        inside = np.array([math.cos(theta) - 1, math.sin(theta)])
        nearest = track[np.argmin(np.hypot(*(track - corner).T))]
        assert (nearest - corner) @ inside > 0


def sharp_bend(turn_towards_block: bool):
    """East along y = -0.21 (0.21 m south of the block) to the corner (2.21, -0.21), then north
    past the block's east side (towards it) or south (away)."""
    after = (2.21, 4.0) if turn_towards_block else (2.21, -4.0)
    return [(-2.0, -0.21), (2.21, -0.21), after]


def test_mitigation_triggers_at_a_sharp_bend_next_to_an_obstacle():
    scenario = square_scenario()
    checks = M.check_corners(scenario, sharp_bend(True), speed_m_s=1.0, required_clearance_m=0.15)
    assert len(checks) == 1
    (check,) = checks
    assert check.mitigate and check.index == 1 and check.obstacle == "block"
    assert check.turn_deg == pytest.approx(90.0) and check.clearance_m < 0.15
    assert "hold" in check.reason and "block" in check.reason
    m = M.plan_to_mission(make_plan(sharp_bend(True)), scenario)
    assert m.holds == (1,)
    assert m.items[m.waypoint_seqs[0]].param1 == M.HOLD_S
    assert m.items[m.waypoint_seqs[1]].param1 == 0.0
    assert m.predicted_clearance_m >= 0.15


def test_no_mitigation_on_a_straight_line_or_a_bend_away_from_the_obstacle():
    scenario = square_scenario()
    straight = [(-2.0, -0.21), (1.0, -0.21), (4.0, -0.21)]
    (check,) = M.check_corners(scenario, straight, speed_m_s=1.0, required_clearance_m=0.15)
    assert not check.mitigate and check.cut_m == pytest.approx(0.0, abs=1e-9)
    (away,) = M.check_corners(scenario, sharp_bend(False), speed_m_s=1.0, required_clearance_m=0.15)
    assert not away.mitigate and away.cut_m > 0.1 and away.clearance_m >= 0.21 - 1e-9
    assert M.plan_to_mission(make_plan(straight), scenario).holds == ()


def test_mitigation_depends_on_speed_and_scale():
    slow = square_scenario(speed=0.3)
    assert not M.check_corners(slow, sharp_bend(True), speed_m_s=0.3, required_clearance_m=0.15)[0].mitigate
    bend = make_plan(sharp_bend(True))
    assert M.plan_to_mission(bend, square_scenario(), scale=10).holds == ()  # 2 m margin swallows the cut


def test_paper_missions_keep_the_predicted_track_clear(paper, paper_plan):
    m = M.plan_to_mission(paper_plan, paper)
    required = M.CORNER_KEEP_FRACTION * paper.margin_m
    raw = M.predicted_clearance_m(paper, paper_plan.waypoints, speed_m_s=paper.flight.speed_m_s)
    assert raw < required  # the cut at case 1's bends would eat into the margin ...
    assert m.holds and m.predicted_clearance_m >= required  # ... and the holds stop it
    assert len(m.holds) <= 3


# --------------------------------------------------------------------------- geofence

def test_fence_items_contain_the_inflated_obstacles(paper, paper_plan):
    m = M.plan_to_mission(paper_plan, paper, fence=True)
    items = m.fence_items
    assert [it.seq for it in items] == list(range(len(items)))
    assert all(it.mission_type == FENCE and it.frame == mavlink2.MAV_FRAME_GLOBAL for it in items)
    shapes = M.fence_items_to_shapes(items, paper.origin)
    inclusions = [s for s in shapes if s.inclusion]
    assert len(inclusions) == 1 and inclusions[0].geometry.area == pytest.approx(paper.bounds.area, rel=1e-4)
    exclusions = [s for s in shapes if not s.inclusion]
    assert len(exclusions) == len(paper.obstacles)
    fence_margin = M.FLIGHT_MARGIN_FRACTION * paper.margin_m
    path = shapely.LineString(paper_plan.waypoints)
    for obstacle, shape in zip(paper.obstacles, exclusions):
        inflated = obstacle.inflated(fence_margin)
        if obstacle.kind == "circle":
            assert shape.kind == "circle" and shape.radius_m >= obstacle.radius_m + fence_margin
        else:
            assert shape.kind == "polygon" and len(shape.geometry.exterior.coords) - 1 <= M.FENCE_MAX_VERTICES
        assert shape.geometry.buffer(0.008).contains(inflated)  # superset, to the degE7 rounding
        assert obstacle.inflated(paper.margin_m).contains(shape.geometry)  # but inside the planning margin
        assert not shape.geometry.intersects(path)  # the planned path never breaches it
    polygon_items = [it for it in items if it.command == mavlink2.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION]
    first = polygon_items[0]
    assert first.param1 == len([it for it in polygon_items[:int(first.param1)]])


def test_fence_polygon_is_a_small_superset_for_every_kind(paper):
    for obstacle in paper.obstacles:
        polygon = M.fence_polygon(obstacle, 0.1)
        assert len(polygon.exterior.coords) - 1 <= M.FENCE_MAX_VERTICES
        assert polygon.contains(obstacle.inflated(0.1).buffer(-1e-7))
        assert polygon.area < obstacle.inflated(0.1).area * 1.1


def test_incomplete_fence_polygon_is_an_input_error(paper, paper_plan):
    items = M.plan_to_mission(paper_plan, paper, fence=True).fence_items
    with pytest.raises(InputError, match="incomplete"):
        M.fence_items_to_shapes(items[:2], paper.origin)


def test_waypoints_on_the_same_degE7_position_fly_as_one():
    scenario = square_scenario()
    path = [(-1.0, -1.0), (5.0, -1.0), (5.0005, -1.0002), (5.0, 5.0)]
    m = M.plan_to_mission(make_plan(path), scenario)
    assert len(m.waypoint_seqs) == 2 and m.waypoint_indices == (1, 3)
    positions = [(it.x, it.y) for it in m.items if it.command == mavlink2.MAV_CMD_NAV_WAYPOINT][1:]
    assert len(set(positions)) == len(positions)


def test_hold_indices_refer_to_the_plan_waypoints():
    bend = [(-2.0, -0.21), (-1.0, -0.21), (-1.0002, -0.2101), (2.21, -0.21), (2.21, 4.0)]
    m = M.plan_to_mission(make_plan(bend), square_scenario())
    assert m.holds == (3,)
    assert m.items[m.waypoint_seqs[m.waypoint_indices.index(3)]].param1 == M.HOLD_S


def test_zero_margin_still_holds_where_the_cut_would_enter_the_obstacle():
    scenario = square_scenario(margin=0.0)
    bend = [(-2.0, -0.05), (2.05, -0.05), (2.05, 4.0)]  # 5 cm off the block: the cut goes inside
    (check,) = M.check_corners(scenario, bend, speed_m_s=1.0, required_clearance_m=0.0)
    assert check.mitigate and check.clearance_m < 0
    assert M.plan_to_mission(make_plan(bend, margin=0.0), scenario).holds == (1,)


def test_the_emulators_fence_accepts_our_items_and_guards_the_obstacles(paper, paper_plan):
    from sitl.fence import Fence

    fence = Fence.from_items(M.plan_to_mission(paper_plan, paper, fence=True).fence_items)
    for x, y in paper_plan.waypoints:
        lat, lon, _ = M.local_to_geodetic(x, y, paper.origin)
        assert fence.breach(float(lat), float(lon), 2.0) is None
    for obstacle in paper.obstacles:
        c = obstacle.geometry.representative_point()
        lat, lon, _ = M.local_to_geodetic(c.x, c.y, paper.origin)
        assert "exclusion" in fence.breach(float(lat), float(lon), 2.0)
    lat, lon, _ = M.local_to_geodetic(paper.bounds_max[0] + 1.0, 0.0, paper.origin)
    assert "inclusion" in fence.breach(float(lat), float(lon), 2.0)
