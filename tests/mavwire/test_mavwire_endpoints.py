"""Connection strings as both sides read them (mavwire/endpoints.py): the link takes every kind
pymavlink opens, the emulator a TCP server and UDP outputs; a bad string is one line naming it."""
from __future__ import annotations

import pytest

from mavwire.endpoints import ALL_KINDS, ConnectionStringError, Endpoint, is_host, parse_connection


@pytest.mark.parametrize("spec, expected", [
    ("udpin:0.0.0.0:14550", Endpoint("udpin:0.0.0.0:14550", "udpin", "0.0.0.0", 14550)),
    ("tcp:localhost:5760", Endpoint("tcp:localhost:5760", "tcp", "localhost", 5760)),
    ("tcp:[::1]:5760", Endpoint("tcp:[::1]:5760", "tcp", "::1", 5760)),
    ("/dev/ttyACM0,57600", Endpoint("/dev/ttyACM0,57600", "serial", device="/dev/ttyACM0", baud=57600)),
    ("COM3", Endpoint("COM3", "serial", device="COM3")),
])
def test_good_strings(spec, expected):
    assert parse_connection(spec) == expected


@pytest.mark.parametrize("spec, problem", [
    ("udp:127.0.0.1", "expected"),
    ("tcp:host:99999", "port 99999 out of range 1..65535"),
    ("tcp:127.0.0.1:0", "port 0 out of range 1..65535"),
    ("tcp:127.0.0.1:http", "port 'http' is not a number"),
    ("udpin://0.0.0.0:14550", "not a URL"),
    ("tcp::5760", "no host"),
    ("udpout:256.1.1.1:14550", "host '256.1.1.1' is neither an IP address nor a host name"),
    ("udpout:[1.2.3.4]:14550", "expected"),
    ("ftp:127.0.0.1:21", "expected"),
    ("/dev/ttyUSB0,0", "baud rate must be positive"),
    ("", "expected"),
])
def test_bad_strings_name_the_string_and_the_problem(spec, problem):
    with pytest.raises(ConnectionStringError, match=problem) as info:
        parse_connection(spec)
    assert repr(spec) in str(info.value) and "\n" not in str(info.value)
    assert isinstance(info.value, ValueError)


def test_a_side_chooses_its_kinds_aliases_ports_and_default_host():
    emulator = {"kinds": ("tcp", "udpout"), "aliases": {"tcpin": "tcp", "udp": "udpout"},
                "lowest_port": {"tcp": 0}, "default_host": "127.0.0.1"}
    assert parse_connection("tcpin::0", **emulator) == Endpoint("tcpin::0", "tcp", "127.0.0.1", 0)
    assert parse_connection("udp:gcs:14550", **emulator).kind == "udpout"
    with pytest.raises(ConnectionStringError, match="expected tcp:HOST:PORT or udpout:HOST:PORT"):
        parse_connection("/dev/ttyUSB0", **emulator)
    with pytest.raises(ConnectionStringError, match="port 0 out of range 1..65535"):
        parse_connection("udpout:127.0.0.1:0", **emulator)
    assert "serial" in ALL_KINDS


@pytest.mark.parametrize("host, ok", [("256.1.1.1", False), ("1.2.3", False), ("a b", False), ("-x", False),
                                      ("gcs.123", False), ("127.0.0.1", True), ("::1", True),
                                      ("localhost", True), ("ardupilot-sitl", True), ("example.com.", True)])
def test_hosts(host, ok):
    assert is_host(host) is ok
