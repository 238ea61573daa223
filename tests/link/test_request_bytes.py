"""Uploads answer MISSION_REQUEST(_INT) straight from the received bytes (MavlinkClient.answering,
mission_protocol._Upload): against a peer that writes exact bytes over TCP, a request split
across two reads, one among junk and other messages, a corrupted one, one for another mission
type and one from another system, with the telemetry log kept of both directions."""
from __future__ import annotations

import socket
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace
from types import SimpleNamespace

import pytest
from hypothesis import given
from hypothesis import strategies as st
from pymavlink import mavutil

from habc_mission.link import connection, mission_protocol
from habc_mission.link.connection import mavlink2
from habc_mission.link.items import FENCE, MissionItem

pytestmark = pytest.mark.timeout(60)

QUIET_S = 0.3  # long enough for the client to have answered a request it was going to answer


def _items(n: int) -> list[MissionItem]:
    return [MissionItem(seq=i, frame=mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, command=mavlink2.MAV_CMD_NAV_WAYPOINT,
                        param1=float(i), x=-353632610 + 10 * i, y=1491652300 - 7 * i, z=2.5 + i) for i in range(n)]


class BytePeer:
    """The vehicle end of a TCP link at the byte level: the test decides what bytes go out, in which
    writes; everything the client sends is parsed back."""

    def __init__(self):
        self._server = socket.create_server(("127.0.0.1", 0))
        self.port = self._server.getsockname()[1]
        self.sock: socket.socket | None = None
        self.mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
        self._parser = mavlink2.MAVLink(None)
        self._parser.robust_parsing = True
        self.received: list = []

    def checks_signatures(self, key: bytes) -> None:
        """From now on only what carries a valid signature made with ``key`` counts as received."""
        self._parser.signing.secret_key = key

    def accept(self) -> None:
        self.sock, _ = self._server.accept()
        self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.sock.settimeout(0.05)

    def frame(self, msg, mav=None) -> bytes:
        mav = mav or self.mav
        buf = bytes(msg.pack(mav))
        mav.seq = (mav.seq + 1) % 256
        return buf

    def heartbeat(self) -> bytes:
        return self.frame(self.mav.heartbeat_encode(mavlink2.MAV_TYPE_QUADROTOR, mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                                    mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 0,
                                                    mavlink2.MAV_STATE_STANDBY))

    def request(self, seq: int, mission_type: int = 0, *, legacy: bool = True, mav=None) -> bytes:
        encode = self.mav.mission_request_encode if legacy else self.mav.mission_request_int_encode
        return self.frame(encode(255, 190, seq, mission_type), mav)

    def write(self, *chunks: bytes, pause_s: float = 0.0) -> None:
        for chunk in chunks:
            self.sock.sendall(chunk)
            time.sleep(pause_s)

    def _read(self) -> list:
        """The messages of one read (none if nothing came within the socket's timeout), each kept
        in ``received``."""
        try:
            data = self.sock.recv(65536)
        except socket.timeout:
            return []
        msgs = self._parser.parse_buffer(data) or []
        self.received.extend(msgs)
        return msgs

    def items_within(self, wait_s: float) -> list:
        """MISSION_ITEM_INT the client sent within ``wait_s``."""
        deadline, items = time.monotonic() + wait_s, []
        while time.monotonic() < deadline:
            items += [msg for msg in self._read() if msg.get_type() == "MISSION_ITEM_INT"]
        return items

    def wait_count(self, wait_s: float = 5.0) -> None:
        """Until the client's MISSION_COUNT arrives: a vehicle asks for items only after it (a request
        written sooner reaches a client not yet uploading, which rightly ignores it)."""
        deadline = time.monotonic() + wait_s
        while time.monotonic() < deadline:
            if any(msg.get_type() == "MISSION_COUNT" for msg in self._read()):
                return
        raise AssertionError("no MISSION_COUNT from the client")

    def next_item(self, wait_s: float = 2.0):
        deadline = time.monotonic() + wait_s
        while time.monotonic() < deadline:
            items = self.items_within(0.05)
            if items:
                assert len(items) == 1, [m.seq for m in items]
                return items[0]
        raise AssertionError("no MISSION_ITEM_INT from the client")

    def close(self) -> None:
        if self.sock is not None:
            self.sock.close()
        self._server.close()


@pytest.fixture
def linked(tmp_path):
    """(peer, client, tlog path): a client connected to a BytePeer, writing a telemetry log."""
    peer, tlog = BytePeer(), tmp_path / "link.tlog"
    with ThreadPoolExecutor(1) as pool:
        connecting = pool.submit(connection.connect, f"tcp:127.0.0.1:{peer.port}", timeout_s=5, tlog=tlog)
        peer.accept()
        peer.write(peer.heartbeat())
        client = connecting.result(timeout=10)
    try:
        yield peer, client, tlog
    finally:
        client.close()
        peer.close()


def _same_item(msg, item: MissionItem, seq: int) -> bool:
    return (msg.seq, msg.command, msg.frame, msg.x, msg.y, msg.param1, msg.mission_type, msg.target_system) == \
        (seq, item.command, item.frame, item.x, item.y, item.param1, 0, 1) and msg.z == pytest.approx(item.z)


def test_requests_are_answered_from_the_bytes_and_corrupt_ones_never(linked):
    peer, client, tlog = linked
    items = _items(4)
    with ThreadPoolExecutor(1) as pool:
        uploading = pool.submit(mission_protocol.upload, client, items)
        peer.wait_count()
        # a corrupted request (seq 0 made 3, checksum left): not answered, by neither path
        frame = bytearray(peer.request(0))
        frame[10] = 3
        peer.write(bytes(frame))
        assert peer.items_within(QUIET_S) == []
        # a request split in two writes: answered once the rest arrived
        frame = peer.request(0)
        peer.write(frame[:7], frame[7:], pause_s=0.1)
        assert _same_item(peer.next_item(), items[0], 0)
        # junk, a STATUSTEXT and a MISSION_REQUEST_INT in one write: the text reaches the listeners
        mark = client.statustext_mark()
        text = peer.frame(peer.mav.statustext_encode(mavlink2.MAV_SEVERITY_INFO, b"between requests"))
        peer.write(b"\x01\x02junk" + text + peer.request(1, legacy=False))
        assert _same_item(peer.next_item(), items[1], 1)
        assert client.statustexts_since(mark) == ["between requests"]
        # a request for the fence while the mission goes up, and one from another system: not
        # answered; the byte path hands the fence one on to the listeners as pymavlink parsed it
        other = mavlink2.MAVLink(None, srcSystem=7, srcComponent=1)
        with client.listen(["MISSION_REQUEST"]) as listener:
            peer.write(peer.request(2, FENCE), peer.request(2, mav=other))
            assert peer.items_within(QUIET_S) == []
            declined = listener.get(1.0, what="the declined request")
            assert (declined.seq, declined.mission_type) == (2, FENCE)
        # two requests in one write (a re-request and the next): both answered, in order
        peer.write(peer.request(1) + peer.request(2))
        assert [(m.seq) for m in peer.items_within(QUIET_S)] == [1, 2]
        peer.write(peer.request(3))
        assert _same_item(peer.next_item(), items[3], 3)
        peer.write(peer.frame(peer.mav.mission_ack_encode(255, 190, mavlink2.MAV_MISSION_ACCEPTED, 0)))
        uploading.result(timeout=5)
    client.close()
    logged = mavutil.mavlink_connection(str(tlog))
    seen = []
    while (msg := logged.recv_match(type=["MISSION_REQUEST", "MISSION_REQUEST_INT", "MISSION_ITEM_INT"])) is not None:
        seen.append((msg.get_type(), msg.seq))
    # both directions of the byte path in the log, the declined requests as pymavlink parsed them
    assert seen[:4] == [("MISSION_REQUEST", 0), ("MISSION_ITEM_INT", 0), ("MISSION_REQUEST_INT", 1),
                        ("MISSION_ITEM_INT", 1)]
    assert seen[4:6] == [("MISSION_REQUEST", 2)] * 2  # the declined ones, once each
    assert seen[6:] == [("MISSION_REQUEST", 1), ("MISSION_ITEM_INT", 1), ("MISSION_REQUEST", 2),
                        ("MISSION_ITEM_INT", 2), ("MISSION_REQUEST", 3), ("MISSION_ITEM_INT", 3)]


def test_packet_sequence_runs_on_across_both_send_paths(linked):
    # items sent from the bytes and messages packed by pymavlink share one packet sequence, so
    # the vehicle's loss counting sees no gap
    peer, client, _ = linked
    with ThreadPoolExecutor(1) as pool:
        uploading = pool.submit(mission_protocol.upload, client, _items(3))
        peer.wait_count()
        for seq in range(3):
            peer.write(peer.request(seq))
            peer.next_item()
        peer.write(peer.frame(peer.mav.mission_ack_encode(255, 190, mavlink2.MAV_MISSION_ACCEPTED, 0)))
        uploading.result(timeout=5)
    sent = peer.received  # all the client sent since it connected: heartbeats, COUNT, items
    assert [m.get_type() for m in sent if m.get_type() != "HEARTBEAT"] == ["MISSION_COUNT"] + ["MISSION_ITEM_INT"] * 3
    assert {(b.get_seq() - a.get_seq()) % 256 for a, b in zip(sent, sent[1:])} == {1}


def test_a_link_signed_outside_the_client_answers_with_signed_items(linked):
    # MAVProxy's signing module sets up signing on the connection it hands to MavproxyLink, so the
    # client holds no key of its own: the items must still go out signed, through pymavlink
    peer, client, _ = linked
    key = b"s" * 32
    client.conn.setup_signing(key, sign_outgoing=True)
    peer.mav.signing.secret_key, peer.mav.signing.sign_outgoing = key, True
    peer.mav.signing.timestamp = int((time.time() - 1420070400) * 1e5)  # as mavutil's setup_signing
    peer.checks_signatures(key)
    assert client.signing_key is None and client.is_signed
    with ThreadPoolExecutor(1) as pool:
        uploading = pool.submit(mission_protocol.upload, client, _items(2))
        peer.wait_count()
        for seq in range(2):
            peer.write(peer.request(seq))
            item = peer.next_item()
            assert item.seq == seq and item.get_signed()
        peer.write(peer.frame(peer.mav.mission_ack_encode(255, 190, mavlink2.MAV_MISSION_ACCEPTED, 0)))
        uploading.result(timeout=5)


_float32 = st.floats(width=32)
_mission_items = st.builds(MissionItem, seq=st.integers(0, 65535), frame=st.integers(0, 255),
                           command=st.integers(0, 65535), current=st.integers(0, 1), autocontinue=st.integers(0, 1),
                           param1=_float32, param2=_float32, param3=_float32, param4=_float32,
                           x=st.integers(-2**31, 2**31 - 1), y=st.integers(-2**31, 2**31 - 1), z=_float32)


@given(st.lists(_mission_items, min_size=1, max_size=4), st.sampled_from([0, 1, 2]), st.integers(0, 255))
def test_item_templates_frame_each_item_as_pymavlink_packs_it(items, mission_type, packet_seq):
    mav = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
    client = connection.MavlinkClient(connection.parse_connection("tcp:127.0.0.1:5760"), SimpleNamespace(mav=mav))
    client.target_system, client.target_component = 3, 1
    templates = mission_protocol.item_templates(client, items, mission_type)
    for seq, (item, template) in enumerate(zip(items, templates)):
        mav.seq = packet_seq
        message = mission_protocol.item_to_message(client, replace(item, seq=seq, mission_type=mission_type))
        assert template.frame(packet_seq) == message.pack(mav)
