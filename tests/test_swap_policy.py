"""habc_mission.swap_policy: one contract over every autopilot's stop, each autopilot's own, and the
late-swap rules both follow."""
from __future__ import annotations

import pytest

from habc_mission.mission.items import AUTOPILOTS
from habc_mission.swap_policy import (MAX_LATE_REPLANS, MAX_MADE_FOR_S, POLICIES, SwapPolicy, learnt_s, policy_for,
                                      replans_late)


@pytest.mark.parametrize("autopilot", AUTOPILOTS)
def test_every_policy_keeps_the_contract(autopilot):
    policy: SwapPolicy = policy_for(autopilot)
    assert policy.autopilot == autopilot
    # a stop from rest is none; a faster vehicle goes on no less far
    stops = [policy.stop_m(v, 2.5) for v in (0.0, 0.5, 1.0, 2.0, 5.0)]
    assert stops[0] == 0.0 and stops == sorted(stops)


def test_each_autopilot_missions_are_made_for_has_a_policy():
    assert set(POLICIES) == set(AUTOPILOTS)
    with pytest.raises(ValueError, match="no swap policy for autopilot 'inav'"):
        policy_for("inav")


def test_each_stops_its_own_way():
    # PX4's Hold stops at its braking distance after the mode switch: further than a constant 2.5 m/s^2
    ardupilot, px4 = policy_for("ardupilot"), policy_for("px4")
    assert ardupilot.stop_m(1.0, 2.5) == pytest.approx(0.2) and px4.stop_m(1.0, 2.5) == pytest.approx(0.2 + 1 / 6 + 0.6)


def test_late_replans_in_a_row_are_bounded_and_what_a_swap_allows_for_is_learnt_damped():
    # once refused, late replans stay refused (the vehicle then brakes)
    assert [replans_late(n) for n in range(MAX_LATE_REPLANS + 2)] == [True] * MAX_LATE_REPLANS + [False, False]
    # the lower median of the dry run's and the last LEARN_FROM seen: one stall teaches nothing, two
    # of three do; never below the dry run's, at most the cap
    assert learnt_s(0.4, []) == 0.4 and learnt_s(0.4, [6.0]) == 0.4 and learnt_s(0.4, [6.0, 6.0]) == 6.0
    assert learnt_s(0.4, [6.0, 0.5, 6.0]) == 0.5 and learnt_s(0.4, [0.1, 0.2]) == 0.4
    assert learnt_s(0.4, [6.0] * 9 + [0.5]) == 6.0 and learnt_s(0.4, [6.0] * 9 + [0.5] * 3) == 0.5
    assert learnt_s(0.2, [500.0, 500.0]) == MAX_MADE_FOR_S and learnt_s(0.2, [500.0] * 2, 7.0) == 7.0
