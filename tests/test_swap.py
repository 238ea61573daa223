"""habc_mission.swap: the monitor against a simulated flight (the vehicle follows the path it has)."""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from habc_mission import pipeline
from habc_mission.events import events_from_dict
from habc_mission.geometry import path_length_m
from habc_mission.mission.items import track_model
from habc_mission.popup import popup_events
from habc_mission.inflight import point_at
from habc_mission.planning.plan import PlannerSettings, plan
from habc_mission.replan import ReplanSettings, progress_along
from habc_mission.scenario import resolve
from habc_mission.swap import (MAX_UPLOAD_ATTEMPTS, REFUSED_MARGIN_GROWTH, SETTLE_S, Brake, Hold, ReturnHome, SwapMonitor,
                              Upload)

DT_S = 0.2


@pytest.fixture(scope="module")
def paper():
    scenario = resolve("paper", "case1")[0]
    return scenario, np.asarray(plan(scenario, "case1", PlannerSettings(), seed=1).waypoints)


def zone_on(path, fraction, radius=0.35, name="popup"):
    p = np.asarray(path)
    c = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(p, axis=0).T))])
    s = fraction * c[-1]
    return {"name": name, "circle": {"center": [float(np.interp(s, c, p[:, 0])), float(np.interp(s, c, p[:, 1]))],
                                     "radius": radius}}


def fly(monitor, *, speed=1.0, fail_uploads=0, limit_s=60.0):
    """Fly the monitor's path at ``speed``, turning at once; carry out its actions."""
    position, t, track, actions = monitor.path[0].copy(), 0.0, [], []
    flying = monitor.path
    stopped = False
    while t < limit_s:
        fraction, ahead = progress_along(flying, position)
        step = ahead[0] - position
        distance = float(np.hypot(*step))
        velocity = np.zeros(2) if stopped or distance < 1e-9 else step / distance * speed
        for action in monitor.on_sample(t, position, velocity):
            actions.append(action)
            if isinstance(action, Upload):
                ok = fail_uploads == 0
                fail_uploads = max(0, fail_uploads - 1)
                actions.extend(monitor.on_upload(ok, t))
                if ok:
                    flying, stopped = np.asarray(action.path), False
                elif isinstance(actions[-1], Brake):
                    stopped = True
            elif isinstance(action, Brake):
                stopped = True
            elif isinstance(action, (ReturnHome, Hold)):
                return track, actions
        track.append((t, *position))
        if distance < 1e-6 and len(ahead) == 1:
            break
        if not stopped:
            position = position + velocity * DT_S if distance > speed * DT_S else ahead[0].copy()
        t += DT_S
    return track, actions


def test_a_popup_zone_is_flown_round_without_a_brake(paper):
    scenario, path = paper
    events = events_from_dict({"events": [{"at_fraction": 0.1, "action": "add", "zone": zone_on(path, 0.4)}]},
                              scenario)
    monitor = SwapMonitor(scenario, path, events)
    track, actions = fly(monitor)
    assert [type(a) for a in actions] == [Upload]
    t, xy = np.array([r[0] for r in track]), np.array([r[1:] for r in track])
    assert np.allclose(xy[-1], path[-1])
    (entry,) = monitor.report(t, xy, verify_margin_m=0.1)
    assert entry["passed"] and entry["clearance_after_m"] >= 0.1 and not entry["braked"]
    assert entry["brake_avoidable"] is None  # no brake to judge
    assert entry["replan_s"] > 0 and entry["swap_s"] is not None and entry["swap_s"] <= 1.0


def test_a_refused_upload_brakes_then_retries(paper):
    scenario, path = paper
    events = events_from_dict({"events": [{"at_fraction": 0.1, "action": "add", "zone": zone_on(path, 0.4)}]},
                              scenario)
    monitor = SwapMonitor(scenario, path, events)
    track, actions = fly(monitor, fail_uploads=1)
    assert [type(a) for a in actions] == [Upload, Brake, Upload]
    (entry,) = monitor.report(*zip(*[(r[0], r[1:]) for r in track]), verify_margin_m=0.1)
    assert entry["passed"] and entry["braked"]


def test_uploads_that_keep_failing_return_home_along_a_clear_path(paper):
    scenario, path = paper
    events = events_from_dict({"events": [{"at_fraction": 0.1, "action": "add", "zone": zone_on(path, 0.4)}]},
                              scenario)
    monitor = SwapMonitor(scenario, path, events)
    _, actions = fly(monitor, fail_uploads=MAX_UPLOAD_ATTEMPTS)
    assert isinstance(actions[-1], ReturnHome) and np.allclose(actions[-1].path[-1], path[0])


def test_a_zone_that_swallows_the_goal_returns_home(paper):
    scenario, path = paper
    swallow = {"name": "big", "circle": {"center": list(map(float, path[-1])), "radius": 0.5}}
    events = events_from_dict({"events": [{"at_fraction": 0.2, "action": "add", "zone": swallow}]}, scenario)
    _, actions = fly(SwapMonitor(scenario, path, events))
    # the way back is planned from rest: a moving vehicle brakes first
    assert [type(a) for a in actions] == [Brake, ReturnHome], actions
    assert all("covers the goal" in a.reason for a in actions)


def length_m(path) -> float:
    return float(np.sum(np.hypot(*np.diff(np.asarray(path), axis=0).T)))


def test_a_brake_from_the_latency_allowed_for_is_avoidable(paper):
    """A latency so long that the vehicle would reach the zone's margin before the swap: it brakes,
    and the report says an instant swap would have flown round (brake_avoidable)."""
    scenario, path = paper
    at = 0.4 - 3.0 / length_m(path)  # the zone 3 m of path ahead
    events = events_from_dict({"events": [{"at_fraction": at, "action": "add", "zone": zone_on(path, 0.4)}]}, scenario)
    monitor = SwapMonitor(scenario, path, events, settings=ReplanSettings(swap_latency_s=3.0))
    track, actions = fly(monitor)
    assert isinstance(actions[0], Brake) and "before a new mission can take effect" in actions[0].reason
    (entry,) = monitor.report(*zip(*[(r[0], r[1:]) for r in track]), verify_margin_m=0.1)
    assert entry["braked"] and entry["brake_avoidable"] is True and entry["passed"]


def test_a_zone_inside_the_stopping_distance_is_an_unavoidable_brake(paper):
    scenario, path = paper
    at = 0.4 - 0.5 / length_m(path)  # the zone's margin under the vehicle: no swap could fly round
    events = events_from_dict({"events": [{"at_fraction": at, "action": "add", "zone": zone_on(path, 0.4)}]}, scenario)
    monitor = SwapMonitor(scenario, path, events, settings=ReplanSettings(swap_latency_s=0.0))
    track, actions = fly(monitor)
    assert isinstance(actions[0], Brake)
    (entry,) = monitor.report(*zip(*[(r[0], r[1:]) for r in track]), verify_margin_m=0.1)
    assert entry["braked"] and entry["brake_avoidable"] is False


def test_two_zones_in_quick_succession_and_one_lifted(paper):
    scenario, path = paper
    events = events_from_dict({"events": [
        {"at_fraction": 0.1, "action": "add", "zone": zone_on(path, 0.4)},
        {"at_fraction": 0.12, "action": "add", "zone": zone_on(path, 0.7, radius=0.3, name="second")},
        {"at_fraction": 0.5, "action": "remove", "zone": {"name": "popup"}}]}, scenario)
    monitor = SwapMonitor(scenario, path, events)
    track, actions = fly(monitor)
    assert [type(a) for a in actions] == [Upload, Upload, Upload]
    t, xy = np.array([r[0] for r in track]), np.array([r[1:] for r in track])
    entries = monitor.report(t, xy, verify_margin_m=0.1)
    assert [e["action"] for e in entries] == ["add", "add", "remove"]
    assert all(e["passed"] for e in entries if e["action"] == "add")


def test_a_slow_vehicle_flying_its_mission_is_planned_at_the_cruise_speed_along_its_path(paper):
    """Just resumed after a brake, a vehicle drifts a few cm/s in any direction; in AUTO it then flies
    its path at the cruise speed while the new mission goes up: the replan takes that, not the drift."""
    scenario, path = paper
    monitor = SwapMonitor(scenario, path, ())
    leg = (path[1] - path[0]) / np.hypot(*(path[1] - path[0]))
    here = path[0] + 0.5 * leg
    cruise = scenario.flight.speed_m_s
    assert np.allclose(monitor.planning_velocity(here, (-0.05, 0.11)), cruise * leg)
    assert np.allclose(monitor.planning_velocity(here, (0.0, 0.0)), cruise * leg)
    fast_off_path = (0.9 * cruise, 0.0)  # as fast as that, its velocity is what it flies (an old swap's fly-on)
    assert np.allclose(monitor.planning_velocity(here, fast_off_path), fast_off_path)
    monitor.waiting = True  # braked, waiting to stop: at rest it stays at rest
    assert np.allclose(monitor.planning_velocity(here, (0.0, 0.0)), (0.0, 0.0))


def test_a_zone_ahead_of_a_vehicle_at_rest_in_its_mission_brakes_when_the_swap_is_slow(paper):
    """At rest in AUTO (a brake just resumed), with a 3 s swap: it would fly 3 m of its path into the
    zone 2 m ahead before the new mission took effect, so it brakes (it had planned from rest)."""
    scenario, path = paper
    length = length_m(path)
    at = 0.4 - 2.0 / length
    events = events_from_dict({"events": [{"at_fraction": at, "action": "add", "zone": zone_on(path, 0.4)}]}, scenario)
    monitor = SwapMonitor(scenario, path, events, settings=ReplanSettings(swap_latency_s=3.0))
    monitor.on_sample(0.0, path[0], (0.0, 0.0))
    here = point_at(path, at * length + 0.01)  # on the first leg (4.5 m): the distance flown is the path's
    actions = monitor.on_sample(1.0, here, (0.0, 0.0))
    assert len(actions) == 1 and isinstance(actions[0], Brake), actions
    assert "before a new mission can take effect" in actions[0].reason


def test_a_braked_vehicle_is_replanned_only_once_it_stays_stopped(paper):
    """Past its stop and coming back (the emulator's BRAKE), a vehicle is slower than STOPPED_M_S for
    a moment at the turn: the replan waits until it has been that slow for SETTLE_S."""
    scenario, path = paper
    at = 0.4 - 0.5 / length_m(path)  # the zone's margin under the vehicle: it brakes
    events = events_from_dict({"events": [{"at_fraction": at, "action": "add", "zone": zone_on(path, 0.4)}]}, scenario)
    monitor = SwapMonitor(scenario, path, events, settings=ReplanSettings(swap_latency_s=0.0))
    leg = (path[1] - path[0]) / np.hypot(*(path[1] - path[0]))
    monitor.on_sample(0.0, path[0], leg)
    here = point_at(path, at * length_m(path) + 0.01)
    assert isinstance(monitor.on_sample(1.0, here, leg)[0], Brake)
    assert monitor.on_sample(1.1, here, 0.05 * leg) == []  # the turn of the overshoot
    assert monitor.on_sample(1.2, here - 0.03 * leg, -0.3 * leg) == []  # coming back
    t = 1.3
    while t < 1.3 + SETTLE_S - 1e-9:
        assert monitor.on_sample(t, here - 0.05 * leg, (0.0, 0.0)) == [], t
        t += 0.1
    (action,) = monitor.on_sample(t, here - 0.05 * leg, (0.0, 0.0))
    assert isinstance(action, Upload) and np.allclose(action.path[0], here - 0.05 * leg)  # from where it stopped


def test_a_late_swap_replans_from_where_the_vehicle_is_and_brakes_only_where_that_replan_must(paper):
    """A swap that runs late (the machine's load), its way on no longer clear: given where the vehicle
    is now, the monitor replans from there as for an event and brakes only if that replan says so
    (issue 14: inside the zone's margin or unable to stop before it); without a state, it brakes."""
    scenario, path = paper
    length = length_m(path)
    at = 0.4 - 3.0 / length  # the zone 3 m of path ahead when it appears
    events = events_from_dict({"events": [{"at_fraction": at, "action": "add", "zone": zone_on(path, 0.4)}]}, scenario)
    leg = (path[1] - path[0]) / np.hypot(*(path[1] - path[0]))

    def late_monitor():
        monitor = SwapMonitor(scenario, path, events, settings=ReplanSettings(swap_latency_s=0.2))
        monitor.on_sample(0.0, path[0], leg)
        here = point_at(path, at * length + 0.01)
        (first,) = monitor.on_sample(1.0, here, leg)
        assert isinstance(first, Upload)
        return monitor

    # 0.5 m on along its path (the late making's fly-on), the zone still 2.5 m ahead: flown round
    monitor = late_monitor()
    on = point_at(path, at * length + 0.5)
    (action,) = monitor.on_late(1.5, "late", vehicle=(on, leg * scenario.flight.speed_m_s))
    assert isinstance(action, Upload) and np.allclose(action.path[0], on), action
    assert not monitor.records[0].braked
    # already inside the zone's margin: that replan brakes, and the brake is recorded
    monitor = late_monitor()
    inside = point_at(path, 0.4 * length - 0.4)
    (action,) = monitor.on_late(2.0, "late", vehicle=(inside, leg * scenario.flight.speed_m_s))
    assert isinstance(action, Brake) and "margin" in action.reason, action
    assert monitor.records[0].braked and monitor.waiting
    # no state to replan from: brake, then replan at rest, as before
    monitor = late_monitor()
    (action,) = monitor.on_late(1.5, "late")
    assert isinstance(action, Brake) and monitor.waiting


def test_a_zone_whose_replan_brakes_is_not_avoided_by_the_mission_before_it(paper):
    """A second zone whose replan brakes (its margin within the stopping distance): the vehicle,
    braking, still moves along the first zone's new mission, which was planned without the
    second zone; that is no swap for the second zone (its swap time, from which the live guard and
    the report hold the track to it, stays open until a mission made after it)."""
    scenario, path = paper
    events = events_from_dict({"events": [{"at_fraction": 0.1, "action": "add", "zone": zone_on(path, 0.4)}]}, scenario)
    monitor = SwapMonitor(scenario, path, events)
    track, actions = fly(monitor, limit_s=4.0)  # round the first zone, on its new mission
    assert [type(a) for a in actions] == [Upload] and monitor.records[0].swap_s is not None
    t, x, y = track[-1]
    position = np.array([x, y])
    _, ahead = progress_along(monitor.path, position)
    heading = (ahead[0] - position) / float(np.hypot(*(ahead[0] - position)))
    # a second zone 0.45 m ahead on that mission's leg: inside the stopping distance, the replan brakes
    centre = position + 0.45 * heading
    second = events_from_dict({"events": [{"at_s": 0.0, "action": "add", "zone": {
        "name": "second", "circle": {"center": [float(centre[0]), float(centre[1])], "radius": 0.1}}}]}, scenario)[0]
    monitor.events = monitor.events + (replace(second, index=len(monitor.events)),)
    actions = monitor.on_sample(t + DT_S, position, heading)
    assert [type(a) for a in actions] == [Brake], actions
    for k in range(1, 4):  # slowing down along the first new mission's leg
        monitor.on_sample(t + (k + 1) * DT_S, position + 0.05 * k * heading, 0.5 * heading)
    assert monitor.records[1].braked and monitor.records[1].swap_s is None


def test_a_path_the_builder_refused_is_replanned_with_a_wider_margin(paper):
    # the same margin gives the same path, refused again (PX4's swing past a bend): the retry from
    # rest keeps REFUSED_MARGIN_GROWTH more of it; an upload that failed otherwise keeps the margin
    scenario, path = paper
    events = events_from_dict({"events": [{"at_s": 0.0, "action": "add", "zone": zone_on(path, 0.4)}]}, scenario)
    for refused, margin in ((True, (1.0 + REFUSED_MARGIN_GROWTH) * scenario.margin_m), (False, scenario.margin_m)):
        monitor = SwapMonitor(scenario, path, events)
        heading = (path[1] - path[0]) / float(np.hypot(*(path[1] - path[0])))
        (upload,) = monitor.on_sample(0.0, path[0], heading)
        assert isinstance(upload, Upload) and monitor.pending.margin_m == scenario.margin_m
        assert [type(a) for a in monitor.on_upload(False, 0.1, refused=refused)] == [Brake]
        at = path[0] + 0.3 * heading
        actions = [a for k in range(6) for a in monitor.on_sample(0.2 + 0.2 * k, at, (0.0, 0.0))]
        assert [type(a) for a in actions] == [Upload]
        assert monitor.pending.margin_m == pytest.approx(margin)
        assert monitor.pending.min_clearance_m >= margin - 1e-9


def replanning_at_the_start(paper):
    """(a monitor whose zone, known at once, had it replan at the start, the unit heading there)."""
    scenario, path = paper
    events = events_from_dict({"events": [{"at_s": 0.0, "action": "add", "zone": zone_on(path, 0.4)}]}, scenario)
    monitor = SwapMonitor(scenario, path, events)
    heading = (path[1] - path[0]) / float(np.hypot(*(path[1] - path[0])))
    (upload,) = monitor.on_sample(0.0, path[0], heading)
    assert isinstance(upload, Upload)
    return monitor, heading


def test_a_path_the_builder_refused_in_flight_is_replanned_from_where_the_vehicle_is(paper):
    # not a brake: the replan from the vehicle's state then, with the margin wider for each refusal in
    # a row; nothing went up, so no upload attempt is counted
    scenario, path = paper
    monitor, heading = replanning_at_the_start(paper)
    for k in (1, 2):
        at = path[0] + 0.1 * k * heading
        (again,) = monitor.on_refused(0.1 * k, (at, heading))
        assert isinstance(again, Upload) and np.allclose(again.path[0], at)
        assert monitor.pending.margin_m == pytest.approx((1.0 + k * REFUSED_MARGIN_GROWTH) * scenario.margin_m)
        assert monitor.attempts == 0 and not monitor.waiting
    monitor.on_upload(True, 0.3)
    assert monitor.refusals == 0


def test_a_path_the_builder_refused_while_the_vehicle_is_held_is_replanned_at_rest_with_a_wider_margin(paper):
    # held (the watchdog braked while the refused mission was made): Brake, then the replan once at
    # rest with the margin wider, as in flight, and no upload attempt counted (on main: a failed upload)
    scenario, path = paper
    monitor, heading = replanning_at_the_start(paper)
    assert [type(a) for a in monitor.on_refused(0.1)] == [Brake]
    assert monitor.attempts == 0 and monitor.waiting and monitor.records[0].braked
    at = path[0] + 0.3 * heading
    actions = [a for k in range(6) for a in monitor.on_sample(0.2 + 0.2 * k, at, (0.0, 0.0))]
    assert [type(a) for a in actions] == [Upload] and np.allclose(actions[0].path[0], at)
    assert monitor.pending.margin_m == pytest.approx((1.0 + REFUSED_MARGIN_GROWTH) * scenario.margin_m)
    assert monitor.attempts == 0


def test_where_the_latency_allowed_for_leaves_no_first_leg_the_swap_as_measured_is_planned_for():
    # PX4 pop-up campaign, paper case11 seed 10 at 30 %: allowed 0.74 s (1.25 x the 0.51 s a swap
    # measured, plus a position period), the first leg cut 0.140 m into a margin and it braked; an
    # instant swap needed none (brake_avoidable). Planned for the swap as measured, it flies round.
    scenario = resolve("paper", "case11")[0]
    planned = pipeline.plan_case(scenario, "case11", seed=10)
    prepared = pipeline.prepare(scenario, planned, autopilot="px4")
    path = np.asarray(prepared.flown_plan.waypoints, float)
    (event,) = popup_events(scenario, planned.waypoints, fraction=0.3, ahead_m=3.0, radius_m=0.35)
    position = point_at(path, event.at_fraction * path_length_m(path))
    ahead = progress_along(path, position)[1][0] - position
    velocity = ahead / float(np.hypot(*ahead)) * prepared.world.flight.speed_m_s
    px4 = ReplanSettings(swap_latency_s=0.74, rejoin_line=True, track_model=track_model("px4", prepared.world.flight))
    outcomes = {}
    for quick in (None, 0.51):
        monitor = SwapMonitor(prepared.world, path, (replace(event, at_fraction=None, at_s=0.0),), settings=px4, seed=10)
        monitor.quick_latency_s = quick
        outcomes[quick] = monitor.on_sample(0.0, position, velocity)
    assert [type(a) for a in outcomes[None]] == [Brake] and "first leg would cut" in outcomes[None][0].reason
    assert [type(a) for a in outcomes[0.51]] == [Upload], outcomes[0.51]
    assert monitor.pending.swap_latency_s == pytest.approx(0.51) and monitor.pending.first_leg_clearance_m >= 0
