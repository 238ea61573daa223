"""The post-pass that places waypoints for the flown track: corners move instead of holding,
short legs merge, holds only where no clear placement exists, every result checked by shapely."""
from __future__ import annotations

import math

import numpy as np
import pytest
import shapely
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from habc_mission import api
from habc_mission.errors import NoPathError
from habc_mission.frames import e7_to_local
from habc_mission.geometry import path_is_clear
from habc_mission.mission.corner_cut import HOLD_S, check_corners, predicted_track
from habc_mission.mission.flown_time import path_time_s
from habc_mission.mission.flown_track import fit_flown_track, merge_short_legs
from habc_mission.mission.items import WIRE_TOLERANCE_M, CornerHolds, plan_to_mission, require_predicted_clear

from .cases import hemmed_scenario, make_plan, sharp_bend, square_scenario


def flown_waypoints(mission, scenario) -> np.ndarray:
    """The outbound path as the vehicle gets it: the takeoff point, then every NAV_WAYPOINT."""
    seqs = (mission.waypoint_seqs[0] - 1,) + mission.waypoint_seqs  # NAV_TAKEOFF precedes them
    items = [mission.items[s] for s in seqs]
    return np.column_stack(e7_to_local([it.x for it in items], [it.y for it in items], scenario.origin))


def predicted_clearance_by_shapely(scenario, waypoints, stops=()) -> float:
    """The predicted flown track as a polyline, measured against every obstacle by shapely."""
    _, track = predicted_track(waypoints, scenario.flight.speed_m_s, stops=stops)
    line = shapely.LineString(track)
    return min(o.geometry.distance(line) for o in scenario.obstacles)


def test_a_bend_that_needed_a_hold_is_flown_through_with_the_margin_kept():
    scenario, bend = square_scenario(), sharp_bend(True)
    required = scenario.margin_m - WIRE_TOLERANCE_M
    (check,) = check_corners(scenario, bend, speed_m_s=1.0, required_clearance_m=required)
    assert check.mitigate  # as planned, the corner needs a hold ...
    assert predicted_clearance_by_shapely(scenario, bend) < required  # ... the cut would eat the margin
    m = plan_to_mission(make_plan(bend), scenario)
    assert m.holds == () and m.hold_notes() == []  # ... the post-pass moves it instead
    assert all(m.items[s].param1 == 0.0 for s in m.waypoint_seqs)
    flown = flown_waypoints(m, scenario)
    assert np.hypot(*(flown[1] - bend[1])) > 0.05 and m.moved_m[0] > 0.05  # the corner moved out
    assert flown[0] == pytest.approx(bend[0], abs=0.01) and flown[-1] == pytest.approx(bend[-1], abs=0.01)
    assert path_is_clear(scenario, flown, required)
    assert predicted_clearance_by_shapely(scenario, flown) >= required
    assert m.predicted_clearance_m >= required


@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_a_path_is_placed_once_however_often_the_passes_come_back_to_it(monkeypatch, autopilot):
    # a hold with nothing merged next to it: the retry with those merges frozen, and the unmerged
    # try, are the path placed first (in flight that was 31 % of PX4's placements and their time)
    from habc_mission.mission import flown_track
    from habc_mission.mission.corner_cut import TrackModel

    placed = []
    place = flown_track.place_for_flown_track
    monkeypatch.setattr(flown_track, "place_for_flown_track",
                        lambda scenario, waypoints, **kw: placed.append(1) or place(scenario, waypoints, **kw))
    # PX4 at a 1 m radius: at 0.5 m (the model after px4fid's emulator: its airframe's delay, the D term)
    # PX4 flies this bend unheld 0.20 m from the block, as the emulator's PX4 does (0.205 m), and holds nothing
    model = TrackModel(autopilot=autopilot, acceptance_radius_m=1.0 if autopilot == "px4" else 0.2)
    placement = fit_flown_track(hemmed_scenario(), sharp_bend(True), speed_m_s=1.0, margin_m=0.2, for_time=False,
                                model=model)
    assert placement.holds == (1,)
    assert len(placed) == 1


def test_a_bend_with_no_clear_placement_holds_and_says_why():
    scenario, bend = hemmed_scenario(), sharp_bend(True)
    assert path_is_clear(scenario, bend, scenario.margin_m)
    m = plan_to_mission(make_plan(bend, scenario="hemmed"), scenario)
    assert m.holds == (1,) and m.items[m.waypoint_seqs[0]].param1 == HOLD_S
    (note,) = m.hold_notes()
    assert "plan waypoint 1" in note and "no clear placement" in note and "'block'" in note
    flown = flown_waypoints(m, scenario)
    assert predicted_clearance_by_shapely(scenario, flown, stops=(1,)) >= scenario.margin_m - WIRE_TOLERANCE_M


def test_paper_missions_hold_at_most_once_and_their_predicted_track_keeps_the_margin():
    paper = api.load("paper")
    required = paper.margin_m - WIRE_TOLERANCE_M
    before = after = 0
    for case in paper.cases:
        plan = api.plan_case(paper, case.id, algorithm="habc", seed=1)
        before += sum(c.mitigate for c in check_corners(paper, plan.waypoints, speed_m_s=paper.flight.speed_m_s,
                                                         required_clearance_m=required))
        m = plan_to_mission(plan, paper)
        assert len(m.holds) <= 1, (case.id, m.hold_notes())
        after += len(m.holds)
        flown = flown_waypoints(m, paper)
        stops = [k for k, i in enumerate((0,) + m.waypoint_indices) if i in m.holds]
        assert path_is_clear(paper, flown, required), case.id
        assert predicted_clearance_by_shapely(paper, flown, stops) >= required, case.id
        assert len(flown) <= len(plan.waypoints)
    assert after < before


def test_a_leg_of_centimetres_round_a_corner_is_merged_into_one_waypoint():
    scenario = square_scenario()
    rounded = [(-2.0, -0.21), (2.2, -0.21), (2.21, -0.2), (2.21, 4.0)]  # a 1.4 cm leg at the corner
    merged, spans = merge_short_legs(scenario, rounded, speed_m_s=1.0, margin_m=0.2)
    assert spans == [(0,), (1, 2), (3,)]
    assert merged[1] == pytest.approx((2.21, -0.21))  # where the legs before and after it meet
    assert path_is_clear(scenario, merged, 0.2)
    gentle = rounded[:3] + [(4.0, 4.0)]  # a 63-degree bend: the merged corner moves out, no hold
    m = plan_to_mission(make_plan(gentle), scenario)
    assert m.waypoint_indices == (1, 3) and len(m.waypoint_seqs) == 2  # a merge keeps the first index
    assert m.holds == () and m.moved_m[0] > 0


def test_a_corner_split_by_a_centimetre_leg_is_flown_as_a_stop_not_a_hold():
    # 90 degrees round the block's corner: the merged corner would need a hold; unmerged, the
    # 1.4 cm leg cannot be blended into (SCurve's speed condition: its vel_max is ~0), so the
    # vehicle stops there anyway and the model predicts no cut: no hold is needed
    scenario = square_scenario()
    rounded = [(-2.0, -0.21), (2.2, -0.21), (2.21, -0.2), (2.21, 4.0)]
    m = plan_to_mission(make_plan(rounded), scenario)
    assert m.waypoint_indices == (1, 2, 3) and m.holds == ()
    assert m.predicted_clearance_m >= scenario.margin_m - WIRE_TOLERANCE_M


def test_start_and_goal_stay_and_every_placement_is_clear():
    paper = api.load("paper")
    for case_id in ("case1", "case7", "case10"):
        plan = api.plan_case(paper, case_id, algorithm="habc", seed=1)
        placement = fit_flown_track(paper, plan.waypoints, speed_m_s=1.0, margin_m=paper.margin_m)
        p = placement.waypoints_m
        assert p[0] == pytest.approx(plan.waypoints[0]) and p[-1] == pytest.approx(plan.waypoints[-1])
        assert path_is_clear(paper, p, paper.margin_m)
        assert [i for span in placement.spans for i in span] == list(range(len(plan.waypoints)))


def test_the_time_polish_shortens_the_modelled_flight_and_keeps_every_check():
    # case10: five legs of 1.2-2.7 m, each jerk-limited; the polish re-splits them (README, issue 15)
    paper = api.load("paper")
    plan = api.plan_case(paper, "case10", algorithm="habc", seed=1)
    kept, target = paper.margin_m, paper.margin_m - WIRE_TOLERANCE_M
    plain = fit_flown_track(paper, plan.waypoints, speed_m_s=1.0, margin_m=kept, for_time=False)
    timed = fit_flown_track(paper, plan.waypoints, speed_m_s=1.0, margin_m=kept)
    assert path_time_s(timed.waypoints_m, 1.0) < path_time_s(plain.waypoints_m, 1.0) - 0.1
    assert timed.holds == plain.holds == ()
    assert path_is_clear(paper, timed.waypoints_m, kept)
    assert predicted_clearance_by_shapely(paper, timed.waypoints_m) >= target
    assert timed.waypoints_m[0] == pytest.approx(plan.waypoints[0]) and timed.waypoints_m[-1] == pytest.approx(
        plan.waypoints[-1])


def test_a_predicted_track_inside_the_margin_never_reaches_the_uploader():
    square = square_scenario()
    ok = CornerHolds(corners=(), holds=frozenset(), predicted_clearance_m=0.195)
    short = CornerHolds(corners=(), holds=frozenset(), predicted_clearance_m=0.15)
    require_predicted_clear(square, make_plan(sharp_bend(True)), [ok], 1.0)
    with pytest.raises(NoPathError, match="predicted flown track"):
        require_predicted_clear(square, make_plan(sharp_bend(True)), [ok, short], 1.0)


def test_no_waypoint_moves_where_the_predicted_track_already_keeps_the_margin():
    scenario = square_scenario()
    bend = make_plan([(-1.0, -1.0), (5.0, -1.0), (5.0, 5.0)])
    m = plan_to_mission(bend, scenario, for_time=False)
    assert m.moved_m == (0.0, 0.0) and m.holds == ()
    assert [it.command for it in m.items].count(mavlink2.MAV_CMD_NAV_WAYPOINT) == 3  # home + 2
    # the time polish moves the corner only to a faster path that shapely still shows clear
    timed = plan_to_mission(bend, scenario)
    flown, before = flown_waypoints(timed, scenario), flown_waypoints(m, scenario)
    assert timed.moved_m[0] > 0.0 and timed.holds == ()
    assert path_time_s(flown, 1.0) < path_time_s(before, 1.0)
    assert path_is_clear(scenario, flown, scenario.margin_m - WIRE_TOLERANCE_M)


def _popup_map(scenario, path, fraction=0.4, radius_m=0.35):
    """``scenario`` with a circular zone centred on ``path`` at ``fraction`` of its length (the
    pop-up campaign's zone), and the path from 1 m before the zone's edge re-planned round it."""
    from dataclasses import replace

    from habc_mission.planning.exact import shortest_path
    from habc_mission.scenario import Case, Obstacle, circle_to_polygon

    line = shapely.LineString(path)
    centre = line.interpolate(fraction, normalized=True)
    here = line.interpolate(max(fraction * line.length - radius_m - scenario.margin_m - 1.0, 0.0))
    zone = Obstacle(name="popup", kind="circle", geometry=circle_to_polygon((centre.x, centre.y), radius_m),
                    center=(centre.x, centre.y), radius_m=radius_m)
    world = replace(scenario, obstacles=tuple(scenario.obstacles) + (zone,))
    case = Case(id="swap", start=(here.x, here.y), goal=tuple(path[-1]))
    return world, shortest_path(world, case, world.margin_m)


def _placement_cases():
    from habc_mission.mission.corner_cut import TrackModel
    from habc_mission.mission.items import track_model
    from habc_mission.planning.exact import shortest_path
    from habc_mission.scenario import bundled_scenarios, load_scenario

    # (map, case, autopilot, swapped: planned round a pop-up zone from before it, the first waypoint kept)
    chosen = (("paper", "case4", "px4", False), ("paper", "case7", "px4", True), ("paper", "case10", "px4", True),
              ("paper", "case4", "ardupilot", False), ("warehouse", "dock-to-bay", "px4", False),
              ("warehouse", "inside-the-l", "px4", True))
    for map_name, case_id, autopilot, swapped in chosen:
        scenario = load_scenario(bundled_scenarios()[map_name])
        path = shortest_path(scenario, scenario.case(case_id), scenario.margin_m)
        integrator = (0.4, -0.3) if swapped else (0.0, 0.0)  # PX4's, swapped in flight
        model = TrackModel() if autopilot == "ardupilot" else \
            track_model("px4", scenario.flight, takeoff=not swapped, integrator_m_s2=integrator)
        if swapped:
            scenario, path = _popup_map(scenario, path)
        yield (f"{map_name}-{case_id}-{autopilot}{'-swap' if swapped else ''}", scenario, path, model,
               frozenset({1} if swapped else ()))


_PLACEMENT_CASES = list(_placement_cases())


@pytest.mark.parametrize("name, scenario, path, model, fixed", _PLACEMENT_CASES, ids=[c[0] for c in _PLACEMENT_CASES])
def test_the_incremental_placement_places_as_the_whole_recomputation_does(name, scenario, path, model, fixed):
    # Px4Tracks flies each try only from the first leg it changes and drops it at the first leg that
    # fails; the placement (fit_flown_track: merges, moves, holds) must come out the same, to the bit
    placed = [fit_flown_track(scenario, path, speed_m_s=scenario.flight.speed_m_s, margin_m=scenario.margin_m,
                              target_m=model.required_clearance_m(scenario.margin_m) + WIRE_TOLERANCE_M,
                              for_time=False, model=model, fixed=fixed, incremental=incremental)
              for incremental in (True, False)]
    fast, whole = placed
    assert np.array_equal(fast.waypoints_m, whole.waypoints_m)
    assert (fast.holds, fast.spans, fast.moved_m) == (whole.holds, whole.spans, whole.moved_m)
    assert fast.predicted_clearance_m == whole.predicted_clearance_m


def test_px4_tracks_answer_as_the_whole_track_after_every_kind_of_change(paper, paper_plan):
    # a random walk of tries against one Px4Tracks: moves of any waypoint (the first and the last
    # interior ones, several at once), holds added and taken away, short legs that change a radius,
    # the same path again, another length; each answered as _worst answers the whole track (a cache
    # that missed a leg a change reaches would answer the path before it)
    from habc_mission.mission.flown_track import Px4Tracks, _worst
    from habc_mission.mission.items import track_model

    model = track_model("px4", paper.flight, integrator_m_s2=(0.3, 0.1))
    p = np.asarray(paper_plan.waypoints, float)
    assert len(p) >= 5
    tracks, rng = Px4Tracks(paper, 1.0, model), np.random.default_rng(3)
    holds: set[int] = set()
    kinds = ["move", "moves", "hold", "short", "same", "longer"]
    for step in range(60):
        kind = kinds[step % len(kinds)] if step < len(kinds) else rng.choice(kinds)
        q = p.copy()
        if kind == "move":
            q[rng.integers(1, len(q) - 1)] += rng.normal(0.0, 0.05, 2)
        elif kind == "moves":
            q[rng.choice(np.arange(1, len(q) - 1), 2, replace=False)] += rng.normal(0.0, 0.05, (2, 2))
        elif kind == "hold":
            holds ^= {int(rng.integers(1, len(q) - 1))}
        elif kind == "short":  # a leg shorter than PX4_SHORT_LEG_RADII radii: both ends take the held radius
            i = int(rng.integers(1, len(q) - 1))
            q[i] = q[i + 1] + 0.3 * (q[i] - q[i + 1]) / np.hypot(*(q[i] - q[i + 1]))
        elif kind == "longer":
            q = np.vstack([q[:2], (q[1] + q[2]) / 2.0, q[2:]])
        reject_at = -math.inf if rng.random() < 0.5 else float(_worst(paper, q, 1.0, holds, model)[0]) - 0.01
        got, want = tracks.worst(q, holds, reject_at=reject_at), _worst(paper, q, 1.0, holds, model)
        assert got is not None, (step, kind)  # its clearance is above reject_at
        assert got[0] == want[0] and got[1] == want[1] and np.array_equal(got[2], want[2]), (step, kind)
        if tracks.worst(q, holds, reject_at=want[0]) is not None:  # at most reject_at: dropped
            pytest.fail(f"step {step} ({kind}): a try at the rejection level was kept")
        if kind != "longer" and rng.random() < 0.7:
            p = q  # the walk goes on from the try (the base moves with it)
