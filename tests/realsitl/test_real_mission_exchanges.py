"""Late and doubled mission items against real ArduPilot SITL and PX4 SIH: the answers the
emulator gives in tests/sitl/test_mission_exchanges.py (see tests/mission_exchanges.py)."""
from __future__ import annotations

import pytest
from pymavlink import mavutil

from tests.mission_exchanges import EXPECTED, late_and_doubled_items

pytestmark = pytest.mark.timeout(300)
HOME = (-35.363261, 149.165230, 584.0, 0.0)


@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_late_and_doubled_items_are_answered_as_the_emulator_expects(start_real_sitl, autopilot):
    sitl = start_real_sitl(autopilot, HOME)
    conn = mavutil.mavlink_connection(sitl.connection, source_system=255, source_component=190,
                                      autoreconnect=False)
    try:
        if sitl.connection.startswith("udpout:"):
            conn.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        assert conn.wait_heartbeat(timeout=60) is not None, sitl.log_tail()
        assert late_and_doubled_items(conn, HOME[0], HOME[1]) == EXPECTED[autopilot]
    finally:
        conn.close()
