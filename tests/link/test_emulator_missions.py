"""Upload and read-back verify against the bundled emulator over real TCP sockets: every paper case
(ArduPilot), a few on PX4 and through MAVSDK, geofence items, a refused item."""
from __future__ import annotations

import time

import pytest
import shapely

from habc_mission.errors import MissionRejected
from habc_mission.link import connection, mission_protocol
from habc_mission.link.client import open_client
from habc_mission.link.connection import mavlink2
from habc_mission.link.items import FENCE, MISSION, MissionItem
from habc_mission.mission.corner_cut import FLIGHT_MARGIN_FRACTION
from habc_mission.mission.fence import fence_items_to_shapes
from habc_mission.mission.items import plan_to_mission
from habc_mission.planning.plan import plan, require_feasible
from habc_mission.scenario import resolve

pytestmark = pytest.mark.timeout(120)

CASES = [f"case{i}" for i in range(1, 12)]


def _plan(case: str):
    scenario, c = resolve(case, None)
    return scenario, require_feasible(plan(scenario, c.id, seed=1))


def _emulator(autopilot: str, home=None):
    from sitl.server import Emulator, SitlConfig
    fields = dict(autopilot=autopilot, listen="tcp:127.0.0.1:0", speedup=20.0, prearm_delay_s=1.0, seed=1)
    if home is not None:
        fields["home"] = home
    return Emulator(SitlConfig(**fields)).start()


@pytest.fixture(scope="module")
def ardupilot():
    emu = _emulator("ardupilot")
    client = connection.connect(f"tcp:127.0.0.1:{emu.tcp_port}", timeout_s=5)
    yield client
    client.close()
    emu.stop()


@pytest.mark.parametrize("case", CASES)
def test_every_paper_case_uploads_and_reads_back(ardupilot, case):
    scenario, p = _plan(case)
    mission = plan_to_mission(p, scenario, autopilot="ardupilot")
    n = len(mission.items)
    assert mission_protocol.upload_verified(ardupilot, mission.items) == f"uploaded {n} items, verified"
    back = mission_protocol.download(ardupilot)
    assert [it.command for it in back] == [it.command for it in mission.items]
    # Waypoints land where the plan put them (degE7 exact), whatever frame the vehicle reports.
    for seq in mission.waypoint_seqs:
        assert (back[seq].x, back[seq].y) == (mission.items[seq].x, mission.items[seq].y)
        assert back[seq].frame in (mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT, mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)


def test_geofence_read_back_matches_the_inflated_obstacles(ardupilot):
    scenario, p = _plan("case4")
    mission = plan_to_mission(p, scenario, autopilot="ardupilot", fence=True)
    text = mission_protocol.upload_verified(ardupilot, mission.fence_items, mission_type=FENCE)
    assert text == f"uploaded {len(mission.fence_items)} fence items, verified"
    shapes = fence_items_to_shapes(mission_protocol.download(ardupilot, mission_type=FENCE), scenario.origin)
    margin = FLIGHT_MARGIN_FRACTION * scenario.margin_m
    inclusion = [s for s in shapes if s.inclusion]
    exclusion = [s for s in shapes if not s.inclusion]
    assert len(inclusion) == 1
    assert shapely.hausdorff_distance(inclusion[0].geometry, scenario.bounds) < 0.01
    ordered = [o for o in scenario.obstacles if o.kind != "circle"] + [o for o in scenario.obstacles if o.kind == "circle"]
    assert len(exclusion) == len(ordered)
    for shape, obstacle in zip(exclusion, ordered):
        inflated = obstacle.inflated(margin)
        assert shape.geometry.buffer(0.01).contains(inflated), obstacle.name
        # and no bigger than the fence conversion's mitre slack
        assert shapely.hausdorff_distance(shape.geometry, inflated) <= 1.5 * margin + 0.02, obstacle.name


def test_refused_item_is_reported_by_name(ardupilot):
    scenario, p = _plan("case2")
    items = list(plan_to_mission(p, scenario, autopilot="ardupilot").items)
    items[3] = MissionItem(seq=3, frame=mavlink2.MAV_FRAME_LOCAL_NED, command=mavlink2.MAV_CMD_NAV_WAYPOINT,
                           x=1, y=2, z=-2.0)
    with pytest.raises(MissionRejected, match=r"vehicle rejected mission item 3: MAV_MISSION_UNSUPPORTED_FRAME") as info:
        mission_protocol.upload(ardupilot, items)
    assert info.value.exit_code == 5 and info.value.result_name == "MAV_MISSION_UNSUPPORTED_FRAME"


@pytest.mark.parametrize("backend", ["pymavlink", "mavsdk"])
def test_px4_upload_and_verify_with_both_backends(backend):
    emu = _emulator("px4")
    try:
        with open_client(f"tcp:127.0.0.1:{emu.tcp_port}", backend=backend, timeout_s=5) as client:
            assert client.autopilot == "px4"
            for case in ("case1", "case6", "case11"):
                scenario, p = _plan(case)
                mission = plan_to_mission(p, scenario, autopilot="px4", fence=True)
                assert client.upload_verified(mission.items) == f"uploaded {len(mission.items)} items, verified"
                assert client.upload_verified(mission.fence_items, mission_type=FENCE).endswith("verified")
            back = client.download(mission_type=MISSION)
            assert len(back) == len(mission.items) and back[0].command == mission.items[0].command
    finally:
        emu.stop()


def test_mavsdk_ardupilot_upload_keeps_home_at_seq0():
    emu = _emulator("ardupilot")
    try:
        with open_client(f"tcp:127.0.0.1:{emu.tcp_port}", backend="mavsdk", timeout_s=5) as client:
            assert client.autopilot == "ardupilot"
            scenario, p = _plan("case7")
            mission = plan_to_mission(p, scenario, autopilot="ardupilot")
            assert client.upload_verified(mission.items) == f"uploaded {len(mission.items)} items, verified"
    finally:
        emu.stop()


def test_signing_vehicle_obeys_only_the_signed_client(make_emulator):
    from habc_mission.errors import LinkTimeout
    key = connection.signing_key_from_passphrase("habc link test")
    emu = make_emulator(autopilot="ardupilot", speedup=20.0, signing_key=key)
    url = f"tcp:127.0.0.1:{emu.tcp_port}"
    scenario, p = _plan("case5")
    items = plan_to_mission(p, scenario).items
    with connection.connect(url, timeout_s=5, signing_key=key) as signed:
        assert mission_protocol.upload_verified(signed, items) == f"uploaded {len(items)} items, verified"
    with connection.connect(url, timeout_s=5) as unsigned:  # hears the vehicle, is not heard
        with pytest.raises(LinkTimeout):
            mission_protocol.upload(unsigned, items[:3], timeout_s=0.2, retries=2)
    with emu.lock:
        assert len(emu.vehicle.store.items(MISSION)) == len(items)  # the signed upload is still there


def test_clear_set_current_and_command_int(ardupilot):
    from habc_mission.link import commands
    scenario, p = _plan("case9")
    items = plan_to_mission(p, scenario).items
    mission_protocol.upload(ardupilot, items)
    mission_protocol.set_current(ardupilot, 3)
    assert ardupilot.latest["MISSION_CURRENT"].seq == 3
    ack = commands.command_int(ardupilot, mavlink2.MAV_CMD_DO_SET_MISSION_CURRENT,
                               frame=mavlink2.MAV_FRAME_MISSION, params=(2,))
    assert ack.result == mavlink2.MAV_RESULT_ACCEPTED
    mission_protocol.clear_all(ardupilot)
    assert len(mission_protocol.download(ardupilot)) <= 1  # ArduPilot keeps only home


@pytest.mark.parametrize("backend", ["pymavlink", "mavsdk"])
def test_udp_ground_station_link_like_px4_sitl(make_emulator, backend):
    import socket
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    make_emulator(autopilot="px4", speedup=20.0, listen=None, outputs=(f"udpout:127.0.0.1:{port}",))
    scenario, p = _plan("case3")
    items = plan_to_mission(p, scenario, autopilot="px4").items
    with open_client(f"udpin:127.0.0.1:{port}", backend=backend, timeout_s=5) as client:
        assert client.autopilot == "px4"
        assert client.upload_verified(items) == f"uploaded {len(items)} items, verified"


def test_a_px4_download_ended_by_a_stale_request_is_asked_for_again(make_emulator):
    """A copy of the request for item 0 arriving after the one for item 2 (a lossy link reorders):
    PX4 ends the download with MISSION_ACK(ERROR) and ignores the requests after it
    (mavlink_mission.cpp:825-846, :866-872; tests/data/traces/px4-overlapping-downloads.tlog); the
    client asks for the list again (mission_protocol.DOWNLOAD_RESTARTS) instead of timing out."""
    emu = make_emulator(autopilot="px4", speedup=20.0)
    lat, lon = emu.config.home[:2]
    items = [MissionItem(seq, mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mavlink2.MAV_CMD_NAV_WAYPOINT,
                         x=round((lat + 1e-5 * seq) * 1e7), y=round(lon * 1e7), z=5.0) for seq in range(4)]
    with connection.connect(f"tcp:127.0.0.1:{emu.tcp_port}", timeout_s=5) as client:
        mission_protocol.upload(client, items)
        send, stale = client.send, []

        def send_then_a_stale_copy(msg):
            send(msg)
            if msg.get_type() == "MISSION_REQUEST_INT" and msg.seq == 2 and not stale:
                stale.append(client.conn.mav.mission_request_int_encode(msg.target_system, msg.target_component, 0, 0))
                send(stale[0])

        client.send = send_then_a_stale_copy
        back = mission_protocol.download(client, timeout_s=0.2, retries=2)
    assert stale and [(it.x, it.y) for it in back] == [(it.x, it.y) for it in items]


def test_a_px4_upload_after_a_download_whose_final_ack_was_lost_goes_through(make_emulator):
    """Real PX4 1.15.4 keeps a download whose final MISSION_ACK never came open until 5 s after its
    last request and answers an upload's MISSION_COUNT meanwhile with "IGN MISSION_COUNT: Busy" and
    MISSION_ACK(ERROR) (mavlink_mission.cpp:1012-1018; tests/data/traces/px4-ack-lost-then-upload.tlog).
    The refusal is addressed to us, so the open download is ours: the client ends it and uploads at
    once, instead of failing (as it did on real PX4: "vehicle rejected the mission (4 items):
    MAV_MISSION_ERROR") or waiting out PX4's timeout."""
    emu = make_emulator(autopilot="px4", speedup=1.0)  # PX4's 5 s in wall seconds
    lat, lon = emu.config.home[:2]

    def items(n: int) -> list[MissionItem]:
        return [MissionItem(seq, mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mavlink2.MAV_CMD_NAV_WAYPOINT,
                            x=round((lat + 1e-5 * seq) * 1e7), y=round(lon * 1e7), z=5.0) for seq in range(n)]

    with connection.connect(f"tcp:127.0.0.1:{emu.tcp_port}", timeout_s=5) as client:
        assert mission_protocol.upload_verified(client, items(3)) == "uploaded 3 items, verified"
        send, lost = client.send, []

        def lose_the_download_ack(msg):
            if msg.get_type() == "MISSION_ACK" and msg.type == mavlink2.MAV_MISSION_ACCEPTED and not lost:
                lost.append(msg)
                return
            send(msg)

        client.send = lose_the_download_ack
        assert len(mission_protocol.download(client)) == 3 and lost
        client.send = send
        started_s = time.monotonic()
        assert mission_protocol.upload_verified(client, items(4)) == "uploaded 4 items, verified"
    assert time.monotonic() - started_s < mission_protocol.BUSY_RETRY_AFTER_S


def test_a_px4_upload_through_mavsdk_after_a_download_whose_final_ack_was_lost_goes_through(make_emulator):
    """The same through the MAVSDK backend: MAVSDK reports PX4's MISSION_ACK(ERROR) to MISSION_COUNT
    as PROTOCOL_ERROR, and its retries met the open download each time (failed 10 times in 0.01 s).
    MavsdkClient ends the download with MISSION_ACK(OPERATION_CANCELLED) (mavlink_mission.cpp:634-650)."""
    pytest.importorskip("mavsdk")
    emu = make_emulator(autopilot="px4", speedup=1.0)  # PX4's 5 s in wall seconds
    lat, lon = emu.config.home[:2]
    items = [MissionItem(seq, mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mavlink2.MAV_CMD_NAV_WAYPOINT,
                         current=int(seq == 0), x=round((lat + 1e-5 * seq) * 1e7), y=round(lon * 1e7), z=5.0)
             for seq in range(4)]
    protocol, lost = emu.vehicle.mission, []
    on_ack = protocol._handlers["MISSION_ACK"]

    def lose_the_download_ack(msg, link):
        if msg.type == mavlink2.MAV_MISSION_ACCEPTED and not lost:
            lost.append(msg)
            return
        on_ack(msg, link)

    with open_client(f"tcp:127.0.0.1:{emu.tcp_port}", backend="mavsdk", timeout_s=10) as client:
        client.upload(items[:3])
        protocol._handlers["MISSION_ACK"] = lose_the_download_ack
        assert len(client.download()) == 3
        deadline = time.monotonic() + 2.0
        while not lost and time.monotonic() < deadline:
            time.sleep(0.01)
        assert lost and protocol.state == "sending"
        started_s = time.monotonic()
        assert client.upload_verified(items) == "uploaded 4 items, verified"
    assert time.monotonic() - started_s < 2.0  # not PX4's 5 s timeout
