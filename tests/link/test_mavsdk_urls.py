"""Our connection strings as MAVSDK URLs, and what MAVSDK cannot do."""
from __future__ import annotations

import pytest

from habc_mission.errors import InputError
from habc_mission.link.client import open_client
from habc_mission.link.mavsdk_client import connection_to_mavsdk_url


@pytest.mark.parametrize("ours,theirs", [
    ("udpin:0.0.0.0:14550", "udpin://0.0.0.0:14550"),
    ("udp:127.0.0.1:14550", "udpin://127.0.0.1:14550"),
    ("udpout:10.1.1.1:14550", "udpout://10.1.1.1:14550"),
    ("tcp:127.0.0.1:5760", "tcpout://127.0.0.1:5760"),
    ("tcpin:0.0.0.0:5760", "tcpin://0.0.0.0:5760"),
    ("/dev/ttyACM0,57600", "serial:///dev/ttyACM0:57600"),
])
def test_connection_strings_translate(ours, theirs):
    assert connection_to_mavsdk_url(ours) == theirs


def test_mavsdk_refuses_signing():
    with pytest.raises(InputError, match="MAVSDK has no MAVLink 2 signing"):
        open_client("tcp:127.0.0.1:5760", backend="mavsdk", signing_key=b"k" * 32)


def test_unknown_backend_is_input_error():
    with pytest.raises(InputError, match="--backend 'grpc'"):
        open_client("tcp:127.0.0.1:5760", backend="grpc")
