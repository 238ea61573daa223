"""One scripted exchange of late and doubled mission items, run against the emulator
(tests/sitl/test_mission_exchanges.py) and against real ArduPilot SITL and PX4 SIH
(tests/realsitl/test_real_mission_exchanges.py), so the emulator's answers are checked against the
real autopilots' and not only against our reading of their source.

What each autopilot answers (the source lines the emulator follows, sitl/mission_protocol.py):
- the last item sent again after the upload was acked: ArduPilot ERROR (GCS_Common.cpp:940-943),
  PX4 ACCEPTED again (mavlink_mission.cpp:1082-1087);
- the same after a whole download of that list: ArduPilot ERROR, PX4 ACCEPTED (the download
  moved its _transfer_seq back to the end, mavlink_mission.cpp:821-824);
- the same after a download ended at its MISSION_COUNT: ArduPilot ERROR, PX4 ERROR (its
  _transfer_seq was reset by MISSION_REQUEST_LIST, mavlink_mission.cpp:754);
- an item sent again during an upload, where the next one was asked for: ArduPilot
  INVALID_SEQUENCE and the upload stays open (MissionItemProtocol.cpp:248-251), PX4 silence
  (mavlink_mission.cpp:1075-1079);
- a rally point sent during a mission upload: ERROR from both, the upload goes on; ArduPilot's
  MISSION_ACK carries the rally type (no rally upload is receiving, GCS_Common.cpp:940), PX4's the
  mission type of its own transfer (mavlink_mission.cpp:1067-1071, send_mission_ack :270).
"""
from __future__ import annotations

import time

from pymavlink.dialects.v20 import ardupilotmega as mav

SILENCE = "silence"
EXPECTED = {
    "ardupilot": {"upload": "ACCEPTED", "last_item_again": "ERROR", "after_download": "ERROR",
                  "after_count_only": "ERROR", "doubled_item": "INVALID_SEQUENCE",
                  "other_type_item": "ERROR in RALLY", "second_upload": "ACCEPTED"},
    "px4": {"upload": "ACCEPTED", "last_item_again": "ACCEPTED", "after_download": "ACCEPTED",
            "after_count_only": "ERROR", "doubled_item": SILENCE,
            "other_type_item": "ERROR in MISSION", "second_upload": "ACCEPTED"},
}
_REQUESTS = ("MISSION_REQUEST", "MISSION_REQUEST_INT")
_INVALID_SEQUENCE = mav.MAV_MISSION_INVALID_SEQUENCE


def _result(ack) -> str:
    return SILENCE if ack is None else mav.enums["MAV_MISSION_RESULT"][ack.type].name.removeprefix("MAV_MISSION_")


class _Exchange:
    def __init__(self, conn, home_lat_deg: float, home_lon_deg: float) -> None:
        self.conn = conn
        self.target = (conn.target_system, conn.target_component or 1)
        self.items = [mav.MAVLink_mission_item_int_message(
            *self.target, seq, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mav.MAV_CMD_NAV_WAYPOINT, 0, 1,
            0, 0.5, 0, float("nan"), round((home_lat_deg + 1e-5 * seq) * 1e7), round(home_lon_deg * 1e7),
            5.0, mav.MAV_MISSION_TYPE_MISSION) for seq in range(3)]

    def recv(self, kinds, timeout_s: float):
        deadline = time.monotonic() + timeout_s
        while (left := deadline - time.monotonic()) > 0:
            msg = self.conn.recv_match(type=list(kinds), blocking=True, timeout=left)
            if msg is not None and getattr(msg, "mission_type", 0) == mav.MAV_MISSION_TYPE_MISSION:
                return msg
        return None

    def send_count(self, timeout_s: float = 20.0):
        """MISSION_COUNT until the first request (ArduPilot answers NO_SPACE until its storage is ready)."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            self.conn.mav.mission_count_send(*self.target, len(self.items), mav.MAV_MISSION_TYPE_MISSION)
            msg = self.recv((*_REQUESTS, "MISSION_ACK"), 1.0)
            if msg is not None and msg.get_type() in _REQUESTS:
                return msg
            time.sleep(0.5)
        raise AssertionError(f"no request for item 0 within {timeout_s:g} s")

    def answer_until_ack(self, request, *, double_item_at: int | None = None, rally_at: int | None = None):
        """Answer requests until the MISSION_ACK; at ``double_item_at`` first send the item before
        it again and note what that got (within 1 s, before answering); at ``rally_at`` first send a
        rally point and note the answer with its mission type."""
        doubled = other = None
        while request is not None and request.get_type() in _REQUESTS:
            if rally_at is not None and request.seq == rally_at:
                other = self.rally_point_answer()
                rally_at = None
            if double_item_at is not None and request.seq == double_item_at:
                self.conn.mav.send(self.items[double_item_at - 1])
                doubled = self.recv(("MISSION_ACK",), 1.0)
                double_item_at = None
            self.conn.mav.send(self.items[request.seq])
            request = self.recv((*_REQUESTS, "MISSION_ACK"), 5.0)
            while request is not None and request.get_type() == "MISSION_ACK" and request.type == _INVALID_SEQUENCE:
                # Real ArduPilot just after boot asks some items twice: the second answer gets this.
                request = self.recv((*_REQUESTS, "MISSION_ACK"), 5.0)
        self.drain()
        return request, doubled, other

    def rally_point_answer(self) -> str:
        """Send one rally point; its MISSION_ACK as 'RESULT in TYPE' (or silence), within 1 s."""
        lat, lon = self.items[0].x, self.items[0].y
        self.conn.mav.mission_item_int_send(*self.target, 0, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                                            mav.MAV_CMD_NAV_RALLY_POINT, 0, 0, 0, 0, 0, 0, lat, lon, 5.0,
                                            mav.MAV_MISSION_TYPE_RALLY)
        ack = self.conn.recv_match(type="MISSION_ACK", blocking=True, timeout=1.0)
        if ack is None:
            return SILENCE
        kind = mav.enums["MAV_MISSION_TYPE"][ack.mission_type].name.removeprefix("MAV_MISSION_TYPE_")
        return f"{_result(ack)} in {kind}"

    def drain(self, quiet_s: float = 0.3) -> None:
        """Let late answers of the step before go by."""
        while self.conn.recv_match(type=["MISSION_ACK", *_REQUESTS], blocking=True, timeout=quiet_s) is not None:
            pass

    def download(self) -> int:
        """The whole list read back; its length."""
        self.conn.mav.mission_request_list_send(*self.target, mav.MAV_MISSION_TYPE_MISSION)
        count = self.recv(("MISSION_COUNT",), 5.0)
        assert count is not None, "no MISSION_COUNT"
        for seq in range(count.count):
            self.conn.mav.mission_request_int_send(*self.target, seq, mav.MAV_MISSION_TYPE_MISSION)
            assert self.recv(("MISSION_ITEM_INT",), 5.0) is not None, f"no item {seq}"
        self.conn.mav.mission_ack_send(*self.target, mav.MAV_MISSION_ACCEPTED, mav.MAV_MISSION_TYPE_MISSION)
        return count.count

    def count_only(self) -> None:
        """A download begun and ended at once (MISSION_COUNT answered with the GCS's ACK)."""
        self.conn.mav.mission_request_list_send(*self.target, mav.MAV_MISSION_TYPE_MISSION)
        assert self.recv(("MISSION_COUNT",), 5.0) is not None, "no MISSION_COUNT"
        self.conn.mav.mission_ack_send(*self.target, mav.MAV_MISSION_ACCEPTED, mav.MAV_MISSION_TYPE_MISSION)

    def last_item_again(self):
        self.conn.mav.send(self.items[-1])
        ack = self.recv(("MISSION_ACK",), 1.0)
        self.drain()
        return ack


def late_and_doubled_items(conn, home_lat_deg: float, home_lon_deg: float) -> dict[str, str]:
    """Run the exchange on ``conn`` (a pymavlink connection that has heard the vehicle's heartbeat);
    the answer to each step by name, as in EXPECTED."""
    ex = _Exchange(conn, home_lat_deg, home_lon_deg)
    said = {}
    ack, _, _ = ex.answer_until_ack(ex.send_count())
    said["upload"] = _result(ack)
    said["last_item_again"] = _result(ex.last_item_again())
    ex.download()
    said["after_download"] = _result(ex.last_item_again())
    ex.count_only()
    said["after_count_only"] = _result(ex.last_item_again())
    ack, doubled, other = ex.answer_until_ack(ex.send_count(), double_item_at=2, rally_at=1)
    said["doubled_item"] = _result(doubled)
    said["other_type_item"] = other
    said["second_upload"] = _result(ack)
    return said
