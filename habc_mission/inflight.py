"""In-flight replanning carried out on the vehicle (issue 14): swap.SwapMonitor's actions done with
a vehicle client, as the observer link.flight.fly_mission calls once per position.

    InFlight(client, prepared, events, *, settings=, seed=, speedup=, say=)   the observer
    InFlight.clearance(x_m, y_m) -> (name, m)    the live guard's: the map, and each zone once avoidable
    InFlight.report(flight, verify_margin_m) -> [dict]   the flight report's ``events`` list
    InFlight.finish()                            the deferred error of a flight that went home (3 / 5)

Everything is on the flown map (``prepared.world``, the scenario ``prepared.scale`` times larger):
the events' zones are scaled once here. Per action:

    Upload      the mission for the new path from where it takes effect (mission.items
                plan_to_mission, on the map with the known zones), uploaded and read back
                (client.upload_verified, link/steps.py) while in AUTO, then MISSION_SET_CURRENT to
                its first waypoint (ArduPilot keeps flying a stale item outside WP submode
                otherwise: docs/swap-measurements.md), and AUTO again if it had been stopped.
                A mission that cannot be made or an upload that fails counts as a failed upload
                (SwapMonitor.on_upload(False)): the monitor brakes and retries from rest.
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
import time
from dataclasses import dataclass, replace
from typing import Callable

import numpy as np
from shapely.geometry import Point

from .errors import HabcError, LinkError, NoPathError
from .events import ZoneEvent
from .frames import scale_scenario
from .geometry import nearest_obstacle, path_length_m
from .link.flight import NewMission, Paused, Sample
from .link.protocol import VehicleClient
from .mission.items import plan_to_mission
from .replan import ReplanSettings
from .scenario import Scenario
from .swap import MAX_UPLOAD_ATTEMPTS, Brake, Hold, ReturnHome, SwapMonitor, Upload

Say = Callable[[str], None]


@dataclass(frozen=True)
class Swapped:
    """One new mission on the vehicle: when it was confirmed (track seconds), its path, and why."""

    t_s: float
    path: tuple[tuple[float, float], ...]
    reason: str
    home: bool = False


def scaled_events(events, scenario: Scenario, k: float) -> tuple[ZoneEvent, ...]:
    """The events with their zones on ``scenario``'s map ``k`` times larger (frames.scale_scenario)."""
    events = tuple(events)
    zones = [e.zone for e in events if e.zone is not None]
    if k == 1.0 or not zones:
        return events
    scaled = iter(scale_scenario(replace(scenario, obstacles=tuple(zones)), k).obstacles)
    return tuple(e if e.zone is None else replace(e, zone=next(scaled)) for e in events)


class InFlight:
    """The observer of one flight with zone events (module docstring)."""

    def __init__(self, client: VehicleClient, prepared, events, *, settings: ReplanSettings = ReplanSettings(),
                 seed: int = 0, speedup: float = 1.0, say: Say = print):
        self.client, self.prepared, self.say, self.speedup = client, prepared, say, float(speedup)
        self.world = prepared.world
        self.monitor = SwapMonitor(self.world, np.asarray(prepared.flown_plan.waypoints, float),
                                   scaled_events(events, prepared.scenario, prepared.scale), settings=settings, seed=seed)
        self.swaps: list[Swapped] = []
        self.paused = False
        self.deferred: HabcError | None = None  # raised by finish() once the vehicle is home
        self.boot_offset_s: float | None = None  # the vehicle's time_boot at track time 0

    # ----- the observer
    def __call__(self, sample: Sample):
        self.boot_offset_s = sample.boot_s - sample.t_s
        actions = list(self.monitor.on_sample(sample.t_s, (sample.x_m, sample.y_m), (sample.vx_m_s, sample.vy_m_s)))
        directive = None
        while actions:
            action = actions.pop(0)
            self.say(f"t={sample.t_s:.1f} s: {type(action).__name__.lower()}: {action.reason}")
            if isinstance(action, Upload):
                directive, more = self._upload(action.path, action.first, action.reason, sample) or (directive, [])
                actions.extend(more)
            elif isinstance(action, Brake):
                directive = self._pause(action.reason) or directive
            elif isinstance(action, ReturnHome):
                directive = self._home(action, sample) or directive
            elif isinstance(action, Hold):
                self._pause(action.reason)
                raise self._failure(action.reason)
        return directive

    def _upload(self, path, first: int, reason: str, sample: Sample):
        """(directive, the monitor's follow-up actions) for one Upload."""
        if first >= len(path):  # it reaches the goal before a new mission could take effect
            return None, self.monitor.on_upload(True, sample.t_s)
        try:
            directive = self._swap(path, first)
        except HabcError as error:
            self.say(f"  the new mission did not reach the vehicle: {error}")
            return None, self.monitor.on_upload(False, self._vehicle_now(sample))
        t = self._vehicle_now(sample)
        self.swaps.append(Swapped(t, tuple(map(tuple, path)), reason))
        self.say(f"  new mission on the vehicle at t={t:.1f} s, {len(path) - first} waypoint(s) to the goal")
        return directive, self.monitor.on_upload(True, t)

    def _home(self, action: ReturnHome, sample: Sample):
        went_wrong = self.monitor.attempts >= MAX_UPLOAD_ATTEMPTS
        self.deferred = self._failure(action.reason, link=went_wrong)
        try:
            directive = self._swap(action.path, 1)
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
        if not self.paused:
            self.client.brake()
            self.paused = True
        return Paused(reason)

    def _swap(self, path, first: int) -> NewMission:
        """Make, upload, verify and make current the mission that flies ``path[first:]``."""
        items, current = self.mission_items(path, first)
        self.client.upload_verified(list(items))
        self.client.set_current(current)
        resumed = self.paused
        if resumed:
            self.client.set_mode("auto")
            self.paused = False
        return NewMission(items=tuple(items), current=current, resumed=resumed)

    def mission_items(self, path, first: int):
        """(items, seq of the first new waypoint) for ``path[first:]``, flown from ``path[first - 1]``
        (where the new mission takes effect), on the map with the zones known now."""
        waypoints = tuple((float(x), float(y)) for x, y in path[first - 1:])
        base = self.prepared.flown_plan
        plan = replace(base, waypoints=waypoints, length_m=path_length_m(np.asarray(waypoints)),
                       unshortened_length_m=path_length_m(np.asarray(waypoints)), case=f"{base.case}-swap")
        world = replace(self.world, obstacles=tuple(self.world.obstacles) + tuple(self.monitor.zones.values()))
        mission = plan_to_mission(plan, world, autopilot=self.client.autopilot, end=self.prepared.end)
        current = mission.waypoint_seqs[0]
        # Only the new first waypoint flagged current: PX4 makes the flagged item current on upload
        # (mavlink_mission.cpp), and the builder flags seq 0 (the takeoff or home).
        return [replace(it, current=int(it.seq == current)) for it in mission.items], current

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
