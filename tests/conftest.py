"""Shared fixtures: a running emulator for tests that need a vehicle to talk to.

``emulator_ardupilot`` / ``emulator_px4``: real-time at speedup 5 with the pre-arm delay cut to
1 simulated second, TCP server on a free loopback port (``emu.tcp_port``), stopped afterwards.
``make_emulator(**SitlConfig fields)``: the same for any configuration (``speedup=0`` gives
lockstep: drive it with ``emu.step(seconds)`` / ``emu.run_until(pred, timeout_s)``).
``gcs_connect(port)``: a pymavlink ground station (sysid 255) that has seen the first HEARTBEAT.
"""
from __future__ import annotations

import os

import pytest

os.environ.setdefault("MAVLINK20", "1")


def _config(**overrides):
    from sitl.server import SitlConfig

    fields = {"listen": "tcp:127.0.0.1:0", "speedup": 5.0, "prearm_delay_s": 1.0, "seed": 1}
    fields.update(overrides)
    return SitlConfig(**fields)


@pytest.fixture
def make_emulator():
    from sitl.server import Emulator

    started = []

    def make(**overrides):
        emu = Emulator(_config(**overrides)).start()
        started.append(emu)
        return emu

    yield make
    for emu in started:
        emu.stop()


@pytest.fixture
def emulator_ardupilot(make_emulator):
    return make_emulator(autopilot="ardupilot")


@pytest.fixture
def emulator_px4(make_emulator):
    return make_emulator(autopilot="px4")


def gcs_connect(port: int, *, source_system: int = 255, timeout_s: float = 5.0):
    """A pymavlink connection to the emulator's TCP port, after its first HEARTBEAT."""
    from pymavlink import mavutil

    conn = mavutil.mavlink_connection(f"tcp:127.0.0.1:{port}", source_system=source_system,
                                      source_component=190, autoreconnect=False)
    if conn.wait_heartbeat(timeout=timeout_s) is None:
        conn.close()
        raise AssertionError(f"no HEARTBEAT from the emulator on tcp:127.0.0.1:{port}")
    return conn


@pytest.fixture
def gcs():
    """``gcs(port)`` -> connected pymavlink link; closed after the test."""
    opened = []

    def connect(port: int, **kwargs):
        conn = gcs_connect(port, **kwargs)
        opened.append(conn)
        return conn

    yield connect
    for conn in opened:
        conn.close()
