"""The in-flight swap as a monitor: telemetry in, actions out, no I/O (issue 14).

The flight loop feeds every position sample to :meth:`SwapMonitor.on_sample` and carries out the
actions it returns with its vehicle client; it reports how an upload went with
:meth:`SwapMonitor.on_upload`. Everything the flight report's ``events`` list needs is kept here
(:meth:`SwapMonitor.report`).

    Upload(path, first)  upload the mission for ``path[first:]`` while in AUTO (the vehicle is at
                   path[0]; what lies before ``first`` it flies of its old mission meanwhile), set
                   the current item to its first waypoint, read back and verify
    Brake(reason)  BRAKE (ArduPilot) / LOITER (PX4) now; the monitor replans once the vehicle is
                   slower than replan.STOPPED_M_S (for SETTLE_S)
    ReturnHome(path)  no way on to the goal: fly ``path`` back to the start and RTL from there
    Hold(reason)   no way on and none back: stay where it is (the caller's exit code 3 or 5)

Zones are planned round grown by ZONE_PAD_FRACTION of the margin (:func:`padded_zone`); what the
report says of them is measured against the zone itself.

Rules, in order, at each sample: the events whose moment came (``at_fraction``: the distance
flown over the planned path's length; ``at_s``: seconds since the monitor started) change the
known zones; if they did, or a brake was waiting for the vehicle to stop, replan from the sample
(replan.replan). A replan that says brake gives Brake; one that finds no path to the goal gives
Brake while the vehicle moves (the way back is planned from rest), then ReturnHome along a path
planned to the start, or Hold. A new mission that took effect later than the
replan allowed for, with the way onto it from where the vehicle is now crossing a zone's margin,
gives a replan from where the vehicle is then (its Brake or Upload), or Brake when the caller has
no such state (:meth:`SwapMonitor.on_late`). A path the mission builder refused while the vehicle
flies on gives a replan from where it is then with a wider margin (:meth:`SwapMonitor.on_refused`,
REFUSED_MARGIN_GROWTH), up to MAX_REFUSED_REPLANS in a row; refused while the vehicle is held, the same
replan once it is at rest. A failed upload gives Brake, and the next
sample at rest retries the same replan; after ``MAX_UPLOAD_ATTEMPTS`` failures ReturnHome.
The swap time of a zone is from its event to the first sample, once the new mission is on the
vehicle, whose velocity points within ``ON_LEG_DEG`` of the new path's first waypoint, or that is
within the margin of one of the new path's legs (from where it takes effect on) moving along it
within ``ON_LEG_DEG`` (the corner cut onto it); its upload time is from the event to the caller's confirmation that the
new mission is on the vehicle and current (the vehicle time ``on_upload`` is given).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
from shapely.geometry.polygon import orient

from .errors import NoPathError
from .events import ZoneEvent, due_events
from .mission.px4_track import px4_integrator_estimate
from .replan import STOPPED_M_S, Replan, ReplanSettings, VehicleState, progress_along, replan, zone_verdict
from .scenario import Obstacle, Scenario, obstacle_from_dict

MAX_UPLOAD_ATTEMPTS = 3
# Zones are planned round (replan, and the mission made of it) grown by this share of the margin; the
# report and the guard measure against the zone itself. The mission's corner model keeps the
# predicted flown track in the flight margin budget; the way onto a new mission from the vehicle's
# velocity, which it does not model, used the rest of it on the emulator (tracks 0.09-0.10 m from
# zones at a 0.1 m verify margin in the pop-up campaign).
ZONE_PAD_FRACTION = 0.25
ON_LEG_DEG = 20.0  # the vehicle is on the new leg when its course is this close to the leg's
# Slower than this share of the cruise speed and not braked, a vehicle in its mission is taken to
# fly on along its path at the cruise speed (SwapMonitor.planning_velocity)
SLOW_FRACTION = 0.5
# Vehicle seconds a braked vehicle stays slower than STOPPED_M_S before it counts as stopped: the
# emulator's ArduPilot BRAKE from 1 m/s overshoots its stop by ~0.3 m and comes back, below
# STOPPED_M_S for one sample at the turn; the replan from there had the mission start 0.3 m from
# where the vehicle then stood, whose way onto it passed 0.09 m from 'pentagon' (pop-up campaign,
# paper case1 seed 0 at 60 %)
SETTLE_S = 0.5
# A replanned path the mission builder refused (its predicted flown track too close to an obstacle:
# PX4's swing past a bend, which holds do not stop) is replanned, at the retry, with the planning
# margin wider by this share of it for each refusal in a row (the same margin had given the same
# path, refused three times: PX4 pop-up campaign, paper case1 seed 11 at 60 %, exit 5); where no
# path keeps the wider margin, with the margin itself
REFUSED_MARGIN_GROWTH = 0.25
# Refused paths replanned in flight in a row (SwapMonitor.on_refused), then the caller brakes
MAX_REFUSED_REPLANS = 3


@dataclass(frozen=True)
class Upload:
    path: tuple[tuple[float, float], ...]
    first: int  # the new mission's first waypoint (Replan.takes_effect_index + 1)
    reason: str


@dataclass(frozen=True)
class Brake:
    reason: str


@dataclass(frozen=True)
class ReturnHome:
    path: tuple[tuple[float, float], ...]
    reason: str


@dataclass(frozen=True)
class Hold:
    reason: str


@dataclass
class ZoneRecord:
    """What the report says of one zone event."""

    zone: Obstacle
    action: str
    known_at_s: float
    replan_s: float | None = None  # the replan's own runtime (the first that was flown)
    swap_s: float | None = None  # event to the first sample on the new leg
    upload_s: float | None = None  # event to the new mission uploaded, verified and current
    braked: bool = False
    lifted_at_s: float = math.inf
    # what the first replan after the event was given (vehicle, waypoints ahead, zones known): the
    # report asks of it whether a brake could have been avoided (SwapMonitor.brake_avoidable)
    event_state: tuple | None = None


@dataclass
class SwapMonitor:
    """The state of one flight's replanning (module docstring)."""

    scenario: Scenario
    planned_path: np.ndarray  # the path the flight started with, start first, goal last
    events: tuple[ZoneEvent, ...]
    settings: ReplanSettings = field(default_factory=ReplanSettings)
    seed: int = 0
    path: np.ndarray = field(init=False)  # the path being flown now (on_upload: the mission's)
    zones: dict[str, Obstacle] = field(init=False, default_factory=dict)
    records: list[ZoneRecord] = field(init=False, default_factory=list)
    fired: set[int] = field(init=False, default_factory=set)
    flown_m: float = field(init=False, default=0.0)
    started_s: float | None = field(init=False, default=None)
    last: np.ndarray | None = field(init=False, default=None)
    waiting: bool = field(init=False, default=False)  # braked: replan once stopped
    attempts: int = field(init=False, default=0)
    pending: Replan | None = field(init=False, default=None)  # uploaded, not yet confirmed
    turning: list[ZoneRecord] = field(init=False, default_factory=list)  # swap time still open
    finished: bool = field(init=False, default=False)  # returning home or holding: no more replans
    confirmed: bool = field(init=False, default=False)  # the pending replan's mission is on the vehicle
    slow_since_s: float | None = field(init=False, default=None)  # slower than STOPPED_M_S since then
    # PX4's velocity integrator, estimated from the samples (VehicleState.integrator_m_s2)
    integrator_m_s2: tuple[float, float] = field(init=False, default=(0.0, 0.0))
    last_t_s: float | None = field(init=False, default=None)
    refusals: int = field(init=False, default=0)  # replanned paths the builder refused in a row (on_upload)
    # A latency shorter than settings.swap_latency_s to plan for when the one allowed for leaves no
    # first leg (its replan brakes): the swap as measured, without the headroom the caller allows
    # (InFlight: LATENCY_FACTOR); None: none tried. Replan.swap_latency_s says which was planned for.
    quick_latency_s: float | None = None

    def __post_init__(self):
        self.planned_path = np.asarray(self.planned_path, float)
        self.path = self.planned_path.copy()
        self.planned_m = float(np.sum(np.hypot(*np.diff(self.planned_path, axis=0).T)))

    def on_sample(self, t_s: float, position_m, velocity_m_s) -> list:
        """The actions for one telemetry sample (vehicle time, local metres, m/s)."""
        position = np.asarray(position_m, float)
        if self.started_s is None:
            self.started_s = t_s
        if self.last is not None:
            self.flown_m += float(np.hypot(*(position - self.last)))
        self.last = position
        if self.last_t_s is not None:
            self.integrator_m_s2 = px4_integrator_estimate(self.integrator_m_s2, velocity_m_s, t_s - self.last_t_s)
        self.last_t_s = t_s
        self._note_on_leg(t_s, position, velocity_m_s)
        changed = self._fire(t_s)
        if self.finished:
            return []
        speed = float(np.hypot(*velocity_m_s))
        self.slow_since_s = (self.slow_since_s if self.slow_since_s is not None else t_s) \
            if speed < STOPPED_M_S else None
        stopped = self.slow_since_s is not None and t_s - self.slow_since_s >= SETTLE_S
        if not changed and not (self.waiting and stopped):
            return []
        return self._replan(t_s, position, velocity_m_s)

    def on_upload(self, ok: bool, t_s: float, flown_path=None, *, refused: bool = False) -> list:
        """How the last Upload went (read back and verified, or not), known at vehicle time ``t_s``.
        ``flown_path``: what the vehicle now flies, when the mission made of the replanned path is
        not that path (the builder merges short legs and moves waypoints for the flown track): the
        stretch it flies before the mission takes effect, then the mission's waypoints from the
        item made current; the path being flown from then on (default: the replanned path).
        ``refused``: no mission could be made of the replanned path (the builder refused it): the
        retry replans with a wider margin (REFUSED_MARGIN_GROWTH); in flight, :meth:`on_refused` instead."""
        if self.finished:
            return []
        if ok:
            self.confirmed = True
            self.path = np.asarray(self.pending.path if flown_path is None else flown_path, float)
            self.attempts, self.waiting, self.refusals = 0, False, 0
            for record in self.records:
                if record.upload_s is None and record.replan_s is not None:
                    record.upload_s = t_s - record.known_at_s
            return []
        self.attempts += 1
        self.refusals = self.refusals + 1 if refused else 0
        self._braking()
        if self.attempts >= MAX_UPLOAD_ATTEMPTS:
            return [self._home(self.last, f"{self.attempts} uploads failed")]
        return [Brake(f"upload {self.attempts} of the new mission failed: brake, then retry")]

    def on_refused(self, t_s: float, vehicle=None) -> list:
        """The mission builder refused the pending replan's path (no mission could be made of it)
        while the vehicle flies on, at ``vehicle`` (its position and velocity at ``t_s``, local
        metres and m/s): replan from there with the margin wider by REFUSED_MARGIN_GROWTH of it for
        each refusal in a row (:meth:`_replan_round`), as the retry after a failed upload does, so
        that a path the builder refuses never stops the vehicle by itself; it brakes only where that
        replan says it must. Nothing went up: the upload attempts are not counted (PX4 pop-up
        campaign, paper case7 seed 17 at 30 % and case8 seed 18 at 60 %: "segment 0 touches
        obstacle 'pentagon'", the upload failed and the vehicle braked with the way on clear).
        Without ``vehicle`` the vehicle is held (braked, maybe still slowing): Brake, and the replan
        with the wider margin once it is at rest, again no upload attempt (a refusal after the
        watchdog braked had counted as a failed upload: PX4 paper case8 seeds 7 and 18 at 60 %)."""
        if self.finished:
            return []
        self.refusals += 1
        if vehicle is None:
            self._braking()
            return [Brake(f"the mission builder refused the new path ({self.refusals} in a row) while the vehicle "
                          "is held: replan at rest with a wider margin")]
        position, velocity = vehicle
        return self._replan(t_s, np.asarray(position, float), velocity)

    def on_late(self, t_s: float, why: str, vehicle=None) -> list:
        """The new mission took (or takes) effect later than the replan allowed for, and the way onto
        it from where the vehicle is now cuts into a margin (``why``). Without ``vehicle``: brake, and
        replan at rest. With ``vehicle`` (its position and velocity at ``t_s``, local metres and m/s):
        replan from there, as for an event, so that it brakes only where that replan says it must (a
        zone within its stopping distance or its swap latency, or no first leg it can fly clear): a
        swap late by the machine's load is not itself a reason to stop (issue 14; pop-up campaign,
        paper case2 seed 1 at 30 %: 0.5 vehicle s where 0.2 s was allowed, braked)."""
        if self.finished:
            return []
        if vehicle is not None:
            position, velocity = vehicle
            return self._replan(t_s, np.asarray(position, float), velocity)
        self._braking()
        return [Brake(f"{why}: brake, then replan")]

    def report(self, track_t_s, track_xy, verify_margin_m: float) -> list[dict]:
        """The flight report's ``events`` list: per zone event, when it became known, the replan
        and swap times, and the verdict of the track against it from the moment it could have
        been avoided (its event plus the swap time; never avoided: its event)."""
        out = []
        for record in self.records:
            entry = {"zone": record.zone.name, "action": record.action, "known_at_s": record.known_at_s,
                     "replan_s": record.replan_s, "upload_s": record.upload_s, "swap_s": record.swap_s,
                     "braked": record.braked}
            if record.action == "add":
                avoidable = record.known_at_s + (record.swap_s or 0.0)
                verdict = zone_verdict(track_t_s, track_xy, record.zone, known_at_s=record.known_at_s,
                                       avoidable_from_s=avoidable, verify_margin_m=verify_margin_m,
                                       lifted_at_s=record.lifted_at_s)
                entry |= {"clearance_after_m": verdict.clearance_m, "passed": verdict.passed,
                          "brake_avoidable": self.brake_avoidable(record) if record.braked else None}
            out.append(entry)
        return out

    def brake_avoidable(self, record: ZoneRecord) -> bool:
        """Whether the vehicle could have flown round ``record``'s zone without a brake: the replan
        from the state at its event (the first replan after it) with an instant swap
        (``swap_latency_s`` 0; the autopilot's own behaviour, ArduPilot's fly-on to its stopping
        point, kept) finds a first leg that keeps the margins. False when even that brakes (a zone
        inside the stopping distance, or too close ahead to turn from the vehicle's speed) or finds
        no path; True means the brake came from this side's latency (or a failed upload)."""
        if record.event_state is None:
            return False
        vehicle, ahead, zones = record.event_state
        try:
            ideal = replan(self.scenario, zones, vehicle, ahead, replace(self.settings, swap_latency_s=0.0), self.seed)
        except NoPathError:
            return False
        return not ideal.brake

    # -- inside ------------------------------------------------------------------------------------
    def _fire(self, t_s: float) -> bool:
        fraction = self.flown_m / self.planned_m if self.planned_m > 0 else 1.0
        due = due_events(self.events, self.fired, fraction=fraction, elapsed_s=t_s - self.started_s)
        for event in due:
            self.fired.add(event.index)
            if event.action == "add":
                self.zones[event.zone_name] = padded_zone(event.zone, ZONE_PAD_FRACTION * self.scenario.margin_m)
                self.records.append(ZoneRecord(zone=event.zone, action="add", known_at_s=t_s))
            else:
                zone = self.zones.pop(event.zone_name)
                for record in self.records:
                    if record.zone.name == event.zone_name and record.lifted_at_s == math.inf:
                        record.lifted_at_s = t_s
                self.records.append(ZoneRecord(zone=zone, action="remove", known_at_s=t_s))
        if due:
            self.turning = [r for r in self.records if r.known_at_s == t_s] + self.turning
        return bool(due)

    def planning_velocity(self, position, velocity_m_s) -> np.ndarray:
        """The velocity the replan takes for a vehicle at ``position`` moving at ``velocity_m_s``: that
        one, unless the vehicle flies its mission (not braked) slower than SLOW_FRACTION of the
        cruise speed: it is then starting off (from rest, or from a brake just resumed: its velocity a
        few cm/s of drift in any direction) or slowed in a bend, and flies on along its path at the
        cruise speed while a new mission goes up. Taken at its word, a vehicle just resumed after
        a brake stayed where it was, or drifted north at 0.12 m/s, for the 12-20 s a swap under load
        allowed for, while it flew its mission into the second zone (test_inflight two zones, load 8)."""
        velocity = np.asarray(velocity_m_s, float)
        cruise = float(self.scenario.flight.speed_m_s)
        if self.waiting or float(np.hypot(*velocity)) >= SLOW_FRACTION * cruise:
            return velocity
        ahead = progress_along(self.path, position)[1]
        leg = ahead[0] - np.asarray(position, float)
        length = float(np.hypot(*leg))
        return velocity if length < 1e-9 else leg / length * cruise

    def _replan(self, t_s: float, position: np.ndarray, velocity_m_s) -> list:
        velocity_m_s = self.planning_velocity(position, velocity_m_s)
        vehicle = VehicleState(tuple(position), tuple(float(v) for v in velocity_m_s), self.integrator_m_s2)
        ahead = progress_along(self.path, position)[1]
        for record in self.turning:
            if record.event_state is None:
                record.event_state = (vehicle, ahead, tuple(self.zones.values()))
        try:
            result = self._replan_round(vehicle, ahead)
        except NoPathError as error:
            if vehicle.speed_m_s >= STOPPED_M_S:
                # the way back is planned from rest: a vehicle turned round at speed cuts its corner
                # (0.06 m from a map obstacle on the emulator's ArduPilot); brake, and this replan
                # raises again once it is at rest
                self._braking()
                return [Brake(f"{error}: brake, then back to the start")]
            return [self._home(position, str(error))]
        if result.brake:
            self._braking()
            return [Brake(result.reason)]
        for record in self.turning:
            if record.replan_s is None:  # the replan that is flown (a brake's verdict plans nothing)
                record.replan_s = result.runtime_s
        self.waiting = False
        self.pending, self.confirmed = result, False
        return [Upload(result.path, result.takes_effect_index + 1, result.reason)]

    def _replan_round(self, vehicle: VehicleState, ahead) -> Replan:
        """replan() round the known zones for the latency allowed for; where that brakes a moving
        vehicle, for the quicker one (quick_latency_s) when that does not: the headroom over the
        swaps measured spent rather than a brake (PX4 pop-up campaign, paper case11 seed 10 at 30 %:
        at 0.74 s allowed the first leg cut 0.140 m into a margin, at the 0.51 s measured it kept
        0.041 m; the watchdog and the late swap's checks hold the swap to it, :meth:`on_late`)."""
        result = self._replan_at(vehicle, ahead, self.settings)
        quick = self.quick_latency_s
        if result.brake and vehicle.speed_m_s >= STOPPED_M_S and quick is not None \
                and quick < self.settings.swap_latency_s:
            sooner = self._replan_at(vehicle, ahead, replace(self.settings, swap_latency_s=quick))
            if not sooner.brake:
                return sooner
        return result

    def _replan_at(self, vehicle: VehicleState, ahead, settings: ReplanSettings) -> Replan:
        """replan() round the known zones with ``settings``; after builder refusals with the margin
        wider by REFUSED_MARGIN_GROWTH of it for each, falling back to the margin itself where none keeps it."""
        zones = tuple(self.zones.values())
        if self.refusals:
            margin = self.scenario.margin_m if settings.margin_m is None else settings.margin_m
            wider = replace(settings, margin_m=margin * (1.0 + REFUSED_MARGIN_GROWTH * self.refusals))
            try:
                result = replan(self.scenario, zones, vehicle, ahead, wider, self.seed)
            except NoPathError:
                result = None
            # a moving vehicle's wider margin may reach the zone where the margin itself does not:
            # that is no reason to brake
            if result is not None and not (result.brake and vehicle.speed_m_s >= STOPPED_M_S):
                return result
        return replan(self.scenario, zones, vehicle, ahead, settings, self.seed)

    def _braking(self) -> None:
        """The vehicle brakes: replan once it is stopped; each zone whose swap is still open braked.
        The mission on the vehicle is no longer the one the open zones are swapped round: moving
        along it while braking is no turn onto a new leg for them (_note_on_leg). A second zone's
        replan that braked had its swap time set by the first zone's mission, the vehicle still
        heading into it, and the live guard held the track to the zone from then on."""
        self.waiting, self.confirmed = True, False
        for record in self.turning:
            record.braked = True

    def _home(self, position, why: str):
        self.finished = True
        start = self.planned_path[0]
        vehicle = VehicleState(tuple(position), (0.0, 0.0))
        try:
            back = replan(self.scenario, tuple(self.zones.values()), vehicle, [start], self.settings, self.seed)
        except NoPathError as error:
            return Hold(f"{why}; and no clear way back to the start: {error}")
        return ReturnHome(back.path, f"{why}: back to the start along a clear path")

    def _note_on_leg(self, t_s: float, position: np.ndarray, velocity_m_s) -> None:
        first = None if self.pending is None else self.pending.takes_effect_index + 1
        if not self.turning or first is None or first >= len(self.pending.path) or not self.confirmed:
            return
        speed = float(np.hypot(*velocity_m_s))
        if speed < STOPPED_M_S:
            return
        path = np.asarray(self.pending.path, float)
        if _heading_for(velocity_m_s, path[first] - position) or _on_a_leg(path[first - 1:], position, velocity_m_s,
                                                                             self.pending.margin_m):
            for record in self.turning:
                record.swap_s = t_s - record.known_at_s
            self.turning = []


def padded_zone(zone: Obstacle, pad_m: float) -> Obstacle:
    """``zone`` grown by ``pad_m`` on every side, the same kind of shape (what the replan plans round)."""
    if pad_m <= 0:
        return zone
    if zone.kind == "circle":
        table = {"circle": {"center": list(zone.center), "radius": zone.radius_m + pad_m}}
    elif zone.kind == "ellipse":
        a, b = zone.semi_axes_m
        table = {"ellipse": {"center": list(zone.center), "semi_axes": [a + pad_m, b + pad_m],
                             "angle_deg": zone.angle_deg}}
    else:
        grown = orient(zone.geometry.buffer(pad_m, join_style=2, mitre_limit=2.0).simplify(pad_m / 10))
        table = {"polygon": [list(c) for c in grown.exterior.coords[:-1]]}
    return obstacle_from_dict({"name": zone.name, "k": zone.k, **table}, source="zone", where="padded")


def _heading_for(velocity_m_s, towards) -> bool:
    """The velocity points within ON_LEG_DEG of ``towards``."""
    speed, length = float(np.hypot(*velocity_m_s)), float(np.hypot(*towards))
    return length > 0 and float(np.dot(velocity_m_s, towards)) / (speed * length) >= math.cos(math.radians(ON_LEG_DEG))


def _on_a_leg(legs: np.ndarray, position: np.ndarray, velocity_m_s, within_m: float) -> bool:
    """Within ``within_m`` of one of the polyline's legs and moving along it (ON_LEG_DEG): on the new
    path, having cut the corner onto it rather than aimed at its first waypoint."""
    for a, b in zip(legs[:-1], legs[1:]):
        leg = b - a
        length2 = float(leg @ leg)
        if length2 == 0:
            continue
        u = min(max(float((position - a) @ leg) / length2, 0.0), 1.0)
        if float(np.hypot(*(a + u * leg - position))) <= within_m and _heading_for(velocity_m_s, leg):
            return True
    return False
