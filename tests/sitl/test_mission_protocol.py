"""Vehicle-side mission protocol state machine, in-process with fake links and a fake clock."""
from __future__ import annotations

import dataclasses
import math

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sitl import storage
from sitl.mission_protocol import ARDUPILOT, PX4, MissionProtocol, item_from_message
from sitl.mission_store import FENCE, MISSION, RALLY, MissionItem, MissionStore, StoreError

C = mavlink2
HOME = (-35.363261, 149.165230, 584.0)
GCS = (255, 190)


class Clock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


class FakeLink:
    """Records what the vehicle sends; messages are packed and decoded like on a wire."""

    def __init__(self) -> None:
        self.sent: list = []
        self._mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)

    def send(self, msg) -> None:
        self.sent.append(wire(msg, 1, 1))

    def types(self) -> list[str]:
        return [m.get_type() for m in self.sent]

    def take(self) -> list:
        out, self.sent = self.sent, []
        return out


def wire(msg, sysid: int = GCS[0], compid: int = GCS[1]):
    """Pack as (sysid, compid) would and decode: the message the other side really gets."""
    mav = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    return mav.decode(bytearray(msg.pack(mav)))


def waypoint(seq: int, *, lat=-35.36, lon=149.16, alt=20.0, frame=C.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
             command=C.MAV_CMD_NAV_WAYPOINT, mission_type=MISSION, current=0, **params) -> MissionItem:
    return MissionItem(seq=seq, frame=frame, command=command, current=current,
                       x=round(lat * 1e7), y=round(lon * 1e7), z=alt, mission_type=mission_type, **params)


def item_int(item: MissionItem, target=(1, 1)):
    return mavlink2.MAVLink_mission_item_int_message(
        *target, item.seq, item.frame, item.command, item.current, item.autocontinue, item.param1,
        item.param2, item.param3, item.param4, item.x, item.y, item.z, item.mission_type)


def item_legacy(item: MissionItem, target=(1, 1)):
    return mavlink2.MAVLink_mission_item_message(
        *target, item.seq, item.frame, item.command, item.current, item.autocontinue, item.param1,
        item.param2, item.param3, item.param4, item.x / 1e7, item.y / 1e7, item.z, item.mission_type)


def count(n: int, mission_type=MISSION, target=(1, 1)):
    return mavlink2.MAVLink_mission_count_message(*target, n, mission_type)


class Vehicle:
    """A MissionProtocol with its store, clock and broadcast recorder."""

    def __init__(self, behaviour=PX4, **kwargs) -> None:
        self.clock = Clock()
        self.store = MissionStore(behaviour.capacity)
        self.broadcast = FakeLink()
        self.home = HOME
        kwargs.setdefault("wall_now", self.clock)
        self.proto = MissionProtocol(self.store, behaviour, now=self.clock, home=lambda: self.home,
                                     send_all=self.broadcast.send, **kwargs)

    def rx(self, msg, link, src=GCS) -> bool:
        return self.proto.handle(wire(msg, *src), link)

    def upload(self, items, link, *, mission_type=MISSION, legacy=False, src=GCS):
        """Answer every request like a well-behaved GCS; returns the final MISSION_ACK."""
        self.rx(count(len(items), mission_type), link, src)
        for _ in range(len(items) + 1):
            reply = link.take()
            assert len(reply) == 1, [m.get_type() for m in reply]
            reply = reply[0]
            if reply.get_type() == "MISSION_ACK":
                return reply
            assert reply.get_type() in ("MISSION_REQUEST", "MISSION_REQUEST_INT")
            item = items[reply.seq]
            self.rx(item_legacy(item) if legacy else item_int(item), link, src)
        raise AssertionError("no MISSION_ACK")

    def download(self, link, mission_type=MISSION, *, legacy=False, src=GCS):
        self.rx(mavlink2.MAVLink_mission_request_list_message(1, 1, mission_type), link, src)
        (reply,) = link.take()
        assert reply.get_type() == "MISSION_COUNT"
        items = []
        for seq in range(reply.count):
            request = (mavlink2.MAVLink_mission_request_message if legacy
                       else mavlink2.MAVLink_mission_request_int_message)
            self.rx(request(1, 1, seq, mission_type), link, src)
            (item,) = link.take()
            items.append(item)
        self.rx(mavlink2.MAVLink_mission_ack_message(1, 1, C.MAV_MISSION_ACCEPTED, mission_type), link, src)
        return items


def square_fence(first_seq=0, lat=-35.36, lon=149.16, d=0.001, command=C.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION):
    corners = [(lat - d, lon - d), (lat - d, lon + d), (lat + d, lon + d), (lat + d, lon - d)]
    return [waypoint(first_seq + i, lat=a, lon=o, alt=0.0, frame=C.MAV_FRAME_GLOBAL_INT, command=command,
                     mission_type=FENCE, param1=4.0) for i, (a, o) in enumerate(corners)]


# ---------------------------------------------------------------- upload, both personalities

@pytest.mark.parametrize("behaviour", [ARDUPILOT, PX4], ids=["ardupilot", "px4"])
@pytest.mark.parametrize("n", [1, 5, 50])
def test_upload_then_download_round_trips(behaviour, n):
    v, link = Vehicle(behaviour), FakeLink()
    items = [waypoint(i, lat=-35.36 + i * 1e-5) for i in range(n)]
    ack = v.upload(items, link)
    assert ack.type == C.MAV_MISSION_ACCEPTED and ack.mission_type == MISSION
    assert (ack.target_system, ack.target_component) == GCS
    stored = v.store.items(MISSION)
    assert len(stored) == n
    back = v.download(link)
    assert len(back) == n
    for seq, (sent, got) in enumerate(zip(items, back)):
        assert got.get_type() == "MISSION_ITEM_INT" and got.seq == seq
        if behaviour.home_at_seq0 and seq == 0:
            assert (got.x, got.y, got.z) == (round(HOME[0] * 1e7), round(HOME[1] * 1e7), pytest.approx(HOME[2]))
            assert got.frame == C.MAV_FRAME_GLOBAL
            continue
        assert (got.x, got.y, got.command) == (sent.x, sent.y, sent.command)
        assert got.z == pytest.approx(sent.z)
        expected_frame = C.MAV_FRAME_GLOBAL_RELATIVE_ALT if behaviour is ARDUPILOT else sent.frame
        assert got.frame == expected_frame  # ArduPilot: 6 comes back as 3; PX4 keeps 6
    assert v.proto.state == "idle"


def test_ardupilot_requests_with_legacy_mission_request():
    v, link = Vehicle(ARDUPILOT), FakeLink()
    v.rx(count(3), link)
    kinds = []
    for seq in range(3):
        (request,) = link.take()
        kinds.append(request.get_type())
        v.rx(item_int(waypoint(seq)), link)
    assert kinds == ["MISSION_REQUEST"] * 3
    assert link.take()[0].type == C.MAV_MISSION_ACCEPTED


def test_px4_asks_item_0_legacy_then_int():
    v, link = Vehicle(PX4), FakeLink()
    v.rx(count(3), link)
    kinds = []
    for seq in range(3):
        (request,) = link.take()
        kinds.append(request.get_type())
        v.rx(item_int(waypoint(seq)), link)
    assert kinds == ["MISSION_REQUEST", "MISSION_REQUEST_INT", "MISSION_REQUEST_INT"]


def test_px4_stays_legacy_for_a_legacy_client():
    v, link = Vehicle(PX4), FakeLink()
    v.rx(count(2), link)
    (first,) = link.take()
    v.rx(item_legacy(waypoint(0)), link)
    (second,) = link.take()
    assert (first.get_type(), second.get_type()) == ("MISSION_REQUEST", "MISSION_REQUEST")


def test_ardupilot_replaces_uploaded_item_0_with_home():
    v, link = Vehicle(ARDUPILOT), FakeLink()
    items = [waypoint(0, lat=10.0, lon=20.0), waypoint(1), waypoint(2)]
    assert v.upload(items, link).type == C.MAV_MISSION_ACCEPTED
    stored = v.store.items(MISSION)
    assert (stored[0].lat_deg, stored[0].lon_deg) == pytest.approx(HOME[:2])
    assert stored[1:] == tuple(storage.store("ardupilot", item)[2] for item in items[1:])
    assert v.store.current_seq == 0  # no nav index before a mission starts (ardupilot-current-after-upload.tlog)
    v.home = (1.0, 2.0, 3.0)  # home moves (e.g. at arming): downloads report it as it is now
    assert (v.download(link)[0].x, v.download(link)[0].y) == (10_000_000, 20_000_000)


def test_ardupilot_empty_mission_downloads_home_only():
    v, link = Vehicle(ARDUPILOT), FakeLink()
    (home,) = v.download(link)
    assert home.seq == 0 and home.x == round(HOME[0] * 1e7)
    mc = v.proto.mission_current_message()
    assert (mc.total, mc.mission_state) == (0, C.MISSION_STATE_NO_MISSION)


def test_px4_current_flag_selects_current_item():
    v, link = Vehicle(PX4), FakeLink()
    items = [waypoint(0), waypoint(1, current=1), waypoint(2)]
    v.upload(items, link)
    assert v.store.current_seq == 1
    assert [m.current for m in v.download(link)] == [0, 1, 0]


def test_legacy_upload_and_download_use_float_degrees():
    v, link = Vehicle(PX4), FakeLink()
    items = [waypoint(i, lat=47.3977419 + i * 1e-4, lon=8.5455938) for i in range(3)]
    assert v.upload(items, link, legacy=True).type == C.MAV_MISSION_ACCEPTED
    stored = v.store.items(MISSION)
    # float32 degrees on the wire: within ~1 m, stored as degE7
    assert [s.x for s in stored] == pytest.approx([i.x for i in items], abs=20)
    back = v.download(link, legacy=True)
    assert {m.get_type() for m in back} == {"MISSION_ITEM"}
    assert back[1].x == pytest.approx(47.3978419, abs=1e-5)


@pytest.mark.parametrize("mission_type, items", [
    (FENCE, square_fence()),
    (RALLY, [waypoint(i, command=C.MAV_CMD_NAV_RALLY_POINT, mission_type=RALLY) for i in range(3)]),
])
def test_fence_and_rally_are_stored_separately(mission_type, items):
    v, link = Vehicle(ARDUPILOT), FakeLink()
    mission = [waypoint(i) for i in range(3)]
    v.upload(mission, link)
    version = v.store.version
    assert v.upload(items, link, mission_type=mission_type).type == C.MAV_MISSION_ACCEPTED
    assert v.store.items(mission_type) == tuple(storage.store("ardupilot", item)[2] for item in items)
    assert len(v.store.items(MISSION)) == 3 and v.store.version == version
    assert [m.seq for m in v.download(link, mission_type)] == list(range(len(items)))


# ---------------------------------------------------------------- result codes

def upload_one_bad(behaviour, bad: MissionItem, *, legacy=False):
    v, link = Vehicle(behaviour), FakeLink()
    before = [waypoint(i) for i in range(3)]
    v.upload(before, link)
    stored_before = v.store.items(bad.mission_type)
    items = [waypoint(i, mission_type=bad.mission_type) for i in range(bad.seq)] + [bad]
    ack = v.upload(items, link, mission_type=bad.mission_type, legacy=legacy)
    assert v.store.items(bad.mission_type) == stored_before, "a refused upload must not change the store"
    assert v.proto.state == "idle"
    return ack, v


@pytest.mark.parametrize("bad, result", [
    (waypoint(1, command=31337), C.MAV_MISSION_UNSUPPORTED),
    (waypoint(1, frame=C.MAV_FRAME_LOCAL_NED), C.MAV_MISSION_UNSUPPORTED_FRAME),
    (waypoint(1, frame=C.MAV_FRAME_LOCAL_ENU), C.MAV_MISSION_UNSUPPORTED_FRAME),
    (waypoint(1, frame=C.MAV_FRAME_BODY_FRD), C.MAV_MISSION_UNSUPPORTED_FRAME),
    (waypoint(1, frame=99), C.MAV_MISSION_UNSUPPORTED_FRAME),
    (waypoint(1, lat=91.0), C.MAV_MISSION_INVALID_PARAM5_X),
    (waypoint(1, lon=-181.0), C.MAV_MISSION_INVALID_PARAM6_Y),
    (waypoint(1, alt=math.nan), C.MAV_MISSION_INVALID_PARAM7),
    (waypoint(1, alt=math.inf), C.MAV_MISSION_INVALID_PARAM7),
    (waypoint(1, param1=math.inf), C.MAV_MISSION_INVALID_PARAM1),
    (waypoint(1, command=C.MAV_CMD_DO_JUMP, frame=C.MAV_FRAME_MISSION, param1=math.nan), C.MAV_MISSION_INVALID_PARAM1),
    (waypoint(1, command=C.MAV_CMD_DO_JUMP, frame=C.MAV_FRAME_MISSION, param1=9.0), C.MAV_MISSION_INVALID_PARAM1),
    (waypoint(1, command=C.MAV_CMD_NAV_RALLY_POINT), C.MAV_MISSION_UNSUPPORTED),  # rally item in a mission
    (waypoint(3, command=C.MAV_CMD_NAV_WAYPOINT, mission_type=FENCE), C.MAV_MISSION_UNSUPPORTED),
    (waypoint(0, command=C.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, mission_type=FENCE, param1=-5.0),
     C.MAV_MISSION_INVALID_PARAM1),
])
@pytest.mark.parametrize("behaviour", [ARDUPILOT, PX4], ids=["ardupilot", "px4"])
def test_invalid_item_refused_with_its_result(behaviour, bad, result):
    if bad.mission_type == FENCE and bad.seq == 3:
        bad = dataclasses.replace(bad, seq=0)
    ack, v = upload_one_bad(behaviour, bad)
    assert ack.get_type() == "MISSION_ACK"
    assert ack.type == result, (ack.type, result)
    assert ack.mission_type == bad.mission_type
    assert any(b.get_type() == "STATUSTEXT" for b in v.broadcast.sent)


def test_a_waypoint_in_mav_frame_mission_is_absolute_on_ardupilot_and_refused_by_px4():
    # Recorded on ArduPilot 4.5.7 SITL (tests/data/traces/ardupilot-catalogue.tlog, probe 2): accepted,
    # the altitude taken as AMSL (AP_Mission: MAV_FRAME_MISSION -> relative_alt = 0). PX4's
    # MAV_FRAME_MISSION branch has no NAV_WAYPOINT: MAV_MISSION_UNSUPPORTED.
    items = [waypoint(0), waypoint(1, frame=C.MAV_FRAME_MISSION)]
    v, link = Vehicle(ARDUPILOT), FakeLink()
    assert v.upload(items, link).type == C.MAV_MISSION_ACCEPTED
    assert v.store.items(MISSION)[1].frame == C.MAV_FRAME_GLOBAL
    ack, _ = upload_one_bad(PX4, items[1])
    assert ack.type == C.MAV_MISSION_UNSUPPORTED


@pytest.mark.parametrize("x, y, result", [
    (math.nan, 149.0, C.MAV_MISSION_INVALID_PARAM5_X),
    (-35.0, math.inf, C.MAV_MISSION_INVALID_PARAM6_Y),
    (1e30, 149.0, C.MAV_MISSION_INVALID_PARAM5_X),
])
def test_unrepresentable_legacy_position_is_refused(x, y, result):
    v, link = Vehicle(PX4), FakeLink()
    v.rx(count(1), link)
    link.take()
    v.rx(mavlink2.MAVLink_mission_item_message(1, 1, 0, C.MAV_FRAME_GLOBAL_RELATIVE_ALT, C.MAV_CMD_NAV_WAYPOINT,
                                               0, 1, 0, 0, 0, 0, x, y, 10.0, MISSION), link)
    (ack,) = link.take()
    assert ack.type == result and v.store.items(MISSION) == ()


def test_nan_yaw_is_accepted():
    v, link = Vehicle(PX4), FakeLink()
    assert v.upload([waypoint(0, param4=math.nan)], link).type == C.MAV_MISSION_ACCEPTED
    assert math.isnan(v.store.items(MISSION)[0].param4)


@pytest.mark.parametrize("n", [725, 65535])
def test_count_beyond_capacity_is_no_space(n):
    v, link = Vehicle(ARDUPILOT), FakeLink()
    v.rx(count(n), link)
    (ack,) = link.take()
    assert ack.get_type() == "MISSION_ACK" and ack.type == C.MAV_MISSION_NO_SPACE
    assert v.proto.state == "idle"
    assert "724" in v.broadcast.sent[-1].text


def test_count_at_capacity_is_accepted():
    v, link = Vehicle(ARDUPILOT), FakeLink()
    assert v.upload([waypoint(i) for i in range(724)], link).type == C.MAV_MISSION_ACCEPTED


def test_ardupilot_boot_window_answers_no_space():
    behaviour = dataclasses.replace(ARDUPILOT, storage_ready_after_s=5.0)
    v, link = Vehicle(behaviour), FakeLink()
    v.rx(count(2), link)
    (ack,) = link.take()
    assert ack.type == C.MAV_MISSION_NO_SPACE
    assert v.broadcast.sent[-1].text == "Only 0 items are supported"
    v.clock.t += 5.0
    assert v.upload([waypoint(0), waypoint(1)], link).type == C.MAV_MISSION_ACCEPTED


def test_count_zero_clears():
    v, link = Vehicle(PX4), FakeLink()
    v.upload([waypoint(0), waypoint(1)], link)
    version = v.store.version
    v.rx(count(0), link)
    (ack,) = link.take()
    assert ack.type == C.MAV_MISSION_ACCEPTED
    assert v.store.items(MISSION) == () and v.store.version == version + 1


@pytest.mark.parametrize("message", [
    count(2, mission_type=7),
    mavlink2.MAVLink_mission_request_list_message(1, 1, 9),
    mavlink2.MAVLink_mission_clear_all_message(1, 1, 42),
    mavlink2.MAVLink_mission_clear_all_message(1, 1, C.MAV_MISSION_TYPE_ALL),
    item_int(dataclasses.replace(waypoint(0), mission_type=5)),
])
def test_ardupilot_answers_an_unknown_mission_type_unsupported(message):
    # GCS_Common.cpp:590-597, 724-731, 747-751, 929-933 (tests/data/traces/ardupilot-unknown-types.tlog)
    v, link = Vehicle(ARDUPILOT), FakeLink()
    assert v.rx(message, link)
    (ack,) = link.take()
    assert ack.get_type() == "MISSION_ACK" and ack.type == C.MAV_MISSION_UNSUPPORTED
    assert ack.mission_type == message.mission_type


def test_ardupilot_ignores_requests_of_an_unknown_mission_type_and_clears_nothing_for_type_all():
    v, link = Vehicle(ARDUPILOT), FakeLink()
    v.upload([waypoint(0), waypoint(1)], link)
    v.rx(mavlink2.MAVLink_mission_request_int_message(1, 1, 0, 5), link)
    v.rx(mavlink2.MAVLink_mission_request_message(1, 1, 0, 5), link)
    assert link.take() == []  # GCS_Common.cpp:612-615, 626-629
    v.rx(mavlink2.MAVLink_mission_clear_all_message(1, 1, C.MAV_MISSION_TYPE_ALL), link)
    assert [m.type for m in link.take()] == [C.MAV_MISSION_UNSUPPORTED] and len(v.store.items(MISSION)) == 2


def test_px4_takes_an_unknown_mission_type_for_an_empty_list_that_holds_nothing():
    # mavlink_mission.cpp:409-425, 913-919, 950-955, 1349-1357 (tests/data/traces/px4-unknown-types.tlog)
    v, link = Vehicle(PX4), FakeLink()
    v.upload([waypoint(0), waypoint(1)], link)
    v.rx(mavlink2.MAVLink_mission_request_list_message(1, 1, 9), link)
    assert [(m.get_type(), m.count, m.mission_type) for m in link.take()] == [("MISSION_COUNT", 0, 9)]
    v.rx(mavlink2.MAVLink_mission_ack_message(1, 1, C.MAV_MISSION_ACCEPTED, 9), link)
    for message, result in ((count(2, mission_type=7), C.MAV_MISSION_NO_SPACE),
                            (count(0, mission_type=7), C.MAV_MISSION_ACCEPTED),
                            (mavlink2.MAVLink_mission_clear_all_message(1, 1, 42), C.MAV_MISSION_ACCEPTED)):
        v.rx(message, link)
        assert [(m.type, m.mission_type) for m in link.take()] == [(result, message.mission_type)]
    assert len(v.store.items(MISSION)) == 2


@pytest.mark.parametrize("mission_type, seq, answers", [
    (MISSION, 2, [("MISSION_COUNT", 2), ("MISSION_ACK", C.MAV_MISSION_ERROR)]),
    (MISSION, 9, [("MISSION_COUNT", 2), ("MISSION_ACK", C.MAV_MISSION_ERROR)]),
    (FENCE, 0, [("MISSION_ACK", C.MAV_MISSION_ERROR)]),
    (FENCE, 1, [("MISSION_ACK", C.MAV_MISSION_INVALID_SEQUENCE)]),
    (RALLY, 0, [("MISSION_ACK", C.MAV_MISSION_INVALID_SEQUENCE)]),
])
def test_ardupilot_answers_a_request_past_the_end_as_recorded(mission_type, seq, answers):
    # MissionItemProtocol_Waypoints.cpp:72-83, _Fence.cpp:79-85, _Rally.cpp:155-157
    # (tests/data/traces/ardupilot-request-past-end.tlog)
    v, link = Vehicle(ARDUPILOT), FakeLink()
    v.upload([waypoint(0), waypoint(1)], link)
    v.rx(mavlink2.MAVLink_mission_request_int_message(1, 1, seq, mission_type), link)
    said = link.take()
    assert [(m.get_type(), m.count if m.get_type() == "MISSION_COUNT" else m.type) for m in said] == answers
    assert all(m.mission_type == mission_type for m in said)


def test_px4_answers_requests_only_inside_its_download_and_in_order():
    """PX4 (mavlink_mission.cpp:802-887; tests/data/traces/px4-overlapping-downloads.tlog): a request
    with no download open is ignored, one of another component gets "partner id mismatch", one out
    of order ends the download with MISSION_ACK(ERROR) to the partner."""
    v, link = Vehicle(PX4), FakeLink()
    v.upload([waypoint(0), waypoint(1)], link)
    v.rx(mavlink2.MAVLink_mission_request_int_message(1, 1, 0, MISSION), link)
    assert link.take() == [] and v.broadcast.take() == []
    v.rx(mavlink2.MAVLink_mission_request_int_message(1, 1, 0, MISSION), link, src=(255, 191))
    assert [m.text for m in v.broadcast.take()] == ["WPM: REJ. CMD: partner id mismatch"]
    v.rx(mavlink2.MAVLink_mission_request_list_message(1, 1, MISSION), link)
    assert link.take()[0].count == 2
    v.rx(mavlink2.MAVLink_mission_request_int_message(1, 1, 1, MISSION), link)
    (ack,) = link.take()
    assert ack.type == C.MAV_MISSION_ERROR and (ack.target_system, ack.target_component) == GCS
    assert [m.text for m in v.broadcast.take()] == ["WPM: REJ. CMD: Req. WP was unexpected"]
    assert v.proto.state == "idle"


@pytest.mark.parametrize("behaviour, acked_type", [(ARDUPILOT, RALLY), (PX4, MISSION)], ids=["ardupilot", "px4"])
def test_an_item_of_another_mission_type_mid_upload_is_an_error_and_the_upload_goes_on(behaviour, acked_type):
    v, link = Vehicle(behaviour), FakeLink()
    v.rx(count(2), link)
    link.take()
    v.rx(item_int(waypoint(0, mission_type=RALLY, command=C.MAV_CMD_NAV_RALLY_POINT)), link)
    (ack,) = [m for m in link.take() if m.get_type() == "MISSION_ACK"]
    assert (ack.type, ack.mission_type) == (C.MAV_MISSION_ERROR, acked_type)
    for seq in (0, 1):
        v.rx(item_int(waypoint(seq)), link)
    acks = [m for m in link.take() if m.get_type() == "MISSION_ACK"]
    assert [a.type for a in acks] == [C.MAV_MISSION_ACCEPTED] and len(v.store.items(MISSION)) == 2


def test_px4_answers_an_item_of_another_type_than_its_last_transfer_with_error_and_no_text():
    v, link = Vehicle(PX4), FakeLink()
    v.upload([waypoint(0), waypoint(1)], link)
    v.rx(item_int(waypoint(1, mission_type=FENCE, command=C.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION)), link)
    answers = link.take()
    assert [(m.type, m.mission_type) for m in answers if m.get_type() == "MISSION_ACK"] == [(C.MAV_MISSION_ERROR, MISSION)]
    assert not [m for m in answers if m.get_type() == "STATUSTEXT"]


def test_the_type_of_the_ack_to_a_stray_item_of_another_type_follows_acks_in_transfer_type():
    # one flag decides which mission_type a MISSION_ACK answering an item of another type carries,
    # mid-upload or after it (MissionBehaviour.acks_in_transfer_type)
    v, link = Vehicle(dataclasses.replace(PX4, acks_in_transfer_type=False)), FakeLink()
    v.upload([waypoint(0), waypoint(1)], link)
    v.rx(item_int(waypoint(1, mission_type=FENCE, command=C.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION)), link)
    assert [(m.type, m.mission_type) for m in link.take() if m.get_type() == "MISSION_ACK"] == [(C.MAV_MISSION_ERROR, FENCE)]


def test_fence_structure_checked_when_complete():
    v, link = Vehicle(PX4), FakeLink()
    fence = square_fence()[:3]  # says 4 vertices, only 3 sent
    ack = v.upload(fence, link, mission_type=FENCE)
    assert ack.type == C.MAV_MISSION_INVALID_PARAM1
    assert v.store.items(FENCE) == ()


# ---------------------------------------------------------------- timeouts, loss, duplicates, order

def test_lost_item_is_re_requested_after_timeout():
    v, link = Vehicle(PX4), FakeLink()
    v.rx(count(2), link)
    (request,) = link.take()
    v.proto.tick()
    assert link.take() == []  # not due yet
    v.clock.t += PX4.item_timeout_s
    v.proto.tick()
    (again,) = link.take()
    assert (again.get_type(), again.seq) == ("MISSION_REQUEST", 0)
    v.rx(item_int(waypoint(0)), link)
    v.rx(item_int(waypoint(1)), link)
    assert link.take()[-1].type == C.MAV_MISSION_ACCEPTED


@pytest.mark.parametrize("behaviour", [ARDUPILOT, PX4], ids=["ardupilot", "px4"])
def test_abandoned_upload_keeps_previous_mission(behaviour):
    v, link = Vehicle(behaviour), FakeLink()
    v.upload([waypoint(i) for i in range(4)], link)
    before, version = v.store.items(MISSION), v.store.version
    v.rx(count(3), link)
    v.rx(item_int(waypoint(0)), link)  # then the GCS goes silent
    link.take()
    requests = 0
    for _ in range(behaviour.max_retries + 5):
        v.clock.t += behaviour.item_timeout_s
        v.proto.tick()
        for msg in link.take():
            if msg.get_type() == "MISSION_ACK":
                assert msg.type == C.MAV_MISSION_OPERATION_CANCELLED
                assert v.proto.state == "idle"
                break
            assert msg.seq == 1
            requests += 1
        else:
            continue
        break
    else:
        pytest.fail("upload never abandoned")
    assert requests == behaviour.max_retries
    assert v.store.items(MISSION) == before and v.store.version == version
    # a late item from the dead transfer changes nothing
    v.rx(item_int(waypoint(1)), link)
    v.rx(item_int(waypoint(2)), link)
    assert v.store.items(MISSION) == before


def test_partial_upload_never_applied():
    v, link = Vehicle(PX4), FakeLink()
    v.upload([waypoint(0)], link)
    before = v.store.items(MISSION)
    v.rx(count(5), link)
    for seq in range(4):
        v.rx(item_int(waypoint(seq, lat=1.0)), link)
        assert v.store.items(MISSION) == before


@pytest.mark.parametrize("behaviour", [ARDUPILOT, PX4], ids=["ardupilot", "px4"])
def test_out_of_order_item_dropped_and_expected_asked_again_on_the_timer(behaviour):
    v, link = Vehicle(behaviour), FakeLink()
    v.rx(count(3), link)
    v.rx(item_int(waypoint(0)), link)
    link.take()
    v.rx(item_int(waypoint(2)), link)  # skipped 1
    # ArduPilot answers INVALID_SEQUENCE and keeps the upload open (MissionItemProtocol.cpp:248-251);
    # PX4 says nothing (mavlink_mission.cpp:1075-1079).
    said = [m.type for m in link.take()]
    assert said == ([C.MAV_MISSION_INVALID_SEQUENCE] if behaviour is ARDUPILOT else [])
    assert v.proto.state == "receiving"
    v.clock.t += behaviour.item_timeout_s
    v.proto.tick()
    (request,) = link.take()
    assert request.seq == 1
    v.rx(item_int(waypoint(1)), link)
    v.rx(item_int(waypoint(2)), link)
    assert link.take()[-1].type == C.MAV_MISSION_ACCEPTED
    assert [i.seq for i in v.store.items(MISSION)] == [0, 1, 2]


def test_duplicate_items_are_ignored():
    v, link = Vehicle(PX4), FakeLink()
    items = [waypoint(i, lat=-35.0 - i * 1e-4) for i in range(3)]
    v.rx(count(3), link)
    for item in items:
        v.rx(item_int(item), link)
        v.rx(item_int(item), link)  # every item twice
    sent = link.take()
    acks = [m for m in sent if m.get_type() == "MISSION_ACK"]
    assert len(acks) >= 1 and all(a.type == C.MAV_MISSION_ACCEPTED for a in acks)
    assert v.store.items(MISSION) == tuple(items)


def test_px4_acks_a_repeated_last_item_while_its_transfer_seq_points_past_it():
    # mavlink_mission.cpp:1082-1104, measured on PX4 SIH (tests/realsitl/test_real_mission_exchanges.py).
    v, link = Vehicle(PX4), FakeLink()
    v.upload([waypoint(0), waypoint(1)], link)
    v.clock.t += 60.0  # no time limit
    v.rx(item_int(waypoint(1)), link)
    assert [m.type for m in link.take()] == [C.MAV_MISSION_ACCEPTED]
    v.download(link)  # a whole download moves _transfer_seq back past the last item
    link.take()
    v.rx(item_int(waypoint(1)), link)
    assert [m.type for m in link.take()] == [C.MAV_MISSION_ACCEPTED]
    v.rx(mavlink2.MAVLink_mission_request_list_message(1, 1, MISSION), link)  # _transfer_seq 0
    link.take()
    v.rx(item_int(waypoint(1)), link)
    assert [m.type for m in link.take()] == [C.MAV_MISSION_ERROR]
    assert v.broadcast.sent[-1].text == "IGN MISSION_ITEM: Busy"  # the download is still open
    v.rx(mavlink2.MAVLink_mission_ack_message(1, 1, C.MAV_MISSION_ACCEPTED, MISSION), link)
    v.rx(item_int(waypoint(1)), link)
    assert [m.type for m in link.take()] == [C.MAV_MISSION_ERROR]
    assert v.broadcast.sent[-1].text == "IGN MISSION_ITEM: No transfer"


def test_ardupilot_answers_any_item_outside_an_upload_with_error():
    # GCS_Common.cpp:940-943: no upload open (receiving false) -> MAV_MISSION_ERROR, the repeat of
    # the last item included; the stored mission is the uploaded one.
    v, link = Vehicle(ARDUPILOT), FakeLink()
    items = [waypoint(0), waypoint(1, lat=-35.361)]
    assert v.upload(items, link).type == C.MAV_MISSION_ACCEPTED
    v.rx(item_int(items[1]), link)
    (ack,) = link.take()
    assert ack.type == C.MAV_MISSION_ERROR
    assert v.store.items(MISSION)[1].x == items[1].x


def test_same_partner_may_restart_with_a_new_count():
    """ArduPilot (MissionItemProtocol.cpp:64-76); PX4 does not: test_px4_second_uploader_is_answered_..."""
    v, link = Vehicle(ARDUPILOT), FakeLink()
    v.rx(count(5), link)
    v.rx(item_int(waypoint(0)), link)
    link.take()
    assert v.upload([waypoint(0), waypoint(1)], link).type == C.MAV_MISSION_ACCEPTED
    assert len(v.store.items(MISSION)) == 2


def test_gcs_cancel_returns_to_idle():
    v, link = Vehicle(PX4), FakeLink()
    v.rx(count(3), link)
    v.rx(mavlink2.MAVLink_mission_ack_message(1, 1, C.MAV_MISSION_OPERATION_CANCELLED, MISSION), link)
    assert v.proto.state == "idle"


# ---------------------------------------------------------------- several partners

def test_second_uploader_denied_first_completes():
    v, first, second = Vehicle(ARDUPILOT), FakeLink(), FakeLink()
    v.rx(count(2), first)
    first.take()
    v.rx(count(3), second, src=(254, 190))
    (deny,) = second.take()
    assert deny.type == C.MAV_MISSION_DENIED and (deny.target_system, deny.target_component) == (254, 190)
    # the same ids on another connection are another partner too
    v.rx(count(3), second)
    assert second.take()[0].type == C.MAV_MISSION_DENIED
    v.rx(item_int(waypoint(0)), second)  # items from the intruder are refused, not stored
    assert second.take()[0].type == C.MAV_MISSION_DENIED
    v.rx(mavlink2.MAVLink_mission_request_list_message(1, 1, MISSION), second)
    assert second.take()[0].type == C.MAV_MISSION_DENIED
    v.rx(item_int(waypoint(0)), first)
    v.rx(item_int(waypoint(1)), first)
    assert first.take()[-1].type == C.MAV_MISSION_ACCEPTED
    assert len(v.store.items(MISSION)) == 2


def test_px4_second_uploader_is_answered_through_the_first_and_the_first_completes():
    """PX4 (mavlink_mission.cpp:993-1008, 1064-1079; tests/data/traces/px4-overlapping-transfers.tlog):
    another MISSION_COUNT before the first item only has item 0 asked again of the partner, after it
    "REJ. CMD: Busy" and MISSION_ACK(ERROR) to the partner, whose upload goes on; the second is told
    nothing."""
    v, first, second = Vehicle(PX4), FakeLink(), FakeLink()
    v.rx(count(2), first)
    first.take()
    v.rx(count(3), second, src=(254, 190))
    assert second.take() == [] and [m.seq for m in first.take()] == [0]
    v.rx(item_int(waypoint(0)), first)
    first.take()
    v.rx(count(3), second, src=(254, 190))
    assert second.take() == [] and [m.type for m in first.take()] == [C.MAV_MISSION_ERROR]
    assert [m.text for m in v.broadcast.take()] == ["WPM: REJ. CMD: Busy"]
    v.rx(item_int(waypoint(1)), first)
    assert first.take()[-1].type == C.MAV_MISSION_ACCEPTED
    assert len(v.store.items(MISSION)) == 2


def test_ardupilot_download_serves_an_upload_that_lands_mid_download():
    # MissionItemProtocol.cpp:129-160 reads each item from storage
    # (tests/data/traces/ardupilot-upload-during-download.tlog)
    v, reader, writer = Vehicle(ARDUPILOT), FakeLink(), FakeLink()
    v.upload([waypoint(i, lat=1.0) for i in range(3)], writer)
    v.rx(mavlink2.MAVLink_mission_request_list_message(1, 1, MISSION), reader, src=(200, 1))
    assert reader.take()[0].count == 3
    v.upload([waypoint(i, lat=2.0) for i in range(4)], writer)  # the mission changes between COUNT and items
    for seq in (2, 3):  # 3: past the count the reader was given
        v.rx(mavlink2.MAVLink_mission_request_int_message(1, 1, seq, MISSION), reader, src=(200, 1))
        (item,) = reader.take()
        assert item.seq == seq and item.x == 20_000_000
    v.clock.t += ARDUPILOT.download_timeout_s + 1
    v.proto.tick()
    assert v.proto.state == "idle"


def test_px4_refuses_an_upload_during_a_download_and_the_download_goes_on():
    """PX4 (mavlink_mission.cpp:1013-1018; tests/data/traces/px4-overlapping-transfers.tlog): another's
    MISSION_COUNT during a download gets "IGN MISSION_COUNT: Busy" and MISSION_ACK(ERROR) to the
    downloader; a download left silent ends after 5 s with "Operation timeout" (:562-575)."""
    v, reader, writer = Vehicle(PX4), FakeLink(), FakeLink()
    v.upload([waypoint(i, lat=1.0) for i in range(3)], writer)
    v.rx(mavlink2.MAVLink_mission_request_list_message(1, 1, MISSION), reader, src=(200, 1))
    assert reader.take()[0].count == 3
    v.broadcast.take()
    v.rx(count(1), writer)
    assert writer.take() == [] and [(m.type, m.target_system) for m in reader.take()] == [(C.MAV_MISSION_ERROR, 200)]
    assert [m.text for m in v.broadcast.take()] == ["WPM: IGN MISSION_COUNT: Busy"]
    v.rx(mavlink2.MAVLink_mission_request_int_message(1, 1, 0, MISSION), reader, src=(200, 1))
    (item,) = reader.take()
    assert item.seq == 0 and item.x == 10_000_000
    v.clock.t += PX4.download_timeout_s + 1
    v.proto.tick()
    assert v.proto.state == "idle" and [m.text for m in v.broadcast.take()] == ["Operation timeout"]


# ---------------------------------------------------------------- clear, set current, addressing

def test_clear_all_and_clear_all_types():
    v, link = Vehicle(PX4), FakeLink()
    v.upload([waypoint(0)], link)
    v.upload(square_fence(), link, mission_type=FENCE)
    v.rx(mavlink2.MAVLink_mission_clear_all_message(1, 1, FENCE), link)
    assert link.take()[0].type == C.MAV_MISSION_ACCEPTED
    assert v.store.items(FENCE) == () and len(v.store.items(MISSION)) == 1
    v.rx(mavlink2.MAVLink_mission_clear_all_message(1, 1, C.MAV_MISSION_TYPE_ALL), link)
    assert link.take()[0].type == C.MAV_MISSION_ACCEPTED
    assert v.store.items(MISSION) == ()


def test_clear_refused_during_upload():
    """ArduPilot answers ERROR (MissionItemProtocol.cpp:35-38), PX4 only says it is busy
    (mavlink_mission.cpp:1363-1368)."""
    for behaviour in (ARDUPILOT, PX4):
        v, link, other = Vehicle(behaviour), FakeLink(), FakeLink()
        v.upload([waypoint(0), waypoint(1)], link)
        v.rx(count(2), link)
        v.broadcast.take()
        v.rx(mavlink2.MAVLink_mission_clear_all_message(1, 1, MISSION), other)
        if behaviour is ARDUPILOT:
            assert other.take()[0].type == C.MAV_MISSION_ERROR
        else:
            assert other.take() == [] and [m.text for m in v.broadcast.take()] == ["WPM: IGN CLEAR CMD: Busy"]
        assert len(v.store.items(MISSION)) == 2


@pytest.mark.parametrize("behaviour, good, bad", [(ARDUPILOT, 2, 0), (PX4, 0, 3)], ids=["ardupilot", "px4"])
def test_set_current(behaviour, good, bad):
    v, link = Vehicle(behaviour), FakeLink()
    v.upload([waypoint(i) for i in range(3)], link)
    v.broadcast.take()
    v.rx(mavlink2.MAVLink_mission_set_current_message(1, 1, good), link)
    assert v.store.current_seq == good
    if behaviour.set_current_answered:  # ArduPilot answers at once (GCS_Common.cpp:696-710)
        (current,) = v.broadcast.take()
        assert current.get_type() == "MISSION_CURRENT" and current.seq == good
        assert current.total == (2 if behaviour.home_at_seq0 else 3)
    else:  # PX4: the next periodic MISSION_CURRENT shows it (tests/sitl/test_exchange_replay.py)
        assert v.broadcast.take() == []
        current = v.proto.mission_current_message()
        assert current.seq == good and current.total == 3
    v.rx(mavlink2.MAVLink_mission_set_current_message(1, 1, bad), link)
    (text,) = v.broadcast.take()
    assert text.get_type() == "STATUSTEXT" and v.store.current_seq == good


def test_messages_for_other_systems_are_ignored():
    v, link = Vehicle(PX4), FakeLink()
    assert v.rx(count(2, target=(2, 1)), link)
    assert v.rx(count(2, target=(1, 99)), link)
    assert link.take() == [] and v.proto.state == "idle"
    assert v.rx(count(1, target=(0, 0)), link)  # broadcast
    assert link.take()[0].get_type() == "MISSION_REQUEST"


def test_non_mission_messages_are_not_consumed():
    v, link = Vehicle(PX4), FakeLink()
    heartbeat = mavlink2.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3)
    assert v.rx(heartbeat, link) is False
    assert v.proto.handle(object(), link) is False


def test_partial_list_unsupported():
    v, link = Vehicle(PX4), FakeLink()
    v.rx(mavlink2.MAVLink_mission_write_partial_list_message(1, 1, 0, 1, MISSION), link)
    assert link.take()[0].type == C.MAV_MISSION_UNSUPPORTED


def test_hostile_input_never_raises(caplog):
    """Random field values in every mission message: handle() and tick() never raise, and the
    last-resort exception handler is never needed (every bad value has a deliberate answer)."""
    import random
    rng = random.Random(7)
    v, link = Vehicle(ARDUPILOT), FakeLink()
    floats = [0.0, 1.0, -1.0, math.nan, math.inf, -math.inf, 1e30, -1e30, 149.1, -35.3]
    limits = {"uint8_t": (0, 255), "uint16_t": (0, 65535), "int16_t": (-(2 ** 15), 2 ** 15 - 1),
              "int32_t": (-(2 ** 31), 2 ** 31 - 1),
              "uint32_t": (0, 2 ** 32 - 1)}
    classes = [mavlink2.MAVLink_mission_count_message, mavlink2.MAVLink_mission_item_int_message,
               mavlink2.MAVLink_mission_item_message, mavlink2.MAVLink_mission_request_int_message,
               mavlink2.MAVLink_mission_request_message, mavlink2.MAVLink_mission_request_list_message,
               mavlink2.MAVLink_mission_ack_message, mavlink2.MAVLink_mission_clear_all_message,
               mavlink2.MAVLink_mission_set_current_message, mavlink2.MAVLink_mission_write_partial_list_message]

    def value(kind):
        if kind == "float":
            return rng.choice(floats + [rng.uniform(-200, 200)])
        low, high = limits[kind]
        return rng.choice([low, high, rng.randint(low, high), rng.randint(0, 6), rng.randint(0, 6)])

    for _ in range(3000):
        cls = rng.choice(classes)
        fields = {name: value(kind) for name, kind in zip(cls.fieldnames, cls.fieldtypes)}
        fields["target_system"], fields["target_component"] = 1, rng.choice([0, 1])
        assert v.rx(cls(**fields), link) is True
        v.clock.t += rng.random()
        v.proto.tick()
    assert not [r for r in caplog.records if r.levelname == "ERROR"], caplog.text
    assert sum(m.get_type() == "MISSION_ACK" for m in link.sent) > 100
    # the store only ever holds valid lists
    for mission_type in (MISSION, FENCE, RALLY):
        for item in v.store.items(mission_type):
            assert item.mission_type == mission_type


# ---------------------------------------------------------------- store

def test_store_replace_is_all_or_nothing():
    store = MissionStore()
    good = [waypoint(0), waypoint(1)]
    store.replace(MISSION, good)
    with pytest.raises(StoreError) as error:
        store.replace(MISSION, [waypoint(0), waypoint(2)])
    assert error.value.result == C.MAV_MISSION_INVALID_SEQUENCE
    with pytest.raises(StoreError) as error:
        store.replace(MISSION, [waypoint(0), waypoint(1, lat=95.0)])
    assert error.value.result == C.MAV_MISSION_INVALID_PARAM5_X
    with pytest.raises(StoreError) as error:
        MissionStore({MISSION: 2}).replace(MISSION, [waypoint(i) for i in range(3)])
    assert error.value.result == C.MAV_MISSION_NO_SPACE
    assert store.items(MISSION) == tuple(good) and store.version == 1


def test_store_current_and_version():
    store = MissionStore()
    store.replace(MISSION, [waypoint(i) for i in range(3)], current_seq=2)
    assert store.current_seq == 2
    store.set_current(1)
    with pytest.raises(StoreError):
        store.set_current(3)
    store.clear(MISSION)
    assert (store.version, store.current_seq, store.type_version(FENCE)) == (2, 0, 0)
    store.replace(FENCE, square_fence())
    assert (store.version, store.type_version(FENCE)) == (2, 1)


def test_item_from_legacy_non_global_frame_keeps_integers():
    msg = wire(mavlink2.MAVLink_mission_item_message(1, 1, 0, C.MAV_FRAME_MISSION, C.MAV_CMD_DO_JUMP, 0, 1,
                                                     1.0, 3.0, 0, 0, 5.0, 7.0, 0.0, MISSION))
    item, result, _ = item_from_message(msg)
    assert result == C.MAV_MISSION_ACCEPTED and (item.x, item.y) == (5, 7)


def test_px4_switches_request_kind_when_partner_says_unsupported():
    """MAVSDK answers the legacy MISSION_REQUEST with MISSION_ACK(UNSUPPORTED); PX4 then asks again
    with MISSION_REQUEST_INT."""
    v, link = Vehicle(PX4), FakeLink()
    v.rx(count(2), link)
    assert link.take()[0].get_type() == "MISSION_REQUEST"
    v.rx(mavlink2.MAVLink_mission_ack_message(1, 1, C.MAV_MISSION_UNSUPPORTED, MISSION), link)
    (again,) = link.take()
    assert (again.get_type(), again.seq) == ("MISSION_REQUEST_INT", 0)
    assert v.proto.state == "receiving"


def test_ardupilot_ignores_unsupported_from_partner():
    v, link = Vehicle(ARDUPILOT), FakeLink()
    v.rx(count(2), link)
    link.take()
    v.rx(mavlink2.MAVLink_mission_ack_message(1, 1, C.MAV_MISSION_UNSUPPORTED, MISSION), link)
    assert link.take() == [] and v.proto.state == "receiving"


@pytest.mark.parametrize("behaviour", [ARDUPILOT, PX4], ids=["ardupilot", "px4"])
@pytest.mark.parametrize("result", [C.MAV_MISSION_ACCEPTED, C.MAV_MISSION_ERROR, C.MAV_MISSION_DENIED])
def test_a_late_ack_from_the_partner_does_not_cancel_its_upload(behaviour, result):
    """A reordered ACK of the previous download (or any ack but OPERATION_CANCELLED) arriving
    mid-upload is ignored: only MAV_MISSION_OPERATION_CANCELLED cancels (spec "Canceling
    Operations"), so the upload completes. (It used to kill the upload.)"""
    v, link = Vehicle(behaviour), FakeLink()
    v.upload([waypoint(0)], link)
    v.download(link)
    items = [waypoint(i, lat=-35.36 + i * 1e-5) for i in range(3)]
    v.rx(count(len(items)), link)
    (request,) = link.take()
    v.rx(item_int(items[request.seq]), link)
    v.rx(mavlink2.MAVLink_mission_ack_message(1, 1, result, MISSION), link)  # the late one
    assert v.proto.state == "receiving"
    for _ in range(len(items)):
        (reply,) = link.take()
        if reply.get_type() == "MISSION_ACK":
            break
        v.rx(item_int(items[reply.seq]), link)
    else:
        (reply,) = link.take()
    assert reply.type == C.MAV_MISSION_ACCEPTED
    stored = v.store.items(MISSION)  # (ArduPilot puts its home at seq 0)
    assert len(stored) == len(items) and [it.x for it in stored[1:]] == [it.x for it in items[1:]]


@pytest.mark.parametrize("behaviour", [ARDUPILOT, PX4], ids=["ardupilot", "px4"])
def test_cancel_ack_from_partner_ends_upload_keeping_mission(behaviour):
    v, link = Vehicle(behaviour), FakeLink()
    v.upload([waypoint(0)], link)
    before = v.store.items(MISSION)
    v.rx(count(2), link)
    v.rx(mavlink2.MAVLink_mission_ack_message(1, 1, C.MAV_MISSION_OPERATION_CANCELLED, FENCE), link)
    assert v.proto.state == "receiving"  # a cancel of another mission type is not this upload's
    v.rx(mavlink2.MAVLink_mission_ack_message(1, 1, C.MAV_MISSION_OPERATION_CANCELLED, MISSION), link)
    assert v.proto.state == "idle" and v.store.items(MISSION) == before


# ---------------------------------------------------------------- lossy link, end to end

class LossyWire:
    """Messages delivered after a random delay; some lost, some duplicated (hence reordered)."""

    def __init__(self, rng, clock, *, loss, duplicate) -> None:
        self.rng, self.clock, self.loss, self.duplicate = rng, clock, loss, duplicate
        self.in_flight: list[tuple[float, int, object]] = []
        self._n = 0

    def send(self, msg) -> None:
        copies = 0 if self.rng.random() < self.loss else 1
        copies += int(self.rng.random() < self.duplicate)
        for _ in range(copies):
            self._n += 1
            self.in_flight.append((self.clock.t + self.rng.uniform(0.001, 0.08), self._n, msg))

    def due(self) -> list:
        now = self.clock.t
        ready = sorted(m for m in self.in_flight if m[0] <= now)
        self.in_flight = [m for m in self.in_flight if m[0] > now]
        return [m[2] for m in ready]


class SpecClient:
    """Ground-station side per the spec: resend COUNT / last item after 1.5 s without an answer,
    give up after 5 retries."""

    def __init__(self, items, clock, channel) -> None:
        self.items, self.clock, self.channel = items, clock, channel
        self.result = None
        self.retries = 0
        self.last_sent = count(len(items))
        self.sent_at = clock.t
        channel.send(wire(self.last_sent))

    def on(self, msg) -> None:
        if self.result is not None or msg.get_type() not in ("MISSION_REQUEST", "MISSION_REQUEST_INT", "MISSION_ACK"):
            return
        if msg.get_type() == "MISSION_ACK":
            if msg.type == C.MAV_MISSION_INVALID_SEQUENCE:
                return  # ArduPilot keeps the upload open and asks again (MissionItemProtocol.cpp:248-251)
            sent_last_item = self.last_sent.get_type() == "MISSION_ITEM_INT" and self.last_sent.seq == len(self.items) - 1
            if msg.type == C.MAV_MISSION_ERROR and sent_last_item:
                # The last item came twice (our repeat, or the wire's): ArduPilot answers the
                # second outside the upload (GCS_Common.cpp:940), and its ACCEPTED may have been
                # lost or come later. It may also refuse the item itself. Only a read-back tells.
                self.result = "read back"
                return
            self.result = msg.type
            return
        self.last_sent = item_int(self.items[msg.seq])
        self.sent_at, self.retries = self.clock.t, 0
        self.channel.send(wire(self.last_sent))

    def tick(self) -> None:
        if self.result is None and self.clock.t - self.sent_at > 1.5:
            self.retries += 1
            if self.retries > 5:
                self.result = "gave up"
                return
            self.sent_at = self.clock.t
            self.channel.send(wire(self.last_sent))


@pytest.mark.parametrize("behaviour", [ARDUPILOT, PX4], ids=["ardupilot", "px4"])
@pytest.mark.parametrize("loss", [0.2, 0.6])
@pytest.mark.parametrize("seed", range(8))
def test_upload_over_lossy_link_is_complete_or_absent(behaviour, loss, seed):
    import random
    rng = random.Random(seed)
    v = Vehicle(behaviour)
    old = [waypoint(i, lat=-35.0) for i in range(3)]
    v.store.replace(MISSION, old)
    up = LossyWire(rng, v.clock, loss=loss, duplicate=0.1)    # GCS -> vehicle
    down = LossyWire(rng, v.clock, loss=loss, duplicate=0.1)  # vehicle -> GCS
    items = [waypoint(i, lat=-35.1 - i * 1e-5) for i in range(30)]
    client = SpecClient(items, v.clock, up)
    for _ in range(200_000):
        v.clock.t += 0.01
        for msg in up.due():
            v.proto.handle(msg, down)
        v.proto.tick()
        for msg in down.due():
            client.on(wire(msg, 1, 1))
        client.tick()
        if client.result is not None and v.proto.state != "receiving" and not up.in_flight:
            break
    stored = v.store.items(MISSION)
    kept = tuple(storage.store(behaviour.name, item)[2] for item in items)  # what the autopilot keeps
    expected = kept if not behaviour.home_at_seq0 else (v.proto.home_item(),) + kept[1:]
    assert stored in (tuple(old), expected), "only the old or the complete new mission may be stored"
    if client.result == C.MAV_MISSION_ACCEPTED:
        assert stored == expected
    if loss < 0.5:  # the retries are enough at 20 % loss
        assert client.result == C.MAV_MISSION_ACCEPTED or (client.result == "read back" and stored == expected)
    assert v.proto.state != "receiving"


@pytest.mark.parametrize("home", [None, (math.nan, 1.0, 2.0), (1.0, 2.0)])
def test_home_not_set_downloads_zeros(home):
    v, link = Vehicle(ARDUPILOT), FakeLink()
    v.home = home
    (item,) = v.download(link)
    assert (item.x, item.y, item.z) == (0, 0, 0.0)


def test_abandon_waits_for_wall_time_too():
    """At high speedup the simulated retries run out long before a real-time partner is late."""
    wall = Clock()
    v, link = Vehicle(PX4, wall_now=wall), FakeLink()
    v.rx(count(2), link)
    for _ in range(PX4.max_retries * 3):
        v.clock.t += PX4.item_timeout_s  # simulated time races ahead, the wall clock stands still
        v.proto.tick()
    assert v.proto.state == "receiving"
    assert all(m.get_type() == "MISSION_REQUEST" for m in link.take())
    wall.t += PX4.item_timeout_s * PX4.max_retries
    v.clock.t += PX4.item_timeout_s
    v.proto.tick()
    assert link.take()[-1].type == C.MAV_MISSION_OPERATION_CANCELLED


def test_ardupilot_partial_write_replaces_a_range():
    v, link = Vehicle(ARDUPILOT), FakeLink()
    v.upload([waypoint(i, lat=-35.0) for i in range(5)], link)
    v.rx(mavlink2.MAVLink_mission_write_partial_list_message(1, 1, 2, 3, MISSION), link)
    requested = []
    for seq in (2, 3):
        (request,) = link.take()
        requested.append(request.seq)
        v.rx(item_int(waypoint(seq, lat=-36.0)), link)
    (ack,) = link.take()
    assert (requested, ack.type) == ([2, 3], C.MAV_MISSION_ACCEPTED)
    assert [round(i.lat_deg) for i in v.store.items(MISSION)[1:]] == [-35, -36, -36, -35]


@pytest.mark.parametrize("start, end", [(3, 2), (0, 9), (7, 7), (-1, 2)])
def test_ardupilot_partial_write_out_of_range_is_error(start, end):
    v, link = Vehicle(ARDUPILOT), FakeLink()
    v.upload([waypoint(i) for i in range(5)], link)
    before = v.store.items(MISSION)
    v.rx(mavlink2.MAVLink_mission_write_partial_list_message(1, 1, start, end, MISSION), link)
    (ack,) = link.take()
    assert ack.type == C.MAV_MISSION_ERROR and v.store.items(MISSION) == before


def test_invalid_item_refused_as_soon_as_it_arrives():
    """The error ends the transfer at the bad item: the vehicle asks for nothing after it."""
    v, link = Vehicle(PX4), FakeLink()
    v.rx(count(10), link)
    link.take()
    v.rx(item_int(waypoint(0)), link)
    link.take()
    v.rx(item_int(waypoint(1, frame=C.MAV_FRAME_LOCAL_NED)), link)
    (ack,) = link.take()
    assert ack.get_type() == "MISSION_ACK" and ack.type == C.MAV_MISSION_UNSUPPORTED_FRAME
    assert v.proto.state == "idle"


def test_failing_link_never_raises_out():
    class BrokenLink:
        def send(self, msg):
            raise OSError("connection reset")

    v = Vehicle(PX4)
    assert v.rx(count(3), BrokenLink()) is True
    v.clock.t += 10.0
    v.proto.tick()
    assert v.proto.state == "idle"
