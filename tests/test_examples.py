"""The example flight tests in examples/ (what a user copies to write their own) pass as shipped."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


@pytest.mark.timeout(240)
def test_example_flight_tests_pass_on_the_bundled_emulator():
    result = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "examples/test_my_flight.py",
         "--speedup", "50"],
        cwd=REPO, capture_output=True, text=True, timeout=220)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-2000:]
    assert "3 passed" in result.stdout


@pytest.mark.timeout(240)
def test_example_flight_tests_pass_against_a_vehicle_given_with_connect():
    """`pytest examples/ --connect CONN`: the same tests on an autopilot that cannot be moved
    (here the emulator standing at the paper origin, as ArduPilot SITL would)."""
    from habc_mission import api
    from sitl.server import Emulator, SitlConfig

    origin = api.load("paper").origin
    config = SitlConfig(home=(origin.lat_deg, origin.lon_deg, origin.alt_m, 0.0), speedup=50.0,
                        listen="tcp:127.0.0.1:0")
    with Emulator(config) as vehicle:
        result = subprocess.run(
            [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "examples/test_my_flight.py",
             "--connect", f"tcp:127.0.0.1:{vehicle.tcp_port}"],
            cwd=REPO, capture_output=True, text=True, timeout=220)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-2000:]
    assert "3 passed" in result.stdout
