"""In-flight replanning carried out on the vehicle (issue 14): swap.SwapMonitor's actions done with
a vehicle client, as the observer link.flight.fly_mission calls once per position.

    InFlight(client, prepared, events, *, settings=, seed=, speedup=, say=)   the observer
    InFlight.clearance(x_m, y_m) -> (name, m)    the live guard's: the map, and each zone once avoidable
    InFlight.report(flight, verify_margin_m) -> [dict]   the flight report's ``events`` list
    InFlight.finish()                            the deferred error of a flight that went home (3 / 5)
    InFlight.zone_command(words)                 ``habc zone add|clear ...`` typed while flying (MAVProxy)

The swap latency the replan allows for (ReplanSettings.swap_latency_s: how far the vehicle flies
on along its old path before the new mission takes effect) is measured, not assumed (the setting's
1 s default, the pure replan's, is not a floor here: a zone 3 m ahead at 1 m/s left the vehicle
too little room to turn and it braked, where the swap took 0.1-0.5 vehicle s): at least
MIN_SWAP_LATENCY_S, and at least LATENCY_FACTOR times the vehicle seconds a swap takes here, plus
one position period: a replan and its mission made before the flight (``InFlight._dry_run_s``, the
median of a few zones) plus a swap's transfers (the flight's own mission uploaded again and read
back before the flight, :func:`probe_link_s`); at the emulator's speed-up every wall second
is ``speedup`` vehicle seconds. After every swap it is LATENCY_FACTOR times the sample-to-
confirmation delay learnt from the swaps seen and that measurement, damped (swap_policy.learnt_s:
one stall does not teach its whole length), never below the measured one. Where the replan for
that latency brakes, one for the swap as measured (without LATENCY_FACTOR's headroom) is flown
when it need not (SwapMonitor.quick_latency_s), and the checks below hold the swap to the latency
its replan was planned for. The new mission is made from where the vehicle turns for it after the
making (the making time learnt, damped alike) and the upload (:meth:`InFlight._to_come_s`). A swap
that runs later than allowed is caught (the watchdogs, ``_too_late``, ``_check_late``) when the way on is no
longer clear (one way-on check for all, ``_way_on_clearance_m``; ``_too_late`` asks before the
upload, again when a hold overran, what ``_check_late`` asks once it took effect): the watchdogs
(round the replan, the making, and the hold and the upload) brake once the vehicle could no longer
stop short of a zone; the two others replan from where the vehicle is then
(``_late``: the replan brakes only where one for an event would), up to MAX_LATE_REPLANS times in a
row, then brake (swap_policy's rules); how far the vehicle goes on once told to stop is the
autopilot's (swap_policy.SwapPolicy). While the new mission goes up the vehicle flies its old
path on, into the zone should the upload stall (a lossy link costs a mission transfer 1.5 s a lost
frame): once the latency allowed for is spent, a second watchdog brakes it before it could no longer
stop short of a zone (``_upload_watchdog``), and it replans at rest. A sample that waited in the
queue while a swap held the flight loop up is replaced by the vehicle's latest position (STALE_S).

Everything is on the flown map (``prepared.world``, the scenario ``prepared.scale`` times larger):
the events' zones are scaled once here. Per action:

    Upload      the mission for the new path from where it takes effect (mission.items
                plan_to_mission, on the map with the known zones), uploaded and read back while
                in AUTO and its first waypoint made current (link.steps.swap_mission): on PX4 the
                upload flags it current and the read-back confirms it, else MISSION_SET_CURRENT
                (ArduPilot keeps flying a stale item outside WP submode otherwise:
                docs/swap-measurements.md); and AUTO again if it had been stopped.
                A path the builder refuses while the vehicle flies on is replanned from where it
                is then with a wider margin (SwapMonitor.on_refused); while it is held (also where
                the watchdog braked during the making), the same once it is at rest; one it still
                refuses MAX_REFUSED_REPLANS times in a row, or an upload that fails, counts as a
                failed upload (SwapMonitor.on_upload(False)): the monitor brakes and retries from rest.
    Brake       BRAKE (ArduPilot) / LOITER (PX4); the flight monitor is told (link.flight.Paused).
    ReturnHome  the same upload for the path back to the start, landing there (the start is home:
                what RTL would add there is the climb to its return altitude); after the landing
                :meth:`finish` raises NoPathError (exit 3), or LinkError (exit 5) when it was the
                uploads that failed.
    Hold        BRAKE/LOITER and raise at once: NoPathError (3) or LinkError (5); the vehicle is
                left holding where it is.
"""
from __future__ import annotations

import math
import queue
import threading
import time
from dataclasses import dataclass, replace
from typing import Callable

import numpy as np
import shapely
from shapely.geometry import LineString, Point

from .errors import HabcError, LinkError, MissionRejected, NoPathError
from .events import ZoneEvent, zone_command
from .frames import geodetic_to_local, scale_scenario
from .geometry import cumulative_length_m, nearest_obstacle, path_length_m
from .link.client import POSITION_RATE_HZ
from .link.connection import ARDUPILOT, mavlink2
from .link.flight import NewMission, Paused, Sample
from .link.items import MISSION, MissionItem
from .link.mission_protocol import readback_verdict
from .link.steps import swap_mission
from .link.protocol import VehicleClient
from .mission.corner_cut import CUT_CAP_M, blend_half_length_m
from .mission.items import for_autopilot, mission_path_m, plan_to_mission, track_model
from .replan import (STOPPED_M_S, ReplanSettings, VehicleState, first_leg_clearance_m, flown_on, progress_along,
                     headings_at, headings_near, px4_stop_m, replan, restart_fly_on_m, way_on, way_on_clearance_m,
                     with_fly_on)
from .scenario import Obstacle, Scenario, circle_to_polygon
from .swap import MAX_REFUSED_REPLANS, MAX_UPLOAD_ATTEMPTS, SLOW_FRACTION, Brake, Hold, ReturnHome, SwapMonitor, Upload
from .swap_policy import MAX_LATE_REPLANS, SwapPolicy, learnt_s, policy_for, replans_late

Say = Callable[[str], None]
# The latency allowed for, over the latency measured (plus POSITION_PERIOD_S). The measurement is
# the median of a few zones' swaps (InFlight._dry_run_s); a blanket 2 over one zone's timing had
# allowed 0.2-0.96 s for swaps that took 0.0-0.6 vehicle s: early ones whose way on went
# unchecked, and late ones where that zone had been quicker than the flight's (pop-up campaign, paper)
LATENCY_FACTOR = 1.25
DRY_RUN_FRACTIONS = (0.3, 0.5, 0.7)  # where along the planned path the dry run's zones lie
# One position period: the swap's end is known at the vehicle's time of a position sample
POSITION_PERIOD_S = 1.0 / POSITION_RATE_HZ
# The least latency allowed for: two position periods (the event is seen at a sample, the new
# mission confirmed by the next ones), vehicle seconds
MIN_SWAP_LATENCY_S = 2.0 / POSITION_RATE_HZ
MAX_SWAP_LATENCY_S = 60.0  # the most ReplanSettings.swap_latency_s takes
WATCHDOG_STEP_S = 0.05  # wall seconds between the watchdog's checks once the latency allowed for is spent
# a verified upload and set-current: about three mission downloads' round trips (probe_link_s where the
# vehicle's mission is not the flight's)
UPLOAD_DOWNLOADS = 3.0
LINK_PROBES = 3  # mission downloads, and swaps' transfers, timed before the flight (probe_link_s)
DRY_RUN_RADIUS_MARGINS = 1.75  # the dry run's zone: a circle of this many margins (0.35 m on the paper map)
AHEAD_TOLERANCE_M = 0.05  # a committed point this close ahead of the vehicle counts as passed
START_M = 0.2  # flown less than this of its path, no new mission yet: still taking off (_taking_off)
# Vehicle seconds of positions the heading where a new mission lands is measured over (_measured_velocity):
# two position periods, so that one position's rounding does not turn it
MEASURE_S = 2.0 / POSITION_RATE_HZ
STALE_S = 0.15  # vehicle seconds a queued sample may lag the latest position before that replaces it
# The new mission is built on the obstacles within this many metres (plus the margin) of its path
# (_near_world): what lies further cannot come within the margin of a track that keeps within
# CUT_CAP_M of waypoints moved at most NEAR_M - 2 CUT_CAP_M off the path (checked; else the whole map).
NEAR_M = 6.0


@dataclass(frozen=True)
class Swapped:
    """One new mission on the vehicle: when it was confirmed (track seconds), its path, and why."""

    t_s: float
    path: tuple[tuple[float, float], ...]
    reason: str
    home: bool = False


class Watchdog:
    """Calls ``brake`` on a timer thread ``delay_s`` wall seconds from now unless ``still_safe()``
    says it may wait, then asks again every WATCHDOG_STEP_S; :meth:`stop` ends it and returns
    only once a brake under way has landed. ``delay_s`` None: a watchdog that never fires."""

    def __init__(self, delay_s: float | None, *, still_safe: Callable[[], bool] = lambda: False,
                 brake: Callable[[], None] = lambda: None):
        self.still_safe, self.brake = still_safe, brake
        self.lock = threading.Lock()
        self.stopped = False
        self.timer: threading.Timer | None = None
        if delay_s is not None:
            self._arm(delay_s)

    def _arm(self, delay_s: float) -> None:
        self.timer = threading.Timer(delay_s, self._fire)
        self.timer.daemon = True
        self.timer.start()

    def _fire(self) -> None:
        with self.lock:
            if self.stopped:
                return
            if self.still_safe():
                self._arm(WATCHDOG_STEP_S)
                return
            self.brake()

    def stop(self) -> None:
        with self.lock:
            self.stopped = True
            if self.timer is not None:
                self.timer.cancel()


def point_at(path, s_m: float) -> np.ndarray:
    """The point at arc length ``s_m`` along a polyline (clamped to its ends)."""
    path = np.asarray(path, float)
    along = cumulative_length_m(path)
    s_m = min(max(s_m, 0.0), along[-1])
    return np.array([np.interp(s_m, along, path[:, 0]), np.interp(s_m, along, path[:, 1])])


def probe_link_s(client: VehicleClient, mission: list[MissionItem], probes: int = LINK_PROBES) -> tuple[float, float]:
    """(one mission download, one swap's transfers): wall seconds, each the fastest of ``probes``,
    as a load spike can slow one many-fold (123 ms against 2-5 ms: the swap was then allowed 1.25 s
    where it took 0.1 s, and braked, its way on unchecked; pop-up campaign, paper case8 seed 18 at 30 %).

    A swap's transfers are timed as a swap does them (link.steps.swap_mission): ``mission``, the
    flight's own, uploaded again and read back, which before the flight changes nothing (PX4 does
    not store a list it already has again, mavlink_mission.cpp:1255; ArduPilot stores the same
    items and keeps its nav index until a mission starts, AP_Mission.h:569-572), and on ArduPilot
    one round trip more for its MISSION_SET_CURRENT (a download's time over its count + 1 round
    trips). Where the vehicle's mission is not ``mission`` (read back), nothing is uploaded: a
    swap counts UPLOAD_DOWNLOADS downloads. On PX4 the identical list timed is not stored again,
    where a swap's is (a dataman write more: the latency learnt from the swaps covers it)."""
    downloads, uploads, back = [], [], []
    for _ in range(probes):
        began = time.monotonic()
        back = client.download()
        downloads.append(time.monotonic() - began)
    download_s = min(downloads)
    if len(back) != len(mission):
        return download_s, UPLOAD_DOWNLOADS * download_s
    try:
        readback_verdict(mission, back, mission_type=MISSION, home_at_zero=client.home_is_item_zero,
                         autopilot=client.autopilot)
    except MissionRejected:
        return download_s, UPLOAD_DOWNLOADS * download_s
    for _ in range(probes):
        began = time.monotonic()
        client.upload_verified(list(mission))
        uploads.append(time.monotonic() - began)
    set_current_s = download_s / (len(back) + 1) if client.autopilot == ARDUPILOT else 0.0
    return download_s, min(uploads) + set_current_s


def scaled_events(events, scenario: Scenario, k: float) -> tuple[ZoneEvent, ...]:
    """The events with their zones on ``scenario``'s map ``k`` times larger (frames.scale_scenario)."""
    events = tuple(events)
    zones = [e.zone for e in events if e.zone is not None]
    if k == 1.0 or not zones:
        return events
    scaled = iter(scale_scenario(replace(scenario, obstacles=tuple(zones)), k).obstacles)
    return tuple(e if e.zone is None else replace(e, zone=next(scaled)) for e in events)


def _polyline(waypoints):
    """The path as one shapely geometry (a point for a single waypoint)."""
    return LineString(waypoints) if len(waypoints) > 1 else Point(waypoints[0])


def _near_world(world: Scenario, waypoints, within_m: float) -> Scenario:
    """``world`` with only the obstacles within ``within_m`` of the polyline ``waypoints``: the
    mission builder's corner checks measure every track sample against every obstacle, ~20 ms an
    obstacle on the warehouse map, which made a swap's mission take 0.5-1.6 s (NEAR_M)."""
    line = _polyline(waypoints)
    near = tuple(o for o in world.obstacles if o.geometry.distance(line) <= within_m)
    return world if len(near) == len(world.obstacles) else replace(world, obstacles=near)


def _moved_off_m(mission, world: Scenario, waypoints) -> float:
    """How far the mission's waypoints (moved by the flown-track placement) lie off ``waypoints``."""
    told = mission_path_m(mission, world)
    if told is None:
        return math.inf
    line = _polyline(waypoints)
    return float(np.max(shapely.distance(line, shapely.points(told))))


class InFlight:
    """The observer of one flight with zone events (module docstring)."""

    def __init__(self, client: VehicleClient, prepared, events, *, settings: ReplanSettings = ReplanSettings(),
                 seed: int = 0, speedup: float = 1.0, say: Say = print):
        self.client, self.prepared, self.say, self.speedup = client, prepared, say, float(speedup)
        self.world = prepared.world
        # ArduPilot restarts a swapped leg at its stopping point (sitl/mission_swap.py, measured on
        # 4.5.7): the replan plans from there; PX4 stops its old motion and comes back to the line
        # from where the upload landed to the new item (replan.px4_stop_m, measured on 1.15.4 SIH).
        # The first leg's track follows the autopilot's corner rule (mission.corner_cut.TrackModel).
        settings = replace(settings, restart_at_stopping_point=client.autopilot == "ardupilot",
                           rejoin_line=client.autopilot == "px4",
                           track_model=track_model(client.autopilot, prepared.world.flight))
        self.monitor = SwapMonitor(self.world, np.asarray(prepared.flown_plan.waypoints, float),
                                   scaled_events(events, prepared.scenario, prepared.scale), settings=settings, seed=seed)
        self.swaps: list[Swapped] = []
        self.paused = False
        self.brake_unconfirmed = False  # the watchdog's brake was sent but not confirmed (_brake_now)
        self.deferred: HabcError | None = None  # raised by finish() once the vehicle is home
        self.boot_offset_s: float | None = None  # the vehicle's time_boot at track time 0
        self.fed_s: float | None = None  # the last sample time the monitor was given
        self.typed: queue.SimpleQueue = queue.SimpleQueue()  # events typed on another thread (zone_command)
        self.typed_names: list[str] = []  # zones typed and not yet cleared, for the next command's checks
        self.flown_first = np.zeros((0, 2))  # the last new mission's waypoints from its current item on
        # ... and whether the way onto them from the vehicle was checked when it was made (mission_items)
        self.way_on_checked = False
        self.not_from_here: list[str] = []  # why the last new mission was not made from where the vehicle is
        self.making_s = 0.0  # vehicle seconds the vehicle flies on while a new mission is made
        self.watched: list[tuple[float, float, float]] = []  # (time_boot s, x, y) noted while a swap is held
        self.late_replans = 0  # late swaps replanned from where the vehicle was since the last on time (_late)
        # the mission on the vehicle took effect late and its way on from where the vehicle was then
        # cuts into a margin (_check_late): its follow-up replan must replace it or brake (_upload)
        self.way_on_cuts = False
        # how this autopilot stops (swap_policy)
        self.policy: SwapPolicy = policy_for(client.autopilot)
        link_s, swap_s = probe_link_s(client, list(for_autopilot(prepared.mission, client.autopilot).items))
        self.upload_s = self.speedup * swap_s  # vehicle seconds a swap's upload, read-back and set-current take
        self.round_trip_s = self.speedup * link_s  # ... and one download (the BRAKE's trip: _upload_watchdog)
        replan_s, mission_s = self._dry_run_s()
        self.making_s = self.dry_making_s = self.speedup * mission_s
        self.measured_s = self.speedup * (swap_s + replan_s + mission_s)
        self.makings: list[float] = []  # vehicle s each in-flight making took (_learn_making)
        self.delays: list[float] = []  # vehicle s each swap took, sample to confirmation (_learn_latency)
        self.dry_latency_s = min(MAX_SWAP_LATENCY_S,
                                 max(MIN_SWAP_LATENCY_S, LATENCY_FACTOR * self.measured_s + POSITION_PERIOD_S))
        self._set_latency(self.dry_latency_s)
        say(f"in-flight replanning of {len(self.monitor.events)} zone event(s): the replan allows "
            f"{self.latency_s:.2f} s from an event to the new mission (a replan took {1000 * replan_s:.0f} ms and "
            f"its mission {1000 * mission_s:.0f} ms, a mission download {1000 * link_s:.0f} ms, a swap's upload "
            f"{1000 * swap_s:.0f} ms, at speed-up "
            f"{self.speedup:g})")

    # ----- the observer
    def __call__(self, sample: Sample) -> list:
        """The directives for the flight monitor (link.flight), in order, after this sample's actions."""
        self.boot_offset_s = sample.boot_s - sample.t_s
        while not self.typed.empty():
            self.monitor.events = self.monitor.events + (self.typed.get(),)
        sample = self._fresh(sample)
        if sample is None:
            return []
        position, velocity = (sample.x_m, sample.y_m), (sample.vx_m_s, sample.vy_m_s)
        actions = [(a, sample) for a in self._replanning(lambda: self.monitor.on_sample(sample.t_s, position, velocity),
                                                         sample)]
        directives = []
        while actions:  # each with the sample it was decided at (a late swap's replan: the vehicle's latest)
            action, sample = actions.pop(0)
            self.say(f"t={sample.t_s:.1f} s: {type(action).__name__.lower()}: {action.reason}")
            if isinstance(action, Upload):
                directive, more, at = self._upload(action.path, action.first, action.reason, sample)
                directives.append(directive)
                actions.extend((a, at) for a in more)
            elif isinstance(action, Brake):
                directives.append(self._pause(action.reason))
            elif isinstance(action, ReturnHome):
                directives.append(self._home(action, sample))
            elif isinstance(action, Hold):
                self._pause(action.reason)
                raise self._failure(action.reason)
        return [d for d in directives if d is not None]

    def zone_command(self, words) -> str:
        """A ``habc zone add NAME ...`` / ``habc zone clear NAME`` typed while flying (events.zone_command:
        the zone checked as an [[obstacles]] entry, local metres of the scenario): it becomes an event
        that fires at the next position, exactly as an events file's would. Any thread; one line back."""
        known = [e.zone_name for e in self.monitor.events if e.action == "add"]
        cleared = [e.zone_name for e in self.monitor.events if e.action == "remove"]
        active = [n for n in known if n not in cleared] + [n for n in self.typed_names if n not in known]
        index = len(self.monitor.events) + self.typed.qsize()
        event = zone_command(words, self.prepared.scenario, active, at_s=0.0, index=index)
        (scaled,) = scaled_events((event,), self.prepared.scenario, self.prepared.scale)
        if event.action == "add":
            self.typed_names.append(event.zone_name)
        elif event.zone_name in self.typed_names:
            self.typed_names.remove(event.zone_name)
        self.typed.put(scaled)
        return f"zone {event.zone_name!r} {'added' if event.action == 'add' else 'cleared'}: replanning from the next position"

    def _fresh(self, sample: Sample) -> Sample | None:
        """The sample, or the vehicle's latest position in its place when the sample waited in the
        queue (a swap's upload holds the flight loop up) longer than STALE_S: a replan from where the
        vehicle was a second ago would plan from behind it. Samples older than one already fed are
        dropped (None)."""
        if self.fed_s is not None and sample.t_s <= self.fed_s:
            return None
        latest = self.client.latest_position()
        if latest is not None and latest.t_s - sample.boot_s > STALE_S:
            sample = self._sample_at(latest, sample)
        self.fed_s = sample.t_s
        return sample

    def _sample_at(self, latest, sample: Sample, **changes) -> Sample:
        """``sample`` moved to the vehicle's position event ``latest`` (its time and place; the
        velocity and the rest as ``sample``'s unless in ``changes``)."""
        x, y = (float(v) for v in geodetic_to_local(latest.lat_deg, latest.lon_deg, self.world.origin))
        return replace(sample, t_s=latest.t_s - self.boot_offset_s, x_m=x, y_m=y, boot_s=latest.t_s, **changes)

    def _upload(self, path, first: int, reason: str, sample: Sample):
        """(directive, the monitor's follow-up actions, the sample they were decided at) for one Upload."""
        way_on_cuts, self.way_on_cuts = self.way_on_cuts, False
        if first >= len(path):  # it reaches the goal before a new mission could take effect
            if way_on_cuts:
                # The replan models the vehicle flying the mission on it from where it is; the check
                # after that mission went up found its way on cutting a margin: left on, it flies that
                # way (0.09 m from 'ellipse', a hold stalled 2 s, ArduPilot: test_inflight's stall tests)
                why = ("the goal is reached before a new mission can take effect, but the way onto the "
                       "mission on the vehicle cuts into a margin")
                return self._pause(why), self.monitor.on_late(sample.t_s, why), sample
            return None, self.monitor.on_upload(True, sample.t_s), sample
        was_paused = self.paused
        self.watched = []  # positions noted for this swap only (_measured_velocity: not the last one's hold)
        watchdog = self._watchdog(sample, path, first)
        failed = None
        began_s, making_t = time.monotonic(), self._vehicle_now(sample)
        try:
            here = self._here()
            velocity = (sample.vx_m_s, sample.vy_m_s)
            if not self.paused:  # as the replan took it: a slow vehicle flies on along its path
                velocity = tuple(float(v) for v in self.monitor.planning_velocity(here or (sample.x_m, sample.y_m),
                                                                                  velocity))
            items, current = self.mission_items(path, first, None if here is None else (here, velocity))
        except HabcError as error:
            failed = error
        finally:
            watchdog.stop()  # a brake under way on the timer's thread lands before the checks below
        if failed is not None:
            braked_meanwhile = self.paused and not was_paused
            self.say(f"  no mission for the new path: {failed}" + ("; the watchdog braked meanwhile (making past "
                                                                   "the latency allowed for)" if braked_meanwhile else ""))
            if isinstance(failed, NoPathError):  # the builder's refusal: replanned, flying on or held
                refused = self._refused(sample)
                if refused is not None:
                    return refused
            # the watchdog's brake must reach the flight monitor even when what follows is no Brake
            # (a ReturnHome after the last attempt resumes at once: its BRAKE was unexplained)
            braked = Paused("braked while the mission was made") if braked_meanwhile else None
            refused = isinstance(failed, NoPathError)  # the builder's: the retry plans with a wider margin
            return braked, self.monitor.on_upload(False, self._vehicle_now(sample), refused=refused), sample
        if self.paused and not was_paused:  # the watchdog braked: the vehicle stops, then replans at rest
            late = "making the mission ran past the latency the replan allowed for (braked meanwhile)"
            return self._pause(late), self.monitor.on_late(sample.t_s, late), sample
        made_s = time.monotonic()
        making_took_s = self.speedup * (made_s - began_s)
        if not self.way_on_checked:
            self.say(f"  made as planned, its way on unchecked: {'; '.join(self.not_from_here) or 'no position'}")
        # held until due (a mission made sooner takes effect sooner, from further back than checked)
        hold_until_s = made_s if self.paused else (self._made_for_wall_s(began_s) if self.way_on_checked
                                                   else self._due_wall_s(sample))
        late = self._too_late(sample, making_t, hold_until_s)
        if late:
            self._learn_making(making_took_s)
            return self._late(sample, late)
        # The watch is armed before the hold: the flight loop is held up meanwhile, and a hold that
        # overran (the thread not woken in time under load) had the vehicle fly its old path on unwatched
        watch, failed, sent_s = self._upload_watchdog(sample), None, None
        try:
            late = self._hold_watching(hold_until_s, sample, making_t) if not self.paused else ""
            if not late and not (self.paused and not was_paused):
                sent_s = time.monotonic()
                directive = self._swap(items, current)
        except HabcError as error:
            failed = error
        finally:
            watch.stop()  # a brake under way on the timer's thread lands before the checks below
        if sent_s is None and self.paused and not was_paused:  # the watch braked while the mission was held
            late = (f"the mission was held {self.speedup * (time.monotonic() - made_s):.1f} vehicle s, so long "
                    "that the vehicle could no longer stop short of a zone on its old path (braked meanwhile)")
            return self._pause(late), self.monitor.on_late(sample.t_s, late), sample
        if late:  # the hold overran: the way on from where the vehicle is then is no longer clear
            self._learn_making(making_took_s)
            return self._late(sample, late)
        # the watch braked: the vehicle stops, then replans at rest
        late = (f"the upload ran {self.speedup * (time.monotonic() - sent_s):.1f} vehicle s, so long that the "
                "vehicle could no longer stop short of a zone on its old path (braked meanwhile)"
                if self.paused and not was_paused else "")
        if failed is not None:
            self.say(f"  the new mission did not reach the vehicle: {failed}" + (f"; {late}" if late else ""))
            return (self._pause(late) if late else None), self.monitor.on_upload(False, self._vehicle_now(sample)), sample
        if late:
            return self._pause(late), self.monitor.on_late(sample.t_s, late), sample
        t = self._vehicle_now(sample)
        self.swaps.append(Swapped(t, tuple(map(tuple, path)), reason))
        self.say(f"  new mission on the vehicle at t={t:.1f} s, {len(path) - first} waypoint(s) to the goal "
                 f"(wall: sample to replanned {1000 * (began_s - sample.wall_s):.0f} ms, mission "
                 f"{1000 * (made_s - began_s):.0f} ms, held {1000 * (sent_s - made_s):.0f} ms, upload "
                 f"{1000 * (time.monotonic() - sent_s):.0f} ms; "
                 f"{t - sample.t_s:.2f} vehicle s where the replan allowed {self._allowed_s():.2f})")
        # what the vehicle flies from now on is the mission, not the replanned path (later replans
        # predict its flight along it: flown_on, progress_along)
        flown = np.vstack([np.asarray(path, float)[:first], self.flown_first])
        old_path = np.asarray(self.monitor.path, float)  # what it flew until now (on_upload replaces it)
        self.monitor.on_upload(True, t, flown)
        late = self._check_late(sample, t - sample.t_s, was_paused, since_making_s=t - making_t, old_path=old_path)
        # what the swap itself took: the hold is no cost of it (learnt, it raised the latency allowed
        # for by LATENCY_FACTOR after every held swap, as each took the whole latency by design)
        self._learn_latency(t - sample.t_s - self.speedup * (sent_s - made_s))
        self._learn_making(making_took_s)
        if late:
            self.way_on_cuts = True
            return (directive, *self._late(sample, late)[1:])
        self.late_replans = 0
        return directive, [], sample

    def _late(self, sample: Sample, why: str):
        """(directive, the monitor's follow-up, the sample it was decided at) for a swap that runs or
        ran late with the way onto its mission from where the vehicle is no longer clear (``why``):
        a replan from the vehicle's latest position (:meth:`_latest_sample`), which brakes only where
        a replan for an event would (SwapMonitor.on_late), as many times in a row as the
        rule allows (swap_policy.replans_late); after that, or with no position, BRAKE and replan at rest."""
        latest = self._latest_sample(sample) if replans_late(self.late_replans) else None
        if latest is None:
            return self._pause(why), self.monitor.on_late(sample.t_s, why), sample
        self.late_replans += 1
        self.say(f"  {why}: replan from where the vehicle is at t={latest.t_s:.1f} s")
        vehicle = ((latest.x_m, latest.y_m), (latest.vx_m_s, latest.vy_m_s))
        return None, self._replanning(lambda: self.monitor.on_late(latest.t_s, why, vehicle), latest), latest

    def _refused(self, sample: Sample):
        """(directive, the monitor's follow-up, the sample it was decided at) for a path the mission
        builder refused: replanned with a wider margin (SwapMonitor.on_refused), at most
        MAX_REFUSED_REPLANS times in a row, from the vehicle's latest position while it flies on, or
        once at rest while it is held (also where the watchdog braked while the mission was made:
        that refusal had counted as a failed upload, PX4 pop-up campaign, paper case8 seeds 7 and 18
        at 60 %); None after that or with no position (the caller counts it a failed upload: brake,
        retry at rest)."""
        if self.monitor.refusals >= MAX_REFUSED_REPLANS:
            return None
        if self.paused:
            why = "the mission builder refused the new path while the vehicle is held"
            return self._pause(why), self.monitor.on_refused(sample.t_s), sample
        latest = self._latest_sample(sample)
        if latest is None:
            return None
        self.say(f"  replan with a wider margin from where the vehicle is at t={latest.t_s:.1f} s")
        vehicle = ((latest.x_m, latest.y_m), (latest.vx_m_s, latest.vy_m_s))
        return None, self._replanning(lambda: self.monitor.on_refused(latest.t_s, vehicle), latest), latest

    def _latest_sample(self, sample: Sample) -> Sample | None:
        """The vehicle's latest position as a sample, handed over now (None without one later than
        ``sample``): its velocity the mean over the time since ``sample`` when that spans at least
        two position periods (the sample's own is a window's mean too), else the sample's."""
        latest = self.client.latest_position()
        if latest is None or self.boot_offset_s is None:
            return None
        at = self._sample_at(latest, sample, wall_s=time.monotonic())
        dt = at.t_s - sample.t_s
        if dt <= 0:
            return None
        if dt >= 2.0 * POSITION_PERIOD_S:
            at = replace(at, vx_m_s=(at.x_m - sample.x_m) / dt, vy_m_s=(at.y_m - sample.y_m) / dt)
        self.fed_s = max(self.fed_s or at.t_s, at.t_s)  # samples older than this one are stale now (_fresh)
        return at

    def _made_for_wall_s(self, began_s: float) -> float:
        """Until when (wall) to hold a mission made from where the vehicle is (its way on checked for it taking effect
        :meth:`_to_come_s` after ``began_s``, the making's start, wall) back until the making time
        it was made for has passed: made sooner, it took effect sooner, and the vehicle turned for
        its first waypoint from further back than checked. The making time is learnt
        (:meth:`_learn_making`), so under load a mission is made for the vehicle's place after the
        making seen, not the dry run's (a making stalled to 0.35 s against 0.03 s in the dry run
        had each of three swaps in a row take effect 0.6 s past where it was made for, its way on
        0.009-0.024 m into a margin: paper case2 seed 1 at 30 %, bench_replan --stall-ms 300). On PX4
        too: held instead until the replan's latency was due (session 9), as a mission made as planned, it took effect past the stretch its way on was
        checked for (PX4's line from wherever the upload lands within it), and the re-check after the
        upload braked it (0.028 m into a margin, paper case3 seed 2 at 30 %)."""
        return began_s + self.making_s / max(self.speedup, 1e-9)

    def _learn_making(self, making_s: float) -> None:
        """The making time new missions are made for (:meth:`_to_come_s`), vehicle seconds, after one
        that took ``making_s``: learnt from the makings seen and the dry run's, damped (swap_policy.learnt_s)."""
        self.makings.append(making_s)
        self.making_s = learnt_s(self.dry_making_s, self.makings)

    def _due_wall_s(self, sample: Sample) -> float:
        """Until when (wall) to hold a mission made as planned (its way on from the vehicle unchecked: mission_items)
        back until, uploaded then, it takes effect where the replan has it take effect (the swap
        latency allowed for after the sample): the vehicle flies its old path meanwhile, which
        the replan checked up to there. Sent at once it took effect sooner, and the vehicle turned
        for its first waypoint from further back, at another angle (0.19 m into a margin, 0.1-0.2
        s where 0.8-1.25 s had been allowed: pop-up campaign, paper case8 seeds 7 and 18 at 30 %)."""
        return sample.wall_s + (self._allowed_s() - self.upload_s) / max(self.speedup, 1e-9)

    def _hold_watching(self, until_wall_s: float, sample: Sample, making_t: float) -> str:
        """Sleep until ``until_wall_s`` (wall), noting the vehicle's positions every WATCHDOG_STEP_S
        meanwhile (the flight loop is held up: :meth:`_measured_velocity` reads them). Why the
        mission must not go up after all ("" if it may): a hold that overran its end by more than a
        position period (the thread woken late under load) asks :meth:`_too_late` again, from where
        the vehicle is then: its upload would take effect further on than checked."""
        self.watched = []
        while True:
            self._note_position()
            wait_s = until_wall_s - time.monotonic()
            if wait_s <= 0:
                break
            time.sleep(min(wait_s, WATCHDOG_STEP_S))
        if self.speedup * (time.monotonic() - until_wall_s) <= POSITION_PERIOD_S:
            return ""
        return self._too_late(sample, making_t, time.monotonic())

    def _note_position(self) -> None:
        latest = self._latest_local()
        if latest is not None and (not self.watched or latest[0] > self.watched[-1][0]):
            self.watched.append(latest)

    def _measured_velocity(self) -> tuple[float, float] | None:
        """The vehicle's velocity over the last MEASURE_S vehicle seconds of the positions noted
        while a swap held the flight loop up (:meth:`_hold_watching`) and now; None with too few."""
        self._note_position()
        if len(self.watched) < 2:
            return None
        t1, x1, y1 = self.watched[-1]
        older = [w for w in self.watched[:-1] if t1 - w[0] >= MEASURE_S]
        if not older:
            return None
        t0, x0, y0 = older[-1]
        return (x1 - x0) / (t1 - t0), (y1 - y0) / (t1 - t0)

    def _replanning(self, replan: Callable[[], list], sample: Sample) -> list:
        """The monitor's actions from ``replan()`` (a SwapMonitor call that may replan from
        ``sample``) under a watchdog like the making's (:meth:`_watchdog`): the vehicle flies its old
        path on meanwhile, and a replan stalled by the load (the flight loop held up, nothing else
        watching) had it fly on towards a zone; braked meanwhile, the actions planned for a moving
        vehicle are void: the monitor replans at rest (SwapMonitor.on_late without a vehicle)."""
        if self.paused or (len(self.monitor.fired) >= len(self.monitor.events) and not self.monitor.zones):
            return replan()  # held, or nothing to replan round: no timer thread for every sample
        watchdog = self._stop_watchdog(sample, self._allowed_s() - self.upload_s - self.making_s)
        try:
            actions = replan()
        finally:
            watchdog.stop()
        if not self.paused:
            return actions
        why = "replanning ran so long that the vehicle could no longer stop short of a zone (braked meanwhile)"
        return self.monitor.on_late(sample.t_s, why)

    def _stop_watchdog(self, sample: Sample, due_s: float) -> Watchdog:
        """A timer that brakes the vehicle from ``due_s`` vehicle seconds after ``sample`` on, once it
        could no longer stop short of every known zone's margin after the next check and an
        upload's time (:meth:`_can_still_stop`), checked every WATCHDOG_STEP_S."""
        return self._timed_watchdog(sample, max(due_s, 0.0), self.upload_s + self.speedup * WATCHDOG_STEP_S)

    def _timed_watchdog(self, sample: Sample, due_s: float, ahead_s: float, onto=None) -> Watchdog:
        """The watchdogs' one timer: from ``due_s`` vehicle seconds after ``sample`` on, every
        WATCHDOG_STEP_S, it brakes unless the vehicle can still stop short of every known zone's
        margin ``ahead_s`` vehicle seconds on (:meth:`_can_still_stop`) or, given ``onto`` (the new
        mission from its current item on), the way onto it is still clear (:meth:`_still_flyable`)."""

        def still_safe() -> bool:  # the cheap test first: the way-on check is several track models
            return self._can_still_stop(self._assumed_velocity(sample), ahead_s) or (
                onto is not None and self._still_flyable(onto, sample, ahead_s))

        left_s = sample.wall_s + due_s / max(self.speedup, 1e-9) - time.monotonic()
        return Watchdog(max(0.0, left_s), still_safe=still_safe, brake=self._brake_now)

    def _watchdog(self, sample: Sample, path, first: int) -> Watchdog:
        """A timer that brakes the vehicle should making the mission run past the moment the upload
        must start to take effect within the latency the replan allowed for, unless the way onto
        the new path from where the vehicle is then is still clear (:meth:`_still_flyable`) or the
        vehicle can still stop before every known zone's margin after the next check and an upload's
        time (:meth:`_can_still_stop`; the late mission is then replanned from where the vehicle is
        once made, :meth:`_late`), both checked again every WATCHDOG_STEP_S; :meth:`_too_late`
        then says why."""
        if self.paused:  # held (BRAKE/LOITER): it does not move while the swap is under way
            return Watchdog(None)
        ahead_s = self.upload_s + self.speedup * WATCHDOG_STEP_S  # vehicle seconds to the next check and an upload
        return self._timed_watchdog(sample, self._allowed_s() - self.upload_s, ahead_s, onto=path[first:])

    def _upload_watchdog(self, sample: Sample) -> Watchdog:
        """A timer that brakes the vehicle should the upload of a new mission (upload, read-back,
        set-current) run past the moment the replan had it take effect (the latency allowed for
        after ``sample``), unless the way onto the new mission from where the vehicle is at the
        next check is still clear (:meth:`_still_flyable`) or the vehicle can still
        stop before every known zone's margin (:meth:`_can_still_stop`), both checked again every
        WATCHDOG_STEP_S. Until the new mission is on, the vehicle flies its old path on, the stale
        leg into the zone: a mission transfer waits 1.5 s for every frame the link loses
        (mission_protocol), 3 vehicle s at speed-up 2, and nothing else watched the vehicle
        meanwhile. The horizon is the next check and the BRAKE's own trip (a mission download's
        time, probe_link_s)."""
        if self.paused:  # held: it does not move while the mission goes up
            return Watchdog(None)
        ahead_s = self.speedup * WATCHDOG_STEP_S + self.round_trip_s
        return self._timed_watchdog(sample, self._allowed_s(), ahead_s, onto=self.flown_first)

    def _can_still_stop(self, velocity, latency_s: float) -> bool:
        """The vehicle, flying its old path on for ``latency_s`` vehicle seconds at ``velocity`` and
        then stopping (SwapPolicy.stop_m: on ArduPilot at the replan's deceleration, less than BRAKE's),
        stays out of every known zone inflated by the margin: the issue's brake rule (inside a zone's
        margin, or unable to stop before it), so a making slowed by the load need not stop a vehicle
        that is not yet committed (pop-up campaign, warehouse rack-to-shelves seed 9 at 30 %: the
        watchdog braked 0.3 s into a swap with the zone 2 m ahead). The old path is the mission's,
        clear of the map's obstacles; only the zones lie across it."""
        here = self._here()
        if here is None:
            return False
        speed = math.hypot(*velocity)
        flown, end, u = flown_on(here, velocity, latency_s, self._old_path(np.asarray(here, float)))
        flown, _ = with_fly_on(flown, end, u, self.policy.stop_m(speed, self.monitor.settings.decel_m_s2))
        reach = _polyline(flown)
        return not any(zone.inflated(self.world.margin_m).intersects(reach) for zone in self.monitor.zones.values())

    def _assumed_velocity(self, sample: Sample) -> tuple[float, float]:
        """The velocity the checks of a late swap assume (:meth:`_still_flyable`): a vehicle flying
        its mission (not held) may speed up to the cruise speed along its old path while the swap
        is under way: the sample's velocity, raised to the cruise speed, along the old path's next
        leg when slower than swap.SLOW_FRACTION of the cruise speed (a vehicle at rest in AUTO had flown on into a second
        zone while a swap that took 19 vehicle s went up, the watchdog off: test_inflight under load)."""
        velocity = np.array([sample.vx_m_s, sample.vy_m_s], float)
        cruise = float(self.world.flight.speed_m_s)
        speed = float(np.hypot(*velocity))
        if speed >= cruise:
            return float(velocity[0]), float(velocity[1])
        if speed >= SLOW_FRACTION * cruise:  # slower: its direction may be drift (SwapMonitor.planning_velocity)
            u = velocity / speed
        else:
            here = self._here() or (sample.x_m, sample.y_m)
            old = self._old_path(np.asarray(here, float))
            leg = old[1] - old[0]
            length = float(np.hypot(*leg))
            if length < 1e-9:
                return float(velocity[0]), float(velocity[1])
            u = leg / length
        return float(u[0] * cruise), float(u[1] * cruise)

    def _brake_now(self) -> None:
        self.paused = True  # first: the flight loop must learn of a brake that is sent (Paused)
        try:
            self.client.brake()
        except HabcError:
            # Not confirmed (a mode change slow to show under load may still land: the vehicle then
            # holds, and the flight loop must be told, or it calls the BRAKE unexplained, exit 5;
            # pop-up campaign, paper case8 seed 7 at 60 %): paused stays, :meth:`_pause` sends it again.
            self.brake_unconfirmed = True

    def _too_late(self, sample: Sample, making_t: float, sent_wall_s: float) -> str:
        """Why the new mission must not go up as made ("" if it may; :meth:`_late`), sent at
        ``sent_wall_s`` (wall; the end of its hold): taking effect an upload later, it would need
        the late swap's follow-up by the rule :meth:`_check_late` applies once it took effect
        (:meth:`_needs_way_on_check`; ``making_t``, the vehicle time its making began), and its
        first waypoint lies behind the vehicle (:meth:`_turns_back`) or the way onto it from where
        the vehicle is then would cut into a margin (:meth:`_still_flyable`, the same way-on
        check). The check before the upload had been the on-time test and one straight-line way
        on, the one after it several: a swap let go up on time by the first was caught by neither
        and flew 0.07-0.09 m from 'popup' (test_inflight under load)."""
        if self.paused:
            return ""
        now_s = self._vehicle_now(sample)
        wait_s = max(0.0, self.speedup * (sent_wall_s - time.monotonic()))  # vehicle s of the hold still to come
        effect_s = now_s + wait_s + self.upload_s  # when it would take effect
        delay_s, allowed = effect_s - sample.t_s, self._allowed_s()
        if not self._needs_way_on_check(delay_s, effect_s - making_t):
            return ""
        behind = self._turns_back(self.flown_first)
        if not behind and self._still_flyable(self.flown_first, sample, wait_s + self.upload_s):
            return ""
        if delay_s > allowed:
            self._learn_latency(delay_s)
        return (f"the new mission would take effect {delay_s:.1f} s after its sample (the replan allowed "
                f"{allowed:.1f} s, the way on checked for {self._to_come_s():.1f} s of making and upload), and "
                + ("the vehicle has flown past the new mission's first waypoint" if behind else
                   "the way onto the new path from here would cut into a margin"))

    def _needs_way_on_check(self, delay_s: float, since_making_s: float) -> bool:
        """A new mission taking effect ``delay_s`` vehicle s after its sample, ``since_making_s`` after
        its making began, needs its way on checked from where the vehicle is then: later than the
        replan allowed for, or than the way onto it was checked for (the making's time it was made
        for and the upload, :meth:`_to_come_s`, plus a position period), or its way on unchecked
        (made as planned), or on PX4 always (it flies its new first leg on the line from wherever
        the mission lands: replan's rejoin; a swap during the takeoff's climb flew that line across
        a corner the replan had it past, 0.06-0.09 m from 'ellipse': PX4 pop-up campaign, paper
        case10 seed 9 at 30 %)."""
        checked_for = self._to_come_s() + POSITION_PERIOD_S
        on_time = delay_s <= self._allowed_s() and since_making_s <= checked_for and self.way_on_checked
        return not on_time or self.monitor.settings.rejoin_line

    def _turns_back(self, ahead) -> bool:
        """The first of ``ahead`` lies behind the vehicle flying its old path on from where it is now
        (against the old path's heading there): a mission made late would have it turn back for a
        waypoint it has flown past, whose way back the straight-line check onto it (:meth:`_still_flyable`)
        does not model (ArduPilot flies on to its stopping point first): a making stalled to 960 ms (5.1
        vehicle s where 0.75 s were allowed) had the vehicle fly back 0.10 m past the first zone
        (test_inflight two zones, under load)."""
        here = self._here()
        headings = headings_at(self.monitor.path, here, 0.0)
        if not headings or len(ahead) == 0:
            return False
        heading = headings[-1]  # at a waypoint, the leg it flies next
        return float(np.dot(heading, np.asarray(ahead[0], float) - np.asarray(here, float))) < 0.0

    def _known_world(self, zones=None) -> Scenario:
        """The map with ``zones`` added as obstacles (default: the zones known now)."""
        zones = tuple(self.monitor.zones.values()) if zones is None else tuple(zones)
        return replace(self.world, obstacles=tuple(self.world.obstacles) + zones)

    def _still_flyable(self, ahead, sample: Sample, latency_s: float) -> bool:
        """The way from where the vehicle is now onto ``ahead[0]`` keeps the margins of the map
        and the known zones when it flies its old path on for ``latency_s`` vehicle seconds first,
        every way it may be moving (:meth:`_way_on_clearance_m`)."""
        leg = self._way_on_clearance_m(ahead, sample, latency_s)
        return leg is not None and leg >= 0

    def _dry_run_s(self) -> tuple[float, float]:
        """(replan, mission) wall seconds of a swap here besides the link, timed before the flight:
        from the start, around a zone across the planned path (a circle of DRY_RUN_RADIUS_MARGINS
        margins, as a pop-up would be) at each of DRY_RUN_FRACTIONS of it, so that the replan and
        the mission have a detour to make, the vehicle moving along the path at the cruise speed
        (the mission is then made as in flight, from where it turns: up to three builds, where
        from rest it is one, which had timed 0.06 s against 0.3 s in flight). Each zone run twice,
        the faster taken (one run on a shared machine can be slowed several-fold by the load: 961 ms
        against 142 ms measured), and the median zone counts: one zone's detour may be
        much slower or faster to make than the flight's own (one of three on the warehouse map took
        740 ms where the flight's took 150 ms; one across the middle alone had timed 20 ms where
        a flight's replan took 249 ms). The first run, which loads what any first call loads (compiled
        kernels, the map's prepared geometry), is not counted; a swap that does run slower is
        caught (_watchdog, _too_late)."""
        path = self.monitor.planned_path
        length = path_length_m(path)
        radius = DRY_RUN_RADIUS_MARGINS * self.world.margin_m
        leg = path[1] - path[0]
        velocity = tuple(float(v) for v in leg / max(float(np.hypot(*leg)), 1e-9) * self.world.flight.speed_m_s)
        here = (tuple(path[0]), velocity)
        zones = []
        for k, fraction in enumerate(DRY_RUN_FRACTIONS):
            centre = tuple(float(v) for v in point_at(path, fraction * length))
            dry = (Obstacle(name="dry-run", kind="circle", geometry=circle_to_polygon(centre, radius), center=centre,
                            radius_m=radius),)
            runs = []
            for _ in range(3 if k == 0 else 2):
                began = time.monotonic()
                try:  # as in flight: the vehicle moving along its path, the mission made from where it is
                    result = replan(self.world, dry, VehicleState(tuple(path[0]), velocity), path[1:],
                                    self.monitor.settings, seed=0)
                    replanned = time.monotonic()
                    self.mission_items(result.path, result.takes_effect_index + 1, here, zones=dry)
                except HabcError:
                    replanned = time.monotonic()  # the dry run only times; the flight's own replans report failures
                runs.append((replanned - began, time.monotonic() - replanned))
            zones.append(min(runs[1:] if k == 0 else runs, key=sum))
        return sorted(zones, key=sum)[len(zones) // 2]

    def _check_late(self, sample: Sample, delay_s: float, was_paused: bool, *, since_making_s: float = 0.0,
                    old_path=None) -> str:
        """Why the new mission needs the late swap's follow-up (:meth:`_late`; "" if it does not): it
        took effect later than the replan allowed for, or later than the way onto it was checked for
        (``since_making_s``, vehicle seconds from the start of its making, against
        :meth:`_to_come_s`), or with the way onto it unchecked: the vehicle is elsewhere than
        planned, so its predicted way onto the new mission from where it is now
        (replan.first_leg_clearance_m, the mission's corner-cut model) is checked against the map
        and the zones, and it is needed when that way would cut into a margin. ``old_path``: the path
        the vehicle flew until the swap, whose headings where it is now are checked too
        (:meth:`_headings_on`), as is its velocity measured while the swap was held (:meth:`_measured_velocity`)."""
        # The way on is checked for the making's dry-run median (_to_come_s), so a making slower
        # than that has the vehicle take effect further on than checked, maybe past the turn point,
        # well within the latency the replan allowed for (which adds the replan's time and 25 %)
        if was_paused or not self._needs_way_on_check(delay_s, since_making_s):
            return ""  # held during the upload: where the replan planned from (real ArduPilot drifts a
            # few mm in BRAKE: the check from there braked it again for 0.007 m); or on time, the way
            # onto it checked from where the vehicle was. A mission as planned, its way on unchecked
            # (mission_items), taking effect sooner than planned has the vehicle turn for its first
            # waypoint from where it is: through the first zone, 0.08 m from it (test_inflight two
            # zones, the second mission 0.2 s after the first).
        leg = self._way_on_clearance_m(self.flown_first, sample, 0.0, old_path)
        if leg is None or leg >= 0:
            return ""
        unchecked = "" if self.way_on_checked else "; made as planned, its way on unchecked"
        return (f"the new mission took {delay_s:.1f} s to take effect (the replan allowed "
                f"{self._allowed_s():.1f} s{unchecked}) and the way onto it from here would cut "
                f"{-leg:.3f} m into a margin")

    def _way_on_clearance_m(self, ahead, sample: Sample, latency_s: float, old_path=None) -> float | None:
        """replan.first_leg_clearance_m of the way from where the vehicle is now onto ``ahead`` (the
        new mission from its current item on), flying its old path on for ``latency_s`` vehicle
        seconds first, the least over every way the vehicle may be moving then (below); None with no
        position. The one way-on check of a late swap, before its upload (:meth:`_too_late`, the
        watchdogs) and after it took effect (:meth:`_check_late`): the check before the upload had
        been one straight-line model of these, more optimistic than the one after (test_inflight
        under load: a swap let go up late 0.07-0.09 m from 'popup'). ``old_path``: the path the
        vehicle flies until the swap (default: the monitor's)."""
        here = self._here()
        if here is None:
            return None
        old_path = self.monitor.path if old_path is None else old_path
        world = self._known_world()
        velocity = self._assumed_velocity(sample)
        joins = [self._join(velocity)]
        if self.monitor.settings.restart_at_stopping_point:
            # ArduPilot restarts the leg at the stopping point of its motion when the set-current
            # lands (AC_WPNav.cpp:294, AC_PosControl.cpp:1083-1105): at its own speed too, which may
            # be below the speed assumed above. (A turn from here itself had been checked: the
            # emulator turned 0.2 m on where the model had 1.0 m, 0.07 m from 'circle', paper case8
            # seed 7 at 30 %; that was the emulator flying the set-current's restarted leg from where
            # the vehicle was, since mended: sitl/modes.py _restart_origin.)
            speed = math.hypot(sample.vx_m_s, sample.vy_m_s)
            joins.append(joins[0] | {"corner_ahead_m": restart_fly_on_m(speed, self.monitor.settings.decel_m_s2)})
        checks = [(velocity, join) for join in joins]
        # The sample's velocity is the event's: a vehicle that has rounded a bend of its old path
        # since heads elsewhere, and PX4's stop before its rejoin goes on along that heading (from
        # the sample's heading the way on was clear by 0.06-0.08 m, along the bend's next leg it
        # cut 0.106-0.140 m; the flight went 0.07 m from 'popup': PX4 pop-up campaign, paper case7
        # seed 6 at 30 %)
        speed = math.hypot(*velocity)
        for heading in self._headings_on(old_path, here):
            along = (float(heading[0] * speed), float(heading[1] * speed))
            checks.append((along, self._join(along)))
        # and as measured while the swap was held: a vehicle still stopping after the swap before
        # (PX4 goes on px4_stop_m along its heading then) heads along neither
        measured = self._measured_velocity()
        if measured is not None and math.hypot(*measured) >= STOPPED_M_S:
            checks.append((measured, self._join(measured)))
        if self.monitor.settings.rejoin_line:
            # PX4 from its own velocity too: a vehicle still climbing over its start flies the line
            # from there, straight (paper case10 seed 9 at 30 %)
            actual = (float(sample.vx_m_s), float(sample.vy_m_s))
            checks.append((actual, self._join(actual)))
        flown_on_path = self._old_path(np.asarray(here, float))
        return min(self._way_on_m(world, here, v, ahead, latency_s, flown_on_path, join) for v, join in checks)

    def _headings_on(self, old_path, here) -> list[np.ndarray]:
        """replan.headings_near on ``old_path`` within the acceptance radius of the vehicle at ``here``."""
        return headings_near(old_path, here, float(self.monitor.settings.track_model.acceptance_radius_m))

    def _learn_latency(self, delay_s: float) -> None:
        """The latency the replan allows for after a swap that took ``delay_s`` vehicle seconds: the
        dry run's, or LATENCY_FACTOR times the swap time learnt from the swaps seen and the dry run's
        measurement, damped (swap_policy.learnt_s: one stall teaches nothing), at most what
        ReplanSettings takes (a swap of 52 vehicle s under load had made it 103 s: exit 2)."""
        self.delays.append(delay_s)
        learnt = LATENCY_FACTOR * learnt_s(self.measured_s, self.delays, MAX_SWAP_LATENCY_S)
        self._set_latency(min(max(self.dry_latency_s, learnt), MAX_SWAP_LATENCY_S))

    def _set_latency(self, latency_s: float) -> None:
        """The latency the replan allows for, and the quicker one it may plan for instead where that
        one brakes (SwapMonitor.quick_latency_s): the swap as measured, without LATENCY_FACTOR's headroom."""
        self.latency_s = latency_s
        # a mission is held back until it is due (_due_wall_s, _made_for_wall_s): it takes effect
        # in the upload's last stretch of the latency, not sooner (a position period to spare)
        self.monitor.settings = replace(self.monitor.settings, swap_latency_s=latency_s,
                                        landing_window_s=min(self.upload_s + POSITION_PERIOD_S, latency_s))
        self.monitor.quick_latency_s = max(MIN_SWAP_LATENCY_S, (latency_s - POSITION_PERIOD_S) / LATENCY_FACTOR)

    def _allowed_s(self) -> float:
        """Vehicle seconds from its sample the pending new mission was planned to take effect in:
        the latency allowed for, or the quicker one (Replan.swap_latency_s)."""
        pending = self.monitor.pending
        return self.monitor.settings.swap_latency_s if pending is None else pending.swap_latency_s

    def _home(self, action: ReturnHome, sample: Sample):
        went_wrong = self.monitor.attempts >= MAX_UPLOAD_ATTEMPTS
        self.deferred = self._failure(action.reason, link=went_wrong)
        try:
            directive = self._swap(*self.mission_items(action.path, 1))
        except HabcError as error:
            self._pause(action.reason)
            raise self._failure(f"{action.reason}; and the mission home did not reach the vehicle ({error}): "
                                "left holding", link=True) from None
        self.swaps.append(Swapped(self._vehicle_now(sample), tuple(map(tuple, action.path)), action.reason, home=True))
        return directive

    def _failure(self, reason: str, *, link: bool | None = None) -> HabcError:
        link = self.monitor.attempts >= MAX_UPLOAD_ATTEMPTS if link is None else link
        return (LinkError if link else NoPathError)(f"{self.prepared.plan.case}: {reason}")

    def _pause(self, reason: str):
        if not self.paused or self.brake_unconfirmed:
            self.client.brake()
            self.paused, self.brake_unconfirmed = True, False
        return Paused(reason)  # also after the watchdog braked: the flight monitor must know

    def _swap(self, items, current: int) -> NewMission:
        """Upload, verify and make current a new mission (:meth:`mission_items`); AUTO again if the
        vehicle was held when the swap began (not if the upload's watch braked it meanwhile:
        :meth:`_upload_watchdog`)."""
        resumed = self.paused
        swap_mission(self.client, list(items), current)
        if resumed:
            self.client.set_mode("auto")
            self.paused = False
        return NewMission(items=tuple(items), current=current, resumed=resumed)

    def mission_items(self, path, first: int, here=None, *, zones=None):
        """(items, seq of the item to make current) for ``path[first:]``, flown from ``path[first - 1]``
        (where the new mission takes effect), on the map with the zones known now.

        ``here`` (the vehicle's position and velocity now, local metres and m/s): the new mission
        starts where the vehicle is (:meth:`_from_here`), so that the mission builder's corner model
        sees the corner at ``path[first]`` as the vehicle will fly it (a mission taking effect sooner
        than the replan allowed for heads for ``path[first]`` from before the planned turn point,
        at another angle); failing that, it flies what is still ahead of the stretch it was to fly
        first (``path[:first]``), and failing that ``path[first - 1:]`` as planned.

        An escape (the vehicle at rest inside a zone's or an obstacle's margin: replan's first leg
        leaves it the shortest way) cannot be a mission leg, which the builder rightly refuses; the mission is
        then made from the escape point on, and its NAV_TAKEOFF there becomes the NAV_WAYPOINT the
        vehicle flies first (from rest: no corner to cut). ``zones``: the zones (default: those known now)."""
        world = self._known_world(zones)
        path = np.asarray(path, float)
        # An escape is flown from rest. A moving vehicle whose predicted place when the new mission
        # takes effect falls in a margin (a long latency allowed for) may get the mission sooner,
        # far behind that place: its escape point, made the item to fly first, would be flown to in
        # a straight line across the corners of the old path (0.06-0.09 m from the ellipse,
        # test_inflight's lifted zone under load). It gets the mission of the path as planned, which
        # the builder refuses (a start inside the margin): the upload fails, it brakes and replans.
        moving = here is not None and math.hypot(*here[1]) >= STOPPED_M_S and not self.paused
        escape = first < len(path) and self._inside_margin(path[first - 1], world) and not moving
        if escape and first + 1 < len(path):
            start, waypoints = first, path[first:]
        else:
            start, waypoints = first - 1, path[first - 1:]
        mission, self.not_from_here = None, []
        if start == first - 1 and here is not None:
            mission = self._from_here(path, first, here, world)
        self.way_on_checked = mission is not None or not moving
        mission = mission or self._mission_of(waypoints, world)
        told = mission_path_m(mission, world)
        # what the vehicle flies from the item made current on (the way onto it: _check_late)
        self.flown_first = np.asarray(waypoints if told is None else told, float)[0 if start == first else 1:]
        items = list(mission.items)
        current = mission.waypoint_seqs[0]
        if start == first:
            current = next(it.seq for it in items if it.command == mavlink2.MAV_CMD_NAV_TAKEOFF)
            items = [replace(it, command=mavlink2.MAV_CMD_NAV_WAYPOINT) if it.seq == current else it for it in items]
        # Only the item to fly first flagged current: PX4 makes the flagged item current on upload
        # (mavlink_mission.cpp), and the builder flags seq 0 (the takeoff or home).
        return [replace(it, current=int(it.seq == current)) for it in items], current

    def _from_here(self, path, first: int, here, world):
        """The new mission from where the vehicle turns for it (:meth:`_turn_point`), when the
        builder takes it and the way onto its first waypoint from the vehicle's position and
        velocity keeps the margins (:meth:`_direct_clearance_m`, checked on the waypoints as the
        builder placed them): straight to ``path[first]`` (the builder then models the corner
        there as the vehicle will fly it), else along what is still ahead of it of the stretch it
        was to fly first; None if neither. The vehicle flies from where it is, not from the
        mission's start: unchecked, that way onto a committed waypoint passed a map obstacle at
        0.10 m (pop-up campaign, paper case8 seed 7 at 30 %)."""
        candidates = (np.vstack([self._turn_point(here), path[first:]]),
                      self._still_ahead(path, first, here[0], self._passed_m(here)))
        self.not_from_here = []
        for way, waypoints in zip(("from the turn point", "along what is still ahead"), candidates):
            leg = self._direct_clearance_m(world, here, waypoints[1:])
            if leg < 0:
                self.not_from_here.append(f"{way}: the way on cuts {-leg:.3f} m into a margin")
                continue
            # the builder's placement may move or merge the first waypoint, the way onto which was
            # checked as planned (its model flies the mission from rest at its start, not from the
            # vehicle's velocity): kept where it is first (free, it had moved 0.26 m and merged 10
            # points to 4, the way onto the placed one 0.002 m into a margin: paper case3 seed 2 at
            # 60 %; kept, the build is also faster: 22-195 against 25-430 ms over 5 swaps replayed)
            for keep_first in (True, False):
                try:
                    mission = self._mission_of(waypoints, world, keep_first=keep_first)
                except NoPathError as error:  # not clear by the builder's rules: the next way, else path[first - 1:]
                    self.not_from_here.append(f"{way}{'' if keep_first else ', placed freely'}: the builder refused "
                                              f"it ({error})")
                    continue
                told = mission_path_m(mission, world)
                leg = math.inf if told is None else self._direct_clearance_m(world, here, told[1:])
                if leg >= 0:
                    return mission
                moved = float(np.hypot(*(told[1] - waypoints[1])))
                self.not_from_here.append(f"{way}{'' if keep_first else ', placed freely'}: the way onto the placed "
                                          f"waypoints cuts {-leg:.3f} m into a margin (the first moved {moved:.3f} m, "
                                          f"{len(told)} of {len(waypoints)} points)")
        return None

    def _mission_of(self, waypoints, world, *, keep_first: bool = False):
        waypoints = tuple((float(x), float(y)) for x, y in waypoints)
        base = self.prepared.flown_plan
        plan = replace(base, waypoints=waypoints, length_m=path_length_m(np.asarray(waypoints)),
                       unshortened_length_m=path_length_m(np.asarray(waypoints)), case=f"{base.case}-swap")
        near = _near_world(world, waypoints, NEAR_M + self.world.margin_m)
        # for_time=False: the time polish would add 0.1-1 s to the swap's latency
        # PX4's velocity integrator goes on into the new mission (TrackModel.start_integrator_m_s2)
        options = {"autopilot": self.client.autopilot, "end": self.prepared.end, "for_time": False,
                   "takeoff": self._taking_off(), "integrator_m_s2": self.monitor.integrator_m_s2,
                   "keep_first": keep_first}
        mission = plan_to_mission(plan, near, **options)
        if near is world or _moved_off_m(mission, world, waypoints) <= NEAR_M - 2.0 * CUT_CAP_M:
            return mission
        return plan_to_mission(plan, world, **options)

    def _direct_clearance_m(self, world, here, ahead) -> float:
        """replan.first_leg_clearance_m of the way from ``here`` (position, velocity) onto ``ahead``
        (>= 0: it keeps the margins), the vehicle flying its old path on for :meth:`_to_come_s` first."""
        position, velocity = here
        return self._way_on_m(world, position, velocity, ahead, self._to_come_s(), self._old_path(position))

    def _way_on_m(self, world, position, velocity, ahead, latency_s: float, old_path, join: dict | None = None) -> float:
        """replan.way_on_clearance_m, the replan's own first-leg model, on the vehicle's track model
        (:meth:`_track_model`); ``join``: another turn than its velocity's (ArduPilot's restart at
        the sample's speed)."""
        if join is None:
            return way_on_clearance_m(world, position, velocity, ahead, self.world.margin_m, self.monitor.settings,
                                      latency_s=latency_s, old_path=old_path,
                                      integrator_m_s2=self.monitor.integrator_m_s2, model=self._track_model())
        onto = np.vstack([np.asarray(position, float), np.asarray(ahead, float)])
        return first_leg_clearance_m(world, onto, velocity, self.world.margin_m, latency_s=latency_s,
                                     old_path=old_path, **join)

    def _turn_point(self, here) -> np.ndarray:
        """Where the vehicle at ``here`` (position, velocity) turns for the new mission's first
        waypoint, as replan.first_leg_track models it: on along its old path for the upload, then
        ArduPilot's fly-on to its stopping point, where its restarted leg begins (replan.
        restart_fly_on_m), or on PX4 where the upload lands: its first leg is the line from there
        (replan.first_leg_track's rejoin). The new mission starts there, so that the builder's
        corner model sees the corner at its first waypoint as it is flown (from ``here`` itself the
        corner's angle is another: the 0.08-0.10 m approaches to map obstacles of the pop-up campaign)."""
        position, velocity = here
        speed = math.hypot(*velocity)
        if speed < STOPPED_M_S:
            return np.asarray(position, float)
        _, end, u = flown_on(position, velocity, self._to_come_s(), self._old_path(position))
        if self.monitor.settings.rejoin_line:
            return end
        fly_on = self._fly_on_m(velocity)
        return end + u * (blend_half_length_m(speed) if fly_on is None else fly_on)

    def _to_come_s(self) -> float:
        """Vehicle seconds from the start of making a new mission to its taking effect: the making
        (timed in the dry run) and the upload. Only the upload had been counted: a mission that took
        0.3 s to make took effect 0.6 vehicle s later than its first leg was checked from, and its
        way on cut 0.07 m into a margin (pop-up campaign, paper case9 seed 8 at 60 %)."""
        return self.making_s + self.upload_s

    def _old_path(self, position) -> np.ndarray:
        """The path the vehicle flies until a new mission takes effect, from ``position`` on."""
        return np.vstack([position, progress_along(self.monitor.path, position)[1]])

    def _join(self, velocity) -> dict:
        """How the vehicle turns onto a new mission, as replan.first_leg_clearance_m takes it
        (replan.way_on: ArduPilot's restart at its stopping point, PX4's stop and rejoin of the line)."""
        return way_on(self.monitor.settings, math.hypot(*velocity), self.monitor.integrator_m_s2, self._track_model())

    def _track_model(self):
        """The settings' track model; PX4 still climbing over its start (:meth:`_taking_off`) flies
        its first leg from the climb's end."""
        model = self.monitor.settings.track_model
        if model.px4 and self._taking_off():
            model = replace(model, takeoff_m=float(self.world.flight.altitude_m))
        return model

    def _taking_off(self) -> bool:
        """The vehicle has not left its start and has had no new mission: it is (or will be) still
        climbing when a new mission lands, whose first leg PX4 then flies slowly at the climb's end
        and whose first bend it takes early and cuts (mission.px4_track's climb; a zone at the start
        of paper case11 seed 10 had a mission checked as if at altitude fly 0.06-0.08 m from it)."""
        return not self.swaps and self.monitor.flown_m < START_M

    def _fly_on_m(self, velocity) -> float | None:
        """How far past where a new mission takes effect the vehicle turns: ArduPilot's stopping
        point (replan.restart_fly_on_m); None otherwise."""
        if not self.monitor.settings.restart_at_stopping_point:
            return None
        return restart_fly_on_m(math.hypot(*velocity), self.monitor.settings.decel_m_s2)

    def _passed_m(self, here) -> float:
        """Metres of its path the vehicle at ``here`` (position, velocity) flies before it turns for
        a new mission (:meth:`_turn_point`): a waypoint it passes meanwhile cannot be the one it
        flies first, which ArduPilot would turn back for from its stopping point (the 0.09 m approach to
        the ellipse of the pop-up campaign's paper case6 seed 16 at 60 %)."""
        position, velocity = here
        speed = math.hypot(*velocity)
        if speed < STOPPED_M_S:
            return 0.0
        if self.monitor.settings.rejoin_line:
            return speed * self._to_come_s() + px4_stop_m(speed)
        fly_on = self._fly_on_m(velocity)
        return speed * self._to_come_s() + (blend_half_length_m(speed) if fly_on is None else fly_on)

    @staticmethod
    def _still_ahead(path: np.ndarray, first: int, here, passed_m: float = 0.0) -> np.ndarray:
        """The new mission's points, its start first: ``path[first - 1:]``, or, with ``here``, the
        vehicle's place on the committed stretch ``path[:first]`` and the points of it more than
        ``passed_m`` ahead (:meth:`_passed_m`)."""
        if here is None or first < 2:
            return path[first - 1:]
        committed = path[:first]
        along = cumulative_length_m(committed)
        line = LineString(committed)
        s_now = line.project(Point(float(here[0]), float(here[1])))
        ahead = [j for j in range(1, first) if along[j] > s_now + max(passed_m, AHEAD_TOLERANCE_M)]
        if not ahead:
            return path[first - 1:]
        at = np.asarray(line.interpolate(s_now).coords[0])
        return np.vstack([at, path[ahead[0]:]])

    def _inside_margin(self, point, world) -> bool:
        """Inside the margin of a map obstacle (a flown track may use part of it) or of a zone."""
        here = Point(float(point[0]), float(point[1]))
        return any(o.inflated(self.world.margin_m).intersects(here) for o in world.obstacles)

    def _here(self):
        """The vehicle's latest position, local metres (None before any)."""
        latest = self._latest_local()
        return None if latest is None else latest[1:]

    def _latest_local(self) -> tuple[float, float, float] | None:
        """(time_boot s, x, y local metres) of the vehicle's latest position (None before any)."""
        latest = self.client.latest_position()
        if latest is None:
            return None
        x, y = geodetic_to_local(latest.lat_deg, latest.lon_deg, self.world.origin)
        return float(latest.t_s), float(x), float(y)

    def _vehicle_now(self, sample: Sample) -> float:
        """Track seconds now: the vehicle's latest position time when the backend has one, else the
        sample's time plus the wall time since, at the emulator's speed-up."""
        latest = self.client.latest_position()
        if latest is not None and latest.t_s > 0 and self.boot_offset_s is not None:
            return max(sample.t_s, latest.t_s - self.boot_offset_s)
        return sample.t_s + (time.monotonic() - sample.wall_s) * self.speedup

    # ----- the live guard and the report
    def clearance(self, x_m: float, y_m: float) -> tuple[str | None, float]:
        """Nearest of the map's obstacles and of the zones the vehicle could avoid by now (those it has
        turned onto the new leg for, and not lifted)."""
        name, distance = nearest_obstacle(self.world, [(x_m, y_m)])
        for record in self.monitor.records:
            if record.action != "add" or record.swap_s is None or record.lifted_at_s != math.inf:
                continue
            d = float(record.zone.geometry.distance(Point(x_m, y_m)))
            if d < distance:
                name, distance = record.zone.name, d
        return name, distance

    def report(self, flight, verify_margin_m: float) -> list[dict]:
        xy = np.column_stack([flight.x_m, flight.y_m])
        return self.monitor.report(flight.t_s, xy, verify_margin_m)

    def pictures(self) -> dict:
        """What the rerun recording shows (viz.log_replans): each zone with when it appeared and was
        lifted (track seconds), and each new path with when it reached the vehicle."""
        zones = [(r.zone, r.known_at_s, r.lifted_at_s) for r in self.monitor.records if r.action == "add"]
        return {"zones": zones, "paths": [(s.t_s, s.path, s.home) for s in self.swaps]}

    def finish(self) -> None:
        """After a flight that ended normally: raise what went wrong if it went home instead."""
        if self.deferred is not None:
            raise self.deferred
