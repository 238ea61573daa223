"""The uploader against the bundled emulator over a real socket (issue 12): a refused input sends
nothing and leaves the vehicle's mission as it was; a bad file then a good one at once is no
DENIED; an upload that dies half-way (an exception, Ctrl-C) cancels the transfer on the vehicle,
so the next ground station's upload succeeds at once instead of being denied for seconds."""
from __future__ import annotations

import json
import math
import time
from dataclasses import replace

import hostile
import pytest
from hypothesis import given
from hypothesis import strategies as st

from habc_mission import api, cli, validate
from habc_mission import formats as F
from habc_mission.errors import InputError, MissionRejected
from habc_mission.link import connection, mission_protocol
from habc_mission.link.connection import mavlink2
from habc_mission.link.items import FENCE, MISSION
from habc_mission.mission.items import plan_to_mission

pytestmark = pytest.mark.timeout(120)

MISSION_MESSAGES = {"MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_ITEM", "MISSION_CLEAR_ALL"}
FIELDS = ["frame", "command", "current", "autocontinue", "param1", "param2", "param3", "param4", "x", "y", "z"]


class Vehicle:
    """The emulator and the mission messages it received (what a ground station sent it)."""

    def __init__(self):
        from sitl.server import Emulator, SitlConfig
        self.emu = Emulator(SitlConfig(autopilot="ardupilot", listen="tcp:127.0.0.1:0", speedup=20.0,
                                       prearm_delay_s=1.0, seed=1)).start()
        self.received: list[str] = []
        self.items_received: dict[int, object] = {}  # the last MISSION_ITEM_INT of each seq
        handle = self.emu._on_message

        def record(msg, link):
            if msg.get_type() in MISSION_MESSAGES:
                self.received.append(msg.get_type())
            if msg.get_type() == "MISSION_ITEM_INT":
                self.items_received[msg.seq] = msg
            handle(msg, link)
        self.emu._on_message = record
        self.conn = f"tcp:127.0.0.1:{self.emu.tcp_port}"

    def mission(self):
        with self.emu.lock:
            return self.emu.vehicle.store.items(), self.emu.vehicle.store.version


@pytest.fixture(scope="module")
def vehicle():
    v = Vehicle()
    yield v
    v.emu.stop()


@pytest.fixture(scope="module")
def missions():
    scenario = api.load("paper")
    first = plan_to_mission(api.plan_case(scenario, "case1", algorithm="exact"), scenario)
    second = plan_to_mission(api.plan_case(scenario, "case2", algorithm="exact"), scenario)
    return first, second


@pytest.fixture(scope="module")
def client(vehicle, missions):
    link = connection.connect(vehicle.conn, timeout_s=5)
    mission_protocol.upload_verified(link, missions[0].items)  # the vehicle's previous mission
    yield link
    link.close()


def _cli(capsys, *argv):
    try:
        code = cli.main(list(argv))
    except SystemExit as exit_:
        code = exit_.code
    return code, *capsys.readouterr()


# ------------------------------------------------------------------ refused inputs send nothing

@hostile.SURFACE
@given(field=st.sampled_from(FIELDS), index=st.integers(0, 9), value=hostile.values)
def test_hostile_items_through_the_api_send_nothing(vehicle, client, missions, field, index, value):
    items = list(missions[0].items)
    index %= len(items)  # the mission's length depends on how many waypoints the plan flies with
    items[index] = replace(items[index], **{field: value})
    try:
        validate.mission_items(items)
    except InputError:
        pass
    else:
        return  # a legitimate mission (e.g. another yaw): the other tests upload those
    before, sent = vehicle.mission(), len(vehicle.received)
    with pytest.raises(InputError) as error:
        mission_protocol.upload(client, items)
    assert "\n" not in str(error.value) and str(error.value).startswith("mission item ")
    assert len(vehicle.received) == sent and vehicle.mission() == before


@pytest.fixture(scope="module")
def good_plan_text(missions):
    return json.dumps(F.mission_to_plan_json(missions[1]))


@hostile.SURFACE
@given(data=st.data())
def test_refused_plan_files_never_reach_the_vehicle(vehicle, client, good_plan_text, tmp_path_factory, capsys,
                                                      data):
    document = json.loads(good_plan_text)
    item = data.draw(st.integers(0, len(document["mission"]["items"]) - 1))
    param = data.draw(st.integers(0, 6))
    document["mission"]["items"][item]["params"][param] = data.draw(hostile.values)
    text = json.dumps(document)
    try:
        F.plan_text_to_mission(text, "m.plan")
    except InputError:
        pass
    else:
        return  # accepted files are uploaded by test_bad_file_then_good_file_at_once
    path = tmp_path_factory.mktemp("hostile") / "m.plan"
    path.write_text(text)
    before, sent = vehicle.mission(), len(vehicle.received)
    code, out, err = _cli(capsys, "upload", str(path), "--connect", vehicle.conn)
    assert code == 2 and out == "" and err.count("\n") == 1 and "Traceback" not in err
    assert f"{path}: mission.items[{item}].params[{param}]" in err
    assert len(vehicle.received) == sent and vehicle.mission() == before


def test_bad_file_then_good_file_at_once(vehicle, client, missions, tmp_path, capsys):
    document = F.mission_to_plan_json(missions[1])
    good = tmp_path / "good.plan"
    good.write_text(json.dumps(document))
    document["mission"]["items"][3]["params"][4] = None  # QGroundControl's NaN latitude
    bad = tmp_path / "bad.plan"
    bad.write_text(json.dumps(document))
    before = vehicle.mission()
    code, out, err = _cli(capsys, "upload", str(bad), "--connect", vehicle.conn)
    assert code == 2 and err == (f"habc-mission: error: {bad}: mission.items[3].params[4]: null latitude/x of "
                                 "NAV_WAYPOINT: a position cannot be missing\n")
    assert vehicle.mission() == before
    code, out, err = _cli(capsys, "upload", str(good), "--connect", vehicle.conn)
    assert code == 0 and err == "" and "DENIED" not in out
    assert out.splitlines()[-1] == f"uploaded {len(missions[1].items)} items, verified"
    back = mission_protocol.download(client)
    assert not mission_protocol.compare_items(missions[1].items, back, home_at_zero=True, autopilot="ardupilot")


# ------------------------------------------------------------------ an upload that dies half-way

class Interrupt:
    """The link's writes, raising ``error`` when the uploader sends mission item ``at``: at the
    transport, under both the frame-template path (send_template) and pymavlink's (send)."""

    def __init__(self, link, error: BaseException, at: int):
        self.error, self.at = error, at
        self.write = link.conn.write
        self.parser = mavlink2.MAVLink(None)
        self.acks: list[int] = []

    def __call__(self, buf):
        for msg in self.parser.parse_buffer(bytes(buf)) or ():
            if msg.get_type() == "MISSION_ITEM_INT" and msg.seq == self.at:
                self.at = -1  # only once
                raise self.error
            if msg.get_type() == "MISSION_ACK":
                self.acks.append(msg.type)
        return self.write(buf)


@pytest.mark.parametrize("error", [RuntimeError("a bug half-way"), KeyboardInterrupt()], ids=["exception", "ctrl-c"])
def test_an_upload_interrupted_half_way_cancels_so_the_next_one_succeeds_at_once(vehicle, missions, error):
    items = missions[1].items if error.__class__ is RuntimeError else missions[0].items
    first = connection.connect(vehicle.conn, timeout_s=5)
    try:
        interrupt = Interrupt(first, error, at=len(items) // 2)
        first.conn.write = interrupt
        with pytest.raises(type(error)):
            mission_protocol.upload(first, items)
        assert interrupt.acks and set(interrupt.acks) == {mavlink2.MAV_MISSION_OPERATION_CANCELLED}
    finally:
        first.close()
    # another ground station (a new connection, as the next CLI run): not denied, at once
    with connection.connect(vehicle.conn, timeout_s=5) as second:
        assert mission_protocol.upload_verified(second, items) == f"uploaded {len(items)} items, verified"


def test_denied_is_explained(vehicle, missions):
    # a transfer another station holds open (it sent COUNT and went quiet): the vehicle says DENIED
    with connection.connect(vehicle.conn, timeout_s=5) as holder, connection.connect(vehicle.conn, timeout_s=5) as other:
        with holder.listen(["MISSION_REQUEST_INT", "MISSION_REQUEST"]) as inbox:
            holder.send(holder.conn.mav.mission_count_encode(holder.target_system, holder.target_component, 5, 0))
            inbox.get(5.0, what="the vehicle's first item request")  # its transfer is open now
        with pytest.raises(mission_protocol.MissionRejected) as error:
            mission_protocol.upload(other, missions[0].items, retries=0)
        assert error.value.result_name == "MAV_MISSION_DENIED"
        assert "another upload is in progress, or the vehicle refuses uploads now" in str(error.value)
        mission_protocol._cancel_upload(holder, 0)


def test_more_items_than_a_mission_holds_are_refused_before_anything_is_sent(vehicle, client, missions):
    before, sent = vehicle.mission(), len(vehicle.received)
    items = [missions[0].items[3]] * 65_536
    with pytest.raises(InputError, match="65536 items, a MAVLink mission holds at most 65535"):
        mission_protocol.upload(client, items)
    assert len(vehicle.received) == sent and vehicle.mission() == before


def test_more_items_than_the_vehicle_said_it_takes_are_refused_unsent_the_next_time(vehicle, missions):
    # ArduPilot refuses MISSION_COUNT above its capacity with NO_SPACE after STATUSTEXT "Only N items
    # are supported": the client remembers N and refuses the next longer upload without sending it.
    with vehicle.emu.lock:
        capacity = vehicle.emu.vehicle.store.capacity(MISSION)
        fence_capacity = vehicle.emu.vehicle.store.capacity(FENCE)
    good = missions[0].items
    too_many = [good[i % len(good)] for i in range(capacity + 1)]
    with connection.connect(vehicle.conn, timeout_s=5) as link:
        assert link.mission_capacity == {}
        before, counts = vehicle.mission(), vehicle.received.count("MISSION_COUNT")
        with pytest.raises(MissionRejected) as first:
            mission_protocol.upload(link, too_many)
        assert first.value.result_name == "MAV_MISSION_NO_SPACE"
        assert str(first.value).endswith(f"({capacity + 1} items): MAV_MISSION_NO_SPACE (the vehicle has "
                                         f"no room for that many items): it takes at most {capacity}")
        # one MISSION_COUNT: a NO_SPACE that names the capacity is not retried as storage-not-ready
        assert vehicle.received.count("MISSION_COUNT") == counts + 1
        assert link.mission_capacity == {MISSION: capacity}

        for attempt in (too_many, too_many + [good[1]]):
            with pytest.raises(MissionRejected, match=f"^mission of {len(attempt)} items not sent: the "
                               f"vehicle takes at most {capacity} ") as again:
                mission_protocol.upload(link, attempt)
            assert again.value.result_name == "MAV_MISSION_NO_SPACE" and "\n" not in str(again.value)
        time.sleep(0.3)  # anything sent would have reached the vehicle by now
        assert vehicle.received.count("MISSION_COUNT") == counts + 1 and vehicle.mission() == before

        # what fits still goes, and the capacity is per mission type
        assert mission_protocol.upload_verified(link, good) == f"uploaded {len(good)} items, verified"
        assert FENCE not in link.mission_capacity and fence_capacity != capacity


def test_no_space_while_the_storage_is_not_ready_is_still_waited_out(make_emulator, missions):
    # Just after boot ArduPilot answers NO_SPACE with "Only 0 items are supported": that is no
    # capacity, the upload is retried until the storage is ready.
    emu = make_emulator(autopilot="ardupilot", speedup=1.0, storage_ready_after_s=3.0)
    with connection.connect(f"tcp:127.0.0.1:{emu.tcp_port}", timeout_s=5) as link:
        mark = link.statustext_mark()
        good = missions[0].items
        assert mission_protocol.upload_verified(link, good) == f"uploaded {len(good)} items, verified"
        assert "Only 0 items are supported" in link.statustexts_since(mark)
        assert link.mission_capacity == {}


def test_nan_yaw_survives_the_upload_as_nan(vehicle, client, missions):
    # MAVLink: NAV_WAYPOINT yaw NaN keeps the heading; it reaches the vehicle as a NaN float
    # (what the vehicle then stores is its own business: ArduPilot keeps only the hold time)
    items = list(missions[0].items)
    waypoint = missions[0].waypoint_seqs[0]
    items[waypoint] = replace(items[waypoint], param4=math.nan)
    vehicle.items_received.clear()
    mission_protocol.upload(client, items)
    assert math.isnan(vehicle.items_received[waypoint].param4)
