"""Mission protocol conformance over real sockets, pymavlink as the ground station, both personalities.

Upload and download of 1, 50 and 700 items for MISSION, FENCE and RALLY; clear; set current;
refused invalid items with the right MAV_MISSION_RESULT; a second uploader denied.
"""
from __future__ import annotations

import math
import os
import time

import pytest

os.environ.setdefault("MAVLINK20", "1")  # pymavlink picks the wire protocol from the environment
from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import ardupilotmega as mavlink2  # noqa: E402

from sitl.server import Emulator, SitlConfig  # noqa: E402

C = mavlink2
MISSION, FENCE, RALLY = C.MAV_MISSION_TYPE_MISSION, C.MAV_MISSION_TYPE_FENCE, C.MAV_MISSION_TYPE_RALLY
HOME_LAT, HOME_LON = -35.363261, 149.165230
TIMEOUT_S = 5.0
MISSION_TYPE_NAMES = {MISSION: "mission", FENCE: "fence", RALLY: "rally"}

pytestmark = pytest.mark.timeout(120)


@pytest.fixture(scope="module", params=["ardupilot", "px4"])
def emulator(request):
    # prearm_delay_s: home (ArduPilot's seq 0) is set once the simulated position estimate is ready
    config = SitlConfig(autopilot=request.param, listen="tcp:127.0.0.1:0", speedup=2.0, prearm_delay_s=0.5)
    with Emulator(config) as emu:
        yield emu


@pytest.fixture(scope="module")
def gcs(emulator):
    """One ground-station connection per emulator (a HEARTBEAT wait per test would cost ~1 s each),
    once the vehicle has a home."""
    conn = connect(emulator.tcp_port)
    home = recv(conn, ["HOME_POSITION"], timeout_s=10.0)
    assert (home.latitude / 1e7, home.longitude / 1e7) == pytest.approx((HOME_LAT, HOME_LON), abs=1e-3)
    yield conn
    conn.close()


@pytest.fixture(autouse=True)
def drained(gcs):
    """Start each test on a quiet connection: a late duplicate (a re-request answered after the
    upload ended, the ACK re-sent for it) must not be read as this test's answer."""
    time.sleep(0.02)
    while gcs.recv_match(blocking=False) is not None:
        pass


def connect(port: int, source_system: int = 255):
    mavutil.set_dialect("ardupilotmega")
    conn = mavutil.mavlink_connection(f"tcp:127.0.0.1:{port}", source_system=source_system,
                                      source_component=190, autoreconnect=False)
    heartbeat = conn.wait_heartbeat(timeout=TIMEOUT_S)
    assert heartbeat is not None, "no HEARTBEAT from the emulator"
    return conn


def autopilot(emulator) -> str:
    return emulator.config.autopilot


# ---------------------------------------------------------------- client side of the protocol

def recv(conn, types, timeout_s=TIMEOUT_S):
    msg = conn.recv_match(type=types, blocking=True, timeout=timeout_s)
    assert msg is not None, f"no {types} within {timeout_s} s"
    return msg


def upload(conn, items, mission_type) -> int:
    """Answer the vehicle's requests until its MISSION_ACK; returns the MAV_MISSION_RESULT."""
    conn.mav.mission_count_send(1, 1, len(items), mission_type)
    while True:
        msg = recv(conn, ["MISSION_REQUEST", "MISSION_REQUEST_INT", "MISSION_ACK"])
        if msg.mission_type != mission_type:
            continue
        if msg.get_type() == "MISSION_ACK":
            return msg.type
        item = items[msg.seq]
        conn.mav.mission_item_int_send(1, 1, msg.seq, item["frame"], item["command"], item.get("current", 0),
                                       1, item.get("param1", 0.0), item.get("param2", 0.0), 0.0,
                                       item.get("param4", 0.0), item["x"], item["y"], item["z"], mission_type)


def download(conn, mission_type) -> list:
    conn.mav.mission_request_list_send(1, 1, mission_type)
    count = recv(conn, ["MISSION_COUNT"])
    assert count.mission_type == mission_type
    items = []
    for seq in range(count.count):
        conn.mav.mission_request_int_send(1, 1, seq, mission_type)
        while True:
            item = recv(conn, ["MISSION_ITEM_INT"])
            if item.seq == seq and item.mission_type == mission_type:
                break
        items.append(item)
    conn.mav.mission_ack_send(1, 1, C.MAV_MISSION_ACCEPTED, mission_type)
    return items


# ---------------------------------------------------------------- plans of each type

def offset_deg(east_m: float, north_m: float) -> tuple[int, int]:
    lat = HOME_LAT + north_m / 111_319.5
    lon = HOME_LON + east_m / (111_319.5 * math.cos(math.radians(HOME_LAT)))
    return round(lat * 1e7), round(lon * 1e7)


def mission_items(n: int) -> list[dict]:
    items = []
    for seq in range(n):
        x, y = offset_deg(10.0 * (seq % 30), 10.0 * (seq // 30))
        command = C.MAV_CMD_NAV_TAKEOFF if seq == 1 else C.MAV_CMD_NAV_WAYPOINT
        items.append(dict(frame=C.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, command=command, x=x, y=y,
                          z=20.0 + seq % 7, current=int(seq == 0)))
    return items


def fence_items(n: int) -> list[dict]:
    """1: one inclusion circle; 50: one 50-vertex inclusion polygon; 700: one 100-vertex inclusion
    polygon with six 100-vertex exclusion polygons inside it."""
    def ring(count, radius_m, centre_m, command):
        out = []
        for k in range(count):
            a = 2 * math.pi * k / count
            x, y = offset_deg(centre_m[0] + radius_m * math.cos(a), centre_m[1] + radius_m * math.sin(a))
            out.append(dict(frame=C.MAV_FRAME_GLOBAL_INT, command=command, param1=float(count), x=x, y=y, z=0.0))
        return out
    if n == 1:
        x, y = offset_deg(0, 0)
        return [dict(frame=C.MAV_FRAME_GLOBAL_INT, command=C.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION,
                     param1=500.0, x=x, y=y, z=0.0)]
    if n == 50:
        return ring(50, 400.0, (0, 0), C.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION)
    assert n == 700
    items = ring(100, 2000.0, (0, 0), C.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION)
    for k in range(6):
        items += ring(100, 50.0, (600.0 * math.cos(k), 600.0 * math.sin(k)),
                      C.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION)
    return items


def rally_items(n: int) -> list[dict]:
    return [dict(frame=C.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, command=C.MAV_CMD_NAV_RALLY_POINT,
                 x=offset_deg(5.0 * i, -5.0 * i)[0], y=offset_deg(5.0 * i, -5.0 * i)[1], z=30.0)
            for i in range(n)]


PLANS = {MISSION: mission_items, FENCE: fence_items, RALLY: rally_items}
NON_INT = {C.MAV_FRAME_GLOBAL_INT: C.MAV_FRAME_GLOBAL,
           C.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT: C.MAV_FRAME_GLOBAL_RELATIVE_ALT}


# ---------------------------------------------------------------- tests

@pytest.mark.parametrize("mission_type", [MISSION, FENCE, RALLY], ids=MISSION_TYPE_NAMES.get)
@pytest.mark.parametrize("n", [1, 50, 700])
def test_upload_and_download(emulator, gcs, mission_type, n):
    items = PLANS[mission_type](n)
    assert upload(gcs, items, mission_type) == C.MAV_MISSION_ACCEPTED
    back = download(gcs, mission_type)
    assert len(back) == n
    ardupilot = autopilot(emulator) == "ardupilot"
    for seq, (sent, got) in enumerate(zip(items, back)):
        assert got.seq == seq and got.command == (sent["command"] if not (ardupilot and mission_type == MISSION
                                                                          and seq == 0) else C.MAV_CMD_NAV_WAYPOINT)
        if ardupilot and mission_type == MISSION and seq == 0:
            # ArduPilot keeps home at seq 0 whatever was uploaded there
            assert (got.x / 1e7, got.y / 1e7) == pytest.approx((HOME_LAT, HOME_LON), abs=1e-4)
            continue
        assert (got.x, got.y) == (sent["x"], sent["y"])
        assert got.z == pytest.approx(sent["z"])
        assert got.param1 == pytest.approx(sent.get("param1", 0.0))
        expected_frame = NON_INT.get(sent["frame"], sent["frame"]) if ardupilot else sent["frame"]
        assert got.frame == expected_frame


def test_clear(emulator, gcs):
    assert upload(gcs, mission_items(5), MISSION) == C.MAV_MISSION_ACCEPTED
    gcs.mav.mission_clear_all_send(1, 1, MISSION)
    ack = recv(gcs, ["MISSION_ACK"])
    assert (ack.type, ack.mission_type) == (C.MAV_MISSION_ACCEPTED, MISSION)
    remaining = download(gcs, MISSION)
    assert len(remaining) == (1 if autopilot(emulator) == "ardupilot" else 0)  # ArduPilot: home remains


def test_upload_of_zero_items_clears(emulator, gcs):
    assert upload(gcs, rally_items(3), RALLY) == C.MAV_MISSION_ACCEPTED
    assert upload(gcs, [], RALLY) == C.MAV_MISSION_ACCEPTED
    assert download(gcs, RALLY) == []


def test_set_current(emulator, gcs):
    assert upload(gcs, mission_items(6), MISSION) == C.MAV_MISSION_ACCEPTED
    gcs.mav.mission_set_current_send(1, 1, 4)
    deadline = time.monotonic() + TIMEOUT_S
    while time.monotonic() < deadline:
        current = recv(gcs, ["MISSION_CURRENT"])
        if current.seq == 4:
            break
    else:
        pytest.fail("MISSION_CURRENT never reported seq 4")
    # ArduPilot's read-back flags no item: the command id is compared with the nav index
    # (MissionItemProtocol_Waypoints.cpp:97-102; recorded after a set-current on the ground in
    # tests/data/traces/ardupilot-current-after-upload.tlog)
    flagged = [item.seq for item in download(gcs, MISSION) if item.current]
    assert flagged == ([] if autopilot(emulator) == "ardupilot" else [4])


@pytest.mark.parametrize("bad, result", [
    (dict(frame=C.MAV_FRAME_LOCAL_NED), C.MAV_MISSION_UNSUPPORTED_FRAME),
    (dict(command=42424), C.MAV_MISSION_UNSUPPORTED),
    (dict(x=950_000_000), C.MAV_MISSION_INVALID_PARAM5_X),
    (dict(y=-1_850_000_000), C.MAV_MISSION_INVALID_PARAM6_Y),
    (dict(z=math.nan), C.MAV_MISSION_INVALID_PARAM7),
], ids=["local-frame", "unknown-command", "latitude", "longitude", "nan-altitude"])
def test_invalid_item_refused_previous_mission_kept(emulator, gcs, bad, result):
    good = mission_items(4)
    assert upload(gcs, good, MISSION) == C.MAV_MISSION_ACCEPTED
    before = [(i.x, i.y, i.command) for i in download(gcs, MISSION)]
    items = mission_items(4)
    items[2] = {**items[2], **bad}
    assert upload(gcs, items, MISSION) == result
    assert [(i.x, i.y, i.command) for i in download(gcs, MISSION)] == before


def test_count_beyond_capacity_is_no_space(emulator, gcs):
    gcs.mav.mission_count_send(1, 1, 65535, MISSION)
    ack = recv(gcs, ["MISSION_ACK"])
    assert ack.type == C.MAV_MISSION_NO_SPACE


def test_invalid_fence_refused(emulator, gcs):
    fence = fence_items(50)[:49]  # says 50 vertices, sends 49
    assert upload(gcs, fence, FENCE) == C.MAV_MISSION_INVALID_PARAM1


def test_second_uploader_denied(emulator, gcs):
    """ArduPilot denies the second uploader (MissionItemProtocol.cpp:64-72); PX4 tells it nothing and
    asks the first for item 0 again (mavlink_mission.cpp:993-998)."""
    other = connect(emulator.tcp_port, source_system=254)
    try:
        gcs.mav.mission_count_send(1, 1, 3, MISSION)
        recv(gcs, ["MISSION_REQUEST", "MISSION_REQUEST_INT"])
        other.mav.mission_count_send(1, 1, 2, MISSION)
        if autopilot(emulator) == "ardupilot":
            assert recv(other, ["MISSION_ACK"]).type == C.MAV_MISSION_DENIED
        else:
            assert recv(gcs, ["MISSION_REQUEST", "MISSION_REQUEST_INT"]).seq == 0
            assert other.recv_match(type="MISSION_ACK", blocking=True, timeout=0.5) is None
        gcs.mav.mission_ack_send(1, 1, C.MAV_MISSION_OPERATION_CANCELLED, MISSION)  # free the vehicle
        # the two connections are read in either order: wait until the cancel has been handled
        deadline = time.monotonic() + TIMEOUT_S
        while emulator.vehicle.mission.state == "receiving":
            assert time.monotonic() < deadline, "the first uploader's cancel was never handled"
            time.sleep(0.01)
        assert upload(other, mission_items(2), MISSION) == C.MAV_MISSION_ACCEPTED
    finally:
        other.close()


def test_legacy_client_upload_and_download(emulator, gcs):
    """An old client speaks only MISSION_ITEM (float degrees) and MISSION_REQUEST."""
    items = mission_items(5)
    gcs.mav.mission_count_send(1, 1, len(items), MISSION)
    while True:
        msg = recv(gcs, ["MISSION_REQUEST", "MISSION_REQUEST_INT", "MISSION_ACK"])
        if msg.get_type() == "MISSION_ACK":
            assert msg.type == C.MAV_MISSION_ACCEPTED
            break
        if msg.get_type() == "MISSION_REQUEST_INT":
            # a legacy client refuses the _INT request; the vehicle must fall back or carry on legacy
            gcs.mav.mission_ack_send(1, 1, C.MAV_MISSION_UNSUPPORTED, MISSION)
            continue
        it = items[msg.seq]
        gcs.mav.mission_item_send(1, 1, msg.seq, C.MAV_FRAME_GLOBAL_RELATIVE_ALT, it["command"], it["current"], 1,
                                  0.0, 0.0, 0.0, 0.0, it["x"] / 1e7, it["y"] / 1e7, it["z"], MISSION)
    gcs.mav.mission_request_list_send(1, 1, MISSION)
    assert recv(gcs, ["MISSION_COUNT"]).count == len(items)
    start = 1 if autopilot(emulator) == "ardupilot" else 0
    for seq in range(start, len(items)):
        gcs.mav.mission_request_send(1, 1, seq, MISSION)
        got = recv(gcs, ["MISSION_ITEM"])
        assert got.seq == seq and got.frame == C.MAV_FRAME_GLOBAL_RELATIVE_ALT
        # float32 degrees on the wire: ~1 m resolution
        assert (got.x, got.y) == pytest.approx((items[seq]["x"] / 1e7, items[seq]["y"] / 1e7), abs=2e-5)
    gcs.mav.mission_ack_send(1, 1, C.MAV_MISSION_ACCEPTED, MISSION)


def test_do_set_mission_current_command(emulator, gcs):
    assert upload(gcs, mission_items(6), MISSION) == C.MAV_MISSION_ACCEPTED
    if emulator.config.autopilot == "px4":  # no handler in PX4 1.15.4 (recorded on SIH: UNSUPPORTED)
        gcs.mav.command_long_send(1, 1, C.MAV_CMD_DO_SET_MISSION_CURRENT, 0, 3, 0, 0, 0, 0, 0, 0)
        assert recv(gcs, ["COMMAND_ACK"]).result == C.MAV_RESULT_UNSUPPORTED
        return
    gcs.mav.command_long_send(1, 1, C.MAV_CMD_DO_SET_MISSION_CURRENT, 0, 3, 0, 0, 0, 0, 0, 0)
    ack, current_seen = None, False  # the ACK and the MISSION_CURRENT broadcast come in either order
    deadline = time.monotonic() + TIMEOUT_S
    while ack is None or not current_seen:
        assert time.monotonic() < deadline, f"ack {ack}, MISSION_CURRENT seq 3 seen: {current_seen}"
        msg = recv(gcs, ["COMMAND_ACK", "MISSION_CURRENT"])
        if msg.get_type() == "COMMAND_ACK" and msg.command == C.MAV_CMD_DO_SET_MISSION_CURRENT:
            ack = msg
        elif msg.get_type() == "MISSION_CURRENT":
            current_seen = current_seen or msg.seq == 3
    assert ack.result == C.MAV_RESULT_ACCEPTED
    gcs.mav.command_long_send(1, 1, C.MAV_CMD_DO_SET_MISSION_CURRENT, 0, 99, 0, 0, 0, 0, 0, 0)
    ack = recv(gcs, ["COMMAND_ACK"])
    assert ack.result != C.MAV_RESULT_ACCEPTED


def test_partial_write(emulator, gcs):
    """MISSION_WRITE_PARTIAL_LIST (MAVProxy's "wp update"): ArduPilot re-uploads a range, PX4 refuses."""
    items = mission_items(6)
    assert upload(gcs, items, MISSION) == C.MAV_MISSION_ACCEPTED
    gcs.mav.mission_write_partial_list_send(1, 1, 3, 4, MISSION)
    changed = {seq: {**items[seq], "z": 99.0} for seq in (3, 4)}
    while True:
        msg = recv(gcs, ["MISSION_REQUEST", "MISSION_REQUEST_INT", "MISSION_ACK"])
        if msg.get_type() == "MISSION_ACK":
            break
        it = changed[msg.seq]
        gcs.mav.mission_item_int_send(1, 1, msg.seq, it["frame"], it["command"], 0, 1, 0, 0, 0, 0,
                                      it["x"], it["y"], it["z"], MISSION)
    altitudes = [round(i.z) for i in download(gcs, MISSION)]
    if autopilot(emulator) == "ardupilot":
        assert msg.type == C.MAV_MISSION_ACCEPTED
        assert altitudes[1:] == [round(i["z"]) for i in items[1:3]] + [99, 99, round(items[5]["z"])]
    else:
        assert msg.type == C.MAV_MISSION_UNSUPPORTED
        assert altitudes == [round(i["z"]) for i in items]


def legacy_download(conn, mission_type) -> None:
    """A whole download asked with the legacy MISSION_REQUEST."""
    conn.mav.mission_request_list_send(1, 1, mission_type)
    for seq in range(recv(conn, ["MISSION_COUNT"]).count):
        conn.mav.mission_request_send(1, 1, seq, mission_type)
        recv(conn, ["MISSION_ITEM"])
    conn.mav.mission_ack_send(1, 1, C.MAV_MISSION_ACCEPTED, mission_type)


def test_request_kinds_mirror_the_autopilot(emulator, gcs):
    """Measured: ArduPilot requests every item with the legacy MISSION_REQUEST; PX4 asks in the
    variant it last heard (mavlink_mission.cpp:781-797, 1033-1050): item 0 with MISSION_REQUEST after
    a legacy download (and after boot), the rest with MISSION_REQUEST_INT once answered with
    MISSION_ITEM_INT; after a download with MISSION_REQUEST_INT, item 0 too
    (tests/data/traces/px4-overlapping-transfers.tlog)."""
    legacy_download(gcs, MISSION)
    items = mission_items(4)
    gcs.mav.mission_count_send(1, 1, len(items), MISSION)
    kinds = []
    while True:
        msg = recv(gcs, ["MISSION_REQUEST", "MISSION_REQUEST_INT", "MISSION_ACK"])
        if msg.get_type() == "MISSION_ACK":
            assert msg.type == C.MAV_MISSION_ACCEPTED
            break
        kinds.append(msg.get_type())
        it = items[msg.seq]
        gcs.mav.mission_item_int_send(1, 1, msg.seq, it["frame"], it["command"], it["current"], 1, 0, 0, 0, 0,
                                      it["x"], it["y"], it["z"], MISSION)
    if autopilot(emulator) == "ardupilot":
        assert kinds == ["MISSION_REQUEST"] * 4
    else:
        assert kinds == ["MISSION_REQUEST"] + ["MISSION_REQUEST_INT"] * 3
