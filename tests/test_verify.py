"""Flight verification: clearance of the track as a polyline, verdict, cross-track deviation, report."""
from __future__ import annotations

import json
from types import SimpleNamespace

import numpy as np
import pytest

from habc_mission.errors import ClearanceViolation, InputError
from habc_mission.frames import e7_to_local, local_to_geodetic
from habc_mission.mission.corner_cut import predicted_track
from habc_mission.mission.items import mission_path_m, plan_to_mission
from habc_mission.planning.plan import Plan
from habc_mission.scenario import scenario_from_dict
from habc_mission.verify import DEFAULT_VERIFY_MARGIN_FRACTION, Track, clearance_series_m, cross_track_m, \
    require_clear, verify_track

ORIGIN = {"lat": -35.363261, "lon": 149.165230, "alt": 584.0}


def two_blocks():
    """Blocks "west" (x 0..2) and "east" (x 6..8), both y 0..2; margin 0.2 m, 1 m/s."""
    return scenario_from_dict({
        "name": "blocks", "origin": ORIGIN, "bounds": {"min": [-5.0, -5.0], "max": [12.0, 10.0]},
        "flight": {"altitude": 2.0, "speed": 1.0, "margin": 0.2, "acceptance_radius": 0.2},
        "obstacles": [{"name": "west", "polygon": [[0, 0], [2, 0], [2, 2], [0, 2]]},
                      {"name": "east", "polygon": [[6, 0], [8, 0], [8, 2], [6, 2]]}],
        "cases": [{"id": "a", "start": [-1.0, -1.0], "goal": [9.0, -1.0]}],
    })


def make_plan(waypoints, margin=0.2) -> Plan:
    p = np.asarray(waypoints, float)
    length = float(np.sum(np.hypot(*np.diff(p, axis=0).T)))
    return Plan(scenario="blocks", case="a", algorithm="test", seed=0, waypoints=tuple(map(tuple, p)),
                length_m=length, min_clearance_m=margin, feasible=True, runtime_s=0.0, convergence=(),
                margin_m=margin, shortcut=False, unshortened_length_m=length)


PLAN_PATH = [(-1.0, -1.0), (9.0, -1.0)]  # 1 m south of both blocks


def track_along(points, speed=1.0, step=0.05, dy=0.0):
    """Samples every ``step`` metres along a polyline, y shifted by ``dy``, at ``speed``."""
    p = np.asarray(points, float)
    out = [p[0]]
    for a, b in zip(p[:-1], p[1:]):
        n = max(int(np.ceil(np.hypot(*(b - a)) / step)), 1)
        out.extend(a + (b - a) * t for t in np.linspace(0, 1, n + 1)[1:])
    xy = np.array(out)
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(xy, axis=0).T))])
    return Track(t_s=s / speed, x_m=xy[:, 0], y_m=xy[:, 1] + dy, alt_m=np.full(len(xy), 2.0))


def test_clear_track_passes():
    report = verify_track(two_blocks(), make_plan(PLAN_PATH), track_along(PLAN_PATH))
    assert report.passed and report.violations == []
    assert report.verify_margin_m == pytest.approx(0.1)
    assert report.min_clearance_m == pytest.approx(1.0)
    assert set(report.clearance_by_obstacle_m) == {"west", "east"}
    assert require_clear(report) is report
    assert "PASS" in report.summary()


def test_track_through_an_obstacle_fails_naming_it():
    detour = [(-1.0, -1.0), (7.0, -1.0), (7.0, 1.0), (9.0, -1.0)]  # pokes into "east"
    report = verify_track(two_blocks(), make_plan(PLAN_PATH), track_along(detour))
    assert not report.passed and report.violations == ["east"]
    assert report.nearest_obstacle == "east" and report.min_clearance_m == 0.0
    assert report.clearance_by_obstacle_m["west"] == pytest.approx(1.0)
    with pytest.raises(ClearanceViolation, match="east") as error:
        require_clear(report)
    assert error.value.exit_code == 4
    assert "east" in report.summary() and "FAIL" in report.summary()


def test_the_track_is_a_line_not_just_its_samples():
    # two samples either side of "west": no sample is near it, the segment between crosses it
    track = Track(t_s=[0.0, 1.0], x_m=[-1.0, 3.0], y_m=[1.0, 1.0], alt_m=[2.0, 2.0])
    report = verify_track(two_blocks(), make_plan(PLAN_PATH), track)
    assert clearance_series_m(two_blocks(), track).min() >= 1.0
    assert not report.passed and "west" in report.violations


def test_entering_the_verify_margin_fails_even_outside_the_obstacle():
    close = [(-1.0, -0.05), (9.0, -0.05)]  # 5 cm from both blocks, verify margin 10 cm
    report = verify_track(two_blocks(), make_plan(PLAN_PATH), track_along(close))
    assert not report.passed and sorted(report.violations) == ["east", "west"]
    assert verify_track(two_blocks(), make_plan(PLAN_PATH), track_along(close), margin_m=0.04).passed


def test_cross_track_deviation_of_a_known_offset_track():
    report = verify_track(two_blocks(), make_plan(PLAN_PATH), track_along(PLAN_PATH, dy=-0.3))
    assert report.max_cross_track_m == pytest.approx(0.3, abs=1e-9)
    assert cross_track_m(PLAN_PATH, track_along(PLAN_PATH, dy=0.25)) == pytest.approx(0.25)


def test_lengths_and_durations():
    report = verify_track(two_blocks(), make_plan(PLAN_PATH), track_along(PLAN_PATH, speed=0.5))
    assert report.planned_length_m == pytest.approx(10.0)
    assert report.flown_length_m == pytest.approx(10.0)
    assert report.planned_duration_s == pytest.approx(10.0)  # at the scenario's 1 m/s
    assert report.flown_duration_s == pytest.approx(20.0)
    assert report.samples == len(track_along(PLAN_PATH))


@pytest.mark.parametrize("speed_m_s, noted", [(1.0, False), (1.4, False), (4.4, True)])
def test_legs_flown_well_above_the_missions_speed_get_a_note(speed_m_s, noted):
    # real ArduPilot flew a second mission at WPNAV_SPEED, 4.4 m/s where the mission set 1 m/s
    report = verify_track(two_blocks(), make_plan(PLAN_PATH), track_along(PLAN_PATH, speed=speed_m_s))
    assert report.passed
    assert any("did not take the mission's speed" in note for note in report.notes) is noted
    if noted:
        assert f"{speed_m_s:.1f} m/s on average" in report.summary()


def test_legs_duration_runs_from_leaving_the_start_to_reaching_the_goal():
    legs = track_along(PLAN_PATH, speed=0.5)  # 10 m at 0.5 m/s
    climb = Track(t_s=np.arange(0.0, 5.0, 0.1), x_m=np.full(50, -1.0), y_m=np.full(50, -1.0),
                  alt_m=np.linspace(0.0, 2.0, 50))  # 5 s of takeoff at the start
    after = Track(t_s=legs.t_s + 5.0, x_m=legs.x_m, y_m=legs.y_m, alt_m=legs.alt_m)
    landing = Track(t_s=after.t_s[-1] + np.arange(0.1, 3.0, 0.1), x_m=np.full(29, 9.0), y_m=np.full(29, -1.0),
                    alt_m=np.linspace(2.0, 0.0, 29))
    track = Track(*(np.concatenate([getattr(a, f) for a in (climb, after, landing)])
                    for f in ("t_s", "x_m", "y_m", "alt_m")))
    report = verify_track(two_blocks(), make_plan(PLAN_PATH), track)
    # 0.2 m acceptance radius at each end: the legs are 9.6 m of the 10 m at 0.5 m/s
    assert report.legs_duration_s == pytest.approx(9.6 / 0.5, abs=0.15)
    assert report.flown_duration_s == pytest.approx(5.0 + 20.0 + 2.9, abs=0.15)
    short = track.between(end_s=10.0)  # never reached the goal
    assert np.isnan(verify_track(two_blocks(), make_plan(PLAN_PATH), short).legs_duration_s)


def test_scale_scales_the_map_and_the_default_margin():
    scenario, plan = two_blocks(), make_plan(PLAN_PATH)
    big_track = track_along([(x * 10, y * 10) for x, y in PLAN_PATH], step=0.5)
    report = verify_track(scenario, plan, big_track, scale=10)
    assert report.passed and report.verify_margin_m == pytest.approx(10 * 0.2 * DEFAULT_VERIFY_MARGIN_FRACTION)
    assert report.min_clearance_m == pytest.approx(10.0)
    assert report.planned_length_m == pytest.approx(100.0)
    assert report.to_json()["scale"] == 10


def test_track_from_telemetry_round_trips_through_the_geodesy():
    scenario = two_blocks()
    x, y = np.array([0.0, 3.0, -2.5]), np.array([-1.0, 4.0, 0.5])
    lat, lon, _ = local_to_geodetic(x, y, scenario.origin)
    track = Track.from_geodetic([0.0, 0.1, 0.2], lat, lon, [1.0, 2.0, 2.0], scenario.origin)
    assert track.x_m == pytest.approx(x, abs=1e-6) and track.y_m == pytest.approx(y, abs=1e-6)
    messages = [SimpleNamespace(time_boot_ms=1000 + 100 * i, lat=int(round(la * 1e7)), lon=int(round(lo * 1e7)),
                                relative_alt=2000) for i, (la, lo) in enumerate(zip(lat, lon))]
    no_fix = SimpleNamespace(time_boot_ms=900, lat=0, lon=0, relative_alt=0)
    telemetry = Track.from_global_position_int([no_fix] + messages, scenario.origin)
    assert telemetry.t_s == pytest.approx([1.0, 1.1, 1.2])
    assert telemetry.x_m == pytest.approx(x, abs=0.01) and telemetry.y_m == pytest.approx(y, abs=0.01)
    assert telemetry.alt_m == pytest.approx([2.0, 2.0, 2.0])


def test_report_json_is_serialisable_with_every_field():
    report = verify_track(two_blocks(), make_plan(PLAN_PATH), track_along(PLAN_PATH))
    data = json.loads(json.dumps(report.to_json()))
    for key in ("passed", "verify_margin_m", "min_clearance_m", "nearest_obstacle", "clearance_by_obstacle_m",
                "violations", "max_cross_track_m", "planned_length_m", "flown_length_m",
                "planned_duration_s", "flown_duration_s", "samples", "legs_duration_s"):
        assert key in data
    assert data["passed"] is True and data["clearance_by_obstacle_m"]["east"] == pytest.approx(1.0)


def test_predicted_cut_fails_verification_and_the_placement_or_a_hold_fixes_it():
    """The corner-cut model and the verdict agree: a sharp bend 0.21 m from a block, flown
    without a stop, cuts into the verify margin; with a hold there, it does not; and neither does
    the track of the mission's waypoints, placed for the flown track without a hold."""
    scenario = two_blocks()
    bend = [(-2.0, -0.21), (2.21, -0.21), (2.21, 4.0)]
    plan = make_plan(bend)
    s, cut_track = predicted_track(bend, 1.0)
    flown = Track(t_s=s, x_m=cut_track[:, 0], y_m=cut_track[:, 1], alt_m=np.full(len(s), 2.0))
    assert not verify_track(scenario, plan, flown).passed
    s, held_track = predicted_track(bend, 1.0, stops=(1,))
    flown = Track(t_s=s, x_m=held_track[:, 0], y_m=held_track[:, 1], alt_m=np.full(len(s), 2.0))
    assert verify_track(scenario, plan, flown).passed
    mission = plan_to_mission(plan, scenario)
    assert mission.holds == ()
    items = [mission.items[q] for q in (mission.waypoint_seqs[0] - 1,) + mission.waypoint_seqs]
    placed = np.column_stack(e7_to_local([it.x for it in items], [it.y for it in items], scenario.origin))
    s, placed_track = predicted_track(placed, 1.0)
    flown = Track(t_s=s, x_m=placed_track[:, 0], y_m=placed_track[:, 1], alt_m=np.full(len(s), 2.0))
    assert verify_track(scenario, plan, flown).passed


def test_between_cuts_the_track_by_time():
    track = track_along([(-1.0, -1.0), (7.0, -1.0), (7.0, 1.0)])  # ends inside "east"
    goal_reached_s = 8.0
    report = verify_track(two_blocks(), make_plan(PLAN_PATH), track.between(end_s=goal_reached_s))
    assert report.passed and report.flown_duration_s == pytest.approx(8.0)
    assert not verify_track(two_blocks(), make_plan(PLAN_PATH), track).passed


def test_zero_margin_tells_touching_from_entering():
    scenario, plan = two_blocks(), make_plan(PLAN_PATH, margin=0.0)
    along_edge = track_along([(-1.0, 0.0), (3.0, 0.0)])  # runs along the south side of "west"
    report = verify_track(scenario, plan, along_edge)
    assert report.verify_margin_m == 0.0 and report.passed and report.min_clearance_m == 0.0
    assert not verify_track(scenario, plan, track_along([(-1.0, 0.5), (3.0, 0.5)])).passed


def test_cross_track_is_measured_on_the_missions_path_and_clearance_on_the_obstacles():
    """A vehicle flying exactly the placed mission, which lies off the plan's path, has no
    cross-track error from what it was told to fly; its clearance is the same either way."""
    scenario = two_blocks()
    bend = [(-2.0, -0.21), (2.21, -0.21), (2.21, 4.0)]
    plan = make_plan(bend)
    mission = plan_to_mission(plan, scenario)
    told = mission_path_m(mission, scenario)
    assert told[0] == pytest.approx(bend[0], abs=0.01) and told[-1] == pytest.approx(bend[-1], abs=0.01)
    off_plan = float(np.max(cross_track_m(bend, track_along(told))))
    assert off_plan > 0.05  # the placement moved the corner waypoint off the plan's path
    on_plan = verify_track(scenario, plan, track_along(told))
    on_mission = verify_track(scenario, plan, track_along(told), mission_path_m=told)
    assert on_plan.cross_track_to == "plan" and on_plan.max_cross_track_m == pytest.approx(off_plan)
    assert on_mission.cross_track_to == "mission" and on_mission.max_cross_track_m < 0.01
    assert on_mission.min_clearance_m == on_plan.min_clearance_m
    assert on_mission.planned_length_m == on_plan.planned_length_m  # the ratio stays against the plan
    with pytest.raises(InputError, match="mission path"):
        verify_track(scenario, plan, track_along(told), mission_path_m=[1.0, 2.0])
