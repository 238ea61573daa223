"""Record scripted mission-protocol exchanges with a real ArduPilot SITL or PX4 SIH as tlogs, for
tests/sitl/test_exchange_replay.py to replay against the emulator.

    python tools/record_exchanges.py --autopilot px4 --out tests/data/traces

Needs the variables of sitl/real.py. Writes, per autopilot:
    AUTOPILOT-overlapping-downloads.tlog  one upload, then mission downloads that overlap: a second
        component's MISSION_REQUEST_LIST during the first one's download, the same component's
        MISSION_REQUEST_LIST again in the middle of its download, and a fence MISSION_REQUEST_LIST
        during a mission download; each ground-station message is followed by SETTLE_S of listening,
        so every answer in the log belongs to the message before it
    AUTOPILOT-overlapping-transfers.tlog  one upload, then a second component's upload during the
        first one's download, and its download and upload during the first one's upload
    ardupilot-current-after-upload.tlog   (ArduPilot) a fresh boot, an upload, SETTLE_CURRENT_S of
        MISSION_CURRENT, a read-back; a second upload, the same again; MISSION_SET_CURRENT 2 on the
        ground, the same again
    AUTOPILOT-ack-lost-then-upload.tlog   a whole download without its final MISSION_ACK, then an
        upload tried at ACK_LOST_PROBES_S after the download's last request, until it is taken
    AUTOPILOT-request-past-end.tlog       requests past the end of the mission (in a download, after
        it, legacy) and of the empty fence and rally lists
    AUTOPILOT-upload-during-download.tlog a second component uploads a longer list at other positions
        while the first downloads, which asks on to one past the old count
    AUTOPILOT-unknown-types.tlog          every mission message with mission_type 5, then a download;
        MISSION_CLEAR_ALL of MAV_MISSION_TYPE_ALL, then a download
    px4-set-current.tlog                  (PX4) MISSION_SET_CURRENT SET_CURRENT_TRIES times (at other
        points of PX4's second, SET_CURRENT_PHASE_S apart), each followed by listening until MISSION_CURRENT shows its seq and by a read-back; then an upload
        with another item flagged current, a read-back, and listening until MISSION_CURRENT shows it
Each tlog keeps both directions of the mission protocol, STATUSTEXT, MISSION_CURRENT and a heartbeat
every 2 s per sender.
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mav

from habc_mission import api
from habc_mission.scenario import resolve
from sitl import real

GCS_SYSTEM_ID = 255
FIRST_COMPONENT, SECOND_COMPONENT = 190, 191  # two ground-station components on one link
SETTLE_S = 0.5
SETTLE_CURRENT_S = 3.0
KEPT_TYPES = {
    "HEARTBEAT", "MISSION_COUNT", "MISSION_REQUEST", "MISSION_REQUEST_INT", "MISSION_ITEM",
    "MISSION_ITEM_INT", "MISSION_ACK", "MISSION_REQUEST_LIST", "MISSION_CURRENT", "STATUSTEXT",
}
HEARTBEAT_PERIOD_S = 2.0
MISSION, FENCE = mav.MAV_MISSION_TYPE_MISSION, mav.MAV_MISSION_TYPE_FENCE
REL = mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT


class Recorder:
    """A pymavlink link that logs what it sends and what it keeps of what it hears as a tlog."""

    def __init__(self, connection: str, tlog: Path) -> None:
        self.conn = mavutil.mavlink_connection(connection, source_system=GCS_SYSTEM_ID,
                                               source_component=FIRST_COMPONENT, dialect="ardupilotmega")
        self.sink = tlog.open("wb")
        self.last_heartbeat_s: dict[int, float] = {}
        self.target = (1, 1)
        self.heard: list = []  # what the last listen kept
        self.last_request_s = 0.0  # when the ground station last asked for an item (time.monotonic)

    def close(self) -> None:
        self.sink.close()
        self.conn.close()

    def _log(self, buf: bytes) -> None:
        self.sink.write(int(time.time() * 1e6).to_bytes(8, "big") + bytes(buf))

    def send(self, msg, component: int = FIRST_COMPONENT) -> None:
        self.conn.mav.srcComponent = component
        self.conn.mav.send(msg)
        self._log(msg.get_msgbuf())

    def heartbeat(self) -> None:
        self.send(mav.MAVLink_heartbeat_message(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3))

    def listen(self, seconds: float, until=None):
        """Log what arrives for ``seconds`` (or until ``until(msg)``); the message that ended it."""
        deadline = time.monotonic() + seconds
        next_heartbeat = time.monotonic()
        self.heard = []
        while (left := deadline - time.monotonic()) > 0:
            if time.monotonic() >= next_heartbeat:
                self.heartbeat()
                next_heartbeat = time.monotonic() + 1.0
            msg = self.conn.recv_match(blocking=True, timeout=min(left, 0.2))
            if msg is None or msg.get_type() not in KEPT_TYPES:
                continue
            if msg.get_type() == "HEARTBEAT":
                src = msg.get_srcSystem()
                if msg._timestamp < self.last_heartbeat_s.get(src, -1e9) + HEARTBEAT_PERIOD_S:
                    continue
                self.last_heartbeat_s[src] = msg._timestamp
            self._log(msg.get_msgbuf())
            self.heard.append(msg)
            if until is not None and until(msg):
                return msg
        return None

    def wait_vehicle(self, timeout_s: float = 60.0) -> None:
        hb = self.listen(timeout_s, until=lambda m: m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1
                         and m.type != mav.MAV_TYPE_GCS)
        if hb is None:
            raise RuntimeError("no heartbeat from the vehicle")
        self.target = (hb.get_srcSystem(), 1)

    def step(self, msg, component: int = FIRST_COMPONENT) -> list:
        """Send ``msg`` and listen SETTLE_S; what the vehicle said."""
        if msg.get_type() in ("MISSION_REQUEST", "MISSION_REQUEST_INT"):
            self.last_request_s = time.monotonic()
        self.send(msg, component)
        self.listen(SETTLE_S)
        return self.heard

    # -- messages ------------------------------------------------------------------------------------
    def request_list(self, mission_type: int = MISSION):
        return mav.MAVLink_mission_request_list_message(*self.target, mission_type)

    def request(self, seq: int, mission_type: int = MISSION):
        return mav.MAVLink_mission_request_int_message(*self.target, seq, mission_type)

    def ack(self, mission_type: int = MISSION):
        return mav.MAVLink_mission_ack_message(*self.target, mav.MAV_MISSION_ACCEPTED, mission_type)

    def upload(self, items, timeout_s: float = 30.0) -> int:
        """MISSION_COUNT (again each second until the first request: ArduPilot answers NO_SPACE
        until its storage is ready), each requested item; the vehicle's MISSION_ACK type."""
        deadline = time.monotonic() + timeout_s
        is_answer = lambda m: m.get_type() in ("MISSION_REQUEST", "MISSION_REQUEST_INT", "MISSION_ACK")  # noqa: E731
        while time.monotonic() < deadline:
            self.send(mav.MAVLink_mission_count_message(*self.target, len(items), MISSION))
            answer = self.listen(1.0, until=is_answer)
            while answer is not None and answer.get_type() != "MISSION_ACK":
                item = items[answer.seq]
                self.send(mav.MAVLink_mission_item_int_message(*self.target, *item))
                answer = self.listen(5.0, until=is_answer)
            if answer is not None and answer.type == mav.MAV_MISSION_ACCEPTED:
                return answer.type
            time.sleep(1.0)
        raise RuntimeError("the vehicle did not accept the upload")

    def download(self, count: int) -> None:
        """A whole download of ``count`` items, step by step."""
        self.step(self.request_list())
        for seq in range(count):
            self.step(self.request(seq))
        self.step(self.ack())


def mission(home, autopilot: str, legs: int = 2, spacing: int = 1) -> list[tuple]:
    """MISSION_ITEM_INT fields after the target: takeoff and ``legs`` waypoints ``spacing`` times
    (5e-6, 3e-6) degrees apart (ArduPilot: home first)."""
    lat7, lon7 = round(home[0] * 1e7), round(home[1] * 1e7)

    def item(seq, frame, command, x, y, z, current=0):
        return (seq, frame, command, current, 1, 0.0, 0.0, 0.0, 0.0, x, y, z, MISSION)

    body = [(REL, mav.MAV_CMD_NAV_TAKEOFF, lat7, lon7, 5.0)]
    body += [(REL, mav.MAV_CMD_NAV_WAYPOINT, lat7 + 50 * k * spacing, lon7 + 30 * k * spacing, 5.0)
             for k in range(1, legs + 1)]
    if autopilot == "ardupilot":
        body = [(mav.MAV_FRAME_GLOBAL_INT, mav.MAV_CMD_NAV_WAYPOINT, lat7, lon7, home[2])] + body
    return [item(seq, *fields, current=int(seq == 0)) for seq, fields in enumerate(body)]


def uploaded_mission(rec: Recorder, home, autopilot: str, legs: int = 2) -> list[tuple]:
    """Upload ``mission`` and listen SETTLE_S after its MISSION_ACK; its items."""
    items = mission(home, autopilot, legs)
    rec.upload(items)
    rec.listen(SETTLE_S)
    return items


def overlapping_downloads(rec: Recorder, home, autopilot: str) -> None:
    items = uploaded_mission(rec, home, autopilot)
    a, b = FIRST_COMPONENT, SECOND_COMPONENT
    # a second component asks for the list while the first is downloading it
    rec.step(rec.request_list(), a)
    rec.step(rec.request(0), a)
    rec.step(rec.request_list(), b)
    rec.step(rec.request(1), a)
    for seq in range(len(items)):
        rec.step(rec.request(seq), b)
    rec.step(rec.ack(), b)
    rec.step(rec.request(2), a)
    rec.step(rec.ack(), a)
    # the same component asks for the list again in the middle of its download
    rec.step(rec.request_list(), a)
    rec.step(rec.request(0), a)
    rec.step(rec.request(1), a)
    rec.step(rec.request_list(), a)
    rec.step(rec.request(2), a)
    rec.step(rec.request(0), a)
    rec.step(rec.ack(), a)
    # the fence list asked for during a mission download
    rec.step(rec.request_list(), a)
    rec.step(rec.request_list(FENCE), a)
    rec.step(rec.request(0), a)
    rec.step(rec.ack(), a)
    # and a whole download after it all, to show the vehicle serves downloads again
    rec.download(len(items))


def item_message(rec: Recorder, fields: tuple):
    return mav.MAVLink_mission_item_int_message(*rec.target, *fields)


def overlapping_transfers(rec: Recorder, home, autopilot: str) -> None:
    items = uploaded_mission(rec, home, autopilot)
    a, b = FIRST_COMPONENT, SECOND_COMPONENT
    count = mav.MAVLink_mission_count_message(*rec.target, len(items), MISSION)
    # a second component uploads while the first downloads (the same items: the list stays as it was)
    rec.step(rec.request_list(), a)
    rec.step(rec.request(0), a)
    rec.step(count, b)
    for fields in items:
        rec.step(item_message(rec, fields), b)
    for seq in range(1, len(items)):
        rec.step(rec.request(seq), a)
    rec.step(rec.ack(), a)
    # and downloads, then uploads, while the first one uploads
    rec.step(count, a)
    rec.step(item_message(rec, items[0]), a)
    rec.step(rec.request_list(), b)
    rec.step(count, b)
    for fields in items[1:]:
        rec.step(item_message(rec, fields), a)
    rec.download(len(items))


def current_after_upload(rec: Recorder, home, autopilot: str) -> None:
    """ArduPilot streams MISSION_CURRENT once asked (MAV_CMD_SET_MESSAGE_INTERVAL)."""
    rec.send(mav.MAVLink_command_long_message(*rec.target, mav.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                              mav.MAVLINK_MSG_ID_MISSION_CURRENT, 500_000, 0, 0, 0, 0, 0))
    rec.listen(SETTLE_CURRENT_S)
    for legs in (2, 3):
        items = uploaded_mission(rec, home, autopilot, legs)
        rec.listen(SETTLE_CURRENT_S)
        rec.download(len(items))
        rec.listen(SETTLE_CURRENT_S)
    rec.send(mav.MAVLink_mission_set_current_message(*rec.target, 2))
    rec.listen(SETTLE_CURRENT_S)
    rec.download(len(items))
    rec.listen(SETTLE_CURRENT_S)


SET_CURRENT_TRIES = 6
SET_CURRENT_WAIT_S = 2.0  # longer than PX4's 1 Hz MISSION_CURRENT (mavlink_mission.h _slow_rate_limiter)
SET_CURRENT_PHASE_S = 0.17  # each try waits this much longer first: the tries fall at other points of that second


def set_current(rec: Recorder, home, autopilot: str) -> None:
    """How soon MISSION_CURRENT confirms a MISSION_SET_CURRENT (PX4 sends it at once only when the
    navigator's mission result differs from what the set-current already stored,
    mavlink_mission.cpp:163, :501-509; else at 1 Hz), what a read-back flags current then, and the
    same for an upload whose items flag another one current (:1235, :1256)."""
    items = uploaded_mission(rec, home, autopilot, legs=3)
    shows = lambda seq: lambda m: m.get_type() == "MISSION_CURRENT" and m.seq == seq  # noqa: E731
    for k in range(SET_CURRENT_TRIES):
        seq = 2 if k % 2 == 0 else 1
        rec.listen(k * SET_CURRENT_PHASE_S)
        rec.send(mav.MAVLink_mission_set_current_message(*rec.target, seq))
        rec.listen(SET_CURRENT_WAIT_S, until=shows(seq))
        rec.download(len(items))
    new = [fields[:3] + (int(fields[0] == 3),) + fields[4:] for fields in mission(home, autopilot, legs=3, spacing=2)]
    rec.upload(new)
    rec.download(len(new))
    rec.listen(SET_CURRENT_WAIT_S, until=shows(3))


def _asked_for_an_item(answers) -> bool:
    return any(m.get_type() in ("MISSION_REQUEST", "MISSION_REQUEST_INT") for m in answers)


# When the upload after a download whose final ACK was lost is tried, in seconds after that
# download's last request: twice within PX4's 5 s protocol timeout, once after it.
ACK_LOST_PROBES_S = (0.5, 3.0, 6.5)


def ack_lost_then_upload(rec: Recorder, home, autopilot: str) -> None:
    """A whole download whose final MISSION_ACK the vehicle never gets, then an upload of another
    list: MISSION_COUNT at each of ACK_LOST_PROBES_S until the vehicle asks for item 0, then the
    items, then a download of what it stores."""
    items = uploaded_mission(rec, home, autopilot)
    rec.step(rec.request_list())
    for seq in range(len(items)):
        rec.step(rec.request(seq))
    new = mission(home, autopilot, legs=3)
    count = mav.MAVLink_mission_count_message(*rec.target, len(new), MISSION)
    for probe_s in ACK_LOST_PROBES_S:
        rec.listen(max(0.0, rec.last_request_s + probe_s - time.monotonic()))
        if _asked_for_an_item(rec.step(count)):
            break
    else:
        raise RuntimeError("the vehicle never asked for the upload's items")
    for fields in new:
        rec.step(item_message(rec, fields))
    rec.download(len(new))


def request_past_end(rec: Recorder, home, autopilot: str) -> None:
    """Requests for items past the end: within a download, after its ACK, in the legacy
    MISSION_REQUEST, and of the (empty) fence and rally lists without a list asked for."""
    items = uploaded_mission(rec, home, autopilot)
    n = len(items)
    rec.step(rec.request_list())
    for seq in range(n):
        rec.step(rec.request(seq))
    rec.step(rec.request(n))
    rec.step(rec.request(n + 3))
    rec.step(rec.ack())
    rec.step(rec.request(n))
    rec.step(mav.MAVLink_mission_request_message(*rec.target, n, MISSION))
    for kind in (FENCE, mav.MAV_MISSION_TYPE_RALLY):
        rec.step(rec.request(0, kind))
    rec.download(n)


def upload_during_download(rec: Recorder, home, autopilot: str) -> None:
    """A second component uploads a longer list, at other positions, while the first downloads:
    which list the first one's later requests are served from (and one past the old count)."""
    items = uploaded_mission(rec, home, autopilot)
    new = mission(home, autopilot, legs=3, spacing=2)
    a, b = FIRST_COMPONENT, SECOND_COMPONENT
    rec.step(rec.request_list(), a)
    rec.step(rec.request(0), a)
    rec.step(mav.MAVLink_mission_count_message(*rec.target, len(new), MISSION), b)
    for fields in new:
        rec.step(item_message(rec, fields), b)
    for seq in range(1, len(items) + 1):
        rec.step(rec.request(seq), a)
    rec.step(rec.ack(), a)
    rec.download(len(new))


UNKNOWN_TYPE = 5  # no MAV_MISSION_TYPE has this value


def unknown_types(rec: Recorder, home, autopilot: str) -> None:
    """Each mission message with a mission_type neither autopilot has, then a download to show the
    mission is still served; MISSION_CLEAR_ALL of MAV_MISSION_TYPE_ALL and a download after it."""
    items = uploaded_mission(rec, home, autopilot)
    odd = UNKNOWN_TYPE
    rec.step(rec.request_list(odd))
    rec.step(rec.request(0, odd))
    rec.step(rec.ack(odd))
    rec.step(mav.MAVLink_mission_count_message(*rec.target, 1, odd))
    rec.step(item_message(rec, items[0][:-1] + (odd,)))
    rec.step(mav.MAVLink_mission_clear_all_message(*rec.target, odd))
    rec.download(len(items))
    rec.step(mav.MAVLink_mission_clear_all_message(*rec.target, mav.MAV_MISSION_TYPE_ALL))
    rec.download(len(items))


EXCHANGES = {"overlapping-downloads": overlapping_downloads, "overlapping-transfers": overlapping_transfers,
             "current-after-upload": current_after_upload, "ack-lost-then-upload": ack_lost_then_upload,
             "request-past-end": request_past_end, "upload-during-download": upload_during_download,
             "unknown-types": unknown_types, "set-current": set_current}
ONLY = {"current-after-upload": ("ardupilot",), "set-current": ("px4",)}


def case1_home() -> tuple[float, float, float, float]:
    scenario, case = resolve("case1")
    return api.home_at(scenario, case.start)


def record(autopilot: str, name: str, out: Path) -> Path:
    path = out / f"{autopilot}-{name}.tlog"
    home = case1_home()
    with real.start(autopilot, home) as sitl:
        rec = Recorder(sitl.connection, path)
        try:
            rec.wait_vehicle()
            rec.listen(5.0)  # past the boot's first seconds (PX4's dataman, ArduPilot's storage)
            EXCHANGES[name](rec, home, autopilot)
        finally:
            rec.close()
    return path


def main(argv: list[str] | None = None) -> int:
    parser = real.recorder_arguments(__doc__.splitlines()[0])
    parser.add_argument("--only", choices=sorted(EXCHANGES), action="append")
    args = parser.parse_args(argv)
    if not real.ready_to_record("record_exchanges", args):
        return 2
    for name in args.only or sorted(EXCHANGES):
        if args.autopilot in ONLY.get(name, real.AUTOPILOTS):
            print(record(args.autopilot, name, args.out), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
