"""habc_mission.swap_policy: one contract over every autopilot's late-swap policy, and what each
autopilot's is."""
from __future__ import annotations

import pytest

from habc_mission.mission.items import AUTOPILOTS
from habc_mission.swap_policy import MAX_LATE_REPLANS, MAX_MADE_FOR_S, POLICIES, SwapPolicy, policy_for


@pytest.mark.parametrize("autopilot", AUTOPILOTS)
def test_every_policy_keeps_the_contract(autopilot):
    policy: SwapPolicy = policy_for(autopilot)
    assert policy.autopilot == autopilot
    # late replans in a row are bounded, and once refused stay refused (the vehicle then brakes)
    allowed = [policy.replans_late(n) for n in range(10)]
    assert not allowed[-1] and allowed == sorted(allowed, reverse=True)
    # the making a mission is made for never falls below what it was, nor beyond the longer of it and
    # the making seen, nor grows past the cap
    for made_for_s, took_s in ((0.05, 0.4), (0.4, 0.05), (1.0, 1.0), (0.2, 500.0)):
        new_s = policy.made_for_s(made_for_s, took_s)
        assert made_for_s <= new_s <= max(made_for_s, took_s) and new_s <= max(made_for_s, MAX_MADE_FOR_S)
    assert isinstance(policy.waits_while_stoppable(), bool)
    # a stop from rest is none; a faster vehicle goes on no less far
    stops = [policy.stop_m(v, 2.5) for v in (0.0, 0.5, 1.0, 2.0, 5.0)]
    assert stops[0] == 0.0 and stops == sorted(stops)


def test_each_autopilot_missions_are_made_for_has_a_policy():
    assert set(POLICIES) == set(AUTOPILOTS)
    with pytest.raises(ValueError, match="no swap policy for autopilot 'inav'"):
        policy_for("inav")


def test_both_replan_a_late_swap_and_learn_the_making_each_with_its_own_stop():
    ardupilot, px4 = policy_for("ardupilot"), policy_for("px4")
    assert [ardupilot.replans_late(n) for n in range(MAX_LATE_REPLANS + 1)] == [True] * MAX_LATE_REPLANS + [False]
    assert ardupilot.waits_while_stoppable()
    assert ardupilot.made_for_s(0.05, 0.4) == 0.4 and ardupilot.made_for_s(0.4, 0.05) == 0.4
    assert [px4.replans_late(n) for n in range(MAX_LATE_REPLANS + 1)] == [True] * MAX_LATE_REPLANS + [False]
    assert px4.waits_while_stoppable() and px4.made_for_s(0.05, 0.4) == 0.4
    # PX4's Hold stops at its braking distance after the mode switch: further than a constant 2.5 m/s^2
    assert ardupilot.stop_m(1.0, 2.5) == pytest.approx(0.2) and px4.stop_m(1.0, 2.5) == pytest.approx(0.2 + 1 / 6 + 0.6)
