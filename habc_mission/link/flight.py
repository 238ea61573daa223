"""Fly an uploaded mission and record the vehicle's own position telemetry.

    fly_mission(client, *, items, to_local, altitude_m, timeout_s, guard=None, on_progress=None,
                end="land") -> FlightResult

``client`` is any :class:`~habc_mission.link.protocol.VehicleClient`. ``fly_mission`` starts the
mission (link.steps.start_flight), then folds the client's event stream through :func:`monitor`
(``monitor(state, event, now_s) -> (state, outcome)``, a pure step written once for both backends)
until an outcome ends the flight.

The flight ends at landing (disarm: ArduPilot reports landing only as disarm), on arrival at the
final loiter item with ``end="loiter"`` (the vehicle is left loitering there), or at ``timeout_s``
(LinkTimeout). The live guard, when given, commands BRAKE (PX4: HOLD) then RTL as soon as a position
comes closer to an obstacle than its threshold and raises ClearanceViolation. A failsafe STATUSTEXT
or a mode change we did not command (RTL, LAND, anything but the mission mode) raises VehicleFailsafe.

The observer (in-flight replanning, habc_mission.inflight) sees every position as a :class:`Sample`
once the mission runs and answers with a list of directives, in order: ``Paused`` (it stopped the vehicle
itself, BRAKE/LOITER: no failsafe) or ``NewMission`` (it uploaded and made current a new mission:
progress and the ending follow that one from now on). It talks to the vehicle through the client
itself; this module knows nothing of planning.
"""
from __future__ import annotations

import math
import queue
import re
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from ..errors import ClearanceViolation, HabcError, LinkError, LinkTimeout, VehicleFailsafe
from .connection import mavlink2
from .items import MissionItem
from .protocol import FlightEvent, VehicleClient
from .steps import start_flight

HEARTBEAT_LOSS_S = 5.0  # wall seconds without a vehicle heartbeat before the flight is abandoned
LOITER_ARRIVAL_M = 0.5  # end="loiter": the flight is over once this close to the loiter item
FAILSAFE_REASON_WAIT_S = 1.5  # wall seconds an uncommanded mode change waits for its reason
PROGRESS_PERIOD_S = 0.5  # wall seconds between progress reports while the item does not change
EVENT_POLL_S = 0.2
FAILSAFE_TEXT = re.compile(r"failsafe|breach|geofence|fence violation|battery (low|critical)|low battery"
                           r"|gcs lost|link lost", re.IGNORECASE)
NAV_COMMANDS_WITH_POSITION = {mavlink2.MAV_CMD_NAV_WAYPOINT, mavlink2.MAV_CMD_NAV_LAND,
                              mavlink2.MAV_CMD_NAV_LOITER_UNLIM, mavlink2.MAV_CMD_NAV_LOITER_TIME,
                              mavlink2.MAV_CMD_NAV_TAKEOFF}
TICK = FlightEvent("tick")  # no event for a while: lets time-outs inside the monitor fire
VELOCITY_WINDOW_S = 0.3  # vehicle seconds of positions a Sample's velocity is the mean over


@dataclass(frozen=True)
class Progress:
    seq: int  # current mission item
    last_seq: int
    distance_to_go_m: float  # horizontal, to the current item (nan if it has no position)
    t_s: float  # vehicle time since the first position sample
    x_m: float
    y_m: float

    def __str__(self) -> str:
        togo = "" if math.isnan(self.distance_to_go_m) else f", {self.distance_to_go_m:.1f} m to go"
        return f"item {self.seq} of {self.last_seq}{togo}"


@dataclass(frozen=True)
class Guard:
    """Live clearance guard: ``clearance(x_m, y_m) -> (obstacle name, distance m)``."""

    clearance: Callable[[float, float], tuple[str | None, float]]
    threshold_m: float


@dataclass(frozen=True)
class Sample:
    """One position as the observer sees it: vehicle seconds since the track's first sample, local
    metres, the velocity over the last VELOCITY_WINDOW_S (m/s, x east, y north), the current item."""

    t_s: float
    x_m: float
    y_m: float
    vx_m_s: float
    vy_m_s: float
    current: int
    boot_s: float = 0.0  # the vehicle's own time of the sample (time_boot)
    wall_s: float = 0.0  # time.monotonic() when it was handed over


@dataclass(frozen=True)
class NewMission:
    """Directive: ``items`` are on the vehicle now and ``current`` is the item it flies; when it
    had been paused, the mission mode has been commanded again (``resumed``)."""

    items: tuple[MissionItem, ...]
    current: int
    resumed: bool = False


@dataclass(frozen=True)
class Paused:
    """Directive: the observer stopped the vehicle (BRAKE/LOITER) on purpose: not a failsafe."""

    reason: str


Observer = Callable[[Sample], "list[NewMission | Paused]"]  # the directives, in order (often none)


@dataclass
class FlightResult:
    t_s: np.ndarray  # vehicle time, 0 at the first sample
    x_m: np.ndarray
    y_m: np.ndarray
    alt_m: np.ndarray  # above home
    lat_deg: np.ndarray
    lon_deg: np.ndarray
    reached: tuple[int, ...]
    ended: str  # "landed" | "loitering" | "aborted" (attached as ``error.flight`` to a failure)
    progress: list[Progress] = field(default_factory=list)

    @property
    def duration_s(self) -> float:
        return float(self.t_s[-1] - self.t_s[0]) if len(self.t_s) > 1 else 0.0


@dataclass(frozen=True)
class Ended:
    """Outcome: the flight is over (``ended``: "landed" | "loitering")."""

    ended: str


@dataclass(frozen=True)
class Abort:
    """Outcome: the flight failed with ``error``; ``stop``: first command "rtl" or "land" (after a
    brake), or None (the vehicle's own failsafe is flying it)."""

    error: HabcError
    stop: str | None = None


@dataclass
class MonitorState:
    """What the monitor knows about a flight; :func:`initial_state` makes the first one."""

    last_seq: int
    positions: dict[int, tuple[float, float]]  # item seq -> local (x_m, y_m)
    to_local: Callable[[float, float], tuple[float, float]]
    mission_mode: str
    end: str = "land"
    guard: Guard | None = None
    report_progress: bool = False
    samples: list[tuple[float, float, float, float, float, float]] = field(default_factory=list)
    reached: list[int] = field(default_factory=list)
    progress: list[Progress] = field(default_factory=list)
    recent_texts: list[str] = field(default_factory=list)
    current: int = -1
    armed_seen: bool = False
    in_mission: bool = False
    commanded: bool = False  # we sent BRAKE/RTL ourselves
    unexplained: tuple[float, str] | None = None  # (wall deadline, message): a mode change, awaiting its why
    last_progress_s: float = 0.0
    paused: bool = False  # the observer stopped the vehicle itself: other modes are ours
    resuming: bool = False  # ... and has commanded the mission mode again: paused until it shows
    resumed_at_s: float = 0.0  # wall time of that command: only a state queued after it shows it
    syncing: int | None = None  # a new mission's current seq: older MISSION_CURRENTs are ignored till then
    syncing_since_s: float = 0.0  # wall time the new mission was confirmed: what is queued after it is the new one's


def initial_state(items: list[MissionItem], *, to_local, mission_mode: str, end: str = "land",
                  guard: Guard | None = None, report_progress: bool = False) -> MonitorState:
    return MonitorState(last_seq=max((item.seq for item in items), default=0), positions=_positions(items, to_local),
                        to_local=to_local, mission_mode=mission_mode, end=end, guard=guard,
                        report_progress=report_progress)


def _positions(items, to_local) -> dict[int, tuple[float, float]]:
    return {item.seq: to_local(item.x / 1e7, item.y / 1e7) for item in items
            if item.command in NAV_COMMANDS_WITH_POSITION and (item.x or item.y)}


def directed(state: MonitorState, directive, now_s: float = 0.0) -> MonitorState:
    """The monitor after an observer's directive (module docstring), carried out by wall time
    ``now_s``: a new mission replaces the items whose progress and ending it follows; a pause
    excuses the modes the observer commands until a state queued after the resume shows the
    mission mode (one queued before it, from before the pause, must not end the pause: the
    pause's own BRAKE queued behind it was then called unexplained, exit 5)."""
    if isinstance(directive, Paused):
        state.paused, state.resuming = True, False
    elif isinstance(directive, NewMission):
        state.positions = _positions(directive.items, state.to_local)
        state.last_seq = max((item.seq for item in directive.items), default=0)
        state.current, state.syncing, state.syncing_since_s = directive.current, directive.current, now_s
        state.reached = [seq for seq in state.reached if seq < directive.current]
        if state.paused and directive.resumed:
            state.resuming, state.resumed_at_s = True, now_s
    return state


def sample_of(state: MonitorState) -> Sample:
    """The observer's view of the last position (velocity over VELOCITY_WINDOW_S of the track)."""
    t, x, y = state.samples[-1][:3]
    t0 = state.samples[0][0]
    k = len(state.samples) - 1
    while k > 0 and t - state.samples[k - 1][0] <= VELOCITY_WINDOW_S:
        k -= 1
    if k == len(state.samples) - 1 and k > 0:
        k -= 1
    dt = t - state.samples[k][0]
    vx, vy = ((x - state.samples[k][1]) / dt, (y - state.samples[k][2]) / dt) if dt > 0 else (0.0, 0.0)
    return Sample(t_s=t - t0, x_m=x, y_m=y, vx_m_s=vx, vy_m_s=vy, current=state.current, boot_s=t,
                  wall_s=time.monotonic())


def monitor(state: MonitorState, event: FlightEvent, now_s: float):
    """One step of the flight monitor: ``(state, event, wall time) -> (state, outcome)``; the
    outcome is None (go on), a :class:`Progress` to report, :class:`Ended` or :class:`Abort`."""
    if state.unexplained is not None and now_s > state.unexplained[0]:
        return state, Abort(VehicleFailsafe(state.unexplained[1]))
    step = _STEPS.get(event.kind)
    return (state, None) if step is None else step(state, event, now_s)


def _on_position(state: MonitorState, event: FlightEvent, now_s: float):
    x, y = state.to_local(event.lat_deg, event.lon_deg)
    state.samples.append((event.t_s, x, y, event.rel_alt_m, event.lat_deg, event.lon_deg))
    guard = state.guard
    # Not after an uncommanded mode change: the vehicle's own failsafe is flying it now.
    if guard is not None and not state.commanded and state.unexplained is None:
        name, distance = guard.clearance(x, y)
        if distance < guard.threshold_m:
            state.commanded = True
            # Already on the way home (RTL flies straight, it may be what brought us here):
            # stop and land instead of returning once more.
            returning = state.end == "rtl" and state.current >= state.last_seq
            error = ClearanceViolation(
                f"vehicle came within {distance:.2f} m of obstacle {name!r} at ({x:.2f}, {y:.2f}) "
                f"(guard {guard.threshold_m:g} m): commanded brake, then "
                f"{'land (it was returning to launch)' if returning else 'RTL'}")
            return state, Abort(error, stop="land" if returning else "rtl")
    last = state.last_seq
    if state.end == "loiter" and state.in_mission and state.current == last and last in state.positions:
        gx, gy = state.positions[last]
        if math.hypot(gx - x, gy - y) <= LOITER_ARRIVAL_M:
            return state, Ended("loitering")
    if state.report_progress and state.current >= 0 and now_s - state.last_progress_s > PROGRESS_PERIOD_S:
        state.last_progress_s = now_s
        return state, _record_progress(state)
    return state, None


def _on_current(state: MonitorState, event: FlightEvent, now_s: float):
    # Only forward: ArduPilot resets the current item to 1 after the landing disarm.
    # (MAVSDK reports current == count once the mission is complete.)
    # The old mission's MISSION_CURRENTs may still be queued. One queued after the new mission was
    # confirmed is the new mission's, also for a later item: PX4 shows an upload's current item only
    # in its next 1 Hz MISSION_CURRENT (link.steps.swap_mission), and the vehicle may pass it sooner.
    if state.syncing is not None:
        if event.seq != state.syncing and event.received_s < state.syncing_since_s:
            return state, None
        state.syncing = None
    if state.in_mission and state.current < event.seq <= state.last_seq:
        state.current = event.seq
        if state.report_progress and state.samples:
            return state, _record_progress(state)
    return state, None


def _on_reached(state: MonitorState, event: FlightEvent, now_s: float):
    if event.seq not in state.reached:
        state.reached.append(event.seq)
    if state.end == "loiter" and event.seq == state.last_seq:
        return state, Ended("loitering")
    return state, None


def _on_text(state: MonitorState, event: FlightEvent, now_s: float):
    state.recent_texts.append(event.text)
    if FAILSAFE_TEXT.search(event.text) and not state.commanded:
        return state, Abort(VehicleFailsafe(f"vehicle failsafe: {event.text}"))
    return state, None


def _on_state(state: MonitorState, event: FlightEvent, now_s: float):
    if event.armed:
        state.armed_seen = True
    if event.mode == state.mission_mode and state.armed_seen:
        state.in_mission = True
        if state.resuming and event.received_s >= state.resumed_at_s:
            state.paused = state.resuming = False
    if state.armed_seen and not event.armed and state.in_mission:
        if state.unexplained is not None:  # a failsafe that landed it is no finished flight
            return state, Abort(VehicleFailsafe(state.unexplained[1]))
        if not state.samples:
            return state, Abort(LinkError("vehicle disarmed before any position telemetry arrived"))
        return state, Ended("landed")
    if state.in_mission and event.armed and event.mode != state.mission_mode and not state.commanded \
            and not state.paused:
        end_rtl = state.end == "rtl" and state.current >= state.last_seq and "RTL" in event.mode
        if not end_rtl and state.unexplained is None:
            # The reason may follow the mode change (ArduPilot's FENCE_STATUS at 2 Hz):
            # wait a moment for a failsafe text before saying only that the mode changed.
            texts = state.recent_texts
            why = f" ({'; '.join(texts[-2:])})" if texts else ""
            state.unexplained = (now_s + FAILSAFE_REASON_WAIT_S,
                                 f"vehicle left {state.mission_mode} for {event.mode} without being told to{why}")
    return state, None


_STEPS = {"position": _on_position, "current": _on_current, "reached": _on_reached, "text": _on_text,
          "state": _on_state}


def _record_progress(state: MonitorState) -> Progress:
    p = _progress(state.current, state.last_seq, state.positions, state.samples)
    state.progress.append(p)
    return p


def fly_mission(client: VehicleClient, *, items: list[MissionItem],
                to_local: Callable[[float, float], tuple[float, float]], altitude_m: float, timeout_s: float,
                guard: Guard | None = None, on_progress: Callable[[Progress], None] | None = None,
                end: str = "land", start: Callable[..., None] = start_flight,
                observer: Observer | None = None) -> FlightResult:
    """Start the uploaded mission ``items`` (``start(client, altitude_m=...)``) and fold the events
    through :func:`monitor` to the end; ``observer`` sees each position once the mission runs and
    may direct a pause or a new mission (see module docstring)."""
    state = initial_state(items, to_local=to_local, mission_mode=client.mission_mode, end=end, guard=guard,
                          report_progress=on_progress is not None)
    deadline = time.monotonic() + timeout_s
    events = client.open_events()
    try:
        start(client, altitude_m=altitude_m)
        while True:
            now = time.monotonic()
            if now > deadline:
                raise LinkTimeout(f"flight did not finish within {timeout_s:g} s (at item {state.current} "
                                  f"of {state.last_seq}, {len(state.samples)} positions recorded)")
            if client.seconds_since_heartbeat() > HEARTBEAT_LOSS_S:
                raise LinkError(f"lost the vehicle: no heartbeat for {HEARTBEAT_LOSS_S:g} s")
            try:
                event = events.get(timeout=EVENT_POLL_S)
            except queue.Empty:
                event = TICK
            state, outcome = monitor(state, event, time.monotonic())
            if observer is not None and not isinstance(outcome, (Ended, Abort)) and event.kind == "position" \
                    and state.in_mission and not state.commanded:
                for directive in observer(sample_of(state)):
                    state = directed(state, directive, time.monotonic())
            if isinstance(outcome, Progress):
                on_progress(outcome)
            elif isinstance(outcome, Ended):
                return _result(state.samples, state.reached, outcome.ended, state.progress)
            elif isinstance(outcome, Abort):
                if outcome.stop is not None:
                    _stop_safely(client, land=outcome.stop == "land")
                raise outcome.error
    except HabcError as error:
        # Keep what was flown so far: the report of a failed flight still shows its track.
        error.flight = _result(state.samples, state.reached, "aborted", state.progress) if state.samples else None
        raise
    finally:
        events.close()


def _stop_safely(client: VehicleClient, *, land: bool = False) -> None:
    """BRAKE (HOLD on PX4), then RTL (or land); a refusal of either must not hide the violation."""
    for action in (client.brake, client.land if land else client.return_to_launch):
        try:
            action()
        except LinkError:
            pass


def _progress(current, last_seq, positions, samples) -> Progress:
    t0 = samples[0][0]
    t, x, y = samples[-1][0], samples[-1][1], samples[-1][2]
    target = positions.get(current)
    togo = math.hypot(target[0] - x, target[1] - y) if target is not None else math.nan
    return Progress(seq=current, last_seq=last_seq, distance_to_go_m=togo, t_s=t - t0, x_m=x, y_m=y)


def _result(samples, reached, ended, progress) -> FlightResult:
    if not samples:
        raise LinkError("no position telemetry received during the flight")
    a = np.array(samples, dtype=float)
    # Duplicated or reordered telemetry: keep one sample per vehicle time (the first), in time order
    # (np.unique returns the first index of each time, sorted by time).
    _, keep = np.unique(a[:, 0], return_index=True)
    a = a[keep]
    return FlightResult(t_s=a[:, 0] - a[0, 0], x_m=a[:, 1], y_m=a[:, 2], alt_m=a[:, 3], lat_deg=a[:, 4],
                        lon_deg=a[:, 5], reached=tuple(reached), ended=ended, progress=progress)
