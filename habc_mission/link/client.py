"""The small client interface both backends implement, and the one way to open either.

    open_client(conn_str, *, backend="pymavlink", timeout_s=10, signing_key=None, time_scale=1.0)

Both clients have: ``autopilot`` ("ardupilot" | "px4"), ``home_is_item_zero``, ``home() ->
(lat_deg, lon_deg, alt_m)``, ``upload(items, mission_type=)``, ``download(mission_type=)``,
``upload_verified(items, mission_type=) -> "uploaded 9 items, verified"``, ``enable_fence()``, ``flight() ->
FlightLink`` (for link.flight.fly_mission), ``close()``; and are context managers.
"""
from __future__ import annotations

from ..errors import InputError
from . import commands, mission_protocol
from .connection import MavlinkClient, connect, mavlink2
from .flight import PymavlinkFlight
from .items import MISSION, MissionItem

BACKENDS = ("pymavlink", "mavsdk")


class PymavlinkClient:
    """The client interface over a :class:`MavlinkClient` (``.link`` gives the raw link)."""

    def __init__(self, link: MavlinkClient, *, time_scale: float = 1.0):
        self.link = link
        self.time_scale = time_scale

    @property
    def autopilot(self) -> str:
        return self.link.autopilot

    @property
    def endpoint(self):
        return self.link.endpoint

    @property
    def home_is_item_zero(self) -> bool:
        return self.link.home_is_item_zero

    def home(self, *, timeout_s: float = 30.0) -> tuple[float, float, float]:
        return commands.home_position(self.link, timeout_s=timeout_s)

    def upload(self, items: list[MissionItem], *, mission_type: int = MISSION) -> None:
        mission_protocol.upload(self.link, items, mission_type=mission_type)

    def download(self, *, mission_type: int = MISSION) -> list[MissionItem]:
        return mission_protocol.download(self.link, mission_type=mission_type)

    def upload_verified(self, items: list[MissionItem], *, mission_type: int = MISSION) -> str:
        return mission_protocol.upload_verified(self.link, items, mission_type=mission_type)

    def enable_fence(self) -> bool:
        """MAV_CMD_DO_FENCE_ENABLE (ArduPilot; PX4 enforces an uploaded fence by itself).
        Returns whether the vehicle accepted it."""
        ack = commands.command_long(self.link, mavlink2.MAV_CMD_DO_FENCE_ENABLE, (1,), label="fence enable",
                                    raise_on_refusal=False)
        return ack.result == commands.ACCEPTED

    def flight(self) -> PymavlinkFlight:
        return PymavlinkFlight(self.link)

    def close(self) -> None:
        self.link.close()

    def __enter__(self) -> "PymavlinkClient":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


TLOG_NEEDS_PYMAVLINK = "--tlog needs --backend pymavlink: MAVSDK's traffic does not pass through our link"


def open_client(conn_str: str, *, backend: str = "pymavlink", timeout_s: float = 10.0,
                signing_key: bytes | None = None, time_scale: float = 1.0, tlog: str | None = None):
    """Connect with the chosen backend; errors as :func:`connection.connect`. ``tlog``: record
    every message both ways to that file (pymavlink backend)."""
    if backend == "pymavlink":
        return PymavlinkClient(connect(conn_str, timeout_s=timeout_s, signing_key=signing_key, tlog=tlog),
                               time_scale=time_scale)
    if tlog is not None:
        raise InputError(TLOG_NEEDS_PYMAVLINK)
    if backend == "mavsdk":
        from .mavsdk_client import MavsdkClient
        return MavsdkClient.connect(conn_str, timeout_s=timeout_s, signing_key=signing_key,
                                    time_scale=time_scale)
    raise InputError(f"--backend {backend!r}: expected one of {', '.join(BACKENDS)}")
