"""The client's model of what each autopilot returns on download (habc_mission/link/readback.py),
on cases read from ArduPilot's and PX4's sources, and against the emulator's own, separately
written, model of their storage (sitl/storage.py): where the emulator accepts an item, the two must
predict the same download."""
from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from habc_mission.link.items import FENCE, RALLY, MissionItem
from habc_mission.link.readback import expected_readback, plain_frame
from habc_mission.link.mission_protocol import compare_items
from pymavlink.dialects.v20 import ardupilotmega as mav
from sitl import storage
from sitl.mission_store import MissionItem as StoredItem

REL = mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
NAN = float("nan")


def test_ardupilot_returns_do_commands_in_frame_0_and_land_with_yaw_direction():
    speed = MissionItem(1, mav.MAV_FRAME_MISSION, mav.MAV_CMD_DO_CHANGE_SPEED, param1=1, param2=1.0, param3=-1)
    land = MissionItem(9, REL, mav.MAV_CMD_NAV_LAND, x=10, y=20)
    assert expected_readback(speed, "ardupilot").frame == mav.MAV_FRAME_GLOBAL
    back = expected_readback(land, "ardupilot")
    assert (back.frame, back.param4) == (mav.MAV_FRAME_GLOBAL_RELATIVE_ALT, 1.0)  # "param4 0.0 != 1.0" on 4.5.7
    assert expected_readback(MissionItem(9, REL, mav.MAV_CMD_NAV_LAND, param4=-5.0), "ardupilot").param4 == -1.0


def test_ardupilot_keeps_a_whole_second_hold_and_centimetres():
    wp = MissionItem(3, REL, mav.MAV_CMD_NAV_WAYPOINT, param1=2.7, param2=0.2, param4=NAN, x=1, y=2, z=2.345)
    back = expected_readback(wp, "ardupilot")
    assert (back.param1, back.param2, back.param4, back.z) == (2.0, 0.0, 0.0, 2.34)


def test_px4_keeps_the_params_a_nav_command_uses_and_wraps_yaw():
    wp = MissionItem(0, REL, mav.MAV_CMD_NAV_WAYPOINT, param1=1.0, param2=0.2, param3=5.0, param4=-90.0)
    back = expected_readback(wp, "px4")
    assert (back.param1, back.param2, back.param3) == (1.0, pytest.approx(0.2), 0.0)
    assert back.param4 == pytest.approx(270.0)
    takeoff = MissionItem(0, REL, mav.MAV_CMD_NAV_TAKEOFF, param1=15.0)
    assert expected_readback(takeoff, "px4").param1 == 0.0
    do = MissionItem(1, mav.MAV_FRAME_MISSION, mav.MAV_CMD_DO_CHANGE_SPEED, param1=1, param2=3, param3=-1)
    assert expected_readback(do, "px4") == do  # MAV_FRAME_MISSION items keep all their values


def test_fence_items_lose_autocontinue_and_unknown_autopilots_are_predicted_unchanged():
    vertex = MissionItem(0, mav.MAV_FRAME_GLOBAL, mav.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION, param1=4,
                         mission_type=FENCE)
    for autopilot in ("ardupilot", "px4"):  # recorded on both: "item 0: autocontinue 1 != 0"
        assert expected_readback(vertex, autopilot) == MissionItem(**{**vertex.__dict__, "autocontinue": 0})
    rally = MissionItem(0, REL, mav.MAV_CMD_NAV_RALLY_POINT, param1=3.0, x=10, y=20, z=30.7, mission_type=RALLY)
    assert (expected_readback(rally, "ardupilot").z, expected_readback(rally, "ardupilot").param1) == (30.0, 0.0)
    wp = MissionItem(3, REL, mav.MAV_CMD_NAV_WAYPOINT, param2=0.2)
    assert expected_readback(wp, None) == wp


def test_compare_finds_what_the_autopilot_would_not_return():
    sent = [MissionItem(0, REL, mav.MAV_CMD_NAV_WAYPOINT, param1=3.0, x=10, y=20, z=2.0)]
    good = [expected_readback(sent[0], "ardupilot")]
    assert compare_items(sent, good, autopilot="ardupilot") == []
    dropped_hold = [MissionItem(0, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT, mav.MAV_CMD_NAV_WAYPOINT, x=10, y=20, z=2.0)]
    assert compare_items(sent, dropped_hold, autopilot="ardupilot") == ["item 0: param1 3.0 != 0.0"]
    assert plain_frame(REL) == mav.MAV_FRAME_GLOBAL_RELATIVE_ALT


COMMANDS = [mav.MAV_CMD_NAV_WAYPOINT, mav.MAV_CMD_NAV_TAKEOFF, mav.MAV_CMD_NAV_LAND, mav.MAV_CMD_NAV_LOITER_UNLIM,
            mav.MAV_CMD_NAV_LOITER_TIME, mav.MAV_CMD_NAV_RETURN_TO_LAUNCH, mav.MAV_CMD_DO_CHANGE_SPEED,
            mav.MAV_CMD_DO_JUMP, mav.MAV_CMD_CONDITION_DELAY, mav.MAV_CMD_DO_SET_CAM_TRIGG_DIST,
            mav.MAV_CMD_NAV_LOITER_TURNS, mav.MAV_CMD_IMAGE_START_CAPTURE]
FRAMES = [mav.MAV_FRAME_GLOBAL_INT, REL, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT, mav.MAV_FRAME_MISSION]
PARAMS = st.one_of(st.sampled_from([0.0, 1.0, -1.0, 0.5, 2.7, 359.0, -90.0, 65535.0, 70000.0, NAN]),
                   st.floats(-1000, 1000, width=32))


@settings(max_examples=400, deadline=None)
@given(command=st.sampled_from(COMMANDS), frame=st.sampled_from(FRAMES),
       params=st.tuples(PARAMS, PARAMS, PARAMS, PARAMS), z=st.floats(-100, 500, width=32),
       autopilot=st.sampled_from(["ardupilot", "px4"]))
def test_client_and_emulator_models_agree_on_every_accepted_item(command, frame, params, z, autopilot):
    fields = dict(seq=1, frame=frame, command=command, param1=params[0], param2=params[1], param3=params[2],
                  param4=params[3], x=-353632610, y=1491652300, z=z)
    result, _, kept = storage.store(autopilot, StoredItem(**fields))
    if result != mav.MAV_MISSION_ACCEPTED:
        return
    predicted = expected_readback(MissionItem(**fields), autopilot)
    for name in ("frame", "command", "x", "y"):
        assert getattr(predicted, name) == getattr(kept, name), name
    for name in ("param1", "param2", "param3", "param4", "z"):
        a, b = getattr(predicted, name), getattr(kept, name)
        assert (math.isnan(a) and math.isnan(b)) or a == pytest.approx(b, abs=1e-6), name
