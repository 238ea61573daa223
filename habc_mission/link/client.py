"""The pymavlink backend of :class:`~habc_mission.link.protocol.VehicleClient`, and the one way to
open either backend.

    open_client(conn_str, *, backend="pymavlink"|"mavsdk", timeout_s=10, signing_key=None, tlog=None)
"""
from __future__ import annotations

import time

from ..errors import InputError
from . import commands, mission_protocol, steps
from .connection import ARDUPILOT, MODE_ROLES, MavlinkClient, connect, decode_mode, is_stale, mavlink2
from .items import MISSION, MissionItem
from .protocol import EventStream, FlightEvent, fence_breach_text, has_fix

BACKENDS = ("pymavlink", "mavsdk")
POSITION_RATE_HZ = 10.0
MODE_CONFIRM_S = 3.0  # wall seconds a mode change may take to show in a HEARTBEAT (the ack said yes)
EVENT_TYPES = ("GLOBAL_POSITION_INT", "MISSION_CURRENT", "MISSION_ITEM_REACHED", "STATUSTEXT", "HEARTBEAT",
               "FENCE_STATUS", "EXTENDED_SYS_STATE")


def position_event(msg) -> FlightEvent:
    return FlightEvent("position", t_s=msg.time_boot_ms / 1000.0, lat_deg=msg.lat / 1e7, lon_deg=msg.lon / 1e7,
                       rel_alt_m=msg.relative_alt / 1000.0, alt_m=msg.alt / 1000.0)


class PymavlinkClient:
    """VehicleClient over a :class:`MavlinkClient` (``.link`` gives the raw link)."""

    def __init__(self, link: MavlinkClient, *, position_rate_hz: float = POSITION_RATE_HZ):
        self.link = link
        self.position_rate_hz = position_rate_hz

    @property
    def autopilot(self) -> str:
        return self.link.autopilot

    @property
    def endpoint(self):
        return self.link.endpoint

    @property
    def home_is_item_zero(self) -> bool:
        return self.link.home_is_item_zero

    @property
    def mission_mode(self) -> str:
        return self.link.mode_name("auto")

    @property
    def armed(self) -> bool:
        return self.link.armed

    # ----- vehicle state
    def home(self, *, timeout_s: float = 30.0) -> tuple[float, float, float]:
        return commands.home_position(self.link, timeout_s=timeout_s)

    def latest_position(self) -> FlightEvent | None:
        msg = self.link.latest.get("GLOBAL_POSITION_INT")
        return position_event(msg) if msg is not None and has_fix(msg.lat, msg.lon) else None

    def seconds_since_heartbeat(self) -> float:
        return time.monotonic() - self.link.last_heartbeat_monotonic

    # ----- missions
    def upload(self, items: list[MissionItem], *, mission_type: int = MISSION) -> None:
        mission_protocol.upload(self.link, items, mission_type=mission_type)

    def download(self, *, mission_type: int = MISSION, expect_count: int | None = None) -> list[MissionItem]:
        return mission_protocol.download(self.link, mission_type=mission_type, expect_count=expect_count)

    def upload_verified(self, items: list[MissionItem], *, mission_type: int = MISSION) -> str:
        return steps.upload_verified(self, items, mission_type=mission_type)

    def clear(self, *, mission_type: int = MISSION) -> None:
        mission_protocol.clear_all(self.link, mission_type=mission_type)

    def set_current(self, seq: int) -> None:
        mission_protocol.set_current(self.link, seq)

    def enable_fence(self) -> bool:
        """MAV_CMD_DO_FENCE_ENABLE (ArduPilot; PX4 enforces an uploaded fence by itself)."""
        ack = commands.command_long(self.link, mavlink2.MAV_CMD_DO_FENCE_ENABLE, (1,), label="fence enable",
                                    raise_on_refusal=False)
        return ack.result == commands.ACCEPTED

    # ----- commands
    def request_telemetry(self) -> None:
        link = self.link
        commands.set_message_interval(link, mavlink2.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, self.position_rate_hz)
        commands.set_message_interval(link, mavlink2.MAVLINK_MSG_ID_MISSION_CURRENT, 2.0)
        commands.set_message_interval(link, mavlink2.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, 1.0)
        # ArduPilot 4.5.7 breaches its fence silently (no STATUSTEXT, only RTL): FENCE_STATUS says so.
        commands.set_message_interval(link, mavlink2.MAVLINK_MSG_ID_FENCE_STATUS, 2.0)

    def set_mode(self, role: str) -> None:
        if role not in MODE_ROLES[self.autopilot]:
            raise ValueError(f"mode role {role!r}: expected one of {', '.join(MODE_ROLES[self.autopilot])}")
        commands.set_role_mode(self.link, role, confirm_s=MODE_CONFIRM_S)

    def arm(self) -> None:
        commands.arm(self.link)

    def takeoff(self, altitude_m: float) -> None:
        home_amsl_m = None if self.autopilot == ARDUPILOT else self.home()[2]
        commands.takeoff(self.link, altitude_m, home_amsl_m=home_amsl_m)

    def start_mission(self) -> None:
        if self.autopilot == ARDUPILOT:
            commands.set_mode(self.link, "AUTO")  # MISSION_START starts AUTO only once in AUTO
        commands.start_mission(self.link)
        commands.wait_mode(self.link, self.mission_mode, MODE_CONFIRM_S)

    def brake(self) -> None:
        commands.brake(self.link)

    def return_to_launch(self) -> None:
        commands.return_to_launch(self.link)

    def land(self) -> None:
        commands.set_role_mode(self.link, "land")

    # ----- telemetry
    def open_events(self) -> EventStream:
        last: dict = {}
        link = self.link

        def on_message(msg) -> None:
            event = self._event(msg, last)
            if event is not None:
                stream.put(event)

        # the stream exists before the subscription: the receive thread may call on_message at once
        # (a NameError on `stream` there, seen in a full suite run under load)
        subscription = None
        stream = EventStream(lambda: link.unsubscribe(subscription))
        subscription = link.subscribe(EVENT_TYPES, on_message)
        return stream

    def _event(self, msg, last: dict) -> FlightEvent | None:
        kind = msg.get_type()
        if kind == "GLOBAL_POSITION_INT":
            return position_event(msg) if has_fix(msg.lat, msg.lon) else None
        if kind == "MISSION_CURRENT":
            return FlightEvent("current", seq=msg.seq)
        if kind == "MISSION_ITEM_REACHED":
            return FlightEvent("reached", seq=msg.seq)
        if kind == "STATUSTEXT":
            return FlightEvent("text", text=msg.text)
        if kind == "EXTENDED_SYS_STATE":
            return FlightEvent("landed", on_ground=msg.landed_state == mavlink2.MAV_LANDED_STATE_ON_GROUND)
        if kind == "FENCE_STATUS":
            # Reported once, when the breach starts.
            breached, was = bool(msg.breach_status), last.get(kind, False)
            last[kind] = breached
            return FlightEvent("text", text=fence_breach_text(msg.breach_type, msg.breach_count)) \
                if breached and not was else None
        if is_stale(msg, last.get(kind)):  # a stale HEARTBEAT must not look like a mode change
            return None
        last[kind] = msg
        return FlightEvent("state", armed=bool(msg.base_mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED),
                           mode=decode_mode(self.autopilot, msg.custom_mode))

    def close(self) -> None:
        self.link.close()

    def __enter__(self) -> "PymavlinkClient":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


TLOG_NEEDS_PYMAVLINK = "--tlog needs --backend pymavlink: MAVSDK's traffic does not pass through our link"


def open_client(conn_str: str, *, backend: str = "pymavlink", timeout_s: float = 10.0,
                signing_key: bytes | None = None, tlog: str | None = None):
    """Connect with the chosen backend; errors as :func:`connection.connect`. ``tlog``: record
    every message both ways to that file (pymavlink backend)."""
    if backend == "pymavlink":
        return PymavlinkClient(connect(conn_str, timeout_s=timeout_s, signing_key=signing_key, tlog=tlog))
    if tlog is not None:
        raise InputError(TLOG_NEEDS_PYMAVLINK)
    if backend == "mavsdk":
        try:
            from .mavsdk_client import MavsdkClient  # optional library: imported only when chosen
        except ImportError as error:
            raise InputError(str(error)) from None
        return MavsdkClient.connect(conn_str, timeout_s=timeout_s, signing_key=signing_key)
    raise InputError(f"--backend {backend!r}: expected one of {', '.join(BACKENDS)}")
