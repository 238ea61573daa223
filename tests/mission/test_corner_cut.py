"""The corner-cut model and the holds it places."""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
import shapely
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from habc_mission.mission.corner_cut import (HOLD_S, check_corners, corner_cut_m, corner_half_windows_m,
                                             leg_peak_speed_m_s, path_half_windows_m, predicted_clearance_m,
                                             nearest_clearance_m, predicted_track,
                                             signed_clearances_m)
from habc_mission.mission.flown_track import merge_short_legs
from habc_mission.mission.items import WIRE_TOLERANCE_M, plan_to_mission
from habc_mission.scenario import Obstacle, circle_to_polygon

from .cases import hemmed_scenario, make_plan, sharp_bend, square_scenario


def test_cut_model_reproduces_the_ardupilot_figures():
    # ArduPilot 4.5.7 SITL at a 90-degree corner: 0.376 / 1.793 / 1.429 m at 1 / 3 / 8 m/s
    assert float(corner_cut_m(1.0, math.pi / 2)) == pytest.approx(0.376, rel=0.02)
    assert float(corner_cut_m(3.0, math.pi / 2)) == pytest.approx(1.793, rel=0.02)
    assert 1.429 <= float(corner_cut_m(8.0, math.pi / 2)) <= 1.3 * 1.429  # capped: on the safe side
    speeds = np.linspace(0.1, 10, 50)
    cuts = corner_cut_m(speeds, math.pi / 2)
    assert np.all(np.diff(cuts) >= 0) and np.all(np.diff(cuts[speeds < 2.5]) > 0)  # grows with speed
    angles = np.linspace(0.0, math.pi, 50)
    assert np.all(np.diff(corner_cut_m(1.0, angles)) > 0)  # and with the turn
    assert float(corner_cut_m(2.0, 0.0)) == 0.0


def test_sharp_turns_cut_more_than_the_sine_of_the_turn_says():
    # past 90 degrees SCurve's speed condition lets the blend start from further out
    sine = float(corner_cut_m(1.0, math.pi / 2)) * math.sin(math.radians(60)) / math.sin(math.pi / 4)
    assert float(corner_cut_m(1.0, math.radians(120))) > 2 * sine


def test_a_corner_between_short_legs_blends_at_the_speed_they_reach():
    long = [(0.0, 0.0), (10.0, 0.0), (10.0, 10.0)]
    short = [(9.0, 0.0), (10.0, 0.0), (10.0, 1.0)]  # 1 m legs: the vehicle never reaches 1 m/s
    assert leg_peak_speed_m_s(np.array([1.0]), 1.0)[0] < 0.7
    assert leg_peak_speed_m_s(np.array([2.5]), 1.0)[0] == 1.0
    cut = {}
    for name, path in (("long", long), ("short", short)):
        _, track = predicted_track(path, 1.0, safety_factor=1.0)
        cut[name] = float(np.min(np.hypot(*(track - np.array([10.0, 0.0])).T)))
    assert cut["long"] == pytest.approx(0.376, rel=0.03)
    assert 0 < cut["short"] < 0.7 * cut["long"]


def test_a_bend_between_two_short_legs_cuts_what_scurve_time_conditions_allow():
    # case10's slot entry on real ArduPilot 4.5.7 SITL (dataflash PSCN/PSCE, docs/corner-cut-fit.md):
    # 99 degrees between legs of 2.1 m, the target passed 0.237 m from the waypoint, the vehicle
    # 0.143 m; the speed condition alone (the model before) put it at 0.486 m
    turn = math.radians(99.0)
    corner = np.array([2.1, 0.0])
    path = [(0.0, 0.0), tuple(corner), tuple(corner + 2.1 * np.array([math.cos(turn), math.sin(turn)]))]
    _, track = predicted_track(path, 1.0)
    cut = float(np.min(np.hypot(*(track - corner).T)))
    assert 0.237 <= cut <= 0.3
    peak = leg_peak_speed_m_s(np.array([2.1]), 1.0)
    assert path_half_windows_m(path, 1.0)[1] < 0.6 * corner_half_windows_m(peak, np.array([turn]))[0]
    # between long legs the time conditions do not bind: the 90-degree fit is unchanged
    square = [(0.0, 0.0), (10.0, 0.0), (10.0, 10.0)]
    assert path_half_windows_m(square, 1.0)[1] == pytest.approx(corner_half_windows_m(1.0, np.array([math.pi / 2]))[0])


def test_a_vehicle_already_at_speed_is_not_time_capped_at_its_first_corner():
    # habc_mission.replan models a turn in flight as a path whose first leg is only the blend's
    # window long: the vehicle does not start that leg from rest, so SCurve's time conditions on
    # rest-to-rest legs do not shorten that blend
    turn_path = [(0.0, 0.0), (2.8, 0.0), (2.8, 10.0)]
    speed_only = corner_half_windows_m(1.0, np.array([math.pi / 2]))[0]
    assert path_half_windows_m(turn_path, 1.0, moving_start=True)[1] == pytest.approx(speed_only)
    assert path_half_windows_m(turn_path, 1.0)[1] < 0.9 * speed_only


def test_smoothing_model_matches_the_corner_formula_at_an_isolated_corner():
    for theta in (math.radians(30), math.pi / 2, math.radians(150)):
        corner = np.array([10.0, 0.0])
        after = corner + 10 * np.array([math.cos(theta), math.sin(theta)])
        _, track = predicted_track([(0.0, 0.0), corner, after], 1.0, safety_factor=1.0)
        cut = np.min(np.hypot(*(track - corner).T))
        assert cut == pytest.approx(float(corner_cut_m(1.0, theta)), rel=0.03)
        # the cut lies on the inside of the turn
        inside = np.array([math.cos(theta) - 1, math.sin(theta)])
        nearest = track[np.argmin(np.hypot(*(track - corner).T))]
        assert (nearest - corner) @ inside > 0


def test_mitigation_triggers_at_a_sharp_bend_next_to_an_obstacle_and_holds_where_it_cannot_move():
    scenario = square_scenario()
    checks = check_corners(scenario, sharp_bend(True), speed_m_s=1.0, required_clearance_m=0.15)
    assert len(checks) == 1
    (check,) = checks
    assert check.mitigate and check.index == 1 and check.obstacle == "block"
    assert check.turn_deg == pytest.approx(90.0) and check.clearance_m < 0.15
    assert "hold" in check.reason and "block" in check.reason
    # Where the corner cannot move outward (a post next to it), the mission holds there.
    m = plan_to_mission(make_plan(sharp_bend(True), scenario="hemmed"), hemmed_scenario())
    assert m.holds == (1,)
    assert m.items[m.waypoint_seqs[0]].param1 == HOLD_S
    assert m.items[m.waypoint_seqs[1]].param1 == 0.0
    assert m.predicted_clearance_m >= 0.2 - WIRE_TOLERANCE_M


def test_no_mitigation_on_a_straight_line_or_a_bend_away_from_the_obstacle():
    scenario = square_scenario()
    straight = [(-2.0, -0.21), (1.0, -0.21), (4.0, -0.21)]
    (check,) = check_corners(scenario, straight, speed_m_s=1.0, required_clearance_m=0.15)
    assert not check.mitigate and check.cut_m == pytest.approx(0.0, abs=1e-9)
    (away,) = check_corners(scenario, sharp_bend(False), speed_m_s=1.0, required_clearance_m=0.15)
    assert not away.mitigate and away.cut_m > 0.1 and away.clearance_m >= 0.21 - 1e-9
    assert plan_to_mission(make_plan(straight), scenario).holds == ()


def test_mitigation_depends_on_speed_and_scale():
    slow = square_scenario(speed=0.3)
    assert not check_corners(slow, sharp_bend(True), speed_m_s=0.3, required_clearance_m=0.15)[0].mitigate
    bend = make_plan(sharp_bend(True))
    assert plan_to_mission(bend, square_scenario(), scale=10).holds == ()  # 2 m margin swallows the cut


def test_paper_missions_keep_the_predicted_track_clear(paper, paper_plan):
    m = plan_to_mission(paper_plan, paper)
    required = paper.margin_m - WIRE_TOLERANCE_M
    merged, _ = merge_short_legs(paper, paper_plan.waypoints, speed_m_s=paper.flight.speed_m_s,
                                 margin_m=paper.margin_m)
    raw = predicted_clearance_m(paper, merged, speed_m_s=paper.flight.speed_m_s)
    assert raw < required  # the cut at case 1's merged bends would eat into the margin ...
    assert m.predicted_clearance_m >= required  # ... the placed waypoints (and any hold) stop it
    assert len(m.holds) <= 1


def test_hold_indices_refer_to_the_plan_waypoints():
    bend = [(-2.0, -0.21), (-1.0, -0.21), (-1.0002, -0.2101), (2.21, -0.21), (2.21, 4.0)]
    m = plan_to_mission(make_plan(bend, scenario="hemmed"), hemmed_scenario())
    assert m.holds == (3,)
    assert m.items[m.waypoint_seqs[m.waypoint_indices.index(3)]].param1 == HOLD_S


def test_zero_margin_still_keeps_the_cut_out_of_the_obstacle():
    scenario = square_scenario(margin=0.0)
    bend = [(-2.0, -0.05), (2.05, -0.05), (2.05, 4.0)]  # 5 cm off the block: the cut goes inside
    (check,) = check_corners(scenario, bend, speed_m_s=1.0, required_clearance_m=0.0)
    assert check.mitigate and check.clearance_m < 0
    m = plan_to_mission(make_plan(bend, margin=0.0), scenario)  # the corner moves out instead
    assert m.holds == () and m.predicted_clearance_m >= 0.0


def test_signed_clearances_skip_only_obstacles_that_cannot_be_nearest():
    # the bounded search (boxes, disks) gives what measuring every point against every obstacle
    # gives, also inside overlapping obstacles and on their outlines
    base = square_scenario()
    ring = Obstacle(name="ring", kind="circle", geometry=circle_to_polygon((5.0, 5.0), 1.0), center=(5.0, 5.0),
                    radius_m=1.0)
    over = Obstacle(name="over", kind="circle", geometry=circle_to_polygon((5.6, 5.0), 0.8), center=(5.6, 5.0),
                    radius_m=0.8)
    scenario = replace(base, obstacles=tuple(base.obstacles) + (ring, over))
    rng = np.random.default_rng(3)
    lo, hi = np.asarray(scenario.bounds_min, float), np.asarray(scenario.bounds_max, float)
    points = np.vstack([lo + rng.random((400, 2)) * (hi - lo)]
                       + [shapely.get_coordinates(o.geometry) for o in scenario.obstacles])
    rows = []
    for o in scenario.obstacles:
        d = shapely.distance(o.geometry, shapely.points(points))
        inside = shapely.contains_xy(o.geometry, points[:, 0], points[:, 1])
        d[inside] = -shapely.distance(o.geometry.boundary, shapely.points(points[inside]))
        rows.append(d)
    clear, which = signed_clearances_m(scenario, points)
    assert np.array_equal(clear, np.min(rows, axis=0)) and np.array_equal(which, np.argmin(rows, axis=0))
    assert (clear < 0).any()
    # the nearest point alone (the placement's and the holds' question), also among few points and
    # with a tie (the same point twice: the first counts)
    for some in (points, points[::-1], points[:3], points[-2:], np.vstack([points[5:9], points[5:9]])):
        full = signed_clearances_m(scenario, some)[0]
        assert nearest_clearance_m(scenario, some) == (float(full.min()), int(np.argmin(full)))


def test_the_clearances_of_a_track_on_a_map_of_simple_polygons_are_compiled(monkeypatch):
    # the mission builder asks them thousands of times a mission (PX4's in-flight missions took
    # 0.02-1.5 s, most of it in shapely.distance): on a map of simple polygons none goes through
    # shapely, and the figures are shapely's to the bit; a point on an outline goes to shapely
    from habc_mission.scenario import bundled_scenarios, load_scenario

    paper = load_scenario(bundled_scenarios()["paper"])
    lo, hi = np.asarray(paper.bounds_min, float), np.asarray(paper.bounds_max, float)
    track = lo + np.random.default_rng(5).random((3000, 2)) * (hi - lo)
    exact, nearest = _brute_signed(paper, track)

    def refused(*_, **__):
        raise AssertionError("shapely.distance called")

    monkeypatch.setattr(shapely, "distance", refused)
    clear, which = signed_clearances_m(paper, track)
    assert np.array_equal(clear, exact) and np.array_equal(which, nearest) and (clear < 0).any()
    assert nearest_clearance_m(paper, track) == (float(exact.min()), int(np.argmin(exact)))
    monkeypatch.undo()
    outside = track[exact > 0]
    on_outline = np.vstack([outside, shapely.get_coordinates(paper.obstacles[1].geometry)[:1]])
    assert nearest_clearance_m(paper, on_outline) == (0.0, len(outside))


def test_the_nearest_obstacle_of_a_point_is_shapelys_first_nearest():
    # the placement asks it for every move it tries (14 % of a PX4 in-flight dry run with shapely):
    # compiled, the same obstacle as min(obstacles, key=distance), inside (distance 0: the first
    # that holds the point) and on an outline too
    from habc_mission.mission.corner_cut import nearest_obstacle_index

    base = square_scenario()
    over = Obstacle(name="over", kind="circle", geometry=circle_to_polygon((1.5, 1.0), 0.8), center=(1.5, 1.0),
                    radius_m=0.8)
    scenario = replace(base, obstacles=tuple(base.obstacles) + (over,))
    points = np.vstack([np.random.default_rng(2).uniform(-4.0, 8.0, (300, 2)), [(1.8, 1.0), (2.0, 0.5), (0.0, 0.0)]])
    for q in points:
        here = shapely.Point(q)
        expected = min(range(2), key=lambda i: scenario.obstacles[i].geometry.distance(here))
        assert nearest_obstacle_index(scenario, q) == expected


def _brute_signed(scenario, points):
    """Every point measured against every obstacle: what the bounded search must equal."""
    geoms = shapely.points(points)
    rows = []
    for o in scenario.obstacles:
        d = shapely.distance(o.geometry, geoms)
        inside = shapely.contains_xy(o.geometry, points[:, 0], points[:, 1])
        d[inside] = -shapely.distance(o.geometry.boundary, geoms[inside])
        rows.append(d)
    return np.min(rows, axis=0), np.argmin(rows, axis=0)


_coord = st.floats(-40.0, 40.0, allow_nan=False, width=64)
# a star-shaped (often concave) polygon: a centre, 3-9 vertices at random radii and rising angles
_star = st.tuples(_coord, _coord, st.lists(st.tuples(st.floats(0.05, 6.0), st.floats(0.05, 1.0)), min_size=3,
                                           max_size=9))
_circle = st.tuples(_coord, _coord, st.floats(0.05, 6.0))


def _star_obstacle(k: int, spec) -> Obstacle:
    cx, cy, spokes = spec
    steps = np.cumsum([step for _, step in spokes])
    angles = 2.0 * math.pi * steps / (steps[-1] + 0.05)
    vertices = [(cx + r * math.cos(a), cy + r * math.sin(a)) for (r, _), a in zip(spokes, angles)]
    polygon = shapely.Polygon(vertices)
    assume(polygon.is_valid and polygon.area > 1e-6)
    return Obstacle(name=f"star{k}", kind="polygon", geometry=polygon, vertices=tuple(vertices))


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(stars=st.lists(_star, max_size=4), circles=st.lists(_circle, max_size=4),
       points=st.lists(st.tuples(_coord, _coord), min_size=1, max_size=40), on_outlines=st.booleans(),
       spread=st.integers(0, 700), seed=st.integers(0, 2 ** 16))
def test_the_bounded_clearances_equal_every_obstacle_measured(stars, circles, points, on_outlines, spread, seed):
    # the pruning (boxes, disks, the nearest-first chunks) never reports more clearance, nor
    # another obstacle, nor another first-nearest point, than measuring everything does
    obstacles = [_star_obstacle(k, s) for k, s in enumerate(stars)]
    obstacles += [Obstacle(name=f"circle{k}", kind="circle", geometry=circle_to_polygon((x, y), r), center=(x, y),
                           radius_m=r) for k, (x, y, r) in enumerate(circles)]
    assume(obstacles)
    base = square_scenario()
    scenario = replace(base, obstacles=tuple(obstacles), bounds_min=(-50.0, -50.0), bounds_max=(50.0, 50.0))
    p = np.asarray(points, float)
    if on_outlines:  # vertices and edge midpoints: distance 0, the bound's slack at its tightest
        outline = np.vstack([shapely.get_coordinates(o.geometry) for o in obstacles])
        p = np.vstack([p, outline, 0.5 * (outline[1:] + outline[:-1])])
    if spread:  # more than one NEAREST_CHUNK, most far off
        p = np.vstack([p, np.random.default_rng(seed).uniform(-45.0, 45.0, (spread, 2))])
    clear, which = signed_clearances_m(scenario, p)
    exact, nearest = _brute_signed(scenario, p)
    assert np.array_equal(clear, exact)
    assert np.array_equal(which, nearest)
    assert nearest_clearance_m(scenario, p) == (float(exact.min()), int(np.argmin(exact)))


def test_each_corners_window_reaches_the_samples_it_did_when_every_sample_was_compared():
    # _largest_windows compares each corner only with a searchsorted slice of the samples; on seeded
    # random stretches (legs of centimetres to metres, windows 0 or not, samples exactly at the
    # windows' edges) it must give every sample's largest window as the all-pairs comparison does
    from habc_mission.mission.corner_cut import _largest_windows

    rng = np.random.default_rng(1)
    for _ in range(300):
        n = int(rng.integers(2, 120))
        c = np.concatenate([[0.0], np.cumsum(rng.exponential(rng.choice([0.01, 0.3, 3.0]), n))])
        windows = rng.exponential(0.3, n - 1) * rng.choice([0.0, 1.0], n - 1, p=[0.1, 0.9])
        s = np.unique(np.concatenate([np.linspace(0.0, c[-1], int(rng.integers(2, 2000))), c,
                                      c[1:-1] + windows, c[1:-1] - windows]))
        every = np.zeros(len(s))
        for corner_s, window in zip(c[1:-1], windows):
            every = np.where(np.abs(s - corner_s) < window, np.maximum(every, window), every)
        assert np.array_equal(_largest_windows(s, c[1:-1], windows), every)


def test_a_remembered_stretch_is_the_track_made_afresh(monkeypatch):
    # predicted_track remembers each stretch between stops (_smoothed); what it answers after moves,
    # another speed, another safety factor or a moving start must be what it makes with nothing
    # remembered (a key that missed one of them would answer the stretch made for the other)
    from habc_mission.mission import corner_cut
    from habc_mission.mission.corner_cut import predicted_track

    rng = np.random.default_rng(2)
    p = np.cumsum(rng.normal(0.0, 1.0, (12, 2)), axis=0)
    tries = []
    for step in range(24):
        q = p.copy()
        q[rng.integers(1, len(q) - 1)] += rng.normal(0.0, 0.05, 2)
        options = {"stops": (3, 7) if step % 2 else (5,), "moving_start": step % 3 == 0,
                   "safety_factor": 1.1 if step % 4 else 1.3}
        tries.append((q if step % 5 else p, 1.0 if step % 6 else 2.0, options))
    remembered = [predicted_track(q, speed, **options) for q, speed, options in tries]
    assert corner_cut._SMOOTHED  # the stretches were remembered
    for (q, speed, options), (s, track) in zip(tries, remembered):
        monkeypatch.setattr(corner_cut, "_SMOOTHED", {})
        fresh_s, fresh_track = predicted_track(q, speed, **options)
        assert np.array_equal(s, fresh_s) and np.array_equal(track, fresh_track)
