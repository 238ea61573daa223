"""Fly an uploaded mission and record the vehicle's own position telemetry.

    fly_mission(link, *, items, to_local, altitude_m, guard=None, timeout_s, on_progress=None,
                end="land") -> FlightResult

``link`` is any :class:`FlightLink`: :class:`PymavlinkFlight` here, or the MAVSDK client's
(link/mavsdk_client.py); both turn telemetry into the same :class:`FlightEvent` stream, so the
monitoring (progress, landing, live guard, failsafes) is written once.

The flight ends at landing (disarm: ArduPilot reports landing only as disarm), on arrival at the
final loiter item with ``end="loiter"`` (the vehicle is left loitering there), or at ``timeout_s``
(LinkTimeout). The live guard, when given, commands
BRAKE (PX4: HOLD) then RTL as soon as a position comes closer to an obstacle than its threshold and
raises ClearanceViolation. A failsafe STATUSTEXT or a mode change we did not command (RTL, LAND,
anything but the mission mode) raises VehicleFailsafe.
"""
from __future__ import annotations

import collections
import math
import queue
import re
import time
from dataclasses import dataclass, field
from typing import Callable, Protocol

import numpy as np

from ..errors import ClearanceViolation, CommandRejected, HabcError, LinkError, LinkTimeout, VehicleFailsafe
from . import commands
from .connection import ARDUPILOT, MavlinkClient, decode_mode, is_stale, mavlink2
from .items import MissionItem

POSITION_RATE_HZ = 10.0
HEARTBEAT_LOSS_S = 5.0  # wall seconds without a vehicle heartbeat before the flight is abandoned
LOITER_ARRIVAL_M = 0.5  # end="loiter": the flight is over once this close to the loiter item
CLIMB_FRACTION = 0.8  # ArduPilot: switch from GUIDED takeoff to AUTO at this share of the altitude
TAKEOFF_ATTEMPTS = 3  # ArduPilot: arm + takeoff again if it disarmed itself before the takeoff
FAILSAFE_REASON_WAIT_S = 1.5  # wall seconds an uncommanded mode change waits for its reason
STEADY_WINDOW_S = 5.0  # vehicle seconds the position must stay put before arming (see wait_steady_position)
STEADY_SPREAD_M = 0.5  # PX4 SIH's estimate jitters ~0.3 m (its simulated GPS has 0.2 m white noise)
STEADY_TIMEOUT_S = 120.0
METRES_PER_DEGREE = 111_319.5
FAILSAFE_TEXT = re.compile(r"failsafe|breach|geofence|fence violation|battery (low|critical)|low battery"
                           r"|gcs lost|link lost", re.IGNORECASE)
NAV_COMMANDS_WITH_POSITION = {mavlink2.MAV_CMD_NAV_WAYPOINT, mavlink2.MAV_CMD_NAV_LAND,
                              mavlink2.MAV_CMD_NAV_LOITER_UNLIM, mavlink2.MAV_CMD_NAV_LOITER_TIME,
                              mavlink2.MAV_CMD_NAV_TAKEOFF}


@dataclass(frozen=True)
class FlightEvent:
    """One thing the vehicle told us. kind: position | current | reached | text | state."""

    kind: str
    t_s: float = 0.0  # vehicle time (time_boot_ms) for positions
    lat_deg: float = 0.0
    lon_deg: float = 0.0
    rel_alt_m: float = 0.0
    seq: int = -1
    text: str = ""
    armed: bool = False
    mode: str = ""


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


class FlightLink(Protocol):
    """What fly_mission needs from a backend."""

    autopilot: str

    def open_events(self) -> "queue.Queue[FlightEvent]": ...
    def close_events(self) -> None: ...
    def start(self, *, altitude_m: float) -> None: ...
    def brake(self) -> None: ...
    def return_to_launch(self) -> None: ...
    def land(self) -> None: ...
    def mission_mode(self) -> str: ...
    def seconds_since_heartbeat(self) -> float: ...


class PymavlinkFlight:
    """FlightLink over a :class:`MavlinkClient`."""

    TYPES = ("GLOBAL_POSITION_INT", "MISSION_CURRENT", "MISSION_ITEM_REACHED", "STATUSTEXT", "HEARTBEAT",
             "FENCE_STATUS")

    def __init__(self, client: MavlinkClient, *, position_rate_hz: float = POSITION_RATE_HZ):
        self.client = client
        self.autopilot = client.autopilot
        self.position_rate_hz = position_rate_hz
        self._subscription = None

    def request_telemetry(self) -> None:
        """Ask for what the flight needs (real ArduPilot streams almost nothing until asked)."""
        c = self.client
        commands.set_message_interval(c, mavlink2.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, self.position_rate_hz)
        commands.set_message_interval(c, mavlink2.MAVLINK_MSG_ID_MISSION_CURRENT, 2.0)
        commands.set_message_interval(c, mavlink2.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, 1.0)
        commands.set_message_interval(c, mavlink2.MAVLINK_MSG_ID_FENCE_STATUS, 2.0)

    def open_events(self) -> queue.Queue:
        events: queue.Queue = queue.Queue()
        last = {}

        def on_message(msg) -> None:
            kind = msg.get_type()
            if kind == "GLOBAL_POSITION_INT" and not has_fix(msg.lat, msg.lon):
                return
            if kind == "HEARTBEAT":  # a stale state must not look like a mode change
                if is_stale(msg, last.get(kind)):
                    return
                last[kind] = msg
            if kind == "FENCE_STATUS":
                # ArduPilot 4.5.7 breaches its fence silently (no STATUSTEXT, only RTL): its
                # FENCE_STATUS says so. Reported once, when the breach starts.
                breached, was = bool(msg.breach_status), last.get(kind, False)
                last[kind] = breached
                if breached and not was:
                    events.put(FlightEvent("text", text=_fence_breach_text(msg)))
                return
            events.put(self._event(msg))

        self._subscription = self.client.subscribe(self.TYPES, on_message)
        return events

    def _event(self, msg) -> FlightEvent:
        kind = msg.get_type()
        if kind == "GLOBAL_POSITION_INT":
            return FlightEvent("position", t_s=msg.time_boot_ms / 1000.0, lat_deg=msg.lat / 1e7,
                               lon_deg=msg.lon / 1e7, rel_alt_m=msg.relative_alt / 1000.0)
        if kind == "MISSION_CURRENT":
            return FlightEvent("current", seq=msg.seq)
        if kind == "MISSION_ITEM_REACHED":
            return FlightEvent("reached", seq=msg.seq)
        if kind == "STATUSTEXT":
            return FlightEvent("text", text=msg.text)
        return FlightEvent("state", armed=bool(msg.base_mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED),
                           mode=decode_mode(self.autopilot, msg.custom_mode))

    def close_events(self) -> None:
        if self._subscription is not None:
            self.client.unsubscribe(self._subscription)
            self._subscription = None

    def start(self, *, altitude_m: float) -> None:
        """ArduPilot: GUIDED, arm, NAV_TAKEOFF, climb, AUTO, MISSION_START (it refuses to arm in AUTO).
        PX4: arm (retrying TEMPORARILY_REJECTED), MISSION_START (switches to AUTO.MISSION)."""
        c = self.client
        wait_steady_position(c)
        if c.autopilot == ARDUPILOT:
            commands.set_mode(c, "GUIDED", confirm_s=3.0)
            for attempt in range(TAKEOFF_ATTEMPTS):
                commands.arm(c)
                try:
                    commands.takeoff(c, altitude_m)
                    _wait_altitude(c, CLIMB_FRACTION * altitude_m, timeout_s=60.0)
                    break
                except (CommandRejected, VehicleFailsafe):
                    # ArduPilot disarms itself ~10 s (vehicle time) after arming on the ground; on a
                    # slow link at a high speedup the takeoff can arrive after that: arm again.
                    if attempt == TAKEOFF_ATTEMPTS - 1 or not _disarmed(c, within_s=2.0):
                        raise
            commands.set_mode(c, "AUTO")
            commands.start_mission(c)
        else:
            commands.arm(c)
            commands.start_mission(c)
        commands.wait_mode(c, self.mission_mode(), 3.0)

    def mission_mode(self) -> str:
        return self.client.mode_name("auto")

    def brake(self) -> None:
        commands.brake(self.client)

    def return_to_launch(self) -> None:
        commands.return_to_launch(self.client)

    def land(self) -> None:
        commands.set_role_mode(self.client, "land")

    def seconds_since_heartbeat(self) -> float:
        return time.monotonic() - self.client.last_heartbeat_monotonic


def _fence_breach_text(msg) -> str:
    entry = mavlink2.enums["FENCE_BREACH"].get(msg.breach_type)
    kind = entry.name if entry is not None else f"FENCE_BREACH({msg.breach_type})"
    return f"fence breached ({kind}, FENCE_STATUS breach {msg.breach_count})"


def has_fix(lat_e7: int, lon_e7: int) -> bool:
    """False for GLOBAL_POSITION_INT's "no position yet" (ArduPilot 4.5.7 SITL sends lat 0, lon 0
    for ~10 s after boot, before its EKF has an origin)."""
    return not (lat_e7 == 0 and lon_e7 == 0)


def wait_steady_position(client: MavlinkClient, *, window_s: float = STEADY_WINDOW_S,
                         spread_m: float = STEADY_SPREAD_M, timeout_s: float = STEADY_TIMEOUT_S) -> None:
    """Wait until the vehicle's own position has stayed within ``spread_m`` of its mean for
    ``window_s`` seconds of vehicle time. PX4 1.15 SIH sends GLOBAL_POSITION_INT only ~35 s after boot,
    its first fixes up to 3.5 m off; a flight started on them flew 1.5 m beside its path while the
    estimate converged. ArduPilot SITL's estimate is steady at once (a few seconds' wait)."""
    window: collections.deque = collections.deque()
    deadline = time.monotonic() + timeout_s
    with client.listen(["GLOBAL_POSITION_INT"]) as inbox:
        while True:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise LinkTimeout(f"the vehicle's position did not settle within {spread_m:g} m for "
                                  f"{window_s:g} s in {timeout_s:g} s (no GPS fix, or the estimator is "
                                  "still converging)")
            try:
                msg = inbox.get(min(remaining, 1.0), what="GLOBAL_POSITION_INT")
            except LinkTimeout:
                continue
            if not has_fix(msg.lat, msg.lon):
                continue
            t_s = msg.time_boot_ms / 1000.0
            window.append((t_s, msg.lat / 1e7, msg.lon / 1e7))
            while window and window[0][0] < t_s - window_s:
                window.popleft()
            if window[-1][0] - window[0][0] >= 0.9 * window_s and _spread_m(window) <= spread_m:
                return


def _spread_m(samples) -> float:
    """Largest horizontal distance of a sample from the samples' mean (local flat-earth metres)."""
    lat = np.array([s[1] for s in samples])
    lon = np.array([s[2] for s in samples])
    north = (lat - lat.mean()) * METRES_PER_DEGREE
    east = (lon - lon.mean()) * METRES_PER_DEGREE * math.cos(math.radians(lat.mean()))
    return float(np.max(np.hypot(north, east)))


def _wait_altitude(client: MavlinkClient, alt_m: float, *, timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    seen_armed = False
    while time.monotonic() < deadline:
        msg = client.latest.get("GLOBAL_POSITION_INT")
        if msg is not None and msg.relative_alt / 1000.0 >= alt_m:
            return
        if client.armed:
            seen_armed = True
        elif seen_armed:
            raise VehicleFailsafe("vehicle disarmed before reaching the takeoff altitude")
        time.sleep(0.02)
    raise LinkTimeout(f"vehicle did not climb to {alt_m:.1f} m within {timeout_s:g} s")


def _disarmed(client: MavlinkClient, *, within_s: float) -> bool:
    """True once a HEARTBEAT shows the vehicle disarmed (False if it stays armed ``within_s``)."""
    deadline = time.monotonic() + within_s
    while time.monotonic() < deadline:
        if not client.armed:
            return True
        time.sleep(0.02)
    return False


def _item_positions(items: list[MissionItem], to_local) -> dict[int, tuple[float, float]]:
    out = {}
    for item in items:
        if item.command in NAV_COMMANDS_WITH_POSITION and (item.x or item.y):
            out[item.seq] = to_local(item.x / 1e7, item.y / 1e7)
    return out


def fly_mission(link: FlightLink, *, items: list[MissionItem], to_local: Callable[[float, float], tuple[float, float]],
                altitude_m: float, timeout_s: float, guard: Guard | None = None,
                on_progress: Callable[[Progress], None] | None = None, end: str = "land",
                already_started: bool = False) -> FlightResult:
    """Start the uploaded mission ``items`` and watch it to the end (see module docstring)."""
    last_seq = max((item.seq for item in items), default=0)
    positions = _item_positions(items, to_local)
    events = link.open_events()
    samples: list[tuple[float, float, float, float, float, float]] = []
    reached: list[int] = []
    progress: list[Progress] = []
    recent_texts: list[str] = []
    current = -1
    armed_seen = False
    in_mission = False
    commanded = False  # we sent BRAKE/RTL ourselves
    unexplained: tuple[float, str] | None = None  # (wall deadline, message): a mode change, awaiting its why
    mission_mode = link.mission_mode()
    deadline = time.monotonic() + timeout_s
    last_progress_wall = 0.0
    try:
        if not already_started:
            link.start(altitude_m=altitude_m)
        while True:
            if time.monotonic() > deadline:
                raise LinkTimeout(f"flight did not finish within {timeout_s:g} s (at item {current} "
                                  f"of {last_seq}, {len(samples)} positions recorded)")
            if link.seconds_since_heartbeat() > HEARTBEAT_LOSS_S:
                raise LinkError(f"lost the vehicle: no heartbeat for {HEARTBEAT_LOSS_S:g} s")
            if unexplained is not None and time.monotonic() > unexplained[0]:
                raise VehicleFailsafe(unexplained[1])
            try:
                event = events.get(timeout=0.2)
            except queue.Empty:
                continue
            if event.kind == "position":
                x, y = to_local(event.lat_deg, event.lon_deg)
                samples.append((event.t_s, x, y, event.rel_alt_m, event.lat_deg, event.lon_deg))
                # Not after an uncommanded mode change: the vehicle's own failsafe is flying it now.
                if guard is not None and not commanded and unexplained is None:
                    name, distance = guard.clearance(x, y)
                    if distance < guard.threshold_m:
                        commanded = True
                        # Already on the way home (RTL flies straight, it may be what brought us here):
                        # stop and land instead of returning once more.
                        returning = end == "rtl" and current >= last_seq
                        _stop_safely(link, land=returning)
                        raise ClearanceViolation(
                            f"vehicle came within {distance:.2f} m of obstacle {name!r} at ({x:.2f}, {y:.2f}) "
                            f"(guard {guard.threshold_m:g} m): commanded brake, then "
                            f"{'land (it was returning to launch)' if returning else 'RTL'}")
                if end == "loiter" and in_mission and current == last_seq and last_seq in positions:
                    gx, gy = positions[last_seq]
                    if math.hypot(gx - x, gy - y) <= LOITER_ARRIVAL_M:
                        return _result(samples, reached, "loitering", progress)
                now = time.monotonic()
                if on_progress is not None and current >= 0 and now - last_progress_wall > 0.5:
                    last_progress_wall = now
                    p = _progress(current, last_seq, positions, samples)
                    progress.append(p)
                    on_progress(p)
            elif event.kind == "current":
                # Only forward: ArduPilot resets the current item to 1 after the landing disarm.
                # (MAVSDK reports current == count once the mission is complete.)
                if in_mission and current < event.seq <= last_seq:
                    current = event.seq
                    if on_progress is not None and samples:
                        p = _progress(current, last_seq, positions, samples)
                        progress.append(p)
                        on_progress(p)
            elif event.kind == "reached":
                if event.seq not in reached:
                    reached.append(event.seq)
                if end == "loiter" and event.seq == last_seq:
                    return _result(samples, reached, "loitering", progress)
            elif event.kind == "text":
                recent_texts.append(event.text)
                if FAILSAFE_TEXT.search(event.text) and not commanded:
                    raise VehicleFailsafe(f"vehicle failsafe: {event.text}")
            elif event.kind == "state":
                if event.armed:
                    armed_seen = True
                if event.mode == mission_mode and armed_seen:
                    in_mission = True
                if armed_seen and not event.armed and (in_mission or already_started):
                    if unexplained is not None:  # a failsafe that landed it is no finished flight
                        raise VehicleFailsafe(unexplained[1])
                    if not samples:
                        raise LinkError("vehicle disarmed before any position telemetry arrived")
                    return _result(samples, reached, "landed", progress)
                if in_mission and event.armed and event.mode != mission_mode and not commanded:
                    end_rtl = end == "rtl" and current >= last_seq and "RTL" in event.mode
                    if not end_rtl and unexplained is None:
                        # The reason may follow the mode change (ArduPilot's FENCE_STATUS at 2 Hz):
                        # wait a moment for a failsafe text before saying only that the mode changed.
                        why = f" ({'; '.join(recent_texts[-2:])})" if recent_texts else ""
                        unexplained = (time.monotonic() + FAILSAFE_REASON_WAIT_S,
                                       f"vehicle left {mission_mode} for {event.mode} without being told to{why}")
    except HabcError as error:
        # Keep what was flown so far: the report of a failed flight still shows its track.
        error.flight = _result(samples, reached, "aborted", progress) if samples else None
        raise
    finally:
        link.close_events()


def _stop_safely(link: FlightLink, *, land: bool = False) -> None:
    """BRAKE (HOLD on PX4), then RTL (or land); a refusal of either must not hide the violation."""
    for action in (link.brake, link.land if land else link.return_to_launch):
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
