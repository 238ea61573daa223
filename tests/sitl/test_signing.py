"""MAVLink 2 signing on the emulator: with a key it obeys only correctly signed, fresh messages.

An unsigned ground station (and one with the wrong key) cannot upload, arm, change the mode or set a
parameter; a replayed signed packet is dropped (same link and a new one); RADIO_STATUS is the one
message accepted unsigned (ArduPilot's GCS_Signing.cpp); every drop is counted."""
from __future__ import annotations

import time

import pytest
from pymavlink import mavutil

from sitl.signing import key_from_file, key_from_passphrase

pytestmark = pytest.mark.timeout(60)
M = mavutil.mavlink
KEY = key_from_passphrase("habc reliability test")
ARDUPILOT_GUIDED, ARDUPILOT_LOITER = 4, 5


@pytest.fixture
def signed_emulator(make_emulator):
    return make_emulator(autopilot="ardupilot", speedup=5.0, signing_key=KEY)


def _gcs(port, key=None):
    conn = mavutil.mavlink_connection(f"tcp:127.0.0.1:{port}", source_system=255, source_component=190,
                                      autoreconnect=False)
    if key is not None:
        # sign what we send; accept whatever comes back (a wrong key cannot check the vehicle's)
        conn.setup_signing(key, sign_outgoing=True, allow_unsigned_callback=lambda mav, msg_id: True)
    assert conn.wait_heartbeat(timeout=5) is not None  # the vehicle's heartbeats are signed
    return conn


def _answer(conn, kind, timeout_s=1.0, condition=None):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        msg = conn.recv_match(type=kind, blocking=True, timeout=0.1)
        if msg is not None and (condition is None or condition(msg)):
            return msg
    return None


def _wait_ready(emu, timeout_s=5.0):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        with emu.lock:
            if emu.vehicle.prearm_ok():
                return
        time.sleep(0.05)
    raise AssertionError("vehicle never became ready to arm")


def _arm(conn):
    conn.mav.command_long_send(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
    return _answer(conn, "COMMAND_ACK", condition=lambda m: m.command == M.MAV_CMD_COMPONENT_ARM_DISARM)


def _set_param(conn, name, value):
    conn.mav.param_set_send(1, 1, name.encode(), value, M.MAV_PARAM_TYPE_REAL32)
    return _answer(conn, "PARAM_VALUE", condition=lambda m: m.param_id == name)


@pytest.mark.parametrize("key", [None, key_from_passphrase("not the vehicle's key")], ids=["unsigned", "wrong-key"])
def test_unsigned_or_wrongly_signed_client_cannot_arm(signed_emulator, key):
    emu = signed_emulator
    _wait_ready(emu)
    intruder = _gcs(emu.tcp_port, key)
    assert _arm(intruder) is None
    assert not emu.vehicle.armed
    stats = emu.signing.stats
    assert stats.rejected > 0 and stats.rejected_ids.get(M.MAVLINK_MSG_ID_COMMAND_LONG, 0) >= 1
    if key is not None:
        assert stats.bad_signature > 0
    owner = _gcs(emu.tcp_port, KEY)
    owner.mav.command_long_send(1, 1, M.MAV_CMD_DO_SET_MODE, 0, 1, ARDUPILOT_GUIDED, 0, 0, 0, 0, 0)
    assert _answer(owner, "COMMAND_ACK").result == M.MAV_RESULT_ACCEPTED
    assert _arm(owner).result == M.MAV_RESULT_ACCEPTED  # the same command, signed, is obeyed
    assert emu.vehicle.armed


def test_unsigned_client_cannot_upload_a_mission(signed_emulator):
    emu = signed_emulator
    intruder = _gcs(emu.tcp_port)
    intruder.mav.mission_count_send(1, 1, 3, M.MAV_MISSION_TYPE_MISSION)
    assert _answer(intruder, ["MISSION_REQUEST", "MISSION_REQUEST_INT", "MISSION_ACK"]) is None
    intruder.mav.mission_clear_all_send(1, 1, M.MAV_MISSION_TYPE_MISSION)
    assert _answer(intruder, "MISSION_ACK") is None
    with emu.lock:
        assert emu.vehicle.mission._upload is None and emu.vehicle.store.version == 0
    owner = _gcs(emu.tcp_port, KEY)
    owner.mav.mission_count_send(1, 1, 3, M.MAV_MISSION_TYPE_MISSION)
    assert _answer(owner, ["MISSION_REQUEST", "MISSION_REQUEST_INT"]) is not None


def test_unsigned_client_cannot_change_the_mode(signed_emulator):
    emu = signed_emulator
    intruder = _gcs(emu.tcp_port)
    before = emu.vehicle.mode_name
    intruder.mav.command_long_send(1, 1, M.MAV_CMD_DO_SET_MODE, 0, 1, ARDUPILOT_LOITER, 0, 0, 0, 0, 0)
    intruder.mav.set_mode_send(1, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, ARDUPILOT_LOITER)
    assert _answer(intruder, "COMMAND_ACK") is None
    assert emu.vehicle.mode_name == before != "LOITER"


def test_unsigned_client_cannot_set_a_parameter(signed_emulator):
    emu = signed_emulator
    before = emu.vehicle.params["WPNAV_SPEED"]
    intruder = _gcs(emu.tcp_port)
    assert _set_param(intruder, "WPNAV_SPEED", before + 321) is None
    intruder.mav.param_request_read_send(1, 1, b"WPNAV_SPEED", -1)
    assert _answer(intruder, "PARAM_VALUE") is None  # reads are commands too: ignored
    assert emu.vehicle.params["WPNAV_SPEED"] == before


def test_unsigned_heartbeat_does_not_count_as_a_ground_station(signed_emulator):
    emu = signed_emulator
    intruder = _gcs(emu.tcp_port)
    intruder.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    intruder.mav.radio_status_send(200, 180, 100, 10, 12, 0, 0)  # allowed unsigned (3DR radios cannot sign)
    time.sleep(0.5)
    assert emu.vehicle.failsafes.last_gcs_heartbeat_s is None
    stats = emu.signing.stats
    assert stats.rejected_ids.get(M.MAVLINK_MSG_ID_HEARTBEAT, 0) >= 1
    assert stats.unsigned_accepted >= 1


def test_a_replayed_signed_packet_is_rejected_on_the_same_and_on_a_new_link(signed_emulator):
    emu = signed_emulator
    owner = _gcs(emu.tcp_port, KEY)
    first = owner.mav.param_set_encode(1, 1, b"WPNAV_SPEED", 500.0, M.MAV_PARAM_TYPE_REAL32).pack(owner.mav)
    owner.write(first)
    assert _answer(owner, "PARAM_VALUE", condition=lambda m: m.param_value == 500.0) is not None
    assert _set_param(owner, "WPNAV_SPEED", 700.0).param_value == 700.0
    bad_before = emu.signing.stats.bad_signature
    owner.write(first)  # a recorded packet played back: same signature, old timestamp
    other = _gcs(emu.tcp_port)
    other.write(first)  # ... and from another connection
    time.sleep(0.5)
    assert emu.vehicle.params["WPNAV_SPEED"] == 700.0
    assert emu.signing.stats.bad_signature >= bad_before + 2


def test_a_forged_packet_does_not_lock_out_the_owner(signed_emulator):
    """pymavlink's own check moves a stream's timestamp before checking the signature, so a forged
    packet with a far-future timestamp would make every genuine packet look old; ours does not."""
    emu = signed_emulator
    owner = _gcs(emu.tcp_port, KEY)
    forger = _gcs(emu.tcp_port, key_from_passphrase("forger"))
    forger.mav.signing.link_id = owner.mav.signing.link_id
    forger.mav.signing.timestamp = owner.mav.signing.timestamp + 10**9
    forger.mav.param_set_send(1, 1, b"WPNAV_SPEED", 999.0, M.MAV_PARAM_TYPE_REAL32)
    time.sleep(0.3)
    assert _set_param(owner, "WPNAV_SPEED", 650.0).param_value == 650.0


def test_key_file_holds_a_passphrase(tmp_path):
    path = tmp_path / "key.txt"
    path.write_text("habc reliability test\n")
    assert key_from_file(path) == KEY
    path.write_text("\n")
    with pytest.raises(ValueError, match="empty"):
        key_from_file(path)


def test_a_new_stream_more_than_a_minute_old_is_rejected(signed_emulator):
    """A packet recorded long ago on a stream (link id) the vehicle has not seen yet: correct key,
    but its timestamp is over one minute behind the vehicle's clock, so it is refused; the same
    message stamped now is obeyed."""
    from sitl.signing import signing_timestamp
    emu = signed_emulator
    owner = _gcs(emu.tcp_port, KEY)
    recorder = _gcs(emu.tcp_port, KEY)
    recorder.mav.signing.link_id = 77
    recorder.mav.signing.timestamp = signing_timestamp(time.time() - 120)
    old = recorder.mav.param_set_encode(1, 1, b"WPNAV_SPEED", 444.0, M.MAV_PARAM_TYPE_REAL32).pack(recorder.mav)
    owner.write(old)
    time.sleep(0.4)
    assert emu.vehicle.params["WPNAV_SPEED"] != 444.0
    recorder.mav.signing.link_id = 78
    recorder.mav.signing.timestamp = signing_timestamp()
    assert _set_param(recorder, "WPNAV_SPEED", 444.0).param_value == 444.0
