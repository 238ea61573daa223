"""Corner blending against ArduPilot Copter 4.5.7 SITL (the real-SITL tier's build, copter.parm
defaults, WPNAV_RADIUS 2 m): the same three waypoints, legs of max(40, 12 v) m at 5 m altitude,
flown by ``habc-mission``'s client at --speedup 4; closest approach of the GLOBAL_POSITION_INT
track to the 90-degree corner waypoint 0.376 m at 1 m/s, 1.793 m at 3 m/s, 1.429 m at 8 m/s
(measured 2026-12-17, issue 10; ArduPilot 4.7 had given 0.17 / 1.05 / 1.57 m, issue 3). The
emulator must be within 25 %."""
from __future__ import annotations

import math

import pytest

from sitl.server import Emulator, SitlConfig
from sitl.testing import M, mission_items
from sitl.trajectory import Leg, Limits3, corner_start_time

ARDUPILOT_MEASURED_M = {1.0: 0.376, 3.0: 1.793, 8.0: 1.429}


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
        # the median speed on the legs: the real vehicle overshoots the speed by up to 11 % (1.11 m/s
        # at 1 m/s in that flight) after the corner, so the largest speed says little
        fast = sorted(s for s in (math.hypot(r[7], r[8]) for r in track) if s > 0.5 * speed_m_s)
        assert fast[len(fast) // 2] == pytest.approx(speed_m_s, rel=0.02)
        return min(math.hypot(r[4] - leg_m, r[5]) for r in track), v.reached


@pytest.mark.parametrize("speed_m_s", sorted(ARDUPILOT_MEASURED_M))
def test_corner_closest_approach_matches_ardupilot(speed_m_s):
    distance_m, reached = closest_approach_m(speed_m_s)
    assert distance_m == pytest.approx(ARDUPILOT_MEASURED_M[speed_m_s], rel=0.25)
    assert reached == [1, 3, 4, 5]  # takeoff and the three waypoints (not DO_CHANGE_SPEED, not land)


def test_the_blend_overlaps_at_most_half_of_a_short_next_leg():
    # SCurve::advance_target_along_track (ArduPilot 4.5.7 SCurve.cpp:507) starts the next leg only
    # while get_time_remaining() < next_leg.time_end() * 0.5: before a 1.4 m leg the emulator had
    # overlapped the whole of it, and cut such bends 0.03-0.09 m more than the real vehicle
    limits = Limits3(1.0, 2.5, 1.5, 2.5, 1.0, 1.0, 0.3, 1.0)  # copter.parm's WPNAV_*, cruise 1 m/s
    turn = math.radians(30.0)
    leg = Leg((0.0, 0.0, -2.0), (5.0, 0.0, -2.0), limits)
    short = Leg((5.0, 0.0, -2.0), (5.0 + 1.4 * math.cos(turn), 1.4 * math.sin(turn), -2.0), limits)
    start_s = corner_start_time(leg, short, 2.0)
    assert start_s is not None  # it still blends
    assert leg.duration - start_s <= short.duration / 2.0 + 1e-6
