"""The real-SITL tier: tests that fly real ArduPilot Copter SITL and PX4 SIH.

They are marked ``real_sitl`` and skip, saying which variable is missing, where the binaries are
not configured (CI has none; see sitl/real.py for the variables). Run them with
``python -m pytest -m real_sitl tests/realsitl``.
"""
from __future__ import annotations

from pathlib import Path

import pytest

from sitl import real


HERE = Path(__file__).resolve().parent


def pytest_collection_modifyitems(items):
    # The hook sees the whole session's items: mark only this directory's.
    for item in items:
        if HERE in Path(str(item.fspath)).resolve().parents:
            item.add_marker(pytest.mark.real_sitl)


@pytest.fixture
def start_real_sitl():
    """start(autopilot, home=(lat, lon, alt, heading)) -> RealSitl, stopped after the test."""
    started = []

    def start(autopilot: str, home, **kwargs):
        why = real.missing(autopilot)
        if why:
            pytest.skip(f"real {autopilot} SITL not available: {why}")
        sitl = real.start(autopilot, home, **kwargs)
        started.append(sitl)
        return sitl

    yield start
    for sitl in started:
        sitl.stop()
