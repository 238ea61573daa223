"""Heartbeat, command, parameter and telemetry-interval protocols over a real socket, for both
personalities (pymavlink ground station, lockstep time so rates are counted exactly)."""
from __future__ import annotations

import math
import struct

import pytest

from sitl.personality import ARDUPILOT_MODES, PX4_MODES
from sitl.server import Emulator, SitlConfig
from sitl.testing import LockstepGcs, M, of_type

pytestmark = pytest.mark.timeout(60)


def start(autopilot: str, **cfg) -> tuple[Emulator, LockstepGcs]:
    fields = dict(autopilot=autopilot, listen="tcp:127.0.0.1:0", speedup=0, prearm_delay_s=1.0)
    fields.update(cfg)
    emu = Emulator(SitlConfig(**fields)).start()
    return emu, LockstepGcs(emu)


@pytest.fixture(params=["ardupilot", "px4"])
def gcs(request):
    emu, gcs = start(request.param)
    gcs.step(1.5)
    yield gcs
    gcs.close()
    emu.stop()


def test_heartbeat_identifies_each_autopilot():
    expected = {"ardupilot": (M.MAV_AUTOPILOT_ARDUPILOTMEGA, ARDUPILOT_MODES["STABILIZE"]),
                "px4": (M.MAV_AUTOPILOT_PX4, PX4_MODES["AUTO.LOITER"])}
    for autopilot, (autopilot_id, custom_mode) in expected.items():
        emu, gcs = start(autopilot)
        try:
            hb = gcs.heartbeat
            assert (hb.get_srcSystem(), hb.get_srcComponent()) == (1, 1)
            assert hb.type == M.MAV_TYPE_QUADROTOR and hb.autopilot == autopilot_id
            assert hb.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
            assert not hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
            assert hb.custom_mode == custom_mode
            beats = of_type(gcs.step(5.0), "HEARTBEAT")
            assert len(beats) == 5  # 1 Hz in simulated time
            assert beats[-1].system_status == M.MAV_STATE_STANDBY
        finally:
            gcs.close()
            emu.stop()


def test_px4_custom_mode_encoding():
    assert PX4_MODES["AUTO.MISSION"] == (4 << 16) | (4 << 24)
    assert PX4_MODES["POSCTL"] == 3 << 16


@pytest.mark.parametrize("autopilot,result,text", [
    ("ardupilot", M.MAV_RESULT_FAILED, "PreArm: AHRS: waiting for home"),
    ("px4", M.MAV_RESULT_TEMPORARILY_REJECTED, "Preflight Fail: vertical velocity unstable"),
])
def test_arm_refused_before_position_estimate(autopilot, result, text):
    emu, gcs = start(autopilot, prearm_delay_s=None)  # the personality's own delay
    try:
        gcs.step(1.0)
        assert of_type(gcs.log, "STATUSTEXT") == []
        ack = gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        assert ack.result == result
        texts = [m.text for m in of_type(gcs.drain() + gcs.log, "STATUSTEXT")]
        assert text in texts
        gcs.step(40.0)
        assert gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED
    finally:
        gcs.close()
        emu.stop()


def test_ardupilot_repeats_failing_prearm_checks():
    emu, gcs = start("ardupilot", prearm_delay_s=100.0)
    try:
        texts = [m.text for m in of_type(gcs.step(65.0), "STATUSTEXT")]
        assert texts.count("PreArm: Need Position Estimate") == 3  # at 2 s, 32 s and 62 s
    finally:
        gcs.close()
        emu.stop()


def test_ardupilot_disarms_itself_when_not_taking_off():
    emu, gcs = start("ardupilot")
    try:
        gcs.step(1.5)
        gcs.set_mode(ARDUPILOT_MODES["GUIDED"])
        assert gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED
        gcs.step(9.0)
        assert emu.vehicle.armed
        gcs.step(1.5)
        assert not emu.vehicle.armed  # DISARM_DELAY = 10 s
    finally:
        gcs.close()
        emu.stop()


def test_px4_temporarily_rejects_arming_just_after_mode_change():
    emu, gcs = start("px4", busy_after_change_s=0.5)
    try:
        gcs.step(1.5)
        gcs.set_mode(3)  # POSCTL
        ack = gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        assert ack.result == M.MAV_RESULT_TEMPORARILY_REJECTED
        gcs.step(0.6)
        assert gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED
    finally:
        gcs.close()
        emu.stop()


def test_unsupported_command_is_answered(gcs):
    ack = gcs.command(31999)
    assert ack.result == M.MAV_RESULT_UNSUPPORTED
    assert (ack.target_system, ack.target_component) == (255, 190)
    ack = gcs.command(31999, use_int=True)
    assert ack.result == M.MAV_RESULT_UNSUPPORTED


@pytest.mark.parametrize("command,params", [
    (M.MAV_CMD_DO_CHANGE_SPEED, (1, math.nan)),
    (M.MAV_CMD_DO_CHANGE_SPEED, (1, 1e9)),
    (M.MAV_CMD_COMPONENT_ARM_DISARM, (math.nan,)),
    (M.MAV_CMD_SET_MESSAGE_INTERVAL, (math.nan, 1000)),
    (M.MAV_CMD_DO_SET_MODE, (math.inf, 4)),
])
def test_nan_or_out_of_range_parameter_is_denied(gcs, command, params):
    assert gcs.command(command, *params).result == M.MAV_RESULT_DENIED
    assert gcs.command(M.MAV_CMD_GET_MESSAGE_INTERVAL, 0).result == M.MAV_RESULT_ACCEPTED  # alive


def test_set_message_interval_changes_the_rate(gcs):
    msgid = M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT
    assert gcs.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, msgid, 100_000).result == M.MAV_RESULT_ACCEPTED
    assert len(of_type(gcs.step(5.0), "GLOBAL_POSITION_INT")) == pytest.approx(50, abs=1)
    gcs.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, msgid, 500_000)
    assert len(of_type(gcs.step(5.0), "GLOBAL_POSITION_INT")) == pytest.approx(10, abs=1)
    gcs.command(M.MAV_CMD_GET_MESSAGE_INTERVAL, msgid)
    assert gcs.wait("MESSAGE_INTERVAL").interval_us == 500_000
    gcs.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, msgid, -1)
    assert of_type(gcs.step(3.0), "GLOBAL_POSITION_INT") == []


def test_default_streams_follow_the_personality(gcs):
    names = {m.get_type() for m in gcs.step(5.0)}
    if gcs.emu.config.autopilot == "ardupilot":
        assert names <= {"HEARTBEAT", "STATUSTEXT", "HOME_POSITION", "TIMESYNC"}
        assert "HEARTBEAT" in names and "HOME_POSITION" in names
    else:
        assert {"HEARTBEAT", "SYS_STATUS", "EXTENDED_SYS_STATE", "ALTITUDE", "GPS_RAW_INT",
                "VFR_HUD", "LOCAL_POSITION_NED", "GLOBAL_POSITION_INT", "HOME_POSITION"} <= names


def test_legacy_request_data_stream(gcs):
    gcs.conn.mav.request_data_stream_send(1, 1, M.MAV_DATA_STREAM_POSITION, 4, 1)
    gcs.step(0.1)
    got = of_type(gcs.step(5.0), "LOCAL_POSITION_NED")
    assert len(got) == pytest.approx(20, abs=1)


def test_sys_status_health_and_gps(gcs):
    gcs.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_SYS_STATUS, 1_000_000)
    gcs.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_GPS_RAW_INT, 1_000_000)
    msgs = gcs.step(2.0)
    status = of_type(msgs, "SYS_STATUS")[-1]
    need = M.MAV_SYS_STATUS_SENSOR_3D_GYRO | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL | \
        M.MAV_SYS_STATUS_SENSOR_3D_MAG | M.MAV_SYS_STATUS_SENSOR_GPS
    for field in ("onboard_control_sensors_present", "onboard_control_sensors_enabled",
                  "onboard_control_sensors_health"):
        assert getattr(status, field) & need == need
    prearm = M.MAV_SYS_STATUS_PREARM_CHECK
    assert status.onboard_control_sensors_health & prearm
    in_present = bool(status.onboard_control_sensors_present & prearm)
    assert in_present == (gcs.emu.config.autopilot == "ardupilot")
    gps = of_type(msgs, "GPS_RAW_INT")[-1]
    assert gps.fix_type == M.GPS_FIX_TYPE_3D_FIX and gps.satellites_visible >= 6


def test_request_message_autopilot_version_and_home(gcs):
    assert gcs.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION).result == \
        M.MAV_RESULT_ACCEPTED
    version = gcs.wait("AUTOPILOT_VERSION")
    caps = (M.MAV_PROTOCOL_CAPABILITY_MISSION_INT | M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
            | M.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE | M.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY
            | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT | M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
            | M.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET)
    assert version.capabilities & caps == caps
    assert gcs.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_HOME_POSITION).result == \
        M.MAV_RESULT_ACCEPTED
    home = gcs.wait("HOME_POSITION")
    lat, lon, alt = gcs.emu.vehicle.home
    assert (home.latitude, home.longitude) == (round(lat * 1e7), round(lon * 1e7))
    assert home.altitude == pytest.approx(alt * 1000, abs=1)
    assert gcs.command(M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1).result == M.MAV_RESULT_ACCEPTED
    assert gcs.wait("AUTOPILOT_VERSION").flight_sw_version == version.flight_sw_version


def test_parameter_list_read_by_name_and_index_and_set(gcs):
    params = gcs.emu.vehicle.params
    gcs.conn.mav.param_request_list_send(1, 1)
    values = [gcs.wait("PARAM_VALUE") for _ in range(len(params))]
    assert sorted(v.param_index for v in values) == list(range(len(params)))
    assert all(v.param_count == len(params) for v in values)
    name = "WPNAV_RADIUS" if gcs.emu.config.autopilot == "ardupilot" else "NAV_ACC_RAD"
    index = params.index_of(name)
    gcs.conn.mav.param_request_read_send(1, 1, b"", index)
    by_index = gcs.wait("PARAM_VALUE")
    assert by_index.param_id == name and by_index.param_index == index
    gcs.conn.mav.param_set_send(1, 1, name.encode(), 4.5, M.MAV_PARAM_TYPE_REAL32)
    assert gcs.wait("PARAM_VALUE").param_value == pytest.approx(4.5)
    gcs.conn.mav.param_request_read_send(1, 1, name.encode(), -1)
    assert gcs.wait("PARAM_VALUE").param_value == pytest.approx(4.5)


def test_integer_parameter_encoding(gcs):
    """ArduPilot sends integers as float values (C cast), PX4 as their bytes (bytewise)."""
    ap = gcs.emu.config.autopilot == "ardupilot"
    name = "RTL_ALT" if ap else "COM_DL_LOSS_T"
    gcs.conn.mav.param_request_read_send(1, 1, name.encode(), -1)
    msg = gcs.wait("PARAM_VALUE")
    assert msg.param_type == M.MAV_PARAM_TYPE_INT32
    if ap:
        assert msg.param_value == 1500.0
    else:
        assert struct.unpack("<i", struct.pack("<f", msg.param_value))[0] == 10
        wire = struct.unpack("<f", struct.pack("<i", 20))[0]
        gcs.conn.mav.param_set_send(1, 1, name.encode(), wire, M.MAV_PARAM_TYPE_INT32)
        gcs.wait("PARAM_VALUE")
        assert gcs.emu.vehicle.params[name] == 20


def test_timesync_is_answered(gcs):
    gcs.conn.mav.timesync_send(0, 123456789)
    reply = gcs.wait("TIMESYNC", "TIMESYNC.ts1 == 123456789")
    assert reply.tc1 > 0


def test_commands_for_another_system_are_ignored(gcs):
    gcs.conn.mav.command_long_send(7, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
    assert gcs.conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.3) is None


def test_ardupilot_storage_not_ready_just_after_boot():
    from sitl.testing import mission_items
    emu, gcs = start("ardupilot", storage_ready_after_s=2.0)
    try:
        items = mission_items(emu, [(10, 0)])
        assert gcs.upload(items) == M.MAV_MISSION_NO_SPACE
        gcs.step(2.0)
        assert gcs.upload(items) == M.MAV_MISSION_ACCEPTED
    finally:
        gcs.close()
        emu.stop()


class _CaptureLink:
    """A transport Link whose frames land in a list (in-process, no socket)."""

    def __init__(self):
        from sitl.transport import Link
        self.frames: list[bytes] = []
        self.link = Link("test", 255, 190, self.frames.append)

    def messages(self):
        """(msgid, decoded message or None for ids this dialect lacks) of every frame sent."""
        out = []
        for frame in self.frames:
            msgid = frame[7] | frame[8] << 8 | frame[9] << 16  # MAVLink 2 header
            parser = M.MAVLink(None)
            parser.robust_parsing = True
            decoded = parser.parse_buffer(frame) or []
            known = [m for m in decoded if m.get_type() != "BAD_DATA"]
            out.append((msgid, known[0] if known else None, frame))
        return out


@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_request_message_for_every_id_gets_exactly_one_ack_and_no_traceback(autopilot, caplog):
    """ids 0..500, in-process: one COMMAND_ACK each, never a logged exception (PROTOCOL_VERSION,
    id 300, which MAVSDK asks for, used to log a traceback); refusals as the real autopilot gives
    them: ArduPilot FAILED, PX4 DENIED."""
    emu = Emulator(SitlConfig(autopilot=autopilot, listen="tcp:127.0.0.1:0", speedup=0, prearm_delay_s=1.0)).start()
    try:
        emu.step(1.5)
        capture, mav = _CaptureLink(), M.MAVLink(None, srcSystem=255, srcComponent=190)
        cannot = M.MAV_RESULT_FAILED if autopilot == "ardupilot" else M.MAV_RESULT_DENIED
        results = {}
        caplog.set_level("WARNING")
        for msgid in range(501):
            capture.frames.clear()
            request = M.MAVLink_command_long_message(1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, msgid, 0, 0, 0, 0, 0, 0)
            with emu.lock:
                emu.vehicle.handle(capture.link.parse(request.pack(mav))[0], capture.link)
            sent = capture.messages()
            acks = [m for _, m, _ in sent if m is not None and m.get_type() == "COMMAND_ACK"]
            assert len(acks) == 1, (msgid, sent)
            assert acks[0].command == M.MAV_CMD_REQUEST_MESSAGE
            results[msgid] = acks[0].result
            if msgid == 300:
                protocol = [frame for i, _, frame in sent if i == 300]
                if autopilot == "ardupilot":  # ArduPilot has no PROTOCOL_VERSION stream
                    assert results[300] == M.MAV_RESULT_FAILED and not protocol
                else:  # PX4 answers it: version 200, min 100, max 200 (hashes zero here)
                    assert results[300] == M.MAV_RESULT_ACCEPTED and len(protocol) == 1
                    payload = protocol[0][10:-2]
                    payload += bytes(22 - len(payload))  # MAVLink 2 trims trailing zero bytes
                    assert struct.unpack("<HHH16B", payload)[:3] == (200, 100, 200)
                    assert _crc_ok(protocol[0], crc_extra=217)
        assert not [r for r in caplog.records if r.levelname in ("ERROR", "CRITICAL") or r.exc_info]
        assert set(results.values()) <= {M.MAV_RESULT_ACCEPTED, cannot}
        assert results[M.MAVLINK_MSG_ID_AUTOPILOT_VERSION] == M.MAV_RESULT_ACCEPTED
        assert results[499] == cannot  # no such message
    finally:
        emu.stop()


def _crc_ok(frame: bytes, *, crc_extra: int) -> bool:
    from pymavlink.generator.mavcrc import x25crc
    crc = x25crc(frame[1:-2])
    crc.accumulate([crc_extra])
    return struct.unpack("<H", frame[-2:])[0] == crc.crc
