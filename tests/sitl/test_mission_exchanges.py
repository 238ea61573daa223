"""The emulator answers late and doubled mission items as the real autopilots do (the same
exchange runs against them in tests/realsitl/test_real_mission_exchanges.py)."""
from __future__ import annotations

import pytest

from tests.mission_exchanges import EXPECTED, late_and_doubled_items


@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_late_and_doubled_items_are_answered_as_the_autopilot_does(make_emulator, gcs, autopilot):
    emu = make_emulator(autopilot=autopilot)
    conn = gcs(emu.tcp_port)
    lat_deg, lon_deg = emu.config.home[:2]
    assert late_and_doubled_items(conn, lat_deg, lon_deg) == EXPECTED[autopilot]
