"""A scripted MAVLink peer for protocol edge cases the real emulator does not produce on demand
(duplicated and re-sent requests, a dropped MISSION_COUNT, a refused item, a refused arm).

It listens on UDP 127.0.0.1:<free port>; the client connects with ``udpout:127.0.0.1:<port>``.
"""
from __future__ import annotations

import os
import threading
import time
from dataclasses import dataclass, field

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import ardupilotmega as mav  # noqa: E402


@dataclass
class Script:
    autopilot: int = mav.MAV_AUTOPILOT_ARDUPILOTMEGA
    heartbeat: bool = True
    legacy_requests: bool = True  # MISSION_REQUEST instead of MISSION_REQUEST_INT
    duplicate_requests: bool = False  # every request twice, and item k-1 re-requested after k
    drop_counts: int = 0  # ignore the first N MISSION_COUNT
    reject_item: int | None = None
    reject_result: int = mav.MAV_MISSION_UNSUPPORTED_FRAME
    ardupilot_download: bool = True  # frame 6 comes back as 3, item 0 becomes home
    empty_downloads: int = 0  # answer the first N MISSION_REQUEST_LIST with count 0
    acks_before_count: int = 0  # N MISSION_ACK(ACCEPTED) before each count (PX4 re-acking repeated last items)
    command_results: dict[int, list[int]] = field(default_factory=dict)  # command -> results in order
    refusal_text: str = "PreArm: Need Position Estimate"
    drop_final_acks: int = 0  # complete the upload but lose its MISSION_ACK
    # ArduPilot answers an item outside an upload with MAV_MISSION_ERROR (GCS_Common.cpp:940) and a
    # doubled item within one with MAV_MISSION_INVALID_SEQUENCE (MissionItemProtocol.cpp:248); None: silence.
    answer_item_outside_upload: int | None = None
    answer_doubled_item: int | None = None
    drop_commands: int = 0  # ignore the first N COMMAND_LONG (the client must resend)
    silent_downloads: bool = False  # never answer MISSION_REQUEST_LIST
    signing_key: bytes | None = None  # sign, and drop unsigned or wrongly signed messages
    # PX4 busy with another's transfer: the first N MISSION_COUNT get MISSION_ACK(ERROR) sent to
    # that transfer's partner, this component (mavlink_mission.cpp:1012-1018)
    busy_counts: int = 0
    busy_partner_component: int = 191


class FakeVehicle:
    def __init__(self, script: Script | None = None):
        self.script = script or Script()
        self.conn = mavutil.mavlink_connection("udpin:127.0.0.1:0", source_system=1, source_component=1)
        self.port = self.conn.port.getsockname()[1]
        if self.script.signing_key is not None:
            self.conn.setup_signing(self.script.signing_key, sign_outgoing=True,
                                    allow_unsigned_callback=lambda mav, msg_id: False)
        self.missions: dict[int, list] = {0: [], 1: [], 2: []}
        self.received_counts = 0
        self.request_lists = 0
        self.commands: list = []
        self._upload: dict | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    @property
    def url(self) -> str:
        return f"udpout:127.0.0.1:{self.port}"

    def __enter__(self):
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join(timeout=2)
        self.conn.close()

    def _send(self, msg) -> None:
        self.conn.mav.send(msg)  # udpin answers every client it has heard from

    def _run(self) -> None:
        next_hb = 0.0
        while not self._stop.is_set():
            now = time.monotonic()
            if self.script.heartbeat and now >= next_hb:
                next_hb = now + 0.2
                self._send(self.conn.mav.heartbeat_encode(
                    mav.MAV_TYPE_QUADROTOR, self.script.autopilot,
                    mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 0, mav.MAV_STATE_STANDBY))
            msg = self.conn.recv_match(blocking=True, timeout=0.05)
            if msg is not None and msg.get_type() != "BAD_DATA":
                self._handle(msg)

    def _request(self, seq: int, mission_type: int) -> None:
        for _ in range(2 if self.script.duplicate_requests else 1):
            if self.script.legacy_requests:
                self._send(self.conn.mav.mission_request_encode(255, 190, seq, mission_type))
            else:
                self._send(self.conn.mav.mission_request_int_encode(255, 190, seq, mission_type))

    def _handle(self, msg) -> None:
        kind = msg.get_type()
        s = self.script
        if kind == "MISSION_COUNT":
            self.received_counts += 1
            if self.received_counts <= s.drop_counts:
                return
            if self.received_counts <= s.drop_counts + s.busy_counts:
                self._send(self.conn.mav.statustext_encode(mav.MAV_SEVERITY_CRITICAL, b"WPM: IGN MISSION_COUNT: Busy"))
                self._send(self.conn.mav.mission_ack_encode(255, s.busy_partner_component, mav.MAV_MISSION_ERROR,
                                                            msg.mission_type))
                return
            self._upload = {"type": msg.mission_type, "count": msg.count, "items": {}}
            if msg.count == 0:
                self.missions[msg.mission_type] = []
                self._send(self.conn.mav.mission_ack_encode(255, 190, mav.MAV_MISSION_ACCEPTED,
                                                            msg.mission_type))
                return
            self._request(0, msg.mission_type)
        elif kind in ("MISSION_ITEM_INT", "MISSION_ITEM") and self._upload is None:
            if s.answer_item_outside_upload is not None:
                self._send(self.conn.mav.mission_ack_encode(255, 190, s.answer_item_outside_upload, msg.mission_type))
        elif kind in ("MISSION_ITEM_INT", "MISSION_ITEM"):
            up = self._upload
            if s.reject_item is not None and msg.seq == s.reject_item:
                self._upload = None
                self._send(self.conn.mav.mission_ack_encode(255, 190, s.reject_result, up["type"]))
                return
            first_time = msg.seq not in up["items"]
            up["items"][msg.seq] = msg
            nxt = msg.seq + 1
            if not first_time:  # a duplicate answer: the next request already went out
                if s.answer_doubled_item is not None:
                    self._send(self.conn.mav.mission_ack_encode(255, 190, s.answer_doubled_item, up["type"]))
                return
            if len(up["items"]) == up["count"]:
                self.missions[up["type"]] = [up["items"][i] for i in range(up["count"])]
                self._upload = None
                if s.drop_final_acks > 0:
                    s.drop_final_acks -= 1
                    return
                self._send(self.conn.mav.mission_ack_encode(255, 190, mav.MAV_MISSION_ACCEPTED, up["type"]))
                return
            if s.duplicate_requests and msg.seq > 0 and msg.seq % 3 == 0:
                self._request(msg.seq - 1, up["type"])  # an out-of-order, already answered request
            self._request(nxt, up["type"])
        elif kind == "MISSION_REQUEST_LIST":
            self.request_lists += 1
            if s.silent_downloads:
                return
            for _ in range(s.acks_before_count):
                self._send(self.conn.mav.mission_ack_encode(255, 190, mav.MAV_MISSION_ACCEPTED, msg.mission_type))
            count = len(self.missions[msg.mission_type])
            if s.empty_downloads > 0:
                s.empty_downloads -= 1
                count = 0
            self._send(self.conn.mav.mission_count_encode(255, 190, count, msg.mission_type))
        elif kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            items = self.missions[msg.mission_type]
            if msg.seq >= len(items):
                return
            it = items[msg.seq]
            frame, x, y = it.frame, it.x, it.y
            params = (it.param1, it.param2, it.param3, it.param4)
            if s.ardupilot_download and msg.mission_type == 0:
                if frame == mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT:
                    frame = mav.MAV_FRAME_GLOBAL_RELATIVE_ALT
                if msg.seq == 0:
                    x, y = -353632610, 1491652300
                if it.command == mav.MAV_CMD_NAV_WAYPOINT:  # Copter keeps only the hold time
                    params = (float(int(it.param1)), 0.0, 0.0, 0.0)
            autocontinue = it.autocontinue if msg.mission_type == 0 or not s.ardupilot_download else 0
            self._send(self.conn.mav.mission_item_int_encode(
                255, 190, it.seq, frame, it.command, 0, autocontinue, *params, x, y, it.z, msg.mission_type))
        elif kind == "COMMAND_LONG":
            self.commands.append(msg)
            if s.drop_commands > 0:
                s.drop_commands -= 1
                return
            results = s.command_results.get(msg.command)
            result = results.pop(0) if results else mav.MAV_RESULT_ACCEPTED
            if result != mav.MAV_RESULT_ACCEPTED:
                self._send(self.conn.mav.statustext_encode(mav.MAV_SEVERITY_CRITICAL,
                                                           s.refusal_text.encode()))
            self._send(self.conn.mav.command_ack_encode(msg.command, result))
