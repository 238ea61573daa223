"""Corner blending against ArduPilot 4.7 SITL: default WPNAV parameters, a 90-degree corner,
closest approach to the corner waypoint 0.17 m at 1 m/s, 1.05 m at 3 m/s, 1.57 m at 8 m/s
(measured on the real autopilot, see issue 3). The emulator must be within 25 %."""
from __future__ import annotations

import math

import pytest

from sitl.server import Emulator, SitlConfig
from sitl.testing import M, mission_items

ARDUPILOT_MEASURED_M = {1.0: 0.17, 3.0: 1.05, 8.0: 1.57}


def closest_approach_m(speed_m_s: float) -> tuple[float, list[int]]:
    cfg = SitlConfig(autopilot="ardupilot", listen=None, speedup=0, prearm_delay_s=0.5)
    with Emulator(cfg) as emu:
        emu.step(1.0)
        leg_m = max(40.0, 12.0 * speed_m_s)
        items = mission_items(emu, [(0, 0), (leg_m, 0), (leg_m, leg_m)], speed_m_s=speed_m_s)
        v = emu.vehicle
        with emu.lock:
            v.store.replace(M.MAV_MISSION_TYPE_MISSION, items, current_seq=1)
            v.set_mode("GUIDED")
            v.arm()
            v.mission_start()
        assert emu.run_until(lambda v: not v.armed and v.now() > 5.0, 400)
        track = v.truth_track
        cruise = max(math.hypot(r[7], r[8]) for r in track)
        assert cruise == pytest.approx(speed_m_s, rel=0.02)
        return min(math.hypot(r[4] - leg_m, r[5]) for r in track), v.reached


@pytest.mark.parametrize("speed_m_s", sorted(ARDUPILOT_MEASURED_M))
def test_corner_closest_approach_matches_ardupilot(speed_m_s):
    distance_m, reached = closest_approach_m(speed_m_s)
    assert distance_m == pytest.approx(ARDUPILOT_MEASURED_M[speed_m_s], rel=0.25)
    assert reached == [1, 3, 4, 5]  # takeoff and the three waypoints (not DO_CHANGE_SPEED, not land)
