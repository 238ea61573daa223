"""Client protocol edge cases against a scripted peer (tests/link/fake_vehicle.py)."""
from __future__ import annotations

import socket

import pytest

from habc_mission.errors import CommandRejected, InputError, LinkTimeout, MissionRejected
from habc_mission.link import commands, connection, mission_protocol
from habc_mission.link.items import FENCE, MissionItem

from .fake_vehicle import FakeVehicle, Script, mav

pytestmark = pytest.mark.timeout(60)


def _items(n: int) -> list[MissionItem]:
    items = [MissionItem(seq=0, frame=0, command=mav.MAV_CMD_NAV_WAYPOINT, x=-353632610, y=1491652300)]
    for i in range(1, n):
        items.append(MissionItem(seq=i, frame=mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                                 command=mav.MAV_CMD_NAV_WAYPOINT, param2=0.2,
                                 x=-353632610 + 10 * i, y=1491652300 - 7 * i, z=2.0))
    return items


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.parametrize("text", ["udp:127.0.0.1", "tcp:host:99999", "udpin://0.0.0.0:14550",
                                  "bogus", "tcp::5760", ""])
def test_bad_connection_strings_are_input_errors(text):
    with pytest.raises(InputError) as info:
        connection.parse_connection(text)
    assert "\n" not in str(info.value)


@pytest.mark.parametrize("text,kind", [("udpin:0.0.0.0:14550", "udpin"), ("tcp:127.0.0.1:5760", "tcp"),
                                       ("udpout:10.0.0.2:14550", "udpout"), ("/dev/ttyACM0,57600", "serial"),
                                       ("COM3", "serial"), ("udp:127.0.0.1:14550", "udp")])
def test_good_connection_strings(text, kind):
    assert connection.parse_connection(text).kind == kind


def test_no_heartbeat_is_a_timeout_naming_the_link():
    url = f"udpin:127.0.0.1:{_free_udp_port()}"
    with pytest.raises(LinkTimeout, match=rf"no heartbeat from {url} within 0.5 s"):
        connection.connect(url, timeout_s=0.5)


def test_signing_key_is_sha256_of_the_passphrase(tmp_path):
    path = tmp_path / "key"
    path.write_text("secret phrase\n")
    import hashlib
    assert connection.signing_key_from_file(path) == hashlib.sha256(b"secret phrase").digest()
    (tmp_path / "empty").write_text("")
    with pytest.raises(InputError):
        connection.signing_key_from_file(tmp_path / "empty")


@pytest.mark.parametrize("autopilot,name", [("ardupilot", "AUTO"), ("ardupilot", "GUIDED"),
                                            ("px4", "AUTO.MISSION"), ("px4", "AUTO.RTL"), ("px4", "POSCTL")])
def test_mode_encoding_round_trips(autopilot, name):
    _, main, sub = connection.encode_mode(autopilot, name)
    custom = main << 16 | sub << 24 if autopilot == "px4" else main
    assert connection.decode_mode(autopilot, custom) == name


def test_upload_survives_dropped_count_and_duplicate_reordered_requests():
    script = Script(drop_counts=1, duplicate_requests=True)
    with FakeVehicle(script) as vehicle, connection.connect(vehicle.url, timeout_s=5) as client:
        assert client.autopilot == "ardupilot"
        text = mission_protocol.upload_verified(client, _items(12), timeout_s=0.3)
        assert text == "uploaded 12 items, verified"
        assert vehicle.received_counts == 2
        assert [m.seq for m in vehicle.missions[0]] == list(range(12))


def test_a_burst_of_stale_acks_does_not_use_up_the_download_tries():
    """PX4 re-acks each repeat of an upload's last item: under load a dozen MISSION_ACK(ACCEPTED)
    may arrive before the count. Each used to cost a try (6 in all, spent in milliseconds)."""
    script = Script(acks_before_count=2 * (mission_protocol.RETRIES + 1))
    with FakeVehicle(script) as vehicle, connection.connect(vehicle.url, timeout_s=5) as client:
        assert mission_protocol.upload_verified(client, _items(5), timeout_s=0.5) == "uploaded 5 items, verified"
        assert vehicle.request_lists == 1


def test_px4_style_int_requests_and_empty_first_download():
    script = Script(autopilot=mav.MAV_AUTOPILOT_PX4, legacy_requests=False, ardupilot_download=False,
                    empty_downloads=1)
    with FakeVehicle(script) as vehicle, connection.connect(vehicle.url, timeout_s=5) as client:
        assert client.autopilot == "px4"
        assert mission_protocol.upload_verified(client, _items(5)) == "uploaded 5 items, verified"


def test_lost_final_ack_is_settled_by_reading_the_mission_back():
    with FakeVehicle(Script(drop_final_acks=1)) as vehicle, connection.connect(vehicle.url, timeout_s=5) as client:
        mission_protocol.upload(client, _items(5), timeout_s=0.2, retries=2)
        assert len(vehicle.missions[0]) == 5


def test_doubled_items_answered_invalid_sequence_as_ardupilot_does_still_upload():
    # ArduPilot keeps the upload open after INVALID_SEQUENCE and asks for the item it wants.
    script = Script(duplicate_requests=True, answer_doubled_item=mav.MAV_MISSION_INVALID_SEQUENCE)
    with FakeVehicle(script) as vehicle, connection.connect(vehicle.url, timeout_s=5) as client:
        assert mission_protocol.upload_verified(client, _items(12), timeout_s=0.3) == "uploaded 12 items, verified"
        assert [m.seq for m in vehicle.missions[0]] == list(range(12))


def test_lost_final_ack_then_error_for_the_repeated_last_item_is_settled_by_reading_back():
    # Real ArduPilot: the repeat of the last item after its ACCEPTED was lost gets MAV_MISSION_ERROR.
    script = Script(drop_final_acks=1, answer_item_outside_upload=mav.MAV_MISSION_ERROR)
    with FakeVehicle(script) as vehicle, connection.connect(vehicle.url, timeout_s=5) as client:
        mission_protocol.upload(client, _items(5), timeout_s=0.2, retries=2)
        assert len(vehicle.missions[0]) == 5 and vehicle.request_lists == 1


def test_a_last_item_refused_with_error_is_a_refusal_once_the_read_back_differs():
    script = Script(reject_item=4, reject_result=mav.MAV_MISSION_ERROR)
    with FakeVehicle(script) as vehicle, connection.connect(vehicle.url, timeout_s=5) as client:
        with pytest.raises(MissionRejected, match="vehicle rejected mission item 4: MAV_MISSION_ERROR"):
            mission_protocol.upload(client, _items(5), timeout_s=0.2, retries=2)
        assert vehicle.missions[0] == [] and vehicle.request_lists == 1


def test_a_last_item_refused_with_error_and_no_read_back_says_both():
    script = Script(reject_item=4, reject_result=mav.MAV_MISSION_ERROR, silent_downloads=True)
    with FakeVehicle(script) as vehicle, connection.connect(vehicle.url, timeout_s=5) as client:
        with pytest.raises(MissionRejected, match="item 4: MAV_MISSION_ERROR.*reading the mission back to check "
                                                  "failed: no mission count") as refused:
            mission_protocol.upload(client, _items(5), timeout_s=0.2, retries=1)
        assert refused.value.result_name == "MAV_MISSION_ERROR" and vehicle.request_lists >= 1


def test_an_upload_refused_as_busy_with_anothers_transfer_is_tried_again_after_its_timeout(monkeypatch):
    # PX4 answers MISSION_COUNT with ERROR to another component's open transfer; the client waits for
    # that transfer's timeout (BUSY_RETRY_AFTER_S, shortened here) and tries once more.
    monkeypatch.setattr(mission_protocol, "BUSY_RETRY_AFTER_S", 0.3)
    with FakeVehicle(Script(busy_counts=1)) as vehicle, connection.connect(vehicle.url, timeout_s=5) as client:
        assert mission_protocol.upload_verified(client, _items(5), timeout_s=0.3) == "uploaded 5 items, verified"
        assert vehicle.received_counts == 2 and len(vehicle.missions[0]) == 5


def test_an_upload_still_busy_after_the_wait_is_refused_saying_so(monkeypatch):
    monkeypatch.setattr(mission_protocol, "BUSY_RETRY_AFTER_S", 0.3)
    with FakeVehicle(Script(busy_counts=5)) as vehicle, connection.connect(vehicle.url, timeout_s=5) as client:
        with pytest.raises(MissionRejected, match=r"\(5 items\): MAV_MISSION_ERROR: the vehicle is busy with another "
                                                  "mission transfer") as refused:
            mission_protocol.upload(client, _items(5), timeout_s=0.3)
        assert refused.value.result_name == "MAV_MISSION_ERROR" and vehicle.received_counts == 2


def test_refused_item_names_the_result():
    with FakeVehicle(Script(reject_item=3)) as vehicle, connection.connect(vehicle.url, timeout_s=5) as client:
        with pytest.raises(MissionRejected, match="vehicle rejected mission item 3: MAV_MISSION_UNSUPPORTED_FRAME"):
            mission_protocol.upload(client, _items(6))


def test_fence_upload_and_download():
    fence = [MissionItem(seq=i, frame=mav.MAV_FRAME_GLOBAL, command=mav.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION,
                         param1=4, x=-353632610 + i * 100, y=1491652300, mission_type=FENCE) for i in range(4)]
    with FakeVehicle() as vehicle, connection.connect(vehicle.url, timeout_s=5) as client:
        assert mission_protocol.upload_verified(client, fence, mission_type=FENCE) == \
            "uploaded 4 fence items, verified"
        assert len(vehicle.missions[FENCE]) == 4


def test_verify_reports_a_difference():
    sent = _items(3)
    back = [sent[0], sent[1], MissionItem(**{**sent[2].__dict__, "x": sent[2].x + 50})]
    problems = mission_protocol.compare_items(sent, back, home_at_zero=True)
    assert problems and "item 2: position" in problems[0]
    assert mission_protocol.compare_items(sent, sent[:2], home_at_zero=True)


def test_arm_retries_temporarily_rejected_then_explains_failure():
    arm = mav.MAV_CMD_COMPONENT_ARM_DISARM
    script = Script(command_results={arm: [mav.MAV_RESULT_TEMPORARILY_REJECTED, mav.MAV_RESULT_ACCEPTED]})
    with FakeVehicle(script) as vehicle, connection.connect(vehicle.url, timeout_s=5) as client:
        commands.arm(client, wait_s=5, retry_period_s=0.05)
        assert sum(1 for c in vehicle.commands if c.command == arm) == 2
        script.command_results[arm] = [mav.MAV_RESULT_DENIED]
        with pytest.raises(CommandRejected, match=r"arm refused: MAV_RESULT_DENIED \(PreArm: Need Position"):
            commands.arm(client, wait_s=1)


def test_command_is_retransmitted_with_increasing_confirmation():
    with FakeVehicle(Script(drop_commands=2)) as vehicle, connection.connect(vehicle.url, timeout_s=5) as client:
        commands.command_long(client, mav.MAV_CMD_DO_SET_MODE, (1, 4), timeout_s=0.3)
        sent = [c for c in vehicle.commands if c.command == mav.MAV_CMD_DO_SET_MODE]
        assert [c.confirmation for c in sent] == [0, 1, 2]
        assert sent[0].param2 == 4


def test_silent_vehicle_gives_a_command_timeout():
    with FakeVehicle(Script(drop_commands=100)) as vehicle, connection.connect(vehicle.url, timeout_s=5) as client:
        with pytest.raises(LinkTimeout, match="no COMMAND_ACK for arm .* after 3 tries of 0.2 s"):
            commands.command_long(client, mav.MAV_CMD_COMPONENT_ARM_DISARM, (1,), label="arm",
                                  timeout_s=0.2, retries=2)


def test_signed_client_is_obeyed_and_unsigned_one_ignored():
    key = connection.signing_key_from_passphrase("habc test key")
    with FakeVehicle(Script(signing_key=key)) as vehicle:
        with connection.connect(vehicle.url, timeout_s=5, signing_key=key) as client:
            assert mission_protocol.upload_verified(client, _items(4)) == "uploaded 4 items, verified"
        with connection.connect(vehicle.url, timeout_s=5) as unsigned:
            with pytest.raises(LinkTimeout):
                mission_protocol.upload(unsigned, _items(4), timeout_s=0.2, retries=1)


def test_signing_client_explains_an_unsigned_vehicle():
    key = connection.signing_key_from_passphrase("habc test key")
    with FakeVehicle() as vehicle:
        with pytest.raises(LinkTimeout, match="unsigned messages ignored: is signing set up on the vehicle"):
            connection.connect(vehicle.url, timeout_s=1.0, signing_key=key)


def test_ardupilot_read_back_tolerates_what_it_does_not_store():
    sent = [MissionItem(seq=0, frame=0, command=mav.MAV_CMD_NAV_WAYPOINT),
            MissionItem(seq=1, frame=6, command=mav.MAV_CMD_NAV_WAYPOINT, param1=1.0, param2=0.2, param4=float("nan"),
                        x=10, y=20, z=2.345)]
    # ArduPilot Copter keeps only the whole-second hold of a waypoint and stores altitude in cm.
    back = [sent[0], MissionItem(seq=1, frame=3, command=mav.MAV_CMD_NAV_WAYPOINT, param1=1.0, x=10, y=20, z=2.34)]
    assert mission_protocol.compare_items(sent, back, home_at_zero=True, autopilot="ardupilot") == []
    problems = mission_protocol.compare_items(sent, back, home_at_zero=True, autopilot="px4")
    assert any("param2" in p for p in problems) and any("z " in p for p in problems)
    wrong_hold = [sent[0], MissionItem(**{**back[1].__dict__, "param1": 2.0})]
    assert mission_protocol.compare_items(sent, wrong_hold, home_at_zero=True, autopilot="ardupilot")


def test_arm_waits_longer_only_while_the_vehicle_is_not_ready():
    arm = mav.MAV_CMD_COMPONENT_ARM_DISARM
    failed = mav.MAV_RESULT_FAILED
    script = Script(command_results={arm: [failed, failed, failed, mav.MAV_RESULT_ACCEPTED]})
    with FakeVehicle(script) as vehicle, connection.connect(vehicle.url, timeout_s=5) as client:
        commands.arm(client, wait_s=0.01, not_ready_wait_s=10, retry_period_s=0.05)  # "Need Position Estimate"
        script.refusal_text = "PreArm: RC not calibrated"
        script.command_results[arm] = [failed, failed, mav.MAV_RESULT_ACCEPTED]
        with pytest.raises(CommandRejected, match="RC not calibrated"):
            commands.arm(client, wait_s=0.01, not_ready_wait_s=10, retry_period_s=0.05)
