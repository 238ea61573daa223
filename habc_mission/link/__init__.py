"""MAVLink link to an autopilot: one client interface, two backends, the shared steps over it.

    VehicleClient                                                        (the interface, protocol.py)
    open_client(conn_str, *, backend="pymavlink"|"mavsdk", ...)          (either backend, client.py)
    upload_verified / wait_home / steady_position / start_flight         (shared steps, steps.py)
    fly_mission(client, *, items, to_local, ...) -> FlightResult         (the flight monitor, flight.py)
    connect(conn_str) -> MavlinkClient; upload / download / compare_items (pymavlink link, mission_protocol.py)

MAVSDK is imported only by link/mavsdk_client.py, when the mavsdk backend is chosen.
"""
from .client import BACKENDS, PymavlinkClient, open_client
from .connection import (ARDUPILOT, PX4, Endpoint, MavlinkClient, connect, parse_connection,
                         signing_key_from_file, signing_key_from_passphrase)
from .flight import FlightResult, Guard, Progress, fly_mission
from .items import FENCE, MISSION, RALLY, MissionItem
from .mission_protocol import (clear_all, compare_items, download, set_current, upload,
                               upload_verified)
from .protocol import EventStream, FlightEvent, VehicleClient

__all__ = [
    "ARDUPILOT", "BACKENDS", "Endpoint", "EventStream", "FENCE", "FlightEvent", "FlightResult", "Guard",
    "MISSION", "MavlinkClient", "MissionItem", "PX4", "Progress", "PymavlinkClient", "RALLY", "VehicleClient",
    "clear_all", "compare_items", "connect", "download", "fly_mission", "open_client",
    "parse_connection", "set_current", "signing_key_from_file", "signing_key_from_passphrase",
    "upload", "upload_verified",
]
