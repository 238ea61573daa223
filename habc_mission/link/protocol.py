"""The vehicle-client interface both backends implement (PymavlinkClient in link/client.py,
MavsdkClient in link/mavsdk_client.py), and the event record their telemetry becomes.

Everything above the link (the shared steps in link/steps.py, the flight monitor in
link/flight.py, habc_mission.pipeline) talks to a vehicle only through :class:`VehicleClient`;
tests/link/test_client_contract.py runs one suite over both backends on both emulator
personalities.
"""
from __future__ import annotations

import queue
import time
from dataclasses import dataclass, replace
from typing import Callable, Protocol, runtime_checkable

from .connection import Endpoint, mavlink2
from .items import MISSION, MissionItem

MODE_ROLES = ("guided", "auto", "loiter", "brake", "rtl", "land")


@dataclass(frozen=True)
class FlightEvent:
    """One thing the vehicle told us. kind: position | current | reached | text | state | landed."""

    kind: str
    t_s: float = 0.0  # vehicle time (time_boot_ms) for positions
    lat_deg: float = 0.0
    lon_deg: float = 0.0
    rel_alt_m: float = 0.0  # above home
    alt_m: float = 0.0  # AMSL (position events)
    seq: int = -1
    text: str = ""
    armed: bool = False
    mode: str = ""
    on_ground: bool = False  # landed events
    received_s: float = 0.0  # time.monotonic() when it was queued (EventStream.put stamps it)


class EventStream:
    """Events of one subscription, oldest first: ``get(timeout)`` (queue.Empty when none came),
    ``close()`` ends the subscription (also as a context manager)."""

    def __init__(self, closer: Callable[[], None] = lambda: None):
        self._queue: queue.Queue = queue.Queue()
        self._closer = closer

    def put(self, event: FlightEvent) -> None:
        # stamped: the flight monitor tells an event queued before a command from one after it
        self._queue.put(event if event.received_s else replace(event, received_s=time.monotonic()))

    def get(self, timeout: float | None = None) -> FlightEvent:
        return self._queue.get(timeout=timeout)

    def close(self) -> None:
        closer, self._closer = self._closer, (lambda: None)
        closer()

    def __enter__(self) -> "EventStream":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def has_fix(lat_e7: int, lon_e7: int) -> bool:
    """False for GLOBAL_POSITION_INT's "no position yet" (ArduPilot 4.5.7 SITL sends lat 0, lon 0
    for ~10 s after boot, before its EKF has an origin)."""
    return not (lat_e7 == 0 and lon_e7 == 0)


def fence_breach_text(breach_type: int, breach_count: int) -> str:
    """The failsafe text for a FENCE_STATUS breach (ArduPilot 4.5.7 sends no STATUSTEXT for it)."""
    entry = mavlink2.enums["FENCE_BREACH"].get(breach_type)
    kind = entry.name if entry is not None else f"FENCE_BREACH({breach_type})"
    return f"fence breached ({kind}, FENCE_STATUS breach {breach_count})"


@runtime_checkable
class VehicleClient(Protocol):
    """A connected vehicle. Every method raises the HabcError tree (LinkTimeout, CommandRejected,
    MissionRejected, ...), never returns None for a timeout."""

    endpoint: Endpoint

    @property
    def autopilot(self) -> str:
        """"ardupilot" | "px4" (from the vehicle's heartbeat)."""

    @property
    def home_is_item_zero(self) -> bool:
        """ArduPilot keeps home at mission seq 0 (an uploaded item 0 is replaced)."""

    @property
    def mission_mode(self) -> str:
        """The mode name this backend reports while the vehicle flies its mission."""

    @property
    def armed(self) -> bool: ...

    # ----- vehicle state
    def home(self, *, timeout_s: float = 30.0) -> tuple[float, float, float]:
        """(lat_deg, lon_deg, alt_m AMSL); LinkTimeout while the vehicle has none."""

    def latest_position(self) -> FlightEvent | None:
        """The last position with a fix (kind "position"), None before the first."""

    def seconds_since_heartbeat(self) -> float: ...

    # ----- missions
    def upload(self, items: list[MissionItem], *, mission_type: int = MISSION) -> None: ...

    def download(self, *, mission_type: int = MISSION, expect_count: int | None = None) -> list[MissionItem]: ...

    def upload_verified(self, items: list[MissionItem], *, mission_type: int = MISSION) -> str:
        """link.steps.upload_verified over this client: "uploaded 9 items, verified"."""

    def clear(self, *, mission_type: int = MISSION) -> None: ...

    def set_current(self, seq: int) -> None: ...

    def enable_fence(self) -> bool:
        """Turn an uploaded fence on (ArduPilot); whether the vehicle accepted it."""

    # ----- commands
    def request_telemetry(self) -> None:
        """Ask for the streams a flight needs (real ArduPilot sends almost nothing until asked)."""

    def set_mode(self, role: str) -> None:
        """Switch to this autopilot's mode for ``role`` (MODE_ROLES) and wait until it shows."""

    def arm(self) -> None:
        """Arm, retrying while the vehicle says it is not ready yet."""

    def takeoff(self, altitude_m: float) -> None:
        """NAV_TAKEOFF to ``altitude_m`` above home (ArduPilot flies it in GUIDED)."""

    def start_mission(self) -> None:
        """Fly the uploaded mission from its first item (AUTO and MISSION_START)."""

    def brake(self) -> None: ...

    def return_to_launch(self) -> None: ...

    def land(self) -> None: ...

    # ----- telemetry
    def open_events(self) -> EventStream:
        """A new subscription to position, mission progress (current, reached), text, state
        (armed, mode) and landed events; close it when done."""

    def close(self) -> None: ...

    def __enter__(self) -> "VehicleClient": ...

    def __exit__(self, *exc) -> None: ...
