"""Hostile input against the emulator, in-process (sitl.fuzz.FuzzTarget): hypothesis on the frame
parser and on each protocol state machine (mission, command, parameter), plus the specific answers
a real autopilot gives to MISSION_COUNT 65535, a second uploader, a request for an item that does not
exist, and NaN command parameters. The 100,000-input run is tools/fuzz_emulator.py."""
from __future__ import annotations

import math

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sitl import fuzz
from sitl.mission_store import MISSION, MissionItem

pytestmark = pytest.mark.timeout(120)
M = mavlink2
FAST = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
AUTOPILOTS = st.sampled_from(["ardupilot", "px4"])
FLOATS = st.floats(allow_nan=True, allow_infinity=True, width=32)


def _target(autopilot="ardupilot", **kw):
    return fuzz.FuzzTarget(autopilot, seed=1, **kw)


def test_the_checker_catches_a_crash_an_invalid_and_a_partial_stored_list():
    target = _target()
    try:
        junk = MissionItem(seq=5, frame=3, command=16, x=0, y=0, z=float("nan"))
        target.vehicle.store._lists[MISSION] = (junk,)  # what a buggy protocol might store
        target.vehicle.store._type_versions[MISSION] += 1
        with pytest.raises(fuzz.InvariantBroken, match="mission type 0"):
            target.check()
        target.feed_message(M.MAVLink_mission_count_message(1, 1, 5, MISSION))
        for seq in range(5):
            target.feed_message(M.MAVLink_mission_item_int_message(
                1, 1, seq, 6, M.MAV_CMD_NAV_WAYPOINT, int(seq == 0), 1, 0, 0, 0, 0, -353632610 + seq, 1491652300,
                10.0, MISSION))
        target.check()
        assert len(target.vehicle.store.items(MISSION)) == 5 and target.stats.lists_applied == 2
        target.vehicle.store._lists[MISSION] = target.vehicle.store.items(MISSION)[:3]  # a partial list
        target.vehicle.store._type_versions[MISSION] += 1
        with pytest.raises(fuzz.InvariantBroken, match="3 items stored but no client announced"):
            target.check()
        import logging
        logging.getLogger("sitl.vehicle").error("boom")
        with pytest.raises(fuzz.InvariantBroken, match="boom"):
            target.check()
    finally:
        target.close()


@FAST
@given(autopilot=AUTOPILOTS, chunks=st.lists(st.binary(max_size=400), max_size=8))
def test_random_bytes_never_crash_the_parser(autopilot, chunks):
    target = _target(autopilot)
    try:
        for i, data in enumerate(chunks):
            target.feed_bytes(data, i % 2)
            target.tick(1)
            target.check()
    finally:
        target.close()


@FAST
@given(autopilot=AUTOPILOTS, name=st.sampled_from(fuzz.PROTOCOL_MESSAGES + ("RADIO_STATUS", "GPS_RAW_INT")),
       rng=st.randoms(use_true_random=False), corrupt=st.booleans())
def test_any_message_whole_or_corrupted_is_survived(autopilot, name, rng, corrupt):
    target = _target(autopilot, capture=True)
    try:
        for _ in range(5):
            msg = fuzz.random_message(rng, name, target_system=1, target_component=rng.choice((0, 1)))
            try:
                frame = bytes(msg.pack(target.gcs[0]))
            except Exception:  # noqa: BLE001 - a value pymavlink cannot encode is not an input
                continue
            target.feed_bytes(fuzz.corrupt(rng, frame) if corrupt else frame)
            target.tick(2)
            target.check()
    finally:
        target.close()


# -- mission protocol state machine --------------------------------------------------------------------
def _item_op(seq):
    return st.tuples(st.just("item"), st.integers(0, 1), st.just(seq), st.sampled_from([0, 3, 5, 6, 2, 99]),
                     st.sampled_from(fuzz.NAV_COMMANDS), FLOATS, st.integers(-2**31, 2**31 - 1), FLOATS)


OPS = st.one_of(
    st.tuples(st.just("count"), st.integers(0, 1), st.sampled_from([0, 1, 2, 3, 4, 65535, 725, 2001])),
    st.integers(0, 5).flatmap(_item_op),
    st.tuples(st.just("request_list"), st.integers(0, 1)),
    st.tuples(st.just("request"), st.integers(0, 1), st.sampled_from([0, 1, 3, 65535])),
    st.tuples(st.just("ack"), st.integers(0, 1), st.integers(0, 20)),
    st.tuples(st.just("clear"), st.integers(0, 1)),
    st.tuples(st.just("tick"), st.sampled_from([1, 10, 100, 500])),
    st.tuples(st.just("upload"), st.integers(0, 1), st.integers(1, 6), st.sampled_from([0, 3, 5, 6, 2]),
              st.sampled_from(fuzz.NAV_COMMANDS), FLOATS),
)
APPLIED = []


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(autopilot=AUTOPILOTS, mission_type=st.sampled_from([0, 1, 2]), ops=st.lists(OPS, max_size=25))
def test_mission_protocol_never_stores_an_invalid_or_partial_list(autopilot, mission_type, ops):
    target = _target(autopilot)
    lat7, lon7 = -353632610, 1491652300
    try:
        for op in ops:
            kind, link = op[0], op[1]
            if kind == "count":
                target.feed_message(M.MAVLink_mission_count_message(1, 1, op[2], mission_type), link)
            elif kind == "item":
                _, _, seq, frame, command, p1, dx, z = op
                msg = M.MAVLink_mission_item_int_message(1, 1, seq, frame, command, 0, 1, p1, 0, 0, 0,
                                                         max(-2**31, min(2**31 - 1, lat7 + dx % 1000)), lon7, z,
                                                         mission_type)
                target.feed_message(msg, link)
            elif kind == "request_list":
                target.feed_message(M.MAVLink_mission_request_list_message(1, 1, mission_type), link)
            elif kind == "request":
                target.feed_message(M.MAVLink_mission_request_int_message(1, 1, op[2], mission_type), link)
            elif kind == "ack":
                target.feed_message(M.MAVLink_mission_ack_message(1, 1, op[2], mission_type), link)
            elif kind == "upload":  # a whole session: COUNT then every item in order
                _, _, n, frame, command, z = op
                target.feed_message(M.MAVLink_mission_count_message(1, 1, n, mission_type), link)
                for seq in range(n):
                    target.feed_message(M.MAVLink_mission_item_int_message(
                        1, 1, seq, frame, command, int(seq == 0), 1, 0, 0, 0, 0, lat7 + seq, lon7, z,
                        mission_type), link)
            elif kind == "clear":
                target.feed_message(M.MAVLink_mission_clear_all_message(1, 1, mission_type), link)
            else:
                target.tick(op[1])
            target.check()
        APPLIED.append(target.stats.lists_applied)
    finally:
        target.close()


def test_the_mission_protocol_fuzzing_did_reach_the_store():
    """(Runs after the test above.) Some generated sessions were complete and valid and got stored,
    so the invariant was exercised on real replacements, not only on refusals."""
    assert APPLIED and sum(APPLIED) > 0


# -- command protocol ---------------------------------------------------------------------------------
@FAST
@given(autopilot=AUTOPILOTS, command=st.one_of(st.sampled_from(fuzz.COMMANDS), st.integers(0, 65535)),
       params=st.lists(FLOATS, min_size=7, max_size=7), use_int=st.booleans())
def test_every_command_gets_exactly_one_ack_whatever_its_params(autopilot, command, params, use_int):
    target = _target(autopilot, capture=True)
    try:
        if use_int:
            x, y = (int(v) if math.isfinite(v) and abs(v) < 2**31 else 0 for v in params[4:6])
            msg = M.MAVLink_command_int_message(1, 1, 6, command, 0, 0, *params[:4], x, y, params[6])
        else:
            msg = M.MAVLink_command_long_message(1, 1, command, 0, *params)
        target.feed_message(msg)
        target.check()
        acks = [a for a in target.replies(0, "COMMAND_ACK") if a.command == command]
        assert len(acks) == 1, f"command {command}: {len(acks)} acks"
        target.tick(50)  # and it keeps flying (or sitting) afterwards
        target.check()
        state = target.vehicle.state
        assert all(math.isfinite(v) for v in (state.n_m, state.e_m, state.d_m))
    finally:
        target.close()


# -- parameter protocol -------------------------------------------------------------------------------
@FAST
@given(autopilot=AUTOPILOTS, rng=st.randoms(use_true_random=False), value=FLOATS,
       ptype=st.integers(0, 11), unknown=st.booleans())
def test_parameter_writes_keep_every_parameter_finite_and_answered(autopilot, rng, value, ptype, unknown):
    target = _target(autopilot, capture=True)
    try:
        names = list(target.vehicle.params.names())
        name = "NO_SUCH_PARAM" if unknown else rng.choice(names)
        target.feed_message(M.MAVLink_param_set_message(1, 1, name.encode(), value, ptype))
        target.check()
        values = target.replies(0, "PARAM_VALUE")
        if unknown:
            assert values == []  # both autopilots stay silent for an unknown name
        else:
            assert [v.param_id for v in values] == [name]
        assert all(math.isfinite(target.vehicle.params[n]) for n in names)
        target.feed_message(M.MAVLink_param_request_read_message(1, 1, b"", rng.choice((-2, len(names), 32767))))
        target.check()
    finally:
        target.close()


# -- the right answers -----------------------------------------------------------------------------------
# (second uploader's answer, a download's request past the end): ArduPilot denies the second uploader
# (MissionItemProtocol.cpp:64-72) and answers past the end MISSION_COUNT and ERROR
# (MissionItemProtocol_Waypoints.cpp:72-83, tests/data/traces/ardupilot-request-past-end.tlog); PX4
# asks its partner for item 0 again and tells the second nothing
# (mavlink_mission.cpp:993-998), and ends a download asked out of order with ERROR (:825-846; recorded
# in tests/data/traces/px4-overlapping-downloads.tlog)
HOSTILE_ANSWERS = {"ardupilot": ([M.MAV_MISSION_DENIED], M.MAV_MISSION_ERROR),
                   "px4": ([], M.MAV_MISSION_ERROR)}


@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_specific_hostile_requests_get_the_right_error(autopilot):
    second_uploader, past_the_end = HOSTILE_ANSWERS[autopilot]
    target = _target(autopilot, capture=True)
    try:
        target.feed_message(M.MAVLink_mission_count_message(1, 1, 65535, MISSION))
        assert [a.type for a in target.replies(0, "MISSION_ACK")] == [M.MAV_MISSION_NO_SPACE]
        target.feed_message(M.MAVLink_mission_count_message(1, 1, 3, MISSION), 0)
        target.feed_message(M.MAVLink_mission_count_message(1, 1, 2, MISSION), 1)  # second uploader
        assert [a.type for a in target.replies(1, "MISSION_ACK")] == second_uploader
        target.feed_message(M.MAVLink_mission_ack_message(1, 1, M.MAV_MISSION_OPERATION_CANCELLED, MISSION), 0)
        target.feed_message(M.MAVLink_mission_request_list_message(1, 1, MISSION), 0)
        count = target.replies(0, "MISSION_COUNT")[-1].count
        target.feed_message(M.MAVLink_mission_request_int_message(1, 1, count + 5, MISSION), 0)
        assert [a.type for a in target.replies(0, "MISSION_ACK")] == [past_the_end]
        target.feed_message(M.MAVLink_command_long_message(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                                                           float("nan"), 0, 0, 0, 0, 0, 0))
        acks = target.replies(0, "COMMAND_ACK")
        assert len(acks) == 1 and acks[0].result != M.MAV_RESULT_ACCEPTED and not target.vehicle.armed
        target.check()
    finally:
        target.close()


def test_a_short_generated_run_is_clean():
    stats = fuzz.run(1500, seed=7, autopilot="ardupilot", stop_on_failure=True)
    assert stats.inputs == 1500 and stats.crashes == 0 and stats.invalid_applied == 0
    assert stats.lists_applied > 5  # uploads did complete: the generator reaches the store
