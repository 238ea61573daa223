"""habc_mission.replan: clear of every known zone, a flyable first leg, warm start, brake, no path."""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import shapely

from habc_mission.errors import InputError, NoPathError
from habc_mission.geometry import path_is_clear
from habc_mission.mission.corner_cut import TrackModel, blend_half_length_m
from habc_mission.mission.items import track_model
from habc_mission.planning import roadmap
from habc_mission.planning.exact import shortest_path
from habc_mission.planning.plan import PlannerSettings, plan
from habc_mission.replan import (FLOWN_TOLERANCE_M, ReplanSettings, VehicleState, detours, first_leg_clearance_m,
                                 first_leg_track, flown_on, progress_along, px4_stop_m, replan, stopping_distance_m,
                                 restart_fly_on_m, turn_point, warm_start_polylines, zone_verdict)
from habc_mission.scenario import Case, Obstacle, circle_to_polygon, resolve, scenario_from_dict


PX4 = TrackModel(autopilot="px4", acceptance_radius_m=0.2)


def circle(name, center, radius):
    return Obstacle(name=name, kind="circle", geometry=circle_to_polygon(center, radius), center=center,
                    radius_m=radius)


def along(path, s):
    """The point at arc length s of a polyline and the index of the waypoint after it."""
    p = np.asarray(path, float)
    c = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(p, axis=0).T))])
    j = int(np.searchsorted(c, s, side="right"))
    return np.array([np.interp(s, c, p[:, 0]), np.interp(s, c, p[:, 1])]), j, c[-1]


def popup_case(name, case_id, fraction, *, seed=1, back_m=3.0, radius=0.35):
    """A zone across the planned path at ``fraction`` of it, the vehicle ``back_m`` before it."""
    scenario, case = resolve(name, case_id)
    path = np.asarray(plan(scenario, case.id, PlannerSettings(), seed=seed).waypoints)
    _, _, total = along(path, 0.0)
    centre, _, _ = along(path, fraction * total)
    position, j, _ = along(path, fraction * total - back_m)
    direction = path[j] - path[j - 1]
    velocity = direction / np.hypot(*direction) * scenario.flight.speed_m_s
    zone = circle("popup", tuple(centre), radius)
    return scenario, zone, VehicleState(tuple(position), tuple(velocity)), path[j:]


OPEN = {"name": "open", "origin": {"lat": -35.36, "lon": 149.16, "alt": 584.0},
        "bounds": {"min": [0, 0], "max": [40, 40]}, "flight": {"margin": 0.3, "speed": 4.0},
        "obstacles": [{"name": "wall", "polygon": [[7, 14.5], [12, 14.5], [12, 15.5], [7, 15.5]]}],
        "cases": [{"id": "c", "start": [10, 5], "goal": [25, 13]}]}


@pytest.fixture(scope="module")
def open_map():
    return scenario_from_dict(OPEN)


@pytest.mark.parametrize("name, case_id", [("paper", "case1"), ("warehouse", "dock-to-bay")])
@pytest.mark.parametrize("fraction", [0.3, 0.6])
def test_the_new_path_is_clear_of_every_known_zone(name, case_id, fraction):
    scenario, zone, vehicle, remaining = popup_case(name, case_id, fraction)
    world = replace(scenario, obstacles=scenario.obstacles + (zone,))
    assert not path_is_clear(world, np.vstack([vehicle.position_m, remaining]), scenario.margin_m)  # it must replan
    for seed in range(3):
        result = replan(scenario, (zone,), vehicle, remaining, seed=seed)
        path = np.asarray(result.path)
        assert not result.brake
        assert np.allclose(path[0], vehicle.position_m) and np.allclose(path[-1], remaining[-1])
        assert path_is_clear(world, path, scenario.margin_m)
        assert result.min_clearance_m >= scenario.margin_m
        assert result.first_leg_clearance_m >= 0
        # Near the optimum from there (the exact planner on the same map; from the lead-in point
        # when the first leg needed one).
        origin = path[1] if result.lead_in else path[0]
        best = shortest_path(world, Case("x", tuple(origin), tuple(remaining[-1])), scenario.margin_m)
        optimum = float(np.sum(np.hypot(*np.diff(best, axis=0).T))) + float(np.hypot(*(origin - path[0])))
        assert result.length_m <= 1.15 * optimum


def test_the_colony_is_seeded_with_the_remaining_path_and_its_detours():
    scenario, zone, vehicle, remaining = popup_case("paper", "case1", 0.3)
    path = np.vstack([vehicle.position_m, remaining])
    seeds = warm_start_polylines(replace(scenario, obstacles=scenario.obstacles + (zone,)), (zone,), path,
                                 scenario.margin_m)
    assert np.array_equal(seeds[0], path) and len(seeds) == 3
    for detour in seeds[1:]:  # each way round the zone, clear of it by the margin
        assert np.array_equal(detour[0], path[0]) and np.array_equal(detour[-1], path[-1])
        assert not shapely.linestrings(detour).intersects(zone.inflated(scenario.margin_m))
    left, right = seeds[1:]  # one on each side: together they enclose the zone
    assert shapely.Polygon(np.vstack([left, right[::-1]])).buffer(0).contains(shapely.Point(zone.center))
    # The guides the problem gets are these, resampled (roadmap.resample keeps their vertices).
    points = roadmap.resample(left, len(left) + 2).reshape(-1, 2)
    assert all(np.isclose(points, v).all(axis=1).any() for v in left[1:-1])


def test_the_warm_start_finds_a_clear_path_where_a_random_colony_does_not():
    scenario, zone, vehicle, remaining = popup_case("warehouse", "dock-to-bay", 0.6)
    tiny = dict(bees=4, cycles=2, fallback=False)
    warm = [replan(scenario, (zone,), vehicle, remaining, ReplanSettings(**tiny), seed=s) for s in range(5)]
    assert all(r.warm_started and not r.fallback for r in warm)
    world = replace(scenario, obstacles=scenario.obstacles + (zone,))
    found_cold = 0
    for s in range(5):
        try:
            cold = replan(scenario, (zone,), vehicle, remaining, ReplanSettings(**tiny, warm_start=False), seed=s)
        except NoPathError:
            continue
        found_cold += 1
        assert path_is_clear(world, cold.path, scenario.margin_m)  # never a path that is not clear
    assert found_cold < 5


def test_detours_are_empty_for_a_path_that_does_not_cross():
    path = np.array([[0.0, 0.0], [10.0, 0.0]])
    assert detours(path, circle("far", (5.0, 3.0), 0.5), 0.3) == []
    assert len(detours(path, circle("on", (5.0, 0.1), 0.5), 0.3)) == 2


def test_the_first_leg_model_flies_on_before_it_turns():
    # docs/swap-measurements.md: real ArduPilot at 6.1 m/s north went on ~11 m before turning west.
    track = first_leg_track([(0.0, 22.0), (-40.0, 20.0)], (0.0, 6.1))
    assert 9.0 < track[:, 1].max() - 22.0 < 12.0
    rest = first_leg_track([(0.0, 22.0), (-40.0, 20.0)], (0.0, 0.0))
    assert np.array_equal(rest, [[0.0, 22.0], [-40.0, 20.0]])
    assert np.allclose(turn_point((0, 0), (0, 2.0), latency_s=0.5)[0], 0.0)
    assert turn_point((0, 0), (0, 2.0), latency_s=0.5)[1] > 1.0


def test_a_first_leg_that_would_cut_into_an_obstacle_is_refused(open_map):
    # Flying north at 4 m/s towards a wall 4.5 m ahead: it can stop before it (3.2 m), but the
    # shortest new path turns right at once and the vehicle's overshoot would touch the wall.
    direct = [(10.0, 10.0), (25.0, 13.0)]
    assert path_is_clear(open_map, direct, 0.3)
    assert first_leg_clearance_m(open_map, direct, (0.0, 0.0), 0.3) > 0
    assert first_leg_clearance_m(open_map, direct, (0.0, 4.0), 0.3) < 0
    result = replan(open_map, (), VehicleState((10.0, 10.0), (0.0, 4.0)), [(25.0, 13.0)])
    assert result.brake and "first leg" in result.reason
    slow = replan(open_map, (), VehicleState((10.0, 10.0), (0.0, 0.5)), [(25.0, 13.0)])
    assert not slow.brake and slow.first_leg_clearance_m >= 0
    track = first_leg_track(slow.path, (0.0, 0.5))
    wall = open_map.obstacles[0].geometry
    assert shapely.distance(wall, shapely.linestrings(track)) >= 0.3 - FLOWN_TOLERANCE_M


def test_a_lead_in_point_when_the_shortest_path_turns_too_soon(open_map):
    zone = circle("z", (18.0, 12.5), 0.5)
    result = replan(open_map, (zone,), VehicleState((10.0, 10.0), (0.0, 1.0)), [(25.0, 13.0)])
    assert not result.brake and result.first_leg_clearance_m >= 0
    if result.lead_in:  # the lead-in point lies on the vehicle's heading
        assert result.path[1][0] == pytest.approx(10.0) and result.path[1][1] > 10.0


def test_brake_inside_a_zones_margin_or_when_it_cannot_stop_before_it(open_map):
    inside = circle("near", (10.0, 10.4), 0.3)
    moving = replan(open_map, (inside,), VehicleState((10.0, 10.0), (0.0, 1.0)), [(25.0, 13.0)])
    assert moving.brake and "inside the margin of 'near'" in moving.reason
    ahead = circle("ahead", (10.0, 12.5), 0.3)  # 1.9 m to its margin; 3.2 m to stop from 4 m/s
    fast = replan(open_map, (ahead,), VehicleState((10.0, 10.0), (0.0, 4.0)), [(25.0, 13.0)])
    assert fast.brake and "cannot stop before 'ahead'" in fast.reason
    assert fast.stopping_distance_m == pytest.approx(stopping_distance_m(4.0, 2.5)) == pytest.approx(3.2)
    slow = replan(open_map, (ahead,), VehicleState((10.0, 10.0), (0.0, 1.0)), [(25.0, 13.0)])
    assert not slow.brake


def test_at_rest_inside_a_margin_the_first_leg_leaves_it(open_map):
    zone = circle("near", (10.0, 10.4), 0.3)
    result = replan(open_map, (zone,), VehicleState((10.0, 10.0), (0.0, 0.0)), [(25.0, 13.0)])
    assert result.escape and not result.brake
    exit_point = np.asarray(result.path[1])
    assert zone.geometry.distance(shapely.Point(exit_point)) > 0.3
    assert zone.geometry.distance(shapely.Point(exit_point)) < 0.35  # the nearest way out
    world = replace(open_map, obstacles=open_map.obstacles + (zone,))
    assert path_is_clear(world, result.path[1:], 0.3)


def test_a_zone_that_swallows_the_goal_is_no_path(open_map):
    with pytest.raises(NoPathError, match="zone 'big' covers the goal .*: no path") as caught:
        replan(open_map, (circle("big", (25.0, 13.2), 1.0),), VehicleState((10.0, 10.0), (0.0, 1.0)), [(25.0, 13.0)])
    assert caught.value.exit_code == 3 and "\n" not in str(caught.value)


def test_zones_that_cut_the_vehicle_off_are_no_path(open_map):
    ring = shapely.Point(25.0, 13.0).buffer(3.0).difference(shapely.Point(25.0, 13.0).buffer(2.0))
    fence = Obstacle(name="ring", kind="polygon", geometry=ring)
    with pytest.raises(NoPathError, match="separate them"):
        replan(open_map, (fence,), VehicleState((10.0, 10.0)), [(25.0, 13.0)])


def test_two_events_in_quick_succession_replan_from_the_first_new_path():
    scenario, first, vehicle, remaining = popup_case("paper", "case1", 0.3)
    one = replan(scenario, (first,), vehicle, remaining)
    path = np.asarray(one.path)
    centre, _, _ = along(path, 0.6 * along(path, 0.0)[2])
    second = circle("second", tuple(centre), 0.3)
    position, j, _ = along(path, 0.3)
    two = replan(scenario, (first, second), VehicleState(tuple(position), vehicle.velocity_m_s), path[j:])
    world = replace(scenario, obstacles=scenario.obstacles + (first, second))
    assert path_is_clear(world, two.path, scenario.margin_m) and two.warm_started


def test_a_lifted_zone_is_flown_through_again():
    scenario, zone, vehicle, remaining = popup_case("paper", "case1", 0.3)
    around = replan(scenario, (zone,), vehicle, remaining)
    lifted = replan(scenario, (), vehicle, np.asarray(around.path)[1:])
    assert lifted.length_m <= around.length_m + 1e-9


def test_bad_arguments_are_input_errors(open_map):
    with pytest.raises(InputError):
        VehicleState((float("nan"), 0.0))
    with pytest.raises(InputError):
        ReplanSettings(decel_m_s2=0.0)
    with pytest.raises(InputError, match="remaining_m"):
        replan(open_map, (), VehicleState((10.0, 10.0)), [])


def test_progress_along_a_path():
    path = [(0.0, 0.0), (4.0, 0.0), (4.0, 4.0)]
    fraction, ahead = progress_along(path, (2.0, 0.3))
    assert fraction == pytest.approx(0.25) and np.array_equal(ahead, [[4.0, 0.0], [4.0, 4.0]])
    fraction, ahead = progress_along(path, (4.2, 4.5))
    assert fraction == pytest.approx(1.0) and np.array_equal(ahead, [[4.0, 4.0]])


def test_zone_verdict_counts_only_the_time_after_the_vehicle_could_avoid_the_zone():
    zone = circle("z", (5.0, 0.0), 0.5)
    t = np.arange(11.0)
    through = np.column_stack([t, np.zeros_like(t)])  # straight through the zone at t = 5
    early = zone_verdict(t, through, zone, known_at_s=4.0, avoidable_from_s=6.0, verify_margin_m=0.1)
    assert early.passed and early.clearance_m == pytest.approx(0.5, abs=0.02)  # the segment 5 -> 6 leaves it
    late = zone_verdict(t, through, zone, known_at_s=1.0, avoidable_from_s=2.0, verify_margin_m=0.1)
    assert not late.passed and late.clearance_m == 0.0
    lifted = zone_verdict(t, through, zone, known_at_s=1.0, avoidable_from_s=2.0, verify_margin_m=0.1,
                          lifted_at_s=3.0)
    assert lifted.passed
    between = np.array([[0.0, 0.0], [10.0, 0.0]])  # two samples either side: the segment crosses it
    assert not zone_verdict([0.0, 10.0], between, zone, known_at_s=0.0, avoidable_from_s=0.0,
                            verify_margin_m=0.1).passed
    assert set(late.to_json()) >= {"zone", "known_at_s", "clearance_m", "passed"}


def test_the_vehicle_flies_its_old_path_until_the_new_mission_takes_effect():
    old = [(0.0, 0.0), (1.0, 0.0), (1.0, 5.0)]
    flown, end, u = flown_on((0.0, 0.0), (1.0, 0.0), 1.5, old)
    assert np.allclose(end, (1.0, 0.5)) and np.allclose(u, (0.0, 1.0))
    assert np.allclose(flown, [(0.0, 0.0), (1.0, 0.0), (1.0, 0.5)])
    _, end, u = flown_on((0.0, 0.0), (0.0, 1.0), 1.5, old)  # not flying along it: straight on
    assert np.allclose(end, (0.0, 1.5)) and np.allclose(u, (0.0, 1.0))
    _, end, _ = flown_on((0.0, 0.0), (0.0, 0.0), 1.5, old)  # at rest: where it is
    assert np.allclose(end, (0.0, 0.0))


def test_the_new_mission_starts_where_the_vehicle_will_be():
    scenario, zone, vehicle, remaining = popup_case("warehouse", "dock-to-bay", 0.6)
    result = replan(scenario, (zone,), vehicle, remaining)
    i = result.takes_effect_index
    _, end, _ = flown_on(vehicle.position_m, vehicle.velocity_m_s, ReplanSettings().swap_latency_s,
                         np.vstack([vehicle.position_m, remaining]))
    assert i >= 1 and np.allclose(result.path[i], end)
    old = shapely.linestrings(np.vstack([vehicle.position_m, remaining]))
    assert all(old.distance(shapely.Point(q)) < 1e-9 for q in result.path[:i + 1])


def test_arducopter_flies_on_to_its_stopping_point_before_it_turns():
    # AP_Math/control.cpp inv_sqrt_controller with PSC_POSXY_P 1, WPNAV_ACCEL 2.5 m/s^2.
    assert restart_fly_on_m(1.0) == pytest.approx(1.0)
    assert restart_fly_on_m(6.1) == pytest.approx(1.25 + 6.1 ** 2 / 5.0)  # 8.7 m: real 4.5.7 flew on ~7-11 m
    # Flying north, a new leg west: the modelled track goes on to the stopping point and turns there
    # (its corner cut as one flown at speed), not where the blend alone would turn.
    plain = first_leg_track([(0.0, 0.0), (-5.0, 0.5)], (0.0, 2.0), latency_s=0.0)
    restart = first_leg_track([(0.0, 0.0), (-5.0, 0.5)], (0.0, 2.0), latency_s=0.0, corner_ahead_m=4.0)
    assert restart[:, 1].max() > plain[:, 1].max() + 0.5
    before = restart[: int(np.argmax(restart[:, 1]))]
    assert np.allclose(before[before[:, 1] < 4.0 - blend_half_length_m(2.0), 0], 0.0)  # straight on until its window


def test_px4_stops_then_rejoins_the_line_from_where_the_mission_took_effect():
    # Measured on PX4 1.15.4 SIH (docs/swap-measurements.md): from 0.88 m/s north it went on 0.50 m
    # past where the upload was acked, then back to the line from there to the new waypoint.
    assert 0.50 <= px4_stop_m(0.88) <= 0.65
    assert px4_stop_m(0.0) == 0.0 and px4_stop_m(2.0) > px4_stop_m(1.0)
    stop = px4_stop_m(1.0)
    track = first_leg_track([(0.0, 0.0), (-5.0, 0.0)], (0.0, 1.0), latency_s=0.0, line_stop_m=stop)
    assert track[:, 1].max() == pytest.approx(stop)  # on along the velocity first
    assert np.allclose(track[-2:], [[0.0, 0.0], [-5.0, 0.0]])  # then back to that line, along it
    # a waypoint behind: back to where the line starts, then to it (FlightTaskAuto's target behind)
    back = first_leg_track([(0.0, 0.0), (0.0, -3.0)], (0.0, 1.0), latency_s=0.0, line_stop_m=stop)
    assert np.allclose(back[-3:], [[0.0, stop], [0.0, 0.0], [0.0, -3.0]])


def test_px4s_stop_ahead_refuses_a_first_leg_it_would_cut(open_map):
    # A post 0.85 m ahead of a vehicle flying north at 1 m/s, the new leg due west: PX4's stop
    # (0.7 m on) comes within the margin, a stop of 0.1 m would not; the post 3 m further on is
    # clear from where the mission takes effect, not after 3 s of latency flown straight on.
    world = replace(open_map, obstacles=(circle("post", (10.0, 11.05), 0.2),))
    stop = px4_stop_m(1.0)
    west = [(10.0, 10.0), (5.0, 10.0)]
    assert first_leg_clearance_m(world, west, (0.0, 1.0), 0.2, latency_s=0.0, line_stop_m=stop) < 0
    assert first_leg_clearance_m(world, west, (0.0, 1.0), 0.2, latency_s=0.0, line_stop_m=0.1) >= 0
    earlier = [(10.0, 7.0), (5.0, 7.0)]
    assert first_leg_clearance_m(world, earlier, (0.0, 1.0), 0.2, latency_s=0.0, line_stop_m=stop) >= 0
    assert first_leg_clearance_m(world, earlier, (0.0, 1.0), 0.2, latency_s=3.0, line_stop_m=stop) < 0


def test_px4s_rejoin_is_flown_at_px4s_gains_and_swings_past_the_line(open_map):
    # The PX4 track model (mission.px4_track) flies the stop and the way back to the line from the
    # vehicle's velocity: it stops as far on, then comes back south faster than it can turn west,
    # so it crosses the line a little before it settles on it; the straight model stops at the line.
    stop = px4_stop_m(1.0)
    west = [(10.0, 10.0), (5.0, 10.0)]
    straight = first_leg_track(west, (0.0, 1.0), latency_s=0.0, line_stop_m=stop)
    flown = first_leg_track(west, (0.0, 1.0), latency_s=0.0, line_stop_m=stop, model=PX4)
    assert flown[:, 1].max() == pytest.approx(straight[:, 1].max(), abs=0.05)
    assert straight[:, 1].min() == pytest.approx(10.0) and flown[:, 1].min() < 9.95
    assert np.hypot(*(flown[-1] - west[1])) <= PX4.acceptance_radius_m
    # a post just south of the line, 0.23 m from it where PX4's swing is deepest (2.2 m along the
    # line, PositionSmoothing turning onto it): clear of the straight model, not of PX4's swing
    world = replace(open_map, obstacles=(circle("post", (7.8, 9.72), 0.05),))
    assert first_leg_clearance_m(world, west, (0.0, 1.0), 0.2, latency_s=0.0, line_stop_m=stop) >= 0
    assert first_leg_clearance_m(world, west, (0.0, 1.0), 0.2, latency_s=0.0, line_stop_m=stop, model=PX4) < 0


@pytest.mark.parametrize("case_id, seed, fraction, back_m, latency_s", [
    ("case1", 0, 0.6, 3.0, 0.8), ("case1", 0, 0.6, 2.0, 0.3), ("case6", 16, 0.3, 3.0, 0.3)])
def test_a_px4_first_leg_the_replan_passes_the_mission_builder_passes_too(case_id, seed, fraction, back_m, latency_s):
    # The mission builder (inflight.InFlight._from_here) checks the way onto the new mission from
    # the vehicle, its old path flown on for the latency, the line from both ends of that stretch
    # (PX4's starts where the upload lands). The replan had checked it from where the mission takes
    # effect only: these first legs passed it and cut the builder's by 0.06-0.14 m (main's PX4
    # pop-up campaign: "made as planned, its way on unchecked", then the late checks braked).
    scenario, zone, vehicle, remaining = popup_case("paper", case_id, fraction, seed=seed, back_m=back_m, radius=0.4)
    model = track_model("px4", scenario.flight)
    settings = ReplanSettings(rejoin_line=True, track_model=model, swap_latency_s=latency_s)
    result = replan(scenario, (zone,), vehicle, remaining, settings, seed=seed)
    world = replace(scenario, obstacles=scenario.obstacles + (zone,))
    path = np.asarray(result.path)
    onto = np.vstack([vehicle.position_m, path[result.takes_effect_index + 1:]])
    old = np.vstack([vehicle.position_m, remaining])
    builders = first_leg_clearance_m(world, onto, vehicle.velocity_m_s, scenario.margin_m, latency_s=latency_s,
                                     old_path=old, line_stop_m=px4_stop_m(vehicle.speed_m_s), model=model)
    assert result.brake or (result.first_leg_clearance_m >= 0 and builders >= 0)
    assert result.brake == (result.first_leg_clearance_m < 0)


def test_a_px4_first_leg_the_replan_passes_keeps_the_margins_along_every_heading_the_late_checks_try():
    # A vehicle rounding a bend of its old path (paper case6 seed 5 at 30 %: the next waypoint
    # 0.19 m ahead, within PX4's acceptance radius) may head along either leg, or between, when the
    # mission lands; the late swap's checks (inflight.InFlight._way_on_clearance_m) try each, and
    # PX4's stop goes on along it. The replan had checked the velocity at the sample only: its
    # first leg passed, and cut 0.14 m into a margin along one of the headings the late checks try.
    scenario, zone, vehicle, remaining = popup_case("paper", "case6", 0.3, seed=5, back_m=3.0, radius=0.4)
    model = track_model("px4", scenario.flight)
    settings = ReplanSettings(rejoin_line=True, track_model=model, swap_latency_s=0.3)
    result = replan(scenario, (zone,), vehicle, remaining, settings, seed=5)
    world = replace(scenario, obstacles=scenario.obstacles + (zone,))
    path = np.asarray(result.path)
    onto = np.vstack([vehicle.position_m, path[result.takes_effect_index + 1:]])
    old = np.vstack([vehicle.position_m, remaining])
    legs = np.diff(old[:4], axis=0)  # the legs within the acceptance radius (replan.headings_near) and their mean
    headings = [leg / np.hypot(*leg) for leg in legs] + [(legs[0] / np.hypot(*legs[0]) + legs[-1] / np.hypot(*legs[-1]))]
    headings[-1] = headings[-1] / np.hypot(*headings[-1])
    along = [first_leg_clearance_m(world, onto, tuple(h * vehicle.speed_m_s), scenario.margin_m, latency_s=0.3,
                                   old_path=old, line_stop_m=px4_stop_m(vehicle.speed_m_s), model=model)
             for h in headings]
    assert result.brake or min(along) >= 0


def test_a_px4_mission_held_until_due_has_its_line_checked_from_where_the_upload_lands_only():
    # InFlight holds a new mission back until it is due, so it takes effect within the upload's
    # last stretch of the latency (ReplanSettings.landing_window_s), not anywhere from the vehicle
    # on: the line from the vehicle itself, rounding the office's corner, would cut 0.12 m into its
    # margin and brake (warehouse office-to-forklift seed 7 at 30 %), the line from where it lands
    # keeps the margins; and the builder's check, with the same window, passes that first leg.
    scenario, zone, vehicle, remaining = popup_case("warehouse", "office-to-forklift", 0.3, seed=7, back_m=3.0,
                                                    radius=0.4)
    model = track_model("px4", scenario.flight)
    anywhere = ReplanSettings(rejoin_line=True, track_model=model, swap_latency_s=0.8)
    assert replan(scenario, (zone,), vehicle, remaining, anywhere, seed=7).brake
    held = replace(anywhere, landing_window_s=0.15)
    result = replan(scenario, (zone,), vehicle, remaining, held, seed=7)
    assert not result.brake and result.first_leg_clearance_m >= 0
    world = replace(scenario, obstacles=scenario.obstacles + (zone,))
    path = np.asarray(result.path)
    onto = np.vstack([vehicle.position_m, path[result.takes_effect_index + 1:]])
    old = np.vstack([vehicle.position_m, remaining])
    line_stop = px4_stop_m(vehicle.speed_m_s)
    assert first_leg_clearance_m(world, onto, vehicle.velocity_m_s, scenario.margin_m, latency_s=0.8, old_path=old,
                                 line_stop_m=line_stop, model=model, window_s=0.15) >= 0
    assert first_leg_clearance_m(world, onto, vehicle.velocity_m_s, scenario.margin_m, latency_s=0.8, old_path=old,
                                 line_stop_m=line_stop, model=model) < 0


def test_replan_settings_take_only_a_track_model():
    with pytest.raises(InputError):
        ReplanSettings(track_model="px4")


def test_the_replan_plans_from_arducopters_stopping_point():
    scenario, zone, vehicle, remaining = popup_case("warehouse", "dock-to-bay", 0.6)
    settings = ReplanSettings(restart_at_stopping_point=True)
    result = replan(scenario, (zone,), vehicle, remaining, settings)
    _, end, u = flown_on(vehicle.position_m, vehicle.velocity_m_s, settings.swap_latency_s,
                         np.vstack([vehicle.position_m, remaining]))
    start = end + u * restart_fly_on_m(vehicle.speed_m_s, settings.decel_m_s2)
    assert np.allclose(result.path[result.takes_effect_index], start)
    assert not result.brake and result.first_leg_clearance_m >= 0


def test_arducopter_brakes_when_its_fly_on_ends_inside_an_obstacles_margin():
    """Flying west along the bottom of 'ellipse' (y -1.5 at x 5), its path bending away to the south
    just ahead: a swapped leg restarts at the stopping point 1 m straight on, 0.13 m from the ellipse,
    inside its 0.2 m margin, where no mission can start; from 0.3 m further south it need not brake."""
    scenario = resolve("paper", "case1")[0]
    ellipse_only = replace(scenario, obstacles=tuple(o for o in scenario.obstacles if o.name == "ellipse"))
    settings = ReplanSettings(restart_at_stopping_point=True, swap_latency_s=0.0)
    for y, brakes in ((-1.62, True), (-1.92, False)):
        vehicle = VehicleState((6.2, y), (-1.0, 0.0))
        remaining = [(5.9, y), (5.4, -2.6), (3.0, -2.8)]
        result = replan(ellipse_only, (), vehicle, remaining, settings)
        assert result.brake is brakes, result.reason
        if brakes:
            assert "stopping point" in result.reason and "'ellipse'" in result.reason
