"""Steps written once over the :class:`~habc_mission.link.protocol.VehicleClient` interface, so
both backends do them the same way:

    upload_verified(client, items, mission_type=MISSION) -> "uploaded 9 items, verified"
    swap_mission(client, items, current_seq) -> "read-back" | "set-current"   a new mission, made current
    wait_home(client, timeout_s) -> (lat_deg, lon_deg, alt_m)      home, waiting while it has none
    steady_position(client, ...) -> FlightEvent                     position once it stays put
    start_flight(client, altitude_m=...)                           into the mission (ArduPilot: GUIDED
                                                                   takeoff first, PX4: MISSION_START)
"""
from __future__ import annotations

import collections
import math
import queue
import time
from dataclasses import replace

import numpy as np

from ..errors import CommandRejected, LinkError, LinkTimeout, VehicleFailsafe
from .connection import ARDUPILOT, PX4
from .items import MISSION, MissionItem
from .mission_protocol import readback_verdict
from .protocol import FlightEvent, VehicleClient

CLIMB_FRACTION = 0.8  # ArduPilot: switch from GUIDED takeoff to AUTO at this share of the altitude
CLIMB_TIMEOUT_S = 60.0
TAKEOFF_ATTEMPTS = 3  # ArduPilot: arm + takeoff again if it disarmed itself before the takeoff
STEADY_WINDOW_S = 5.0  # vehicle seconds the position must stay put before arming (see steady_position)
STEADY_SPREAD_M = 0.5  # PX4 SIH's estimate jitters ~0.3 m (its simulated GPS has 0.2 m white noise)
STEADY_TIMEOUT_S = 120.0
HOME_RETRY_S = 0.5
METRES_PER_DEGREE = 111_319.5
POLL_S = 0.02
# ArduPilot's AUTO resumes its mission where it stopped (AP_Mission::resume, AP_Mission.cpp:127-172,
# MIS_RESTART 0), and a mission that ended in a land is restarted at the disarm and stopped at its
# first NAV item (AP_Arming.cpp:841 reset; recorded: "Mission: 2 Takeoff", MISSION_CURRENT 2), which
# an upload keeps: so a second mission on one vehicle skipped its item 1, the DO_CHANGE_SPEED, and
# flew at WPNAV_SPEED (real ArduCopter 4.5.7: 127 m in 29 s at --scale 10; the recording
# tests/data/traces/ardupilot-second-mission.tlog). MISSION_SET_CURRENT 1 while the mission is
# stopped loads item 1 as the DO command that AUTO's resume runs first (AP_Mission.cpp:588-620).
ARDUPILOT_FIRST_ITEM = 1


def upload_verified(client: VehicleClient, items: list[MissionItem], *, mission_type: int = MISSION) -> str:
    """Upload, read back, compare (mission_protocol.readback_verdict); MissionRejected if they differ."""
    return _uploaded_and_read_back(client, items, mission_type)[0]


def _uploaded_and_read_back(client: VehicleClient, items: list[MissionItem],
                            mission_type: int) -> tuple[str, list[MissionItem]]:
    """:func:`upload_verified`'s verdict and the items read back (swap_mission reads their current flag)."""
    client.upload(items, mission_type=mission_type)
    back = client.download(mission_type=mission_type, expect_count=len(items))
    return readback_verdict(items, back, mission_type=mission_type, home_at_zero=client.home_is_item_zero,
                            autopilot=client.autopilot), back


def swap_mission(client: VehicleClient, items: list[MissionItem], current_seq: int) -> str:
    """Upload and verify ``items`` and make item ``current_seq`` current, the quickest way the
    autopilot confirms; how it was confirmed: "read-back" or "set-current".

    PX4 1.15.4 takes the item flagged current in an upload as its current one
    (mavlink_mission.cpp:1235 ``_transfer_current_seq``, update_active_mission at :1256) and a
    download flags the current item (:369, :382), so one upload and its read-back make and confirm
    the swap (~10 ms on PX4 SIH); MISSION_CURRENT confirms a MISSION_SET_CURRENT only at 1 Hz, as
    the set-current itself stores the seq the navigator then reports (:163, :501-509; recorded:
    tests/data/traces/px4-set-current.tlog), 0-1 s while the vehicle already flies the new item.
    Where the read-back flags another item (a list the vehicle already has is not stored again,
    :1255), and on ArduPilot (it answers MISSION_SET_CURRENT at once; an upload keeps its nav
    index: sitl/mission_protocol.py _finish), MISSION_SET_CURRENT."""
    if client.autopilot == PX4:
        sent = [replace(item, current=int(item.seq == current_seq)) for item in items]
        _, back = _uploaded_and_read_back(client, sent, MISSION)
        shown = [item.seq for item in back if item.current]
        # the item flagged, or the next: the vehicle reached the first already (a swap's mission starts where it is)
        # and PX4 went on (mission_result seq_current, :501-509); made current again it would fly
        # back to it, and MISSION_CURRENT might never show it (set_current then timed out on the
        # emulator, 7.8 vehicle s). Not further: a list PX4 already had keeps its old current item.
        if shown in ([current_seq], [current_seq + 1]):
            return "read-back"
    else:
        client.upload_verified(items)
    client.set_current(current_seq)
    return "set-current"


def wait_home(client: VehicleClient, *, timeout_s: float) -> tuple[float, float, float]:
    """The vehicle's home, asking again while it has none yet (no position estimate after boot)."""
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            return client.home(timeout_s=max(0.1, min(30.0, deadline - time.monotonic())))
        except LinkError:
            if time.monotonic() >= deadline:
                raise
            time.sleep(HOME_RETRY_S)


def steady_position(client: VehicleClient, *, window_s: float = STEADY_WINDOW_S,
                    spread_m: float = STEADY_SPREAD_M, timeout_s: float = STEADY_TIMEOUT_S) -> FlightEvent:
    """The last position once the vehicle's own position has stayed within ``spread_m`` of its mean
    for ``window_s`` seconds of vehicle time. PX4 1.15 SIH sends GLOBAL_POSITION_INT only ~35 s after
    boot, its first fixes up to 3.5 m off; a flight started on them flew 1.5 m beside its path while
    the estimate converged. ArduPilot SITL's estimate is steady at once (a few seconds' wait).
    Positions without a fix (lat 0, lon 0) never reach the event stream (backends drop them)."""
    window: collections.deque = collections.deque()
    deadline = time.monotonic() + timeout_s
    with client.open_events() as events:
        while True:
            if time.monotonic() > deadline:
                raise LinkTimeout(f"the vehicle's position did not settle within {spread_m:g} m for "
                                  f"{window_s:g} s in {timeout_s:g} s (no GPS fix, or the estimator is "
                                  "still converging)")
            try:
                event = events.get(timeout=0.2)
            except queue.Empty:
                continue
            if event.kind != "position":
                continue
            window.append(event)
            while window and window[0].t_s < event.t_s - window_s:
                window.popleft()
            if window[-1].t_s - window[0].t_s >= 0.9 * window_s and _spread_m(window) <= spread_m:
                return event


def _spread_m(samples) -> float:
    """Largest horizontal distance of a sample from the samples' mean (local flat-earth metres)."""
    lat = np.array([s.lat_deg for s in samples])
    lon = np.array([s.lon_deg for s in samples])
    north = (lat - lat.mean()) * METRES_PER_DEGREE
    east = (lon - lon.mean()) * METRES_PER_DEGREE * math.cos(math.radians(lat.mean()))
    return float(np.max(np.hypot(north, east)))


def start_flight(client: VehicleClient, *, altitude_m: float) -> None:
    """Wait for a steady position, then into the mission. ArduPilot: GUIDED, arm, NAV_TAKEOFF, climb
    to CLIMB_FRACTION of the altitude, item 1 made current (ARDUPILOT_FIRST_ITEM), then the mission
    (AUTO + MISSION_START): it refuses to arm in
    AUTO, and real ArduCopter boots in STABILIZE, where NAV_TAKEOFF is refused. PX4: arm,
    MISSION_START (it switches to AUTO.MISSION itself)."""
    steady_position(client)
    if client.autopilot == ARDUPILOT:
        client.set_mode("guided")
        ardupilot_takeoff(client, altitude_m)
        client.set_current(ARDUPILOT_FIRST_ITEM)
    else:
        client.arm()
    client.start_mission()


def ardupilot_takeoff(client: VehicleClient, altitude_m: float) -> None:
    """Arm and take off in GUIDED, up to TAKEOFF_ATTEMPTS times: ArduPilot disarms itself ~10 s
    (vehicle time) after arming on the ground, and on a slow link at a high speed-up the takeoff
    can arrive after that."""
    for attempt in range(TAKEOFF_ATTEMPTS):
        client.arm()
        try:
            client.takeoff(altitude_m)
            wait_altitude(client, CLIMB_FRACTION * altitude_m, timeout_s=CLIMB_TIMEOUT_S)
            return
        except (CommandRejected, VehicleFailsafe):
            if attempt == TAKEOFF_ATTEMPTS - 1 or not _disarmed(client, within_s=2.0):
                raise


def wait_altitude(client: VehicleClient, alt_m: float, *, timeout_s: float) -> None:
    """Until the vehicle is ``alt_m`` above home; VehicleFailsafe if it disarms on the way."""
    deadline = time.monotonic() + timeout_s
    seen_armed = False
    while time.monotonic() < deadline:
        position = client.latest_position()
        if position is not None and position.rel_alt_m >= alt_m:
            return
        if client.armed:
            seen_armed = True
        elif seen_armed:
            raise VehicleFailsafe("vehicle disarmed before reaching the takeoff altitude")
        time.sleep(POLL_S)
    raise LinkTimeout(f"vehicle did not climb to {alt_m:.1f} m within {timeout_s:g} s")


def _disarmed(client: VehicleClient, *, within_s: float) -> bool:
    """True once the vehicle shows disarmed (False if it stays armed ``within_s``)."""
    deadline = time.monotonic() + within_s
    while time.monotonic() < deadline:
        if not client.armed:
            return True
        time.sleep(POLL_S)
    return False
