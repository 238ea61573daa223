"""One way to reach an autopilot: a pymavlink connection string in, a :class:`MavlinkClient` out.

    connect(conn_str, *, timeout_s=10.0, signing_key=None) -> MavlinkClient

The client behaves like a ground station: it waits for the autopilot's HEARTBEAT (component 1, not a
GCS), detects ArduPilot or PX4 from the heartbeat's ``autopilot`` field, sends its own GCS HEARTBEAT at
1 Hz of vehicle time from a background thread (faster against a sped-up simulator, whose GCS-loss
failsafe counts vehicle seconds), and runs one receive thread that hands every message to the waiters
registered with :meth:`MavlinkClient.listen` (so no message is lost between two waits). During an
upload it answers the vehicle's item requests itself, from the bytes (:meth:`MavlinkClient.answering`).

Connection strings are pymavlink's: ``udp:HOST:PORT`` / ``udpin:HOST:PORT`` (listen),
``udpout:HOST:PORT`` (send first), ``tcp:HOST:PORT`` (connect), ``tcpin:HOST:PORT`` (listen), or a
serial device with an optional baud rate (``/dev/ttyACM0,115200``, ``COM3,57600``).

MAVLink 2 signing: ``signing_key`` is the 32-byte secret; :func:`signing_key_from_file` derives it as
MAVProxy's ``signing setup`` does, SHA-256 of the passphrase the file holds.
"""
from __future__ import annotations

import collections
import contextlib
import os
import queue
import struct
import threading
import time
from pathlib import Path
from typing import Callable, Iterable, Iterator, Protocol

from mavwire import endpoints, frames, signing
from mavwire.endpoints import Endpoint

from .. import validate
from ..errors import InputError, LinkError, LinkTimeout

os.environ.setdefault("MAVLINK20", "1")  # pymavlink picks the wire protocol from the environment
from pymavlink import mavutil  # noqa: E402  (must follow MAVLINK20)
from pymavlink.dialects.v20 import ardupilotmega as mavlink2  # noqa: E402

ARDUPILOT = "ardupilot"
PX4 = "px4"

GCS_SYSTEM_ID = 255
GCS_COMPONENT_ID = mavlink2.MAV_COMP_ID_MISSIONPLANNER  # 190, what QGroundControl and MAVProxy use
AUTOPILOT_COMPONENT_ID = mavlink2.MAV_COMP_ID_AUTOPILOT1

HEARTBEAT_PERIOD_S = 1.0  # of vehicle time (faster against a sped-up simulator)
MAX_TIME_RATE = 100.0
RATE_WINDOW_S = 0.5
STATUSTEXT_KEEP = 50

# ArduPilot Copter custom_mode numbers (ArduCopter/mode.h).
ARDUPILOT_COPTER_MODES = {
    "STABILIZE": 0, "ACRO": 1, "ALT_HOLD": 2, "AUTO": 3, "GUIDED": 4, "LOITER": 5, "RTL": 6,
    "CIRCLE": 7, "LAND": 9, "DRIFT": 11, "SPORT": 13, "FLIP": 14, "AUTOTUNE": 15, "POSHOLD": 16,
    "BRAKE": 17, "THROW": 18, "AVOID_ADSB": 19, "GUIDED_NOGPS": 20, "SMART_RTL": 21,
}
# PX4 (main_mode, sub_mode); custom_mode = main << 16 | sub << 24 (px4_custom_mode.h).
PX4_MODES = {
    "MANUAL": (1, 0), "ALTCTL": (2, 0), "POSCTL": (3, 0), "AUTO.READY": (4, 1),
    "AUTO.TAKEOFF": (4, 2), "AUTO.LOITER": (4, 3), "AUTO.MISSION": (4, 4), "AUTO.RTL": (4, 5),
    "AUTO.LAND": (4, 6), "AUTO.PRECLAND": (4, 9), "ACRO": (5, 0), "OFFBOARD": (6, 0),
    "STABILIZED": (7, 0),
}
# What the flight code asks for, per autopilot (PX4 has no BRAKE: HOLD is AUTO.LOITER).
MODE_ROLES = {
    ARDUPILOT: {"guided": "GUIDED", "auto": "AUTO", "loiter": "LOITER", "brake": "BRAKE",
                "rtl": "RTL", "land": "LAND"},
    PX4: {"guided": "AUTO.LOITER", "auto": "AUTO.MISSION", "loiter": "AUTO.LOITER",
          "brake": "AUTO.LOITER", "rtl": "AUTO.RTL", "land": "AUTO.LAND"},
}

def parse_connection(conn_str: str) -> Endpoint:
    """Check a pymavlink connection string; InputError (one line) names what is wrong with it."""
    if not isinstance(conn_str, str):
        raise InputError(f"connection {validate.show(conn_str)}: expected a connection string such as tcp:127.0.0.1:5760")
    try:
        endpoint = endpoints.parse_connection(conn_str.strip())
    except endpoints.ConnectionStringError as error:
        raise InputError(str(error)) from None
    if endpoint.ipv6:  # mavutil splits HOST:PORT at every colon
        raise InputError(f"connection string {conn_str!r}: pymavlink cannot open an IPv6 address; "
                         "use IPv4 or a host name")
    return endpoint


# The 32-byte MAVLink 2 secret key as MAVProxy derives it: SHA-256 of the passphrase.
signing_key_from_passphrase = signing.key_from_passphrase


def signing_key_from_file(path: str | Path) -> bytes:
    """Read a passphrase (first line, stripped) from ``path`` and derive the signing key."""
    try:
        return signing.key_from_file(path)
    except ValueError as error:
        raise InputError(str(error)) from None


def encode_mode(autopilot: str, name: str) -> tuple[int, int, int]:
    """DO_SET_MODE params (base_mode, param2, param3) for a mode ``name`` of ``autopilot``."""
    flag = mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    if autopilot == PX4:
        if name not in PX4_MODES:
            raise InputError(f"unknown PX4 mode {name!r} (valid: {', '.join(PX4_MODES)})")
        main, sub = PX4_MODES[name]
        return flag, main, sub
    if name not in ARDUPILOT_COPTER_MODES:
        raise InputError(f"unknown ArduPilot mode {name!r} (valid: {', '.join(ARDUPILOT_COPTER_MODES)})")
    return flag, ARDUPILOT_COPTER_MODES[name], 0


def decode_mode(autopilot: str, custom_mode: int) -> str:
    """The mode name for a HEARTBEAT ``custom_mode`` (``"MODE(n)"`` when unknown)."""
    if autopilot == PX4:
        main, sub = (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
        for name, pair in PX4_MODES.items():
            if pair == (main, sub):
                return name
        for name, pair in PX4_MODES.items():
            if main != 4 and pair[0] == main:
                return name
        return f"MODE({main}.{sub})"
    for name, number in ARDUPILOT_COPTER_MODES.items():
        if number == custom_mode:
            return name
    return f"MODE({custom_mode})"


def is_stale(msg, previous) -> bool:
    """True if ``msg`` is not newer than ``previous`` by MAVLink packet sequence (8-bit, wrapping):
    a duplicate or a reordered packet from the same sender."""
    if previous is None:
        return False
    ahead = (msg.get_seq() - previous.get_seq()) % 256
    return ahead == 0 or ahead > 128


def autopilot_from_heartbeat(autopilot_field: int) -> str:
    return PX4 if autopilot_field == mavlink2.MAV_AUTOPILOT_PX4 else ARDUPILOT


class Subscription:
    """A callback for messages of some types (see MavlinkClient.subscribe)."""

    def __init__(self, types: frozenset[str], predicate, callback):
        self.types = types
        self.predicate = predicate
        self.callback = callback

    def offer(self, msg) -> None:
        if msg.get_type() in self.types and self.predicate(msg):
            self.callback(msg)


class Inbox:
    """Messages of some types that arrived after the inbox was opened (see MavlinkClient.listen)."""

    def __init__(self, client: "MavlinkClient", types: frozenset[str], predicate):
        self._client = client
        self.types = types
        self.predicate = predicate
        self._queue: queue.Queue = queue.Queue()

    def offer(self, msg) -> None:
        if msg.get_type() in self.types and (self.predicate is None or self.predicate(msg)):
            self._queue.put(msg)

    def get(self, timeout_s: float, what: str = "answer"):
        """The next message; LinkTimeout after ``timeout_s`` (or LinkError if the link died)."""
        deadline = time.monotonic() + timeout_s
        while True:
            remaining = deadline - time.monotonic()
            try:
                return self._queue.get(timeout=max(0.0, min(remaining, 0.2)))
            except queue.Empty:
                pass
            self._client.raise_if_dead()
            if time.monotonic() >= deadline:
                raise LinkTimeout(f"no {what} from {self._client.endpoint.text} within {timeout_s:g} s")


class Tlog:
    """A telemetry log of both directions, as MAVProxy and QGroundControl write it: each message's
    bytes after a big-endian uint64 of wall-clock microseconds. ``mavlogdump.py`` reads it."""

    def __init__(self, path: str | Path):
        try:
            self._file = open(path, "wb")
        except OSError as error:
            raise InputError(f"--tlog {path}: cannot write: {error.strerror or error}") from None
        self._lock = threading.Lock()

    def write(self, msg) -> None:
        buf = msg.get_msgbuf()
        if buf:
            self.write_frame(bytes(buf))

    def write_frame(self, frame: bytes) -> None:
        stamp = struct.pack(">Q", int(time.time() * 1e6))
        with self._lock:
            if not self._file.closed:
                self._file.write(stamp + frame)

    def close(self) -> None:
        with self._lock:
            self._file.close()


class MavlinkClient:
    """A ground-station link to one autopilot (pymavlink). Build it with :func:`connect`."""

    def __init__(self, endpoint: Endpoint, conn, *, signing_key: bytes | None = None,
                 target_system: int | None = None, tlog: "Tlog | None" = None):
        self.endpoint = endpoint
        self.tlog = tlog
        self._wanted_system = target_system
        self.conn = conn
        self.signing_key = signing_key
        self.target_system = 0
        self.target_component = AUTOPILOT_COMPONENT_ID
        self.autopilot = ARDUPILOT
        self.last_heartbeat = None
        self.last_heartbeat_monotonic = 0.0
        self.vehicle_time_rate = 1.0  # vehicle seconds per wall second (see _track_time_rate)
        self._rate_base: tuple[float, int] | None = None
        self.latest: dict[str, object] = {}
        self._send_lock = threading.Lock()
        self._inbox_lock = threading.Lock()
        self._inboxes: list[Inbox] = []
        self._statustexts: collections.deque = collections.deque(maxlen=STATUSTEXT_KEEP)
        self._statustext_count = 0
        self._stop = threading.Event()
        self._dead: BaseException | None = None
        self._responder: Responder | None = None  # see answering()
        self._held = b""  # the start of a frame whose rest has not arrived (while answering)
        self._rx_thread = threading.Thread(target=self._receive_loop, name="habc-link-rx", daemon=True)
        self._hb_thread = threading.Thread(target=self._heartbeat_loop, name="habc-link-hb", daemon=True)
        # One mission transfer at a time on a link (the protocol has no transfer id).
        self.transfer_lock = threading.RLock()
        # Items of each mission type the vehicle takes at most, once it said so: ArduPilot (and the
        # emulator) refuse a longer upload with NO_SPACE and STATUSTEXT "Only N items are supported"
        # (link.mission_protocol.upload learns it there and refuses the next longer one unsent).
        self.mission_capacity: dict[int, int] = {}

    # ----- lifecycle
    def start(self) -> None:
        self._rx_thread.start()
        self._hb_thread.start()

    def close(self) -> None:
        self._stop.set()
        for thread in (self._rx_thread, self._hb_thread):
            if thread.is_alive() and thread is not threading.current_thread():
                thread.join(timeout=1.0)
        with contextlib.suppress(Exception):
            self.conn.close()
        if self.tlog is not None:
            self.tlog.close()

    def __enter__(self) -> "MavlinkClient":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def raise_if_dead(self) -> None:
        if self._dead is not None:
            raise LinkError(f"link {self.endpoint.text} failed: {self._dead}")

    # ----- sending
    def send(self, msg) -> None:
        """Send one pymavlink message object (signed when a key is set)."""
        self.raise_if_dead()
        with self._send_lock:
            try:
                self.conn.mav.send(msg)
            except OSError as error:
                raise LinkError(f"link {self.endpoint.text}: send failed: {error}") from None
            if self.tlog is not None:
                self.tlog.write(msg)

    @property
    def is_signed(self) -> bool:
        """True if pymavlink signs what we send or checks signatures on what we receive: our key,
        or one set up on a connection we were handed (MAVProxy's ``signing`` module)."""
        state = self.conn.mav.signing
        return bool(state.sign_outgoing or state.secret_key is not None)

    def send_template(self, template: frames.FrameTemplate) -> None:
        """Send a frame made from ``template`` (built for this link's source ids: see
        :meth:`frame_template`) with our next packet sequence: about a microsecond, where packing
        a pymavlink message takes ~30."""
        if self.is_signed:
            raise LinkError("send_template cannot sign: use send() on a signed link")
        self.raise_if_dead()
        with self._send_lock:
            mav = self.conn.mav
            buf = template.frame(mav.seq)
            mav.seq = (mav.seq + 1) % 256
            mav.total_packets_sent += 1
            mav.total_bytes_sent += len(buf)
            try:
                self.conn.write(buf)
            except OSError as error:
                raise LinkError(f"link {self.endpoint.text}: send failed: {error}") from None
            if self.tlog is not None:
                self.tlog.write_frame(buf)

    def frame_template(self, message_class, payload: bytes) -> frames.FrameTemplate:
        """A frame of ``payload`` (packed with ``message_class``'s layout) from us, for send_template."""
        mav = self.conn.mav
        return frames.FrameTemplate(message_class.id, message_class.crc_extra, payload,
                                    system=mav.srcSystem, component=mav.srcComponent)

    def _heartbeat_loop(self) -> None:
        while True:
            msg = self.conn.mav.heartbeat_encode(mavlink2.MAV_TYPE_GCS, mavlink2.MAV_AUTOPILOT_INVALID,
                                                 0, 0, mavlink2.MAV_STATE_ACTIVE)
            with contextlib.suppress(Exception):
                with self._send_lock:
                    self.conn.mav.send(msg)
                    if self.tlog is not None:
                        self.tlog.write(msg)
            if self._stop.wait(self.heartbeat_period_s):
                return

    # ----- receiving
    def _receive_loop(self) -> None:
        while not self._stop.is_set():
            try:
                data = _read_bytes(self.conn)
            except Exception as error:  # the link itself failed (socket closed, device gone)
                if not self._stop.is_set():
                    self._dead = error
                return
            if data or self._held:
                self._take(data)

    def _take(self, data: bytes) -> None:
        """Hand what arrived to pymavlink, in order; while a responder is registered, first cut it
        into frames and let the responder answer its requests straight from the bytes."""
        if self._held:
            data, self._held = self._held + data, b""
        responder = self._responder
        if responder is None or self.conn.mav.buf_len():
            self._parse(data)  # (pymavlink holds part of a frame: let it finish that first)
            return
        passed = at = 0  # bytes before `passed` are handed on; `at` is where the next frame starts
        end_of_data = len(data)
        while at < end_of_data:
            length = frames.frame_length(data, at)
            if length is None:
                self._held, end_of_data = data[at:], at  # the rest of this frame is still to come
                break
            end = at + length
            if self._is_request(data, at, end, responder):
                if passed < at:
                    self._parse(data[passed:at])  # what came before the request, first
                passed = end
                frame = data[at:end]
                if self.tlog is not None:
                    self.tlog.write_frame(frame)
                if not responder.answer(frame[7] | frame[8] << 8 | frame[9] << 16, frame[10:end - at - 2]):
                    self._parse(frame, logged=True)  # not one it answers after all: the usual way
            at = end
        if passed < end_of_data:
            self._parse(data[passed:end_of_data])

    def _is_request(self, data: bytes, start: int, end: int, responder: "Responder") -> bool:
        """An intact, unsigned v2 frame from the vehicle of a message the responder answers."""
        if data[start] != frames.V2_MARKER or data[start + 2] != 0:  # v1, or signed / unknown flags
            return False
        if data[start + 5] != self.target_system or data[start + 6] != self.target_component:
            return False
        crc_extra = responder.requests.get(data[start + 7] | data[start + 8] << 8 | data[start + 9] << 16)
        return crc_extra is not None and frames.frame_is_intact(data[start:end], crc_extra)

    def _parse(self, data: bytes, *, logged: bool = False) -> None:
        # Not mavutil's post_message: its per-system bookkeeping is unused here (MavlinkClient keeps its own).
        for msg in self.conn.mav.parse_buffer(data) or ():
            if msg.get_type() != "BAD_DATA":
                self._dispatch(msg, logged=logged)

    @contextlib.contextmanager
    def answering(self, responder: "Responder") -> Iterator[None]:
        """While open, the receive thread hands the vehicle's unsigned MAVLink 2 messages whose ids
        ``responder.requests`` lists (intact: header, checksum and CRC_EXTRA checked) to
        ``responder.answer`` as bytes, skipping pymavlink's message objects and the listeners
        (they see only messages it declines). On a signed link it is not used: pymavlink checks
        each signature, and the caller's subscription sees every message as before."""
        if self.is_signed:
            yield
            return
        self._responder = responder
        try:
            yield
        finally:
            self._responder = None

    def _dispatch(self, msg, *, logged: bool = False) -> None:
        if self.tlog is not None and not logged:
            self.tlog.write(msg)
        kind = msg.get_type()
        src_system = msg.get_srcSystem()
        if (kind == "HEARTBEAT" and self.target_system == 0 and self._is_autopilot_heartbeat(msg)
                and self._wanted_system in (None, src_system)):
            self.target_system = src_system
            self.target_component = msg.get_srcComponent()
            self.autopilot = autopilot_from_heartbeat(msg.autopilot)
        if self.target_system and src_system == self.target_system:
            if kind == "HEARTBEAT" and msg.get_srcComponent() == self.target_component:
                if not self._is_stale_heartbeat(msg):
                    self.last_heartbeat = msg
                self.last_heartbeat_monotonic = time.monotonic()
            if kind == "STATUSTEXT":
                self._statustexts.append(msg.text)
                self._statustext_count += 1
            self.latest[kind] = msg
            boot_ms = getattr(msg, "time_boot_ms", None)
            if boot_ms is not None:
                self._track_time_rate(boot_ms)
        with self._inbox_lock:
            inboxes = list(self._inboxes)
        for inbox in inboxes:
            inbox.offer(msg)

    @property
    def heartbeat_period_s(self) -> float:
        """Wall seconds between our heartbeats: 1 s, or 0.5 s of vehicle time against a simulator
        running faster than real time (its GCS-loss timeout counts vehicle seconds)."""
        rate = min(self.vehicle_time_rate, MAX_TIME_RATE)
        return HEARTBEAT_PERIOD_S if rate <= 1.2 else 0.5 * HEARTBEAT_PERIOD_S / rate

    def _track_time_rate(self, boot_ms: int) -> None:
        """Estimate vehicle seconds per wall second (a simulator's speedup) from time_boot_ms, so that
        our heartbeat keeps 1 Hz in vehicle time: its GCS-loss failsafe counts vehicle seconds."""
        now = time.monotonic()
        if self._rate_base is None or boot_ms < self._rate_base[1]:
            self._rate_base = (now, boot_ms)
            return
        wall0, boot0 = self._rate_base
        if now - wall0 >= RATE_WINDOW_S:
            self.vehicle_time_rate = (boot_ms - boot0) / 1000.0 / (now - wall0)
            self._rate_base = (now, boot_ms)

    def _is_stale_heartbeat(self, msg) -> bool:
        """A duplicated or reordered HEARTBEAT (its packet sequence is not newer than the last one):
        it must not roll the mode or armed state back."""
        return is_stale(msg, self.last_heartbeat)

    @staticmethod
    def _is_autopilot_heartbeat(msg) -> bool:
        return (msg.get_srcComponent() == AUTOPILOT_COMPONENT_ID
                and msg.type != mavlink2.MAV_TYPE_GCS
                and msg.autopilot != mavlink2.MAV_AUTOPILOT_INVALID)

    def _vehicle_filter(self, predicate: Callable | None, from_vehicle: bool) -> Callable:
        target = (self.target_system, self.target_component)

        def accept(msg) -> bool:
            if from_vehicle and (msg.get_srcSystem(), msg.get_srcComponent()) != target:
                return False
            return predicate is None or predicate(msg)

        return accept

    def subscribe(self, types: Iterable[str], callback: Callable, *, predicate: Callable | None = None,
                  from_vehicle: bool = True) -> "Subscription":
        """Call ``callback(msg)`` from the receive thread for every matching message until
        :meth:`unsubscribe`. Keep the callback short (no waiting on the link inside it)."""
        sub = Subscription(frozenset(types), self._vehicle_filter(predicate, from_vehicle), callback)
        with self._inbox_lock:
            self._inboxes.append(sub)
        return sub

    def unsubscribe(self, sub: "Subscription") -> None:
        with self._inbox_lock:
            if sub in self._inboxes:
                self._inboxes.remove(sub)

    @contextlib.contextmanager
    def listen(self, types: Iterable[str], predicate: Callable | None = None,
               *, from_vehicle: bool = True) -> Iterator[Inbox]:
        """Collect messages of ``types`` (from the autopilot component by default) while open.

        Open it *before* sending the request whose answer you wait for."""
        inbox = Inbox(self, frozenset(types), self._vehicle_filter(predicate, from_vehicle))
        with self._inbox_lock:
            self._inboxes.append(inbox)
        try:
            yield inbox
        finally:
            with self._inbox_lock:
                self._inboxes.remove(inbox)

    def wait_message(self, kind: str, timeout_s: float, predicate: Callable | None = None):
        """The next ``kind`` message from the vehicle (LinkTimeout after ``timeout_s``)."""
        with self.listen([kind], predicate) as inbox:
            return inbox.get(timeout_s, what=kind)

    # ----- STATUSTEXT
    def statustext_mark(self) -> int:
        """A bookmark for :meth:`statustexts_since`."""
        return self._statustext_count

    def statustexts_since(self, mark: int) -> list[str]:
        new = self._statustext_count - mark
        if new <= 0:
            return []
        return list(self._statustexts)[-min(new, len(self._statustexts)):]

    # ----- state from HEARTBEAT
    @property
    def mode(self) -> str:
        hb = self.last_heartbeat
        return decode_mode(self.autopilot, hb.custom_mode) if hb is not None else "UNKNOWN"

    @property
    def armed(self) -> bool:
        hb = self.last_heartbeat
        return bool(hb is not None and hb.base_mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED)

    def mode_name(self, role: str) -> str:
        """This autopilot's mode for a role: guided, auto, loiter, brake, rtl, land."""
        return MODE_ROLES[self.autopilot][role]

    @property
    def home_is_item_zero(self) -> bool:
        """ArduPilot keeps home at mission seq 0 (an uploaded item 0 is replaced)."""
        return self.autopilot == ARDUPILOT

    # ----- telemetry rates
    def request_message_interval(self, message_id: int, rate_hz: float) -> None:
        """SET_MESSAGE_INTERVAL (fire and forget here; commands.set_message_interval waits for ACK)."""
        interval_us = -1 if rate_hz <= 0 else int(1e6 / rate_hz)
        self.send(self.conn.mav.command_long_encode(
            self.target_system, self.target_component, mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
            message_id, interval_us, 0, 0, 0, 0, 0))


RECEIVE_BYTES = 65536
RECEIVE_POLL_S = 0.1


def _read_bytes(conn) -> bytes:
    """All the bytes the link holds now (waiting up to RECEIVE_POLL_S for something).

    One read of what is there, parsed in one go: pymavlink's recv_match reads each message with
    two reads of exactly its header and body and a select between messages, which made our uploads
    twice as slow as MAVSDK's (tools/upload_bench.py)."""
    if not conn.select(RECEIVE_POLL_S):
        return b""
    data = conn.recv(RECEIVE_BYTES)
    if data and conn.first_byte:
        conn.auto_mavlink_version(data)
    return bytes(data) if data else b""


class Responder(Protocol):
    """Answers requests on the receive thread, from the raw frame (see MavlinkClient.answering)."""

    requests: dict[int, int]  # message id -> its CRC_EXTRA

    def answer(self, msg_id: int, payload: bytes) -> bool:
        """Answer one request (payload as received: MAVLink 2 may have stripped trailing zeros);
        False if it is not one to answer here (it then goes to pymavlink and the listeners)."""


def _stream_closed() -> None:
    raise ConnectionError("connection closed by the peer")


def _open(endpoint: Endpoint, *, source_system: int, source_component: int):
    mavutil.set_dialect("ardupilotmega")
    try:
        if endpoint.kind == "serial":
            if not os.path.exists(endpoint.device) and endpoint.device.startswith("/dev/"):
                raise LinkError(f"cannot open {endpoint.text}: no such device {endpoint.device}")
            return mavutil.mavlink_connection(endpoint.device, baud=endpoint.baud,
                                              source_system=source_system,
                                              source_component=source_component)
        conn = mavutil.mavlink_connection(endpoint.text, source_system=source_system,
                                          source_component=source_component, retries=1)
        if endpoint.kind in ("tcp", "tcpin"):
            # pymavlink only prints "EOF on TCP socket" forever; make a closed stream an error.
            conn.handle_eof = conn.handle_disconnect = _stream_closed
        return conn
    except LinkError:
        raise
    except Exception as error:  # socket errors, serial errors: name them, no traceback
        reason = getattr(error, "strerror", None) or str(error) or type(error).__name__
        raise LinkError(f"cannot open {endpoint.text}: {reason}") from None


def connect(conn_str: str, *, timeout_s: float = 10.0, signing_key: bytes | None = None,
            source_system: int = GCS_SYSTEM_ID, source_component: int = GCS_COMPONENT_ID,
            target_system: int | None = None, tlog: str | Path | None = None) -> MavlinkClient:
    """Open ``conn_str``, wait for an autopilot heartbeat, and return a running client.

    Raises InputError for a malformed string, LinkError if it cannot be opened, LinkTimeout
    ("no heartbeat from udp:... within 10 s") if no autopilot answers."""
    endpoint = parse_connection(conn_str)
    if signing_key is not None and len(signing_key) != signing.KEY_BYTES:
        raise InputError("signing key must be 32 bytes (use signing_key_from_file)")
    recorder = Tlog(tlog) if tlog is not None else None
    try:
        conn = _open(endpoint, source_system=source_system, source_component=source_component)
    except BaseException:
        if recorder is not None:
            recorder.close()
        raise
    unsigned = [0]  # messages dropped for lacking a (valid) signature, to explain a timeout

    def reject_unsigned(_mav, _msg_id) -> bool:
        unsigned[0] += 1
        return False

    if signing_key is not None:
        conn.setup_signing(signing_key, sign_outgoing=True, allow_unsigned_callback=reject_unsigned)
    client = MavlinkClient(endpoint, conn, signing_key=signing_key, target_system=target_system,
                           tlog=recorder)
    client.start()
    deadline = time.monotonic() + timeout_s
    try:
        while True:
            client.raise_if_dead()
            if client.last_heartbeat is not None:
                break
            if time.monotonic() >= deadline:
                hint = (f" ({unsigned[0]} unsigned messages ignored: is signing set up on the vehicle "
                        "with the same key?)" if unsigned[0] else "")
                raise LinkTimeout(f"no heartbeat from {endpoint.text} within {timeout_s:g} s{hint}")
            time.sleep(0.02)
    except BaseException:
        client.close()
        raise
    return client
