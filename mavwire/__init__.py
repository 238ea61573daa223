"""MAVLink pieces that both the ground side (habc_mission.link) and the vehicle emulator (sitl)
need and neither owns: connection strings, the MAVLink 2 signing key, the mission item record, and
MAVLink 2 frames as bytes for a hot path.

It imports neither package, so the emulator stays independent of the product it checks.

    parse_connection(spec, *, kinds, ...) -> Endpoint        (endpoints.py)
    key_from_passphrase(text), key_from_file(path) -> bytes   (signing.py)
    MissionItem, MISSION, FENCE, RALLY                        (items.py)
    frame_length, frame_is_intact, crc16, FrameTemplate       (frames.py)
"""
from mavwire.endpoints import (ALL_KINDS, NETWORK_KINDS, ConnectionStringError, Endpoint, is_host,
                               parse_connection)
from mavwire.items import FENCE, MISSION, RALLY, MissionItem
from mavwire.signing import KEY_BYTES, key_from_file, key_from_passphrase

__all__ = [
    "ALL_KINDS", "ConnectionStringError", "Endpoint", "FENCE", "KEY_BYTES", "MISSION", "MissionItem",
    "NETWORK_KINDS", "RALLY", "is_host", "key_from_file", "key_from_passphrase", "parse_connection",
]
