"""habc_mission.inflight through the flight pipeline, against the bundled emulator over a real socket,
on both personalities: a zone swapped round in flight, an upload refused mid-flight (another ground
station holds the vehicle's mission transfer: MAV_MISSION_DENIED), a zone that swallows the goal,
two zones in quick succession, a zone lifted."""
from __future__ import annotations

import contextlib
import threading
import time
from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pytest
from pymavlink import mavutil
from shapely.geometry import LineString, Point

from habc_mission import pipeline
from habc_mission.errors import HabcError, LinkError, NoPathError
from habc_mission.events import events_from_dict
from habc_mission.frames import geodetic_to_local, local_to_geodetic
from habc_mission.geometry import path_is_clear
from habc_mission.inflight import (LATENCY_FACTOR, MAX_LATE_REPLANS, POSITION_PERIOD_S, UPLOAD_DOWNLOADS, InFlight,
                                   Watchdog)
from habc_mission.link.client import open_client
from habc_mission.link.connection import mavlink2
from habc_mission.link.flight import NewMission, Paused, Sample
from habc_mission.link.protocol import FlightEvent
from habc_mission.mission.items import track_model
from habc_mission.popup import point_at
from habc_mission.replan import ReplanSettings
from habc_mission.swap import MAX_REFUSED_REPLANS, Brake, Upload
from habc_mission.swap_policy import ArduPilotSwapPolicy, policy_for
from habc_mission.scenario import Obstacle, circle_to_polygon, resolve

pytestmark = pytest.mark.timeout(240)
PREARM_S = 1.0  # vehicle s before arming (PX4 38 s): the boot is not what these tests fly
SPEEDUP = 5.0  # the swap costs wall time (replan, mission, upload): vehicle time = speed-up x that
AUTOPILOTS = ["ardupilot", "px4"]
# The flights here swap missions against the emulator's clock at SPEEDUP: a wall millisecond of CPU
# lost to another test is SPEEDUP vehicle ms of the swap. The README's test command runs them after
# the rest, one at a time (under pytest-xdist beside other tests' load, a 0.3 s stalled making [px4]
# once flew 0.08 m from 'popup': a fault of the swap under load, kept as issue 14's open problem).
pytestmark = pytest.mark.serial
QUIET_LATENCY_S = 1.0  # vehicle s: above this, the latency measured before the flight says the machine is loaded
# what a brake's line says when the swap itself ran late (inflight.InFlight._too_late, _check_late, the watchdog)
LATE_LINES = ("more than the", "ran past the latency", "to take effect (the replan allowed")
REPLANNED_LATE = "replan from where the vehicle is at"  # inflight.InFlight._late's line


@pytest.fixture(scope="module")
def case1():
    scenario = resolve("paper", "case1")[0]
    return scenario, pipeline.plan_case(scenario, "case1", seed=1)


def zone(plan, fraction, *, radius=0.35, name="popup"):
    c = point_at(np.asarray(plan.waypoints), fraction * plan.length_m)
    return {"name": name, "circle": {"center": [float(c[0]), float(c[1])], "radius": radius}}


def add(plan, at, fraction, **kw):
    return {"at_fraction": at, "action": "add", "zone": zone(plan, fraction, **kw)}


class Flown:
    """What one flight left: the flight (or the error it ended with), the report, the observer, the lines said."""

    def __init__(self):
        self.lines, self.error, self.flight, self.report, self.swap, self.mode, self.armed = [], None, None, None, None, "", None


def fly(scenario, plan, tables, autopilot, *, before_fly=None, on_line=None, proxy=None) -> Flown:
    """Fly ``plan`` with the events ``tables`` through the pipeline on a bundled emulator;
    ``before_fly(emulator)`` once the mission is up, ``on_line(line)`` for every line said;
    ``proxy``: a LossyProxy the client connects through (``proxy.upstream_port`` set to the emulator's)."""
    out = Flown()
    events = events_from_dict({"events": tables}, scenario)
    prepared = pipeline.prepare(scenario, plan, autopilot=autopilot)
    home = pipeline.home_at(prepared.world, prepared.flown_plan.waypoints[0])

    def say(line):
        out.lines.append(line)
        if on_line is not None:
            on_line(line)

    with pipeline.bundled_emulator(autopilot=autopilot, home=home, speedup=SPEEDUP, prearm_delay_s=PREARM_S) as emulator, \
            contextlib.ExitStack() as stack:
        connection = pipeline.emulator_connection(emulator)
        if proxy is not None:
            proxy.upstream_port = emulator.tcp_port
            connection = f"tcp:127.0.0.1:{stack.enter_context(proxy).port}"
        client = stack.enter_context(open_client(connection, timeout_s=30))
        pipeline.upload(client, prepared.mission, say=say)
        out.swap = pipeline.in_flight(client, prepared, events, seed=1, speedup=SPEEDUP, say=say)
        closing = before_fly(emulator) if before_fly is not None else None
        try:
            out.flight = pipeline.fly(client, prepared, timeout_s=pipeline.flight_timeout_s(prepared, speedup=SPEEDUP),
                                      swap=out.swap)
        except HabcError as error:
            out.error, out.flight = error, getattr(error, "flight", None)
            time.sleep(0.5)
            out.mode, out.armed = emulator.vehicle.mode_name, emulator.vehicle.armed
        finally:
            if closing is not None:
                closing.close()  # before the emulator stops
    if out.flight is not None:
        out.report = pipeline.verify(prepared, out.flight, swap=out.swap)
    return out


class OtherGroundStation:
    """A second ground station that keeps a mission upload of its own open (MISSION_COUNT again and
    again, never an item), so the vehicle answers every other upload MAV_MISSION_DENIED, until
    :meth:`release` cancels it (MISSION_ACK OPERATION_CANCELLED, mavlink.io "Canceling Operations")."""

    def __init__(self, port: int):
        self.link = mavutil.mavlink_connection(f"tcp:127.0.0.1:{port}", source_system=200, source_component=190)
        self.holding = threading.Event()
        self.holding.set()
        self.thread = threading.Thread(target=self._hold, daemon=True)
        self.thread.start()

    def _hold(self):
        while self.holding.is_set():
            self.link.mav.mission_count_send(1, 1, 5, mavlink2.MAV_MISSION_TYPE_MISSION)
            time.sleep(0.05)

    def release(self):
        if self.holding.is_set():
            self.holding.clear()
            self.thread.join()
            self.link.mav.mission_ack_send(1, 1, mavlink2.MAV_MISSION_OPERATION_CANCELLED,
                                           mavlink2.MAV_MISSION_TYPE_MISSION)

    def close(self):
        self.release()
        self.link.close()


def zone_clearance(out: Flown, name: str) -> float:
    (record,) = [r for r in out.swap.monitor.records if r.zone.name == name and r.action == "add"]
    t = np.asarray(out.flight.t_s)
    keep = t >= record.known_at_s + (record.swap_s or 0.0)
    track = LineString(np.column_stack([out.flight.x_m, out.flight.y_m])[keep])
    return float(record.zone.geometry.distance(track))


@pytest.mark.parametrize("autopilot", AUTOPILOTS)
def test_a_popup_zone_is_flown_round_without_stopping(case1, autopilot):
    scenario, plan = case1
    emulators = []
    out = fly(scenario, plan, [add(plan, 0.3 - 3.0 / plan.length_m, 0.3)], autopilot, before_fly=emulators.append)
    assert out.error is None, out.lines
    # what the monitor takes the vehicle to fly after the swap (later replans predict it along
    # it) is the mission on the vehicle, its waypoints as the builder placed them, not the replanned path
    told = [it for it in emulators[0].vehicle.store.items() if it.command == mavlink2.MAV_CMD_NAV_WAYPOINT and it.seq > 0]
    origin = out.swap.world.origin
    waypoints = np.array([geodetic_to_local(it.x / 1e7, it.y / 1e7, origin)[:2] for it in told], float)
    assert np.allclose(out.swap.monitor.path[-len(waypoints):], waypoints, atol=1e-3), (out.swap.monitor.path, waypoints,
                                                                                         out.lines)
    assert out.report.passed, out.report.summary()
    (entry,) = out.report.events
    assert entry["passed"] and entry["clearance_after_m"] >= out.report.verify_margin_m
    assert 0 < entry["replan_s"] < 1.0 and entry["upload_s"] is not None and entry["swap_s"] is not None
    brakes = [line for line in out.lines if ": brake: " in line]
    assert entry["braked"] == bool(brakes), out.lines
    # No brake where the vehicle could have flown round: a brake is allowed only where even an instant
    # swap would have braked (the report's brake_avoidable), or where the machine's load made the swap
    # slow: the replan and its mission ran past the latency allowed for (the line says so), or the
    # latency measured before the flight was so long (a quiet machine measures 0.2-0.8 vehicle s at
    # this speed-up) that the replan, planning from where the vehicle is then, found no first leg.
    # (a late swap whose way on was no longer clear replans from where the vehicle is: a brake then
    # is that replan's, after a swap the load made late)
    loaded = out.swap.latency_s > QUIET_LATENCY_S or any(REPLANNED_LATE in line for line in out.lines)
    assert not brakes or entry["brake_avoidable"] is False or loaded or all(
        any(late in line for late in LATE_LINES) for line in brakes), out.lines
    # a brake before the upload (too late) still ends in one swap; one after a swap, or a late swap's
    # replan from where the vehicle is, may add another
    replanned_late = sum(REPLANNED_LATE in line for line in out.lines)
    assert 1 <= len(out.swap.swaps) <= 1 + len(brakes) + replanned_late, out.lines
    # the flown track went round the zone: verified against the map and the zone, from telemetry
    assert zone_clearance(out, "popup") >= out.report.verify_margin_m


@pytest.mark.parametrize("autopilot", AUTOPILOTS)
def test_an_upload_refused_mid_flight_brakes_then_retries_and_flies_on(case1, autopilot):
    scenario, plan = case1
    other = {}

    def on_line(line):
        if "did not reach the vehicle" in line:
            other["gcs"].release()

    out = fly(scenario, plan, [add(plan, 0.3 - 3.0 / plan.length_m, 0.3)], autopilot,
              before_fly=lambda emulator: other.setdefault("gcs", OtherGroundStation(emulator.tcp_port)),
              on_line=on_line)
    assert out.error is None, out.lines
    refused = [line for line in out.lines if "did not reach the vehicle" in line]
    # ArduPilot denies a second uploader (MissionItemProtocol.cpp:64-72); PX4 tells it nothing and asks
    # the first for item 0 again (mavlink_mission.cpp:993-998; tests/sitl/test_mission_conformance.py)
    why = "DENIED" if autopilot == "ardupilot" else "no answer to MISSION_COUNT"
    assert len(refused) == 1 and why in refused[0], out.lines
    assert any(line.split(": ")[1] == "brake" for line in out.lines if line.startswith("t=")), out.lines
    (entry,) = out.report.events
    assert entry["braked"] and entry["passed"] and out.report.passed, out.report.summary()
    assert zone_clearance(out, "popup") >= out.report.verify_margin_m


@pytest.mark.parametrize("autopilot", AUTOPILOTS)
def test_uploads_refused_for_good_leave_the_vehicle_holding_and_exit_5(case1, autopilot):
    scenario, plan = case1
    out = fly(scenario, plan, [add(plan, 0.3 - 3.0 / plan.length_m, 0.3)], autopilot,
              before_fly=lambda emulator: OtherGroundStation(emulator.tcp_port))
    assert isinstance(out.error, LinkError), out.lines
    assert "left holding" in str(out.error) and "\n" not in str(out.error)
    assert out.armed and out.mode in ("BRAKE", "LOITER", "AUTO.LOITER"), out.mode
    assert zone_clearance(out, "popup") >= out.report.verify_margin_m  # stopped short of the zone


@pytest.mark.parametrize("autopilot", AUTOPILOTS)
def test_a_zone_that_swallows_the_goal_returns_home_and_exits_3(case1, autopilot):
    scenario, plan = case1
    goal = plan.waypoints[-1]
    big = {"at_fraction": 0.3, "action": "add",
           "zone": {"name": "big", "circle": {"center": [goal[0], goal[1]], "radius": 0.6}}}
    out = fly(scenario, plan, [big], autopilot)
    assert isinstance(out.error, NoPathError), out.lines
    message = str(out.error)
    assert "\n" not in message and "'big' covers the goal" in message and "back to the start" in message
    assert out.flight.ended == "landed"
    end = np.array([out.flight.x_m[-1], out.flight.y_m[-1]])
    assert np.hypot(*(end - np.asarray(plan.waypoints[0]))) < 0.5  # landed at the start (home)
    assert out.report.passed, out.report.summary()  # the way back kept clear of the map
    (home,) = out.swap.swaps
    assert home.home and path_is_clear(scenario, np.asarray(home.path), scenario.margin_m)


@pytest.mark.parametrize("autopilot", AUTOPILOTS)
def test_two_zones_in_quick_succession_the_second_replans_from_the_first_new_path(case1, autopilot):
    scenario, plan = case1
    first_at = 0.3 - 3.0 / plan.length_m
    # the second 0.6 m of path after the first: while the first swap is under way or just done
    tables = [add(plan, first_at, 0.3), add(plan, first_at + 0.6 / plan.length_m, 0.6, radius=0.3, name="second")]
    out = fly(scenario, plan, tables, autopilot)
    assert out.error is None, out.lines
    assert out.report.passed, out.report.summary()
    assert [e["zone"] for e in out.report.events] == ["popup", "second"]
    assert all(e["passed"] for e in out.report.events)
    world = replace(scenario, obstacles=scenario.obstacles + tuple(r.zone for r in out.swap.monitor.records))
    _, second = out.swap.monitor.records
    if not any(s.t_s <= second.known_at_s for s in out.swap.swaps):
        # No new mission reached the vehicle before the second zone was known: under load the first
        # replan braked (the latency measured before the flight too long to turn in time) or the flight
        # loop fell behind by more than the 0.6 m (both events due at one sample); then one replan
        # takes both zones, and its path must keep clear of both.
        assert out.swap.swaps and path_is_clear(world, np.asarray(out.swap.swaps[0].path), scenario.margin_m)
        return
    # The mission flown when the second zone became known, and the first to go up after: a swap of
    # the first zone that ran late (the machine's load) is replanned from where the vehicle is
    # (InFlight._late), a second swap of that zone; swaps[:2] had taken it for the second zone's
    # (test_inflight under load: the track to the second swap then spans no time)
    one = [s for s in out.swap.swaps if s.t_s <= second.known_at_s][-1]
    after = [s for s in out.swap.swaps if s.t_s > second.known_at_s]
    assert after, out.lines
    two = after[0]
    first, flight = out.swap.monitor.records[0], out.flight
    track = np.column_stack([flight.x_m, flight.y_m])
    # The vehicle flew the first new mission until the second zone was known: its track keeps near
    # the first path (PX4 swings up to 0.27 m off a leg it rejoins: README, lifted zone; measured
    # here 0.00-0.09 m on both personalities, 30 flights)
    at_first_swap = (np.interp(one.t_s, flight.t_s, flight.x_m), np.interp(one.t_s, flight.t_s, flight.y_m))
    flying = track[(flight.t_s >= one.t_s) & (flight.t_s <= second.known_at_s)]
    first_path = LineString([at_first_swap, *one.path])
    assert all(first_path.distance(Point(*q)) < 0.3 for q in flying)
    # The second replan was given the first's new mission as what lay ahead, not the planned path,
    # which crosses the first zone (the vehicle is still on the stretch the two share, 0.02 m from
    # both: a check of its position alone cannot tell them apart). From the vehicle on, that keeps
    # 0.21-0.31 m from the first zone (13 flights), the planned path 0 (it crosses it); the verify
    # margin (half the planning margin) tells them apart.
    vehicle, ahead, _ = second.event_state
    given = LineString(np.vstack([vehicle.position_m, ahead]))
    assert given.distance(first.zone.geometry) >= scenario.margin_m / 2, "the second replan ignored the first's path"
    # The second replan that was flown starts where the vehicle really was once the second zone was
    # known: on its track from then to the second swap. Not necessarily on the first path: when the
    # second replan braked (its mission made too slowly), the vehicle flew on along the first
    # mission and stopped at its stopping point, in a bend 0.26-0.44 m off that path on PX4 (the
    # 0.418 m of a CI run); the replan at rest starts there.
    then = track[(flight.t_s >= second.known_at_s - POSITION_PERIOD_S) & (flight.t_s <= two.t_s)]
    assert LineString(then).distance(Point(two.path[0])) < 0.01
    assert path_is_clear(world, np.asarray(two.path), scenario.margin_m)


@pytest.mark.parametrize("autopilot", AUTOPILOTS)
def test_a_lifted_zone_is_replanned_and_no_longer_guarded(case1, autopilot):
    scenario, plan = case1
    first_at = 0.3 - 3.0 / plan.length_m
    tables = [add(plan, first_at, 0.3), {"at_fraction": 0.45, "action": "remove", "zone": {"name": "popup"}}]
    out = fly(scenario, plan, tables, autopilot)
    assert out.error is None, out.lines
    assert out.report.passed, out.report.summary()
    assert [e["action"] for e in out.report.events] == ["add", "remove"]
    (record,) = [r for r in out.swap.monitor.records if r.action == "add"]
    # round the zone, then replanned without it (a new mission, unless the goal comes first: a swap
    # under load teaches the latency allowed for, 8.8-17.9 vehicle s after a making of 1.5-3.3 s wall
    # at rest); a swap that ran late (the machine's load) is replanned from where the vehicle is
    # (InFlight._late), and one braked retried at rest: one more each, no other (on main: exactly 2
    # swaps, which a late swap under load made 3)
    (lift,) = [r for r in out.swap.monitor.records if r.action == "remove"]
    round_it = [s for s in out.swap.swaps if s.t_s <= record.lifted_at_s]
    extra = sum(REPLANNED_LATE in line or ": brake: " in line for line in out.lines)
    assert round_it and lift.replan_s is not None and len(out.swap.swaps) <= 2 + extra, out.lines
    assert record.lifted_at_s < np.inf and not out.swap.monitor.zones
    inside = record.zone.geometry.centroid
    assert out.swap.clearance(inside.x, inside.y)[0] != "popup"  # the guard forgot it


class Stall:
    """One step of the first in-flight swap held up ``stall_s`` wall seconds (the machine's load):
    ``replan`` (the monitor's replan), ``making`` (the new mission's), ``hold`` (the thread inside
    the hold of a made mission: InFlight._hold_watching's position notes). ``stalled``: it happened."""

    def __init__(self, monkeypatch, step: str, stall_s: float):
        import habc_mission.swap as swap_module

        self.stall_s, self.stalled, self.holding = stall_s, False, False
        if step == "replan":
            replan = swap_module.replan
            monkeypatch.setattr(swap_module, "replan", lambda *a, **k: self._stall() or replan(*a, **k))
        elif step == "making":
            made = InFlight.mission_items

            def making(flight, path, first, here=None, *, zones=None):
                if zones is None and here is not None:  # in flight, not the dry run's
                    self._stall()
                return made(flight, path, first, here, zones=zones)

            monkeypatch.setattr(InFlight, "mission_items", making)
        else:
            hold, note = InFlight._hold_watching, InFlight._note_position

            def holding(flight, *args):
                self.holding = True
                try:
                    return hold(flight, *args)
                finally:
                    self.holding = False

            monkeypatch.setattr(InFlight, "_hold_watching", holding)
            monkeypatch.setattr(InFlight, "_note_position",
                                lambda flight: (self.holding and self._stall()) or note(flight))

    def _stall(self) -> None:
        if not self.stalled:
            self.stalled = True
            time.sleep(self.stall_s)


@pytest.mark.parametrize("step, stall_s, autopilot", [("replan", 1.0, "px4"), ("making", 0.3, "px4"),
                                                       ("hold", 2.0, "ardupilot")])
def test_a_stalled_swap_never_lets_the_track_into_the_verify_margin(case1, monkeypatch, step, stall_s, autopilot):
    # The first swap's replan, making or hold held up by the load (5 vehicle s a wall s here): it
    # may brake (the vehicle could no longer stop short of the zone), replan late from where the
    # vehicle is, or go on; the flown track keeps the verify margin. On main (popup, speed-up 5):
    # replan 1.0 s [px4]: nothing watched the vehicle, which flew into 'popup' (0.000 m); making
    # 0.25-0.3 s [px4]: a late mission let go up by the straight-line check, 0.09-0.10 m from
    # 'popup' (1 run in 3 at 0.25 s); hold 2.0 s [ardupilot]: sent 10.9 vehicle s late, its way on
    # 0.19 m into a margin, the late replan found the goal "reached" (the latency learnt from the
    # stall, 13.6 s), 0.09 m from 'ellipse'; hold 0.5 s [px4]: into 'popup'.
    scenario, plan = case1
    stall = Stall(monkeypatch, step, stall_s)
    out = fly(scenario, plan, [add(plan, 0.3 - 3.0 / plan.length_m, 0.3)], autopilot)
    assert out.error is None, out.lines
    assert out.report.passed, (out.report.summary(), out.lines)
    assert zone_clearance(out, "popup") >= out.report.verify_margin_m, out.lines
    # the stall came (a hold only where the making was on time: under load, a mission made late is
    # replanned from where the vehicle is before any hold)
    assert stall.stalled or (step == "hold" and any(REPLANNED_LATE in line for line in out.lines)), out.lines


class _Watched:
    """What pipeline.verify needs of an InFlight: the monitor's report over the flight."""

    def __init__(self, monitor):
        self.monitor = monitor

    def report(self, flight, verify_margin_m):
        return self.monitor.report(flight.t_s, np.column_stack([flight.x_m, flight.y_m]), verify_margin_m)


def test_a_track_into_a_zone_after_it_could_be_avoided_fails_verification(case1):
    """The vehicle flies on along the old path (every new mission ignored): the map alone passes, the
    zone known from 10 % of the path on fails it, with a one-line reason."""
    from habc_mission.link.flight import FlightResult
    from habc_mission.swap import SwapMonitor, Upload
    from habc_mission.verify import require_clear
    from habc_mission.errors import ClearanceViolation

    scenario, plan = case1
    prepared = pipeline.prepare(scenario, plan)
    path = np.asarray(prepared.flown_plan.waypoints)
    t = np.arange(0.0, plan.length_m, 0.1)  # 1 m/s along the planned path
    xy = np.array([point_at(path, s) for s in t])
    monitor = SwapMonitor(prepared.world, path, events_from_dict({"events": [add(plan, 0.1, 0.5)]}, scenario))
    for k in range(1, len(t)):
        velocity = (xy[k] - xy[k - 1]) / 0.1
        for action in monitor.on_sample(t[k], xy[k], velocity):
            if isinstance(action, Upload):
                monitor.on_upload(True, t[k])
    zeros = np.zeros(len(t))
    flight = FlightResult(t_s=t, x_m=xy[:, 0], y_m=xy[:, 1], alt_m=zeros + 2.0, lat_deg=zeros, lon_deg=zeros,
                          reached=(), ended="landed")
    assert pipeline.verify(prepared, flight).passed  # the planned path keeps clear of the map
    report = pipeline.verify(prepared, flight, swap=_Watched(monitor))
    (entry,) = report.events
    assert not report.passed and not report.violations and entry["passed"] is False
    assert entry["clearance_after_m"] == 0.0
    assert "zone 'popup' after it appeared" in pipeline.report_reason(report)
    with pytest.raises(ClearanceViolation, match=r"once it could have avoided zone 'popup'"):
        require_clear(report)
    assert report.to_json()["events"][0]["passed"] is False


HOLD_LATENCY_S, HOLD_UPLOAD_S, HOLD_SPEEDUP = 1.0, 0.4, 2.0  # the hold ends (1.0 - 0.4) / 2 = 0.3 wall s on
HOLD_SLACK_S = 0.15  # wall s a loaded machine may add to a sleep


def held_flight(*, way_on_checked: bool, paused: bool = False) -> InFlight:
    """An InFlight with everything but InFlight._upload and its hold stubbed (no vehicle, no
    replan): the mission made at once, ``way_on_checked`` as mission_items would set it."""
    flight = object.__new__(InFlight)
    flight.paused, flight.brake_unconfirmed, flight.speedup = paused, False, HOLD_SPEEDUP
    flight.upload_s, flight.way_on_checked, flight.flown_first = HOLD_UPLOAD_S, way_on_checked, np.zeros((1, 2))
    flight.round_trip_s = HOLD_UPLOAD_S / UPLOAD_DOWNLOADS  # one download: the BRAKE's trip (_upload_watchdog)
    flight.world = resolve("paper", "case1")[0]  # what a real watchdog reads (its cruise speed, the map)
    flight.making_s, flight.late_replans, flight.fed_s, flight.policy = 0.0, 0, None, ArduPilotSwapPolicy()
    flight.way_on_cuts = False
    flight.dry_making_s, flight.makings, flight.delays = 0.0, [], []
    flight.dry_latency_s = flight.latency_s = HOLD_LATENCY_S
    flight.measured_s = HOLD_LATENCY_S / LATENCY_FACTOR  # the swap measured before the flight
    flight.watched = []
    flight.swaps, flight.say, flight.boot_offset_s, flight.not_from_here = [], lambda line: None, None, []
    flight.client = SimpleNamespace(latest_position=lambda: None)
    flight.monitor = SimpleNamespace(settings=ReplanSettings(swap_latency_s=HOLD_LATENCY_S), pending=None,
                                     path=np.zeros((1, 2)), fired=set(), events=(), zones={},
                                     planning_velocity=lambda here, velocity: velocity,
                                     on_upload=lambda ok, t_s, flown=None: [])
    flight._watchdog = lambda sample, path, first: Watchdog(None)
    flight._upload_watchdog = lambda sample: Watchdog(None)
    flight._stop_watchdog = lambda sample, due_s: Watchdog(None)  # the replan's: its timer thread read world
    flight._here = lambda: (0.0, 0.0)
    flight.mission_items = lambda path, first, here: ((), 1)
    flight._too_late = lambda sample, making_t, sent_wall_s: ""
    flight._check_late = lambda sample, delay_s, was_paused, **since: ""
    flight._learn_latency = lambda delay_s: None
    flight._swap = lambda items, current: NewMission(items=(), current=1, resumed=False)
    return flight


def upload(flight: InFlight, *, waited_s: float = 0.0) -> Sample:
    """flight._upload of a new path for a sample handed over ``waited_s`` ago; the sample."""
    sample = Sample(t_s=10.0, x_m=0.0, y_m=0.0, vx_m_s=1.0, vy_m_s=0.0, current=1,
                    wall_s=time.monotonic() - waited_s)
    flight._upload(np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 1.0]]), 1, "test", sample)
    return sample


def swap_sent_after_s(*, way_on_checked: bool, paused: bool = False, waited_s: float = 0.0,
                      making_s: float = 0.0) -> float:
    """Wall seconds from a sample's hand-over to the new mission's upload (held_flight; the mission
    made for ``making_s`` vehicle s of making, made at once)."""
    flight = held_flight(way_on_checked=way_on_checked, paused=paused)
    flight.making_s = making_s
    sent = []
    flight._swap = lambda items, current: sent.append(time.monotonic()) or NewMission(items=(), current=1, resumed=False)
    sample = upload(flight, waited_s=waited_s)
    (at,) = sent
    return at - sample.wall_s


def test_a_mission_made_as_planned_goes_up_when_it_takes_effect_where_the_replan_turns():
    # its way on from the vehicle unchecked, it must take effect at the latency the replan allowed
    # for (the upload's own time before it), not sooner: the vehicle would turn from further back
    due_s = (HOLD_LATENCY_S - HOLD_UPLOAD_S) / HOLD_SPEEDUP
    held_s = swap_sent_after_s(way_on_checked=False)
    assert due_s - 1e-3 <= held_s <= due_s + HOLD_SLACK_S, (held_s, due_s)
    # one whose way on was checked from where the vehicle is, one to a held vehicle, and one whose
    # moment has passed go up at once
    assert swap_sent_after_s(way_on_checked=True) < HOLD_SLACK_S
    assert swap_sent_after_s(way_on_checked=False, paused=True) < HOLD_SLACK_S
    assert swap_sent_after_s(way_on_checked=False, waited_s=1.0) - 1.0 < HOLD_SLACK_S


def way_on_rechecked(*, making_s: float) -> bool:
    """Whether InFlight._upload checks the way onto a new mission made from where the vehicle is
    (its way on checked then for the making's dry-run time, 0.2 vehicle s, and the upload's, 0.1),
    its making taking ``making_s`` vehicle s, the whole swap well within the latency allowed for."""
    flight = held_flight(way_on_checked=True)
    flight.upload_s, flight.making_s = 0.1, 0.2
    flight.monitor.settings = ReplanSettings(swap_latency_s=5.0)
    del flight._check_late
    asked = []

    def here():  # where the vehicle is: known when the mission is made, then unknown (no check to run)
        asked.append(1)
        return (0.0, 0.0) if len(asked) == 1 else None

    flight._here = here
    flight.mission_items = lambda path, first, here: time.sleep(making_s / HOLD_SPEEDUP) or ((), 1)
    upload(flight)
    return len(asked) > 1  # _check_late asks where the vehicle is only when it checks


def test_a_mission_made_slower_than_its_way_on_was_checked_for_is_checked_from_where_the_vehicle_is():
    # it takes effect further along the old path than its first waypoint was placed for (maybe
    # past it), though well within the latency the replan allowed for
    assert way_on_rechecked(making_s=1.0)
    assert not way_on_rechecked(making_s=0.0)


def test_a_held_swap_does_not_raise_the_latency_allowed_for():
    # a mission made as planned takes the whole latency allowed for by design (the hold); only
    # what the swap itself took (here the upload, as estimated) may teach the latency
    flight = held_flight(way_on_checked=False)
    flight._learn_latency = InFlight._learn_latency.__get__(flight)
    flight._swap = lambda items, current: time.sleep(HOLD_UPLOAD_S / HOLD_SPEEDUP) or NewMission(items=(), current=1,
                                                                                                 resumed=False)
    flight.latency_s = HOLD_LATENCY_S
    upload(flight)
    assert flight.latency_s == HOLD_LATENCY_S and flight.monitor.settings.swap_latency_s == HOLD_LATENCY_S


def late_swap(case1, *, too_late: str = "", check_late: str = "", replans_before: int = 0, autopilot="ardupilot"):
    """InFlight._upload (held_flight) of a swap that ``too_late`` runs late before its upload, or
    ``check_late`` took effect late, its way on no longer clear; the vehicle's latest position 0.5 m
    east of the sample's, 0.5 vehicle s later. (what _upload returned, the monitor's on_late calls,
    the BRAKEs sent)."""
    scenario = case1[0]
    flight = held_flight(way_on_checked=True)
    flight.policy = policy_for(autopilot)
    flight.late_replans, flight.boot_offset_s, flight.world = replans_before, 0.0, scenario
    lat, lon, _ = local_to_geodetic(0.5, 0.0, scenario.origin)
    brakes, asked = [], []
    flight.client = SimpleNamespace(latest_position=lambda: FlightEvent("position", t_s=10.5, lat_deg=lat, lon_deg=lon),
                                    brake=lambda: brakes.append(1))
    replanned = Upload(path=((0.5, 0.0), (2.0, 1.0)), first=1, reason="replanned")
    flight.monitor.on_late = lambda t_s, why, vehicle=None: asked.append((t_s, why, vehicle)) or (
        [replanned] if vehicle is not None else [Brake(why)])
    flight._too_late = lambda sample, making_t, sent_wall_s: too_late
    flight._check_late = lambda sample, delay_s, was_paused, **since: check_late
    sample = Sample(t_s=10.0, x_m=0.0, y_m=0.0, vx_m_s=0.8, vy_m_s=0.0, current=1, wall_s=time.monotonic())
    out = flight._upload(np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 1.0]]), 1, "test", sample)
    return out, asked, brakes


@pytest.mark.parametrize("autopilot", AUTOPILOTS)
@pytest.mark.parametrize("where", ["too_late", "check_late"])
def test_a_late_swap_whose_way_on_is_no_longer_clear_replans_from_where_the_vehicle_is(case1, where, autopilot):
    # late by the machine's load, the way onto its mission from where the vehicle is no longer clear:
    # not a BRAKE, but a replan from the vehicle's latest position (the monitor brakes only where
    # that replan must: test_swap), its velocity the mean since the sample (0.5 m in 0.5 s east)
    (directive, more, at), asked, brakes = late_swap(case1, autopilot=autopilot, **{where: "late"})
    assert not brakes and not isinstance(directive, Paused)
    assert (directive is None) == (where == "too_late")  # after the upload, the mission it made is on the vehicle
    ((t_s, why, vehicle),) = asked
    assert t_s == pytest.approx(10.5) and why == "late"
    assert np.allclose(vehicle[0], (0.5, 0.0), atol=1e-6) and np.allclose(vehicle[1], (1.0, 0.0), atol=1e-6)
    assert [type(a) for a in more] == [Upload] and at.t_s == pytest.approx(10.5) and at.x_m == pytest.approx(0.5)
    # late again that many times in a row: BRAKE, then replan at rest
    (directive, more, at), asked, brakes = late_swap(case1, replans_before=MAX_LATE_REPLANS, autopilot=autopilot,
                                                     **{where: "late"})
    assert brakes == [1] and asked == [(10.0, "late", None)] and [type(a) for a in more] == [Brake]


@pytest.mark.parametrize("way_on_cuts", [True, False])
def test_a_late_follow_up_that_finds_the_goal_reached_brakes_where_the_mission_on_the_vehicle_cuts_a_margin(
        case1, way_on_cuts):
    # A mission went up late and the check after it found its way on from where the vehicle is cutting
    # a margin; the follow-up replan (from there) says the goal is reached before a new mission can
    # take effect, which leaves that mission on: BRAKE, then replan at rest. Where no such check found
    # the mission on the vehicle cutting, the goal reached is the end of the swap.
    flight = held_flight(way_on_checked=True)
    flight.way_on_cuts = way_on_cuts
    brakes, asked, confirmed = [], [], []
    flight.client = SimpleNamespace(latest_position=lambda: None, brake=lambda: brakes.append(1))
    flight.monitor.on_late = lambda t_s, why, vehicle=None: asked.append((why, vehicle)) or [Brake(why)]
    flight.monitor.on_upload = lambda ok, t_s, flown=None: confirmed.append(ok) or []
    sample = Sample(t_s=10.0, x_m=0.0, y_m=0.0, vx_m_s=0.8, vy_m_s=0.0, current=1, wall_s=time.monotonic())
    path = np.array([[0.0, 0.0], [1.0, 0.0]])
    directive, more, _ = flight._upload(path, len(path), "late", sample)
    if way_on_cuts:
        assert brakes == [1] and isinstance(directive, Paused) and not confirmed
        assert [(vehicle, type(a)) for (why, vehicle), a in zip(asked, more)] == [(None, Brake)]
        assert "cuts into a margin" in asked[0][0]
    else:
        assert not brakes and directive is None and confirmed == [True] and not asked
    assert not flight.way_on_cuts  # a follow-up is answered once


@pytest.mark.parametrize("first_x_m", [-0.4, 0.6])
def test_a_mission_made_late_whose_first_waypoint_the_vehicle_has_passed_is_not_uploaded(first_x_m):
    # The making of a swap stalled (960 ms wall, 5.1 vehicle s where 0.75 s were allowed: test_inflight
    # two zones under load); meanwhile the vehicle flew its old path east past the new mission's first
    # waypoint. The straight way back onto it keeps the margins (_still_flyable), but ArduPilot flies on
    # to its stopping point and turns back: 0.10 m from the first zone. Late with its first waypoint
    # behind, it is replanned from where the vehicle is (_late); ahead, it goes up as made.
    flight = held_flight(way_on_checked=True)
    flight.monitor.path = np.array([[0.0, 0.0], [1.0, 0.0], [3.0, 0.0]])
    flight._here = lambda: (1.2, 0.0)
    flight.flown_first = np.array([[first_x_m + 1.2, 0.5], [3.0, 1.0]])
    flight._still_flyable = lambda ahead, sample, latency_s: True
    flight._allowed_s = lambda: 0.75
    flight._vehicle_now = lambda sample: sample.t_s + 5.1
    flight._assumed_velocity = lambda sample: (0.8, 0.0)
    sample = Sample(t_s=10.0, x_m=0.0, y_m=0.0, vx_m_s=0.8, vy_m_s=0.0, current=1, wall_s=time.monotonic())
    why = InFlight._too_late(flight, sample, sample.t_s, time.monotonic())
    assert ("flown past the new mission's first waypoint" in why) == (first_x_m < 0), why


def bend_flight(case1, *, zone_centre=(3.0, 1.5)):
    """(held_flight with the real _check_late, its sample, the monitor's on_late calls) of a PX4
    mission made as planned for a vehicle that flew east at the sample (at (1, 0), 1 m/s) and is
    at (3, 0.6) when the mission (first waypoint (4.5, 1.8)) lands, a zone of 0.2 m at
    ``zone_centre`` (north of it: on the old path's second leg, from its bend at (3, 0))."""
    scenario = case1[0]
    flight = held_flight(way_on_checked=False)
    del flight._check_late, flight._here
    flight.policy, flight.boot_offset_s, flight.world = policy_for("px4"), 0.0, replace(scenario, obstacles=())
    flight.upload_s, flight.flown_first = 0.0, np.array([[4.5, 1.8], [6.0, 1.8]])
    zone = Obstacle(name="popup", kind="circle", geometry=circle_to_polygon(zone_centre, 0.2), center=zone_centre,
                    radius_m=0.2)
    lat, lon, _ = local_to_geodetic(3.0, 0.6, scenario.origin)
    flight.client = SimpleNamespace(latest_position=lambda: FlightEvent("position", t_s=12.0, lat_deg=lat, lon_deg=lon),
                                    brake=lambda: None)
    asked = []
    flight.monitor.settings = ReplanSettings(swap_latency_s=0.1, rejoin_line=True,
                                             track_model=track_model("px4", scenario.flight))
    flight.monitor.path, flight.monitor.zones = np.array([[1.0, 0.0], [3.0, 0.0], [3.0, 3.0]]), {"popup": zone}
    flight.monitor.integrator_m_s2, flight.monitor.flown_m = (0.0, 0.0), 5.0
    flight.monitor.on_late = lambda t_s, why, vehicle=None: asked.append((t_s, why, vehicle)) or []
    sample = Sample(t_s=10.0, x_m=1.0, y_m=0.0, vx_m_s=1.0, vy_m_s=0.0, current=1, wall_s=time.monotonic())
    return flight, sample, asked


def bend_swap(case1, **kw) -> list:
    """InFlight._upload of bend_flight's mission, the vehicle having rounded the bend (heading
    north) when it lands: the monitor's on_late calls."""
    flight, sample, asked = bend_flight(case1, **kw)
    flight._upload(np.array([[1.0, 0.0], [3.0, 0.0], [4.5, 1.8], [6.0, 1.8]]), 2, "test", sample)
    return asked


def test_a_late_swap_is_checked_along_the_heading_the_vehicle_has_now_not_the_samples(case1):
    # PX4 stops along its heading before it rejoins the new first leg's line: rounded a bend since
    # the sample, it stops towards the zone (0.14 m into its margin), where the sample's heading
    # (east) had it clear by 0.5 m. The late follow-up replans from where it is (PX4 pop-up
    # campaign, paper case7 seed 6 at 30 %: the check from the sample's heading passed, 0.07 m from 'popup')
    ((t_s, why, vehicle),) = bend_swap(case1)
    assert "cut" in why and t_s == pytest.approx(12.0) and np.allclose(vehicle[0], (3.0, 0.6), atol=1e-6)
    # a zone off both headings' ways: no follow-up
    assert bend_swap(case1, zone_centre=(1.5, 2.5)) == []


def test_a_late_swap_is_checked_along_the_heading_measured_while_it_was_held(case1):
    # its old path straight on east, but the vehicle measured heading north while the swap was held
    # (PX4 still stopping after the swap before, along that one's heading): checked along that too
    flight, sample, asked = bend_flight(case1)
    old_path = np.array([[1.0, 0.0], [6.0, 0.0]])
    assert flight._check_late(sample, 2.0, False, old_path=old_path) == ""  # the sample's and the path's heading
    flight.watched = [(11.7, 3.0, 0.3)]  # 0.3 m south of where it is 0.3 vehicle s later
    assert "cut" in flight._check_late(sample, 2.0, False, old_path=old_path)


def test_a_late_made_mission_goes_up_only_if_the_way_on_keeps_the_margins_every_way_the_check_after_models(case1):
    # made late, the mission of bend_flight (the vehicle has rounded the bend since the sample,
    # heading north towards the zone): the check before the upload is the one after it (headings
    # on the old path, measured velocity, PX4's own), not the sample's straight line east alone,
    # clear by 0.5 m; on main that one let it go up (its way on then 0.14 m into the margin)
    flight, sample, _ = bend_flight(case1)
    why = InFlight._too_late(flight, sample, sample.t_s, time.monotonic())
    assert "cut into a margin" in why, why
    # the same check, the zone off both headings' ways: it goes up
    flight, sample, _ = bend_flight(case1, zone_centre=(1.5, 2.5))
    assert InFlight._too_late(flight, sample, sample.t_s, time.monotonic()) == ""


def stalled_hold(*, stall_s: float, watched: bool = False):
    """InFlight._upload (held_flight) of a mission made as planned, held until due 0.3 wall s after
    its sample, the thread held up ``stall_s`` wall s inside the hold (descheduled under load);
    ``watched``: the real upload watch, the way on no longer clear and the vehicle unable to stop
    short of a zone from the start. (the upload times, the _too_late calls' send times past the
    due time, the monitor's on_late calls, the BRAKEs, what _upload returned)."""
    flight = held_flight(way_on_checked=False)
    sent, asked, late, brakes = [], [], [], []
    flight.client = SimpleNamespace(latest_position=lambda: None, brake=lambda: brakes.append(1))
    flight._swap = lambda items, current: sent.append(time.monotonic()) or NewMission(items=(), current=1,
                                                                                        resumed=False)
    due = []
    flight._too_late = lambda sample, making_t, sent_wall_s: asked.append(sent_wall_s - due[0]) or (
        "the way on is no longer clear" if sent_wall_s - due[0] > 0.1 else "")
    flight.monitor.on_late = lambda t_s, why, vehicle=None: late.append((why, vehicle)) or [Brake(why)]
    stalls = [stall_s]
    flight._note_position = lambda: time.sleep(stalls.pop()) if stalls else None
    if watched:
        flight._upload_watchdog = InFlight._upload_watchdog.__get__(flight)
        flight._still_flyable = lambda ahead, sample, latency_s: False
        flight._can_still_stop = lambda velocity, latency_s: False
    sample = Sample(t_s=10.0, x_m=0.0, y_m=0.0, vx_m_s=1.0, vy_m_s=0.0, current=1, wall_s=time.monotonic())
    due.append(sample.wall_s + (HOLD_LATENCY_S - HOLD_UPLOAD_S) / HOLD_SPEEDUP)
    out = flight._upload(np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 1.0]]), 1, "test", sample)
    return sent, asked, late, brakes, out


def test_a_hold_that_overran_asks_again_whether_the_mission_may_go_up():
    # the hold ends 0.3 wall s after the sample; the thread held up 0.7 s in it (under load) would
    # send the mission 2 x 0.4 vehicle s past where it was to take effect: asked again from there, it does
    # not go up (replanned from where the vehicle is: _late). On main it went up, 10.9 vehicle s late
    # after a 2 s stall, its way on 0.19 m into a margin, and the vehicle flew it 0.09 m from
    # 'ellipse' (test_inflight's pop-up, the hold stalled).
    sent, asked, late, _, _ = stalled_hold(stall_s=0.7)
    assert not sent and len(asked) == 2 and asked[1] > 0.3, asked
    assert [why for why, _ in late] == ["the way on is no longer clear"]
    sent, asked, late, _, _ = stalled_hold(stall_s=0.0)  # on time: asked once, before the hold
    assert len(sent) == 1 and len(asked) == 1 and not late, asked


def test_the_upload_watch_watches_the_hold():
    # nothing watched the vehicle while a mission was held (the upload's watch was armed after the
    # hold): a hold stalled 0.5 wall s past the due time (1 vehicle s of old path) flew on unwatched.
    # Now the watch brakes it at the due time, and the mission made for a moving vehicle does not
    # go up: the monitor replans at rest. On main the mission went up to the held vehicle.
    sent, _, late, brakes, (directive, more, _) = stalled_hold(stall_s=0.5, watched=True)
    assert not sent and brakes == [1] and isinstance(directive, Paused), (sent, brakes, directive)
    assert [vehicle for _, vehicle in late] == [None] and [type(a) for a in more] == [Brake]


def refused_swap(case1, *, refusals_before: int = 0, paused: bool = False, stalled: bool = False, brakes=None):
    """InFlight._upload (held_flight) of a path the mission builder refuses, the vehicle's latest
    position 0.5 m east of the sample's, 0.5 vehicle s later; ``stalled``: the refusal comes 0.15
    wall s after the watchdog was due (held_flight: 0.3 wall s in), the way on no longer clear and
    the vehicle unable to stop short of a zone, so it braked meanwhile (``brakes`` hears each BRAKE).
    (what _upload returned, the monitor's on_refused calls, its on_upload calls)."""
    scenario = case1[0]
    flight = held_flight(way_on_checked=True, paused=paused)
    flight.boot_offset_s, flight.world = 0.0, scenario
    lat, lon, _ = local_to_geodetic(0.5, 0.0, scenario.origin)
    brakes = [] if brakes is None else brakes
    flight.client = SimpleNamespace(latest_position=lambda: FlightEvent("position", t_s=10.5, lat_deg=lat, lon_deg=lon),
                                    brake=lambda: brakes.append(1))
    replanned, asked, failed = Upload(path=((0.5, 0.0), (2.0, 1.0)), first=1, reason="replanned"), [], []
    flight.monitor.refusals = refusals_before
    # as SwapMonitor.on_refused: from a moving vehicle a replan (here its Upload), a held one Brake
    flight.monitor.on_refused = lambda t_s, vehicle=None: asked.append((t_s, vehicle)) or (
        [replanned] if vehicle is not None else [Brake("refused while held: replan at rest")])
    flight.monitor.on_upload = lambda ok, t_s, flown=None, refused=False: failed.append((ok, refused)) or [
        Brake("upload failed")]
    if stalled:
        flight._watchdog = InFlight._watchdog.__get__(flight)
        flight._still_flyable = lambda ahead, sample, latency_s: False
        flight._can_still_stop = lambda velocity, latency_s: False

    def builder_refuses(path, first, here):
        if stalled:
            time.sleep(0.45)
        raise NoPathError("plan for paper case8-swap at scale 1: segment 0 touches obstacle 'pentagon' inflated "
                          "by the margin 0.19 m")

    flight.mission_items = builder_refuses
    sample = Sample(t_s=10.0, x_m=0.0, y_m=0.0, vx_m_s=0.8, vy_m_s=0.0, current=1, wall_s=time.monotonic())
    out = flight._upload(np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 1.0]]), 1, "test", sample)
    return out, asked, failed


def test_a_path_the_builder_refuses_in_flight_is_replanned_from_where_the_vehicle_is_without_a_brake(case1):
    # the builder's refusal is no failed upload while the vehicle flies on with its way clear: the
    # monitor replans from the vehicle's latest position (with a wider margin: test_swap); on main
    # it braked (PX4 pop-up campaign, paper case7 seed 17 at 30 %, case8 seed 18 at 60 %)
    (directive, more, at), asked, failed = refused_swap(case1)
    assert directive is None and not failed and [type(a) for a in more] == [Upload]
    ((t_s, vehicle),) = asked
    assert t_s == pytest.approx(10.5) and at.x_m == pytest.approx(0.5)
    assert np.allclose(vehicle[0], (0.5, 0.0), atol=1e-6) and np.allclose(vehicle[1], (1.0, 0.0), atol=1e-6)
    # refused that many times in a row: a failed upload (brake, retry at rest with the margin wider)
    for paused in (False, True):
        out, asked, failed = refused_swap(case1, refusals_before=MAX_REFUSED_REPLANS, paused=paused)
        assert not asked and failed == [(False, True)] and [type(a) for a in out[1]] == [Brake]


def test_a_path_the_builder_refuses_while_the_vehicle_is_held_is_replanned_at_rest_not_a_failed_upload(case1):
    # held from the start, or braked by the watchdog while the refused mission was made (its making
    # past the latency allowed for): the monitor replans at rest with the wider margin (test_swap),
    # and no upload attempt is counted; on main both were failed uploads (PX4 pop-up campaign, paper
    # case8 seeds 7 and 18 at 60 %: "the watchdog braked meanwhile", then "upload 1 ... failed")
    brakes = []
    for (directive, more, _), asked, failed in (refused_swap(case1, paused=True),
                                                refused_swap(case1, stalled=True, brakes=brakes)):
        assert not failed and [vehicle for _, vehicle in asked] == [None] and [type(a) for a in more] == [Brake]
        assert isinstance(directive, Paused)  # the flight monitor learns of the hold (the watchdog's BRAKE)
    assert brakes == [1]  # the watchdog's, once: the held vehicle is not braked again


def slow_making(case1, *, zone_x_m: float, autopilot: str = "ardupilot") -> list:
    """The BRAKEs the watchdog sends while a making runs 0.25 wall s past the moment the upload had
    to start (held_flight: 1.0 vehicle s allowed, 0.4 for the upload, speed-up 2: due 0.3 wall s
    in), the way onto the new path no longer clear, the vehicle at (0, 0) flying east at 1 m/s
    along its old path, a zone of 0.35 m centred ``zone_x_m`` ahead on it."""
    scenario = case1[0]
    flight = held_flight(way_on_checked=True)
    flight.world, flight.policy = scenario, policy_for(autopilot)
    brakes = []
    flight.client = SimpleNamespace(latest_position=lambda: None, brake=lambda: brakes.append(1))
    zone = events_from_dict({"events": [{"at_s": 0.0, "action": "add", "zone": {
        "name": "popup", "circle": {"center": [zone_x_m, 0.0], "radius": 0.35}}}]}, scenario)[0].zone
    flight.monitor.zones, flight.monitor.path = {"popup": zone}, np.array([[0.0, 0.0], [20.0, 0.0]])
    flight.monitor.on_late = lambda t_s, why, vehicle=None: [Brake(why)]
    flight._watchdog = InFlight._watchdog.__get__(flight)
    flight._assumed_velocity = lambda sample: (1.0, 0.0)
    flight._still_flyable = lambda ahead, sample, latency_s: False
    flight.mission_items = lambda path, first, here: time.sleep(0.55) or ((), 1)
    upload(flight)
    return brakes


@pytest.mark.parametrize("autopilot", AUTOPILOTS)
def test_a_slow_making_brakes_only_once_the_vehicle_could_not_stop_before_the_zone(case1, autopilot):
    # the rule: brake if inside the zone's margin or unable to stop before it; a vehicle
    # 3 m short of the zone flies on while the late mission is made (then replanned from there:
    # _late); one whose old path, the next check and an upload's time on, and its stop reach the
    # zone's margin (0.1 m of stop at 2.5 m/s^2 after 0.5 m) is braked by the watchdog
    # (PX4's stop, Hold's braking distance after the switch: 0.97 m from 1 m/s, swap_policy)
    assert slow_making(case1, zone_x_m=3.0, autopilot=autopilot) == []
    assert slow_making(case1, zone_x_m=1.0, autopilot=autopilot) == [1]
    if autopilot == "px4":  # 0.5 m on and ArduPilot's 0.2 m stop keep out of the margin; PX4's does not
        assert slow_making(case1, zone_x_m=1.6, autopilot="ardupilot") == []
        assert slow_making(case1, zone_x_m=1.6, autopilot="px4") == [1]


def test_a_mission_made_from_where_the_vehicle_is_goes_up_no_sooner_than_it_was_made_for():
    # made for taking effect after 0.6 vehicle s of making (0.3 wall s at speed-up 2), made at once:
    # sent at once, it would take effect further back than its way on was checked from
    held_s = swap_sent_after_s(way_on_checked=True, making_s=0.6)
    assert 0.3 - 1e-3 <= held_s <= 0.3 + HOLD_SLACK_S, held_s
    assert swap_sent_after_s(way_on_checked=True, making_s=0.6, paused=True) < HOLD_SLACK_S  # held vehicle


@pytest.mark.parametrize("autopilot", AUTOPILOTS)
def test_a_mission_made_from_where_the_vehicle_is_goes_up_when_it_was_made_for_not_when_the_latency_is_due(autopilot):
    # its way on checked for taking effect after 0.2 vehicle s of making (0.1 wall s at speed-up 2)
    # and the upload: held on to the replan's latency (0.3 wall s), it took effect further on than
    # checked; PX4 did (its re-check then braked: paper case3 seed 2 at 30 %)
    flight = held_flight(way_on_checked=True)
    flight.policy, flight.making_s = policy_for(autopilot), 0.2
    sent = []
    flight._swap = lambda items, current: sent.append(time.monotonic()) or NewMission(items=(), current=1, resumed=False)
    sample = upload(flight)
    (at,) = sent
    assert 0.1 - 1e-3 <= at - sample.wall_s <= 0.1 + HOLD_SLACK_S, at - sample.wall_s


def test_the_making_time_missions_are_made_for_is_learnt_from_more_than_one_making():
    # the dry run's making (0.05 vehicle s) made every mission of a loaded flight for a vehicle 0.6 s
    # short of where it was when the mission took effect: makings that slow are learnt; but one
    # stall alone is not (learnt whole, it made every later mission for it and held each so long)
    flight = held_flight(way_on_checked=True)
    flight.making_s = flight.dry_making_s = 0.05
    flight.mission_items = lambda path, first, here: time.sleep(0.2) or ((), 1)  # 0.4 vehicle s at speed-up 2
    upload(flight)
    assert flight.making_s == 0.05, flight.makings  # one stall: nothing learnt
    upload(flight)
    assert 0.4 - 1e-3 <= flight.making_s <= 0.4 + 2 * HOLD_SLACK_S, flight.makings  # two of three: learnt
    flight.mission_items = lambda path, first, here: ((), 1)
    for _ in range(3):
        upload(flight)
    assert flight.making_s < 0.1, flight.makings  # quick again three of the last five: made for that again


def test_one_stalled_swap_does_not_teach_the_latency_allowed_for_its_whole_length():
    # a swap stalled to 6 vehicle s where the dry run measured 0.5 (0.55 -> 6.47 s learnt on main,
    # and one at rest to ~22 s: every later event then found the goal reached before a new mission
    # could take effect); the same delay twice in three swaps is the machine's: learnt
    flight = held_flight(way_on_checked=True)
    flight.measured_s, flight.dry_latency_s = 0.5, 0.725
    flight._set_latency = lambda latency_s: setattr(flight, "latency_s", latency_s)
    InFlight._learn_latency(flight, 6.0)
    assert flight.latency_s == pytest.approx(0.725)
    InFlight._learn_latency(flight, 6.0)
    assert flight.latency_s == pytest.approx(1.25 * 6.0)


def test_a_swap_mission_keeps_its_first_waypoint_where_the_way_onto_it_was_checked():
    # PX4, paper case3 seed 2, the zone at 60 % (state captured in flight): the mission from the
    # turn point straight to the new path's first waypoint, its way on from the vehicle clear; the
    # builder's placement (its model from rest at the mission's start, not from the vehicle's
    # velocity) moved that waypoint 0.255 m and merged 10 points to 4, and the way onto the placed
    # one cut 0.002 m into a margin, so the swap fell back to another way. Kept where it is, the
    # mission is the one checked.
    scenario = resolve("paper", "case3")[0]
    plan = pipeline.plan_case(scenario, "case3", seed=2)
    prepared = pipeline.prepare(scenario, plan, autopilot="px4")
    client = SimpleNamespace(autopilot="px4", download=lambda: [], latest_position=lambda: None)
    flight = InFlight(client, prepared, (), speedup=2.0, say=lambda line: None)
    zone = events_from_dict({"events": [{"at_s": 0.0, "action": "add", "zone": {
        "name": "popup", "circle": {"center": [5.913544, 0.019019], "radius": 0.4}}}]}, scenario)[0].zone
    flight.monitor.zones = {"popup": zone}  # as padded: 0.35 m and a quarter of the margin
    flight.monitor.path = np.array([[5.0, 6.0], [5.1984, 5.0344], [6.1044, -1.3193], [6.0, -4.0]])
    flight.monitor.integrator_m_s2, flight.monitor.flown_m = (0.0900, -0.4610), 3.072
    flight.monitor.settings = replace(flight.monitor.settings, swap_latency_s=0.2822)
    flight.making_s, flight.upload_s = 0.0818, 0.0295
    path = np.array([[5.5989, 2.9958], [5.6284, 2.7441], [5.3144, 0.0762], [5.3073, -0.0228], [5.3476, -0.2124],
                     [5.4279, -0.3386], [5.4737, -0.3916], [5.8423, -0.7842], [6.0561, -1.0449], [6.1047, -1.3122],
                     [6.0, -4.0]])
    here = ((5.5989, 2.9958), (0.1363, -0.8877))
    flight.mission_items(path, 2, here)
    assert flight.way_on_checked, flight.not_from_here
    assert np.hypot(*(flight.flown_first[0] - path[2])) < 0.01, (flight.flown_first, flight.not_from_here)


MISSION_TRANSFER = {"MISSION_COUNT", "MISSION_REQUEST", "MISSION_REQUEST_INT", "MISSION_ITEM", "MISSION_ITEM_INT",
                    "MISSION_ACK"}
STALL_S = 2.0  # wall s the vehicle's mission-transfer replies are lost for (10 vehicle s at SPEEDUP)
UPLOAD_RAN_LONG = "could no longer stop short of a zone"  # inflight.InFlight._upload's line for the watch's brake


class StallingLink:
    """A proxy (LossyProxy) that loses the vehicle's mission-transfer replies for ``stall_s`` wall
    seconds from the first in-flight upload's MISSION_COUNT, all else passing: on a real link a
    lost frame costs a mission transfer its 1.5 s timeout (mission_protocol) while telemetry flows
    on. :meth:`on_line` hears the flight's lines; ``held``: whether a brake came before the stall
    (the vehicle held while that upload went up: nothing to watch)."""

    def __init__(self, stall_s: float = STALL_S):
        from link.lossy_proxy import LossyProxy
        from sitl.faults import FaultConfig

        self.stall_s, self.lines, self.began_s, self.held = stall_s, [], None, None
        self.proxy = LossyProxy(0, FaultConfig())
        self.proxy.drop = self._drop

    def on_line(self, line: str) -> None:
        self.lines.append(line)

    def _drop(self, msg, from_vehicle: bool) -> bool:
        kind = msg.get_type()
        if self.began_s is None:
            if not from_vehicle and kind == "MISSION_COUNT" and any(": upload: " in line for line in self.lines):
                self.began_s, self.held = time.monotonic(), any(": brake: " in line for line in self.lines)
            return False
        return from_vehicle and kind in MISSION_TRANSFER and time.monotonic() - self.began_s < self.stall_s


@pytest.mark.parametrize("autopilot, stall_s", [("ardupilot", STALL_S), ("px4", STALL_S), ("ardupilot", 10.0)])
def test_an_upload_stalled_by_a_lossy_link_brakes_short_of_the_zone_then_flies_on(case1, autopilot, stall_s):
    # While the new mission goes up the vehicle flies its old path on, the stale leg into the zone:
    # the first upload stalls 2 wall s (10 vehicle s, 10 m at 1 m/s; the zone 3 m ahead). The upload's
    # watch brakes it short of the zone; once the mission is up it replans at rest and flies on. On
    # main nothing watched the upload: the vehicle flew on for 11.6 s of the stale leg (the guard
    # stopped it 0.09 m from 'ellipse'). Stalled 10 s the upload fails (6 silences of 1.5 s,
    # mission_protocol): braked meanwhile, the vehicle retries from rest and flies on.
    scenario, plan = case1
    link = StallingLink(stall_s)
    out = fly(scenario, plan, [add(plan, 0.3 - 3.0 / plan.length_m, 0.3)], autopilot, on_line=link.on_line,
              proxy=link.proxy)
    assert out.error is None, out.lines
    assert link.began_s is not None, out.lines
    # under load the making may run late and brake first: the stalled upload then goes up to a held vehicle
    assert link.held or any(UPLOAD_RAN_LONG in line for line in out.lines), out.lines
    (entry,) = out.report.events
    assert entry["braked"] and entry["passed"] and out.report.passed, out.report.summary()
    assert zone_clearance(out, "popup") >= out.report.verify_margin_m
    refused = [line for line in out.lines if "did not reach the vehicle" in line]
    assert len(refused) == (stall_s > 9.0), out.lines


def stalled_upload(case1, *, zone_x_m: float):
    """(what InFlight._upload returned, the BRAKEs sent, the monitor's on_late calls) for an upload
    that stalls 0.55 wall s (held_flight: 1.0 vehicle s allowed, speed-up 2: the new mission was to
    take effect 0.5 wall s in), the way onto it no longer clear, the vehicle at (0, 0) flying east
    at 1 m/s along its old path, a zone of 0.35 m centred ``zone_x_m`` ahead on it."""
    scenario = case1[0]
    flight = held_flight(way_on_checked=True)
    flight.world = scenario
    brakes, asked = [], []
    flight.client = SimpleNamespace(autopilot="ardupilot", latest_position=lambda: None, brake=lambda: brakes.append(1))
    zone = events_from_dict({"events": [{"at_s": 0.0, "action": "add", "zone": {
        "name": "popup", "circle": {"center": [zone_x_m, 0.0], "radius": 0.35}}}]}, scenario)[0].zone
    flight.monitor.zones, flight.monitor.path = {"popup": zone}, np.array([[0.0, 0.0], [20.0, 0.0]])
    flight.monitor.on_late = lambda t_s, why, vehicle=None: asked.append(vehicle) or [Brake(why)]
    flight._upload_watchdog = InFlight._upload_watchdog.__get__(flight)
    flight._assumed_velocity = lambda sample: (1.0, 0.0)
    flight._still_flyable = lambda ahead, sample, latency_s: False
    flight._swap = InFlight._swap.__get__(flight)
    flight.client.upload_verified = lambda items: time.sleep(0.55)
    flight.client.set_current = lambda seq: None
    sample = Sample(t_s=10.0, x_m=0.0, y_m=0.0, vx_m_s=1.0, vy_m_s=0.0, current=1, wall_s=time.monotonic())
    out = flight._upload(np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 1.0]]), 1, "test", sample)
    return out, brakes, asked


def test_an_upload_that_stalls_brakes_once_the_vehicle_could_not_stop_before_the_zone(case1):
    # the vehicle flies its old path on while the mission goes up: 3 m short of the zone it flies on
    # (the mission then goes on as any late one); 0.8 m short, its old path after the next check and
    # the BRAKE's trip, and its stop, reach the zone's margin: the upload's watch brakes it, and once
    # the mission is up the vehicle replans at rest (not AUTO again on the mission made for it moving).
    # On main nothing braked during an upload.
    (directive, more, _), brakes, asked = stalled_upload(case1, zone_x_m=3.0)
    assert brakes == [] and isinstance(directive, NewMission) and asked == []
    (directive, more, _), brakes, asked = stalled_upload(case1, zone_x_m=0.8)
    assert brakes == [1] and isinstance(directive, Paused) and UPLOAD_RAN_LONG in directive.reason
    assert asked == [None] and [type(a) for a in more] == [Brake]
