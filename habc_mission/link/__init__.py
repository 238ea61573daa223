"""MAVLink link to an autopilot: connect, mission protocol, commands, flight, and two backends.

    connect(conn_str, *, timeout_s, signing_key) -> MavlinkClient      (pymavlink, connection.py)
    open_client(conn_str, *, backend="pymavlink"|"mavsdk", ...)          (the common client, client.py)
    upload / download / upload_verified / compare_items                 (mission_protocol.py)
    fly_mission(flight_link, *, items, to_local, ...) -> FlightResult   (flight.py)

MAVSDK is imported only by link/mavsdk_client.py, when the mavsdk backend is chosen.
"""
from .client import BACKENDS, PymavlinkClient, open_client
from .connection import (ARDUPILOT, PX4, Endpoint, MavlinkClient, connect, parse_connection,
                         signing_key_from_file, signing_key_from_passphrase)
from .flight import FlightEvent, FlightResult, Guard, Progress, PymavlinkFlight, fly_mission
from .items import FENCE, MISSION, RALLY, MissionItem
from .mission_protocol import (clear_all, compare_items, download, set_current, upload,
                               upload_verified)

__all__ = [
    "ARDUPILOT", "BACKENDS", "Endpoint", "FENCE", "FlightEvent", "FlightResult", "Guard", "MISSION",
    "MavlinkClient", "MissionItem", "PX4", "Progress", "PymavlinkClient", "PymavlinkFlight", "RALLY",
    "clear_all", "compare_items", "connect", "download", "fly_mission", "open_client",
    "parse_connection", "set_current", "signing_key_from_file", "signing_key_from_passphrase",
    "upload", "upload_verified",
]
