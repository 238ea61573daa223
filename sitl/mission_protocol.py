"""The vehicle side of the MAVLink mission protocol (https://mavlink.io/en/services/mission.html).

One explicit state machine for all three mission types (MISSION, FENCE, RALLY):

- idle;
- receiving an upload from one partner (sysid, compid, link): MISSION_COUNT -> request item 0 ->
  MISSION_ITEM(_INT) -> request item 1 -> ... -> MISSION_ACK. Only a complete, valid list reaches the
  store; any error or an abandoned transfer leaves the previous list untouched;
- sending downloads: MISSION_REQUEST_LIST -> MISSION_COUNT, then each MISSION_REQUEST(_INT) is
  answered, until the partner's MISSION_ACK. ArduPilot: several partners may download at once (one
  session each), each request is answered from the store as it is then (another's upload may land
  mid-download), and downloads are refused while an upload is in progress. PX4 keeps one transfer,
  upload or download, with one partner, and serves it from the list as it was at the request list
  (MissionBehaviour.one_transfer; recorded in tests/data/traces/px4-overlapping-*.tlog).

Time comes from an injected ``now()`` and timeouts fire in ``tick()``, so tests drive it with a fake
clock. Messages go back on the requester's ``link.send(msg)``; broadcasts through ``send_all(msg)``.
``handle()`` never raises: hostile input (NaN, out-of-range values, unknown mission types, messages
for other systems) is answered with a MISSION_ACK error code or ignored.

Two ``MissionBehaviour`` presets mirror the autopilots, as measured on ArduPilot Copter 4.7 SITL and
PX4 1.15 SITL (see the issue): ARDUPILOT keeps home at seq 0, requests with the legacy
MISSION_REQUEST and reports non-_INT frames on download; PX4 keeps the first uploaded item at seq 0,
asks for items in the variant it last heard (MISSION_REQUEST after boot) and reports frames as stored.
"""
from __future__ import annotations

import logging
import math
import threading
import time
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any, Callable, Mapping, Protocol

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sitl import storage
from sitl.mission_store import (
    DEFAULT_CAPACITY, FENCE, GLOBAL_FRAMES, MISSION, MISSION_TYPES, POSITIONAL_COMMANDS, RALLY,
    MissionItem, MissionStore, StoreError, validate_item,
)

log = logging.getLogger(__name__)

_C = mavlink2
ACCEPTED = _C.MAV_MISSION_ACCEPTED
MAV_MISSION_ERROR = _C.MAV_MISSION_ERROR
INT32_MIN, INT32_MAX = -(2 ** 31), 2 ** 31 - 1
AP_MISSION_CMD_INDEX_NONE = 65535  # ArduPilot's nav index before a mission starts (AP_Mission.h:40)

# ArduPilot reports frames without the _INT suffix on download (measured: 6 comes back as 3).
_NON_INT_FRAME = {
    _C.MAV_FRAME_GLOBAL_INT: _C.MAV_FRAME_GLOBAL,
    _C.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT: _C.MAV_FRAME_GLOBAL_RELATIVE_ALT,
    _C.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT: _C.MAV_FRAME_GLOBAL_TERRAIN_ALT,
}

# How the vehicle asks for upload items.
REQUEST_LEGACY = "legacy"              # always MISSION_REQUEST (ArduPilot)
REQUEST_LEGACY_FIRST = "legacy_first"  # the variant of the last request or item heard, legacy at first (PX4)
REQUEST_INT = "int"                    # always MISSION_REQUEST_INT (the spec's recommendation)


@dataclass(frozen=True)
class MissionBehaviour:
    """How one autopilot runs the mission protocol. Times are in the seconds of ``now()``."""

    name: str
    home_at_seq0: bool
    upload_request: str
    download_non_int_frames: bool
    # Spec "Timeouts and Retries": 250 ms per item and 5 retries recommended. ArduPilot re-requests
    # every 1 s and gives up after 8 s without an item; PX4 re-requests every 250 ms, gives up after 5 s.
    item_timeout_s: float
    max_retries: int
    download_timeout_s: float = 5.0
    capacity: Mapping[int, int] = field(default_factory=lambda: MappingProxyType(dict(DEFAULT_CAPACITY)))
    # ArduPilot just after boot answers uploads with NO_SPACE ("Only 0 items are supported") until its
    # storage is ready; 0 disables that.
    storage_ready_after_s: float = 0.0
    # Lowest seq MISSION_SET_CURRENT accepts (ArduPilot refuses home, seq 0).
    min_current_seq: int = 0
    # PX4 takes the item flagged current=1 in an upload as the current item; ArduPilot starts at 1.
    current_from_upload: bool = False
    # MISSION_SET_CURRENT answered with MISSION_CURRENT at once: ArduPilot's "ack" of the message
    # (GCS_Common.cpp:696-710). PX4 stores the seq (handle_mission_set_current, mavlink_mission.cpp:
    # 687-697 -> update_active_mission, :163), so the navigator's result that follows equals it and
    # sends nothing (:501-509): the seq shows in the next 1 Hz MISSION_CURRENT (_slow_rate_limiter,
    # mavlink_mission.h:147; recorded: tests/data/traces/px4-set-current.tlog), here the telemetry's.
    set_current_answered: bool = True
    # PX4 stores an uploaded MISSION list only when its CRC differs from the stored one's (mavlink_
    # mission.cpp:1254-1257; crc32_for_mission_item, :1869-1888, counts neither seq nor current):
    # the same items again leave the list and its current item as they were, whatever the upload
    # flagged current. ArduPilot stores every upload.
    keeps_an_identical_list: bool = False
    # MISSION_WRITE_PARTIAL_LIST (ArduPilot supports it, PX4 answers UNSUPPORTED).
    partial_write: bool = False
    # Which record the autopilot keeps of an item (sitl/storage.py MODELS); None: as sent.
    storage_model: str | None = None
    # An upload item other than the one expected: ArduPilot answers MISSION_ACK(INVALID_SEQUENCE)
    # and keeps waiting (MissionItemProtocol.cpp:248-251); PX4 ignores it (mavlink_mission.cpp:
    # 1075-1079). Both ask again only on their own re-request timer.
    out_of_sequence_ack: bool = False
    # An item while no upload is open. ArduPilot answers MISSION_ACK(ERROR) (GCS_Common.cpp:940-943),
    # even for a repeat of the last item whose ACCEPTED the partner lost. PX4 answers ACCEPTED an
    # item just before its _transfer_seq (the repeat of an upload's last item, also after a whole
    # download of the same list), ERROR and "IGN MISSION_ITEM: No transfer" anything else, ERROR and
    # "Busy" during a download (mavlink_mission.cpp:1082-1104; see _TransferSeq).
    reacks_repeated_last_item: bool = False
    # An item of another mission type than the open transfer's: both answer ERROR and keep the
    # upload open (ArduPilot: no upload of the item's type is receiving, GCS_Common.cpp:940; PX4:
    # "Unexpected mission type", mavlink_mission.cpp:1067-1071, checked before anything else). PX4's
    # MISSION_ACK carries the type of its own transfer (send_mission_ack, :270), ArduPilot's the item's.
    acks_in_transfer_type: bool = False
    # A download's ``current`` flag: ArduPilot sets it where the item's command id equals the nav
    # index (a quirk of MissionItemProtocol_Waypoints.cpp:97-102), others on the current item.
    current_by_command_id: bool = False
    # PX4 runs one transfer at a time with one partner (mavlink_mission.cpp _state,
    # _transfer_partner_sysid/compid): a second MISSION_REQUEST_LIST of the same type restarts the
    # download for whoever sent it (:733-758), requests out of its order end it with
    # MISSION_ACK(ERROR) (:825-846), others' requests and acks get "partner id mismatch" (:882-886,
    # :683-688), a list of another type or during an upload is ignored (:767-771); idle requests
    # are ignored (:866-872) and a download silent for 5 s ends with "Operation timeout" (:562-575).
    # ArduPilot serves every request from its store (MissionItemProtocol.cpp:103-160).
    one_transfer: bool = False
    # What the vehicle says when a mission upload is stored (ArduPilot: "Flight plan received",
    # MissionItemProtocol_Waypoints.cpp:58-60, also for an empty one); None: nothing.
    mission_stored_text: str | None = None
    # A mission type the autopilot does not have (e.g. 5). ArduPilot answers MISSION_REQUEST_LIST,
    # MISSION_COUNT, an item and MISSION_CLEAR_ALL (MAV_MISSION_TYPE_ALL too) with UNSUPPORTED
    # (GCS_Common.cpp:590-597, 724-731, 747-751, 930-933; get_prot_for_mission_type has no protocol
    # for it, GCS.cpp:575-581) and ignores its requests (:612-615, 626-629). PX4 takes it for an
    # empty list that holds nothing: current_item_count() and current_max_item_count() are 0 out of
    # bounds (mavlink_mission.cpp:409-425), so a list gets MISSION_COUNT 0, a count > 0 NO_SPACE, a
    # count of 0 and a clear ACCEPTED (:950-955, :1349-1357). Recorded: tests/data/traces/
    # {ardupilot,px4}-unknown-types.tlog. True: PX4's way.
    unknown_type_is_empty: bool = False

    def __post_init__(self) -> None:
        if self.upload_request not in (REQUEST_LEGACY, REQUEST_LEGACY_FIRST, REQUEST_INT):
            raise ValueError(f"upload_request must be legacy, legacy_first or int, not {self.upload_request!r}")
        if not self.item_timeout_s > 0:
            raise ValueError(f"item_timeout_s must be > 0, not {self.item_timeout_s}")
        if self.max_retries < 0:
            raise ValueError(f"max_retries must be >= 0, not {self.max_retries}")


ARDUPILOT = MissionBehaviour(
    name="ardupilot", home_at_seq0=True, upload_request=REQUEST_LEGACY, download_non_int_frames=True,
    item_timeout_s=1.0, max_retries=8, min_current_seq=1, partial_write=True, storage_model="ardupilot",
    out_of_sequence_ack=True, current_by_command_id=True, mission_stored_text="Flight plan received",
    capacity=MappingProxyType({MISSION: 724, FENCE: 1000, RALLY: 1000}),
)
PX4 = MissionBehaviour(
    name="px4", home_at_seq0=False, upload_request=REQUEST_LEGACY_FIRST, download_non_int_frames=False,
    item_timeout_s=0.25, max_retries=20, current_from_upload=True, set_current_answered=False,
    keeps_an_identical_list=True, storage_model="px4",
    reacks_repeated_last_item=True, acks_in_transfer_type=True, one_transfer=True, unknown_type_is_empty=True,
    capacity=MappingProxyType({MISSION: 2000, FENCE: 1000, RALLY: 1000}),
)


class Link(Protocol):
    """A connection to one partner: ``send(msg)`` packs and sends a pymavlink message on it.
    The same object must stand for the same connection on every call (it identifies the partner)."""

    def send(self, msg: Any) -> None: ...


@dataclass
class _Upload:
    sysid: int
    compid: int
    link: Any
    mission_type: int
    count: int
    items: list[MissionItem] = field(default_factory=list)
    last_request_s: float = 0.0
    retries: int = 0
    last_progress_wall_s: float = 0.0
    first_seq: int = 0  # > 0 for a partial write (MISSION_WRITE_PARTIAL_LIST)
    partial: bool = False

    @property
    def expected_seq(self) -> int:
        return self.first_seq + len(self.items)

    @property
    def last_seq(self) -> int:
        return self.first_seq + self.count - 1


@dataclass
class _Download:
    snapshot: tuple[MissionItem, ...]  # the list at MISSION_REQUEST_LIST, which PX4 serves (ArduPilot serves its store)
    last_activity_s: float
    mission_type: int = MISSION


@dataclass(frozen=True)
class _TransferSeq:
    """PX4's _mission_type and _transfer_seq (mavlink_mission.cpp): the next item of the last
    transfer, upload or download. MISSION_COUNT and MISSION_REQUEST_LIST set it to 0 (985, 754),
    each item stored (1240) or requested in order (821-824) moves it on."""
    mission_type: int
    next_seq: int


class MissionProtocol:
    """Vehicle-side mission protocol over a MissionStore.

    ``home()`` returns (lat_deg, lon_deg, alt_m AMSL) — or an object with those attributes, or
    None before home is set; ``send_all(msg)`` broadcasts on every link.

    Re-requests are paced in ``now()`` seconds (the simulated clock, as on a real autopilot's SITL),
    but an upload is abandoned only once the partner has also been silent for as long in
    ``wall_now()`` seconds: at --speedup 50 a real-time client is not cut off after 0.1 s of
    wall time when the machine is busy.
    """

    def __init__(self, store: MissionStore, behaviour: MissionBehaviour = ARDUPILOT, *,
                 now: Callable[[], float], home: Callable[[], Any], send_all: Callable[[Any], None],
                 sysid: int = 1, compid: int = 1,
                 mission_state: Callable[[], int] | None = None,
                 wall_now: Callable[[], float] = time.monotonic) -> None:
        self.store = store
        self.behaviour = behaviour
        self._now = now
        self._home = home
        self._send_all = send_all
        self.sysid = sysid
        self.compid = compid
        self._mission_state = mission_state
        self._wall_now = wall_now
        self._boot_s = now()
        self._upload: _Upload | None = None
        self._downloads: dict[tuple[int, int, int, int], _Download] = {}
        self._transfer_seq = _TransferSeq(MISSION, 0)
        self._partner: tuple[int, int] | None = None  # PX4's _transfer_partner_sysid/compid
        self._partner_link: Any = None  # and the link it last spoke on
        # PX4's _int_mode: the variant of the last request or item heard, kept from one transfer to
        # the next (mavlink_mission.cpp:781-797, 1033-1050; MISSION_ACK UNSUPPORTED flips it, :655-663)
        self._int_mode = False
        self._lock = threading.RLock()
        self._handlers: dict[str, Callable[[Any, Any], None]] = {
            "MISSION_COUNT": self._on_count,
            "MISSION_ITEM_INT": self._on_item,
            "MISSION_ITEM": self._on_item,
            "MISSION_REQUEST_LIST": self._on_request_list,
            "MISSION_REQUEST_INT": self._on_request,
            "MISSION_REQUEST": self._on_request,
            "MISSION_ACK": self._on_ack,
            "MISSION_CLEAR_ALL": self._on_clear_all,
            "MISSION_SET_CURRENT": self._on_set_current,
            "MISSION_WRITE_PARTIAL_LIST": self._on_write_partial,
            "MISSION_REQUEST_PARTIAL_LIST": self._on_partial,
        }

    # ------------------------------------------------------------------ public API

    @property
    def state(self) -> str:
        """"receiving", "sending" (download sessions open) or "idle"."""
        if self._upload is not None:
            return "receiving"
        return "sending" if self._downloads else "idle"

    def handle(self, msg: Any, link: Link) -> bool:
        """Process one incoming message; True if it is a mission-protocol message (acted on or not)."""
        try:
            handler = self._handlers.get(msg.get_type())
        except Exception:  # not a pymavlink message at all
            return False
        if handler is None:
            return False
        with self._lock:
            try:
                if self._addressed_to_us(msg):
                    handler(msg, link)
            except Exception:  # a bug here must not take the vehicle down; fail the transfer cleanly
                log.exception("mission protocol failed on %s", msg.get_type())
                upload = self._upload
                if upload is not None and self._is_partner(upload, msg, link):
                    self._abort_quietly()
        return True

    def tick(self) -> None:
        """Re-request overdue upload items, abandon dead uploads, expire download sessions."""
        with self._lock:
            try:
                self._tick()
            except Exception:  # e.g. the partner's link failed while re-requesting
                log.exception("mission protocol tick failed")
                self._abort_quietly()

    def _abort_quietly(self) -> None:
        try:
            self._abort(MAV_MISSION_ERROR, "internal error")
        except Exception:
            log.exception("could not tell the partner the upload failed")
            self._upload = None

    def _tick(self) -> None:
        now = self._now()
        upload = self._upload
        if upload is not None and now - upload.last_request_s >= self.behaviour.item_timeout_s:
            silent_wall_s = self._wall_now() - upload.last_progress_wall_s
            if (upload.retries >= self.behaviour.max_retries
                    and silent_wall_s >= self.behaviour.item_timeout_s * self.behaviour.max_retries):
                # Spec "Timeouts and Retries": give up after the retries and return to idle;
                # ArduPilot tells the partner with OPERATION_CANCELLED. The stored list is untouched.
                self._abort(_C.MAV_MISSION_OPERATION_CANCELLED,
                            f"upload timed out waiting for item {upload.expected_seq}")
            else:
                upload.retries += 1
                self._request_item(upload)
        expired = [key for key, session in self._downloads.items()
                   if now - session.last_activity_s > self.behaviour.download_timeout_s]
        for key in expired:
            del self._downloads[key]
            if self.behaviour.one_transfer:
                self._status(_C.MAV_SEVERITY_CRITICAL, "Operation timeout")

    def set_current(self, seq: int, *, answer: bool = True) -> bool:
        """MISSION_SET_CURRENT / MAV_CMD_DO_SET_MISSION_CURRENT: broadcast MISSION_CURRENT on success
        (``answer``; else it shows in the next periodic one), a STATUSTEXT on failure (spec "Set
        Current Mission Item")."""
        with self._lock:
            count = self.store.count(MISSION)
            if not (self.behaviour.min_current_seq <= seq < count):
                self._status(_C.MAV_SEVERITY_WARNING, f"Mission item {seq} does not exist")
                return False
            self.store.set_current(seq, requested=True)
            if answer:
                self._send_all(self.mission_current_message())
            return True

    def mission_current_message(self) -> Any:
        """MISSION_CURRENT for the store's state (total excludes home, as the message defines)."""
        count = len(self._download_items(MISSION))
        total = count - 1 if self.behaviour.home_at_seq0 else count
        if self._mission_state is not None:
            state = self._mission_state()
        else:
            state = _C.MISSION_STATE_NO_MISSION if total <= 0 else _C.MISSION_STATE_UNKNOWN
        return mavlink2.MAVLink_mission_current_message(self.store.current_seq, max(total, 0), state, 0)

    def home_item(self) -> MissionItem:
        """The item ArduPilot keeps at seq 0: home, absolute altitude (zeros until home is set)."""
        lat_deg, lon_deg, alt_m = _home_tuple(self._home())
        return MissionItem(seq=0, frame=_C.MAV_FRAME_GLOBAL, command=_C.MAV_CMD_NAV_WAYPOINT,
                           x=_clamp_int32(round(lat_deg * 1e7)), y=_clamp_int32(round(lon_deg * 1e7)),
                           z=alt_m, mission_type=MISSION)

    # ------------------------------------------------------------------ upload

    def _on_count(self, msg: Any, link: Any) -> None:
        mission_type = _mission_type(msg)
        if self.behaviour.one_transfer and self._one_transfer_busy_count():
            return
        if mission_type not in MISSION_TYPES:
            self._count_of_unknown_type(msg, link, mission_type)
            return
        upload = self._upload
        if upload is not None:
            if not self._is_partner(upload, msg, link):
                # Someone else is uploading: ArduPilot answers DENIED and carries on with the first.
                self._ack(link, msg, _C.MAV_MISSION_DENIED, mission_type)
                return
            self._upload = None  # the same partner restarts (e.g. its COUNT went unanswered)
        count = int(msg.count)
        if self._now() - self._boot_s < self.behaviour.storage_ready_after_s:
            self._status(_C.MAV_SEVERITY_WARNING, "Only 0 items are supported")
            self._ack(link, msg, _C.MAV_MISSION_NO_SPACE, mission_type)
            return
        capacity = self.store.capacity(mission_type)
        if count > capacity:  # includes 65535
            self._status(_C.MAV_SEVERITY_WARNING, f"Only {capacity} items are supported")
            self._ack(link, msg, _C.MAV_MISSION_NO_SPACE, mission_type)
            return
        if count == 0:
            # Spec "Upload a Mission": an empty upload has the same effect as clearing.
            self.store.clear(mission_type)
            self._transfer_seq = _TransferSeq(mission_type, 0)
            self._ack(link, msg, ACCEPTED, mission_type)
            self._stored_text(mission_type)
            return
        self._upload = _Upload(msg.get_srcSystem(), msg.get_srcComponent(), link, mission_type, count,
                               last_progress_wall_s=self._wall_now())
        self._set_partner(msg, link)
        self._transfer_seq = _TransferSeq(mission_type, 0)
        self._request_item(self._upload)

    def _count_of_unknown_type(self, msg: Any, link: Any, mission_type: int) -> None:
        """See MissionBehaviour.unknown_type_is_empty. PX4 takes the type as its own first
        (_mission_type, mavlink_mission.cpp:909), so a stray item of it is "No transfer"."""
        if not self.behaviour.unknown_type_is_empty:
            self._ack(link, msg, _C.MAV_MISSION_UNSUPPORTED, mission_type)
            return
        self._transfer_seq = _TransferSeq(mission_type, self._transfer_seq.next_seq)
        self._set_partner(msg, link)
        self._ack(link, msg, _C.MAV_MISSION_NO_SPACE if int(msg.count) > 0 else ACCEPTED, mission_type)

    def _one_transfer_busy_count(self) -> bool:
        """PX4's MISSION_COUNT while a transfer is open, from anyone (mavlink_mission.cpp:993-1019):
        during a download "IGN MISSION_COUNT: Busy" and ERROR to the transfer's partner; during an
        upload that has no item yet the request for item 0 again (the new count is not read), after
        its first item "REJ. CMD: Busy" and ERROR to the partner, whose upload goes on. True if busy."""
        if self._sending() is not None:
            self._status(_C.MAV_SEVERITY_CRITICAL, "WPM: IGN MISSION_COUNT: Busy")
            self._ack_partner(MAV_MISSION_ERROR, self._sending().mission_type)
            return True
        upload = self._upload
        if upload is None:
            return False
        if upload.expected_seq == upload.first_seq:
            self._request_item(upload)
        else:
            self._status(_C.MAV_SEVERITY_CRITICAL, "WPM: REJ. CMD: Busy")
            self._ack_partner(MAV_MISSION_ERROR, upload.mission_type)
        return True

    def _on_item(self, msg: Any, link: Any) -> None:
        if _mission_type(msg) not in MISSION_TYPES and not self.behaviour.unknown_type_is_empty:
            # ArduPilot: no protocol for the type, before anything else (GCS_Common.cpp:929-933)
            self._ack(link, msg, _C.MAV_MISSION_UNSUPPORTED, _mission_type(msg))
            return
        upload = self._upload
        if upload is None:
            self._on_item_outside_upload(msg, link)
            return
        if not self.behaviour.one_transfer and not self._is_partner(upload, msg, link):
            # ArduPilot refuses another's items; PX4 reads the type and seq only (mavlink_mission.cpp:1064-1079)
            self._ack(link, msg, _C.MAV_MISSION_DENIED, _mission_type(msg))
            return
        if _mission_type(msg) != upload.mission_type:
            self._ack(link, msg, MAV_MISSION_ERROR, self._answered_type(msg, upload.mission_type))
            return
        seq = int(msg.seq)
        if seq != upload.expected_seq:
            # A stale duplicate or an item ahead of the one asked for: dropped; the vehicle asks
            # again on its re-request timer (tick).
            if self.behaviour.out_of_sequence_ack:
                self._ack(link, msg, _C.MAV_MISSION_INVALID_SEQUENCE, upload.mission_type)
            return
        self._int_mode = msg.get_type() == "MISSION_ITEM_INT"
        home_slot = self.behaviour.home_at_seq0 and upload.mission_type == MISSION and seq == 0
        if home_slot:
            item = self.home_item()  # ArduPilot replaces an uploaded item 0 with home
        else:
            item, result, reason = item_from_message(msg)
            if result == ACCEPTED:
                result, reason = validate_item(item)
            if result == ACCEPTED:
                result, reason, item = storage.store(self.behaviour.storage_model, item)
            if result != ACCEPTED:
                self._abort(result, f"item {seq}: {reason}")
                return
        upload.items.append(item)
        self._transfer_seq = _TransferSeq(upload.mission_type, seq + 1)
        upload.retries = 0
        upload.last_progress_wall_s = self._wall_now()
        if len(upload.items) < upload.count:
            self._request_item(upload)
            return
        self._finish(upload, msg)

    def _finish(self, upload: _Upload, msg: Any) -> None:
        items = list(upload.items)
        current_seq = 0
        if upload.partial:
            # Replace items first_seq..last_seq of the stored list (one past its end appends).
            items = list(self.store.items(upload.mission_type))
            for item in upload.items:
                if item.seq < len(items):
                    items[item.seq] = item
                else:
                    items.append(item)
            current_seq = self.store.current_seq
        elif upload.mission_type == MISSION:
            if self.behaviour.current_from_upload:
                # PX4: the item flagged current, else the current seq kept (mavlink_mission.cpp
                # _transfer_current_seq -1; mission_base.cpp updateMavlinkMission constrains it).
                kept = min(self.store.current_seq, max(len(upload.items) - 1, 0))
                current_seq = next((item.seq for item in upload.items if item.current), kept)
            elif self.behaviour.min_current_seq < len(upload.items):
                # ArduPilot keeps its mission's nav index across an upload (AP_Mission writes the
                # items, _nav_cmd.index stays): the new list is resumed there (vehicle._restart_seq).
                # Before a mission has started the index is AP_MISSION_CMD_INDEX_NONE, reported as
                # 0 (AP_Mission.h:569-572) and kept so: MISSION_CURRENT 0 after an upload on a fresh
                # boot and after a second one (tests/data/traces/ardupilot-current-after-upload.tlog)
                kept = self.store.current_seq
                current_seq = kept if kept == 0 or self.behaviour.min_current_seq <= kept < len(upload.items) \
                    else self.behaviour.min_current_seq
        try:
            if not (upload.mission_type == MISSION and not upload.partial and self.behaviour.keeps_an_identical_list
                    and _same_crc(items, self.store.items(MISSION))):
                self.store.replace(upload.mission_type, items, current_seq=current_seq)
            result = ACCEPTED
        except StoreError as error:
            self._status(_C.MAV_SEVERITY_WARNING, f"Mission rejected: {error}")
            result = error.result
        self._upload = None
        if result != ACCEPTED:  # PX4 stops short of moving _transfer_seq past a list it could not store
            self._transfer_seq = _TransferSeq(upload.mission_type, upload.last_seq)
        self._ack(upload.link, msg, result, upload.mission_type)
        if result == ACCEPTED:
            self._stored_text(upload.mission_type)

    def _stored_text(self, mission_type: int) -> None:
        if mission_type == MISSION and self.behaviour.mission_stored_text is not None:
            self._status(_C.MAV_SEVERITY_INFO, self.behaviour.mission_stored_text)

    def _request_item(self, upload: _Upload) -> None:
        seq = upload.expected_seq
        style = self.behaviour.upload_request
        use_int = style == REQUEST_INT or (style == REQUEST_LEGACY_FIRST and self._int_mode)
        cls = mavlink2.MAVLink_mission_request_int_message if use_int else mavlink2.MAVLink_mission_request_message
        upload.last_request_s = self._now()
        upload.link.send(cls(upload.sysid, upload.compid, seq, upload.mission_type))

    def _abort(self, result: int, reason: str) -> None:
        """Drop the upload in progress (the stored list stays as it was) and tell the partner."""
        upload = self._upload
        self._upload = None
        if upload is None:
            return
        log.info("mission upload from %d/%d abandoned: %s", upload.sysid, upload.compid, reason)
        if result != _C.MAV_MISSION_OPERATION_CANCELLED:
            self._status(_C.MAV_SEVERITY_WARNING, f"Mission rejected: {reason}")
        upload.link.send(mavlink2.MAVLink_mission_ack_message(
            upload.sysid, upload.compid, result, upload.mission_type))

    def _on_item_outside_upload(self, msg: Any, link: Any) -> None:
        """An item with no upload open: the repeat of a finished upload's last item (the partner
        lost our ACK) or a stray one. See MissionBehaviour.reacks_repeated_last_item."""
        mission_type = _mission_type(msg)
        if not self.behaviour.reacks_repeated_last_item:
            self._ack(link, msg, MAV_MISSION_ERROR, mission_type)
            return
        if mission_type != self._transfer_seq.mission_type:  # PX4: no text (mavlink_mission.cpp:1067-1071)
            self._ack(link, msg, MAV_MISSION_ERROR, self._answered_type(msg, self._transfer_seq.mission_type))
            return
        if self._downloads:
            self._status(_C.MAV_SEVERITY_CRITICAL, "IGN MISSION_ITEM: Busy")
            self._ack(link, msg, MAV_MISSION_ERROR, mission_type)
        elif self._transfer_seq == _TransferSeq(mission_type, int(msg.seq) + 1):
            self._ack(link, msg, ACCEPTED, mission_type)
        else:
            self._status(_C.MAV_SEVERITY_CRITICAL, "IGN MISSION_ITEM: No transfer")
            self._ack(link, msg, MAV_MISSION_ERROR, mission_type)

    # ------------------------------------------------------------------ download

    def _refuse_download(self, msg: Any, link: Any, mission_type: int) -> bool:
        """Answer a read that cannot be served (unknown type, or mid-upload); True if refused."""
        if mission_type not in MISSION_TYPES:
            self._ack(link, msg, _C.MAV_MISSION_UNSUPPORTED, mission_type)
            return True
        if self._upload is not None:
            self._ack(link, msg, _C.MAV_MISSION_DENIED, mission_type)  # ArduPilot: no reads mid-upload
            return True
        return False

    def _on_request_list(self, msg: Any, link: Any) -> None:
        mission_type = _mission_type(msg)
        if self.behaviour.one_transfer:
            self._one_transfer_request_list(msg, link, mission_type)
            return
        if self._refuse_download(msg, link, mission_type):
            return
        snapshot = self._download_items(mission_type)
        self._downloads[self._session_key(msg, link, mission_type)] = _Download(snapshot, self._now())
        self._transfer_seq = _TransferSeq(mission_type, 0)
        link.send(mavlink2.MAVLink_mission_count_message(
            msg.get_srcSystem(), msg.get_srcComponent(), len(snapshot), mission_type))

    def _one_transfer_request_list(self, msg: Any, link: Any, mission_type: int) -> None:
        """PX4's MISSION_REQUEST_LIST (mavlink_mission.cpp:719-775, see one_transfer)."""
        if mission_type not in MISSION_TYPES and not self.behaviour.unknown_type_is_empty:
            self._ack(link, msg, _C.MAV_MISSION_UNSUPPORTED, mission_type)
            return
        sending = self._sending()
        if sending is not None and self._transfer_seq.next_seq == len(sending.snapshot):
            self._downloads.clear()  # all items sent, the ACK lost: a new list may start (:726-731)
            sending = None
        if self._upload is not None or (sending is not None and sending.mission_type != mission_type):
            self._status(_C.MAV_SEVERITY_INFO, "Mission download request ignored, already active")
            return
        self._downloads.clear()  # the same type: restarted for this partner (:733-758)
        snapshot = self._download_items(mission_type)
        self._set_partner(msg, link)
        self._downloads[self._session_key(msg, link, mission_type)] = _Download(snapshot, self._now(), mission_type)
        self._transfer_seq = _TransferSeq(mission_type, 0)
        link.send(mavlink2.MAVLink_mission_count_message(*self._partner, len(snapshot), mission_type))

    def _set_partner(self, msg: Any, link: Any) -> None:
        self._partner = (msg.get_srcSystem(), msg.get_srcComponent())
        self._partner_link = link

    def _sending(self) -> _Download | None:
        """PX4: the one download in progress (one_transfer keeps at most one)."""
        return next(iter(self._downloads.values()), None)

    def _one_transfer_request(self, msg: Any, link: Any, mission_type: int) -> None:
        """PX4's MISSION_REQUEST(_INT) (mavlink_mission.cpp:802-887, see one_transfer)."""
        if (msg.get_srcSystem(), msg.get_srcComponent()) != self._partner:
            self._status(_C.MAV_SEVERITY_CRITICAL, "WPM: REJ. CMD: partner id mismatch")
            return
        if self._upload is not None:
            self._status(_C.MAV_SEVERITY_CRITICAL, "WPM: REJ. CMD: Busy")
            return
        sending = self._sending()
        if sending is None or sending.mission_type != mission_type:
            return  # idle: ignored without a word; another type: a warning on PX4's console only
        sending.last_activity_s = self._now()
        seq, next_seq = int(msg.seq), self._transfer_seq.next_seq
        if seq == next_seq and seq < len(sending.snapshot):
            self._transfer_seq = _TransferSeq(mission_type, seq + 1)
        elif seq != next_seq - 1 or seq >= len(sending.snapshot):
            self._downloads.clear()
            self._ack(link, msg, MAV_MISSION_ERROR, mission_type)
            self._status(_C.MAV_SEVERITY_CRITICAL, "WPM: REJ. CMD: Req. WP was unexpected")
            return
        self._send_item(msg, link, mission_type, seq, sending.snapshot[seq])

    def _on_request(self, msg: Any, link: Any) -> None:
        mission_type = _mission_type(msg)
        self._int_mode = msg.get_type() == "MISSION_REQUEST_INT"
        if self.behaviour.one_transfer:
            self._one_transfer_request(msg, link, mission_type)
            return
        if mission_type not in MISSION_TYPES:
            return  # ArduPilot: no protocol for the type, the request is ignored (GCS_Common.cpp:612-615)
        if self._refuse_download(msg, link, mission_type):
            return
        session = self._downloads.get(self._session_key(msg, link, mission_type))
        if session is not None:
            session.last_activity_s = self._now()
        # ArduPilot answers every request from its store as it is now, with or without a REQUEST_LIST
        # (MissionItemProtocol.cpp:129-160 reads the item from storage): an upload another partner
        # finished mid-download is what the rest of the download returns, also past the count it
        # was given (tests/data/traces/ardupilot-upload-during-download.tlog)
        items = self._download_items(mission_type)
        seq = int(msg.seq)
        if not 0 <= seq < len(items):
            self._refuse_past_the_end(msg, link, mission_type, len(items))
            return
        if self._transfer_seq == _TransferSeq(mission_type, seq):
            self._transfer_seq = _TransferSeq(mission_type, seq + 1)
        self._send_item(msg, link, mission_type, seq, items[seq])

    def _refuse_past_the_end(self, msg: Any, link: Any, mission_type: int, count: int) -> None:
        """ArduPilot's answer to a request past the end of its list (recorded: tests/data/traces/
        ardupilot-request-past-end.tlog): for the mission MISSION_COUNT, "to educate the GCS on the
        actual size of the mission", then ERROR (MissionItemProtocol_Waypoints.cpp:72-83); for the
        fence ERROR at its end and INVALID_SEQUENCE past it (MissionItemProtocol_Fence.cpp:79-85,
        `seq > num_stored_items`); for rally points INVALID_SEQUENCE (MissionItemProtocol_Rally.cpp:155-157)."""
        seq = int(msg.seq)
        if mission_type == MISSION:
            link.send(mavlink2.MAVLink_mission_count_message(
                msg.get_srcSystem(), msg.get_srcComponent(), count, MISSION))
            result = MAV_MISSION_ERROR
        elif mission_type == FENCE and seq == count:
            result = MAV_MISSION_ERROR
        else:
            result = _C.MAV_MISSION_INVALID_SEQUENCE
        self._ack(link, msg, result, mission_type)

    def _send_item(self, msg: Any, link: Any, mission_type: int, seq: int, item: MissionItem) -> None:
        """Answer a request for ``item`` in the request's variant (MISSION_REQUEST: legacy floats)."""
        if self.behaviour.home_at_seq0 and mission_type == MISSION and seq == 0:
            item = self.home_item()  # home as it is now
        frame = item.frame
        if self.behaviour.download_non_int_frames:
            frame = _NON_INT_FRAME.get(frame, frame)
        current = self._current_flag(mission_type, seq, item)
        target = (msg.get_srcSystem(), msg.get_srcComponent())
        if msg.get_type() == "MISSION_REQUEST":
            # Legacy clients get the legacy float message (lat/lon in degrees for global frames).
            x, y = (item.x / 1e7, item.y / 1e7) if item.frame in GLOBAL_FRAMES else (float(item.x), float(item.y))
            reply = mavlink2.MAVLink_mission_item_message(
                *target, seq, frame, item.command, current, item.autocontinue,
                item.param1, item.param2, item.param3, item.param4, x, y, item.z, mission_type)
        else:
            reply = mavlink2.MAVLink_mission_item_int_message(
                *target, seq, frame, item.command, current, item.autocontinue,
                item.param1, item.param2, item.param3, item.param4, item.x, item.y, item.z, mission_type)
        link.send(reply)

    def _current_flag(self, mission_type: int, seq: int, item: MissionItem) -> int:
        """A download's ``current``: the item being flown; ArduPilot's get_item compares the
        item's command id with the nav index instead (MissionItemProtocol_Waypoints.cpp:97-102), so
        its read-back flags no item (recorded: none after an upload, whatever the index)."""
        if mission_type != MISSION:
            return 0
        if self.behaviour.current_by_command_id:
            nav_index = self.store.current_seq or AP_MISSION_CMD_INDEX_NONE
            return int(item.command == nav_index)
        return int(seq == self.store.current_seq)

    def _on_ack(self, msg: Any, link: Any) -> None:
        mission_type = _mission_type(msg)
        if self.behaviour.one_transfer and (msg.get_srcSystem(), msg.get_srcComponent()) != self._partner:
            self._status(_C.MAV_SEVERITY_CRITICAL, "REJ. WP CMD: partner id mismatch")  # :683-688
            return
        upload = self._upload
        if upload is not None and self._is_partner(upload, msg, link):
            if msg.type == _C.MAV_MISSION_UNSUPPORTED and self.behaviour.upload_request == REQUEST_LEGACY_FIRST:
                # PX4: the partner does not speak this request variant (MAVSDK refuses the legacy
                # MISSION_REQUEST): switch between MISSION_REQUEST and MISSION_REQUEST_INT and ask again.
                self._int_mode = not self._int_mode
                self._request_item(upload)
                return
            if msg.type == _C.MAV_MISSION_OPERATION_CANCELLED and mission_type == upload.mission_type:
                # mavlink.io/en/services/mission.html, "Canceling Operations": a transfer is cancelled
                # by answering a request with MISSION_ACK(MAV_MISSION_OPERATION_CANCELLED); both
                # sides return to idle and the stored list is unaltered (PX4: PR #14139).
                self._upload = None
                return
            # Any other ack from the partner mid-upload is not part of the upload sequence (the GCS
            # acks only a download): e.g. a late or reordered ACCEPTED of its previous download.
            # Ignore it for the upload, as ArduPilot does (MissionItemProtocol has no MISSION_ACK
            # handler: it keeps re-requesting until its upload timeout); it may still end a download.
        self._downloads.pop(self._session_key(msg, link, mission_type), None)  # download finished

    def _download_items(self, mission_type: int) -> tuple[MissionItem, ...]:
        if mission_type not in MISSION_TYPES:
            return ()  # PX4's empty list of a type it does not have (unknown_type_is_empty)
        items = self.store.items(mission_type)
        if self.behaviour.home_at_seq0 and mission_type == MISSION and not items:
            return (self.home_item(),)  # ArduPilot always has home, even with no mission
        return items

    # ------------------------------------------------------------------ clear, set current, partial

    def _on_clear_all(self, msg: Any, link: Any) -> None:
        mission_type = _mission_type(msg)
        empty = self.behaviour.unknown_type_is_empty
        if mission_type == _C.MAV_MISSION_TYPE_ALL and empty:
            types = MISSION_TYPES  # PX4 clears all three (mavlink_mission.cpp:1338-1347)
        elif mission_type in MISSION_TYPES:
            types = (mission_type,)
        elif empty:
            types = ()  # PX4: ACCEPTED, nothing cleared (see unknown_type_is_empty)
        else:  # ArduPilot: UNSUPPORTED, MAV_MISSION_TYPE_ALL too (see unknown_type_is_empty)
            self._ack(link, msg, _C.MAV_MISSION_UNSUPPORTED, mission_type)
            return
        if self.behaviour.one_transfer and (self._upload is not None or self._sending() is not None):
            self._status(_C.MAV_SEVERITY_CRITICAL, "WPM: IGN CLEAR CMD: Busy")  # PX4: mavlink_mission.cpp:1363-1368
            return
        if self._upload is not None:
            self._ack(link, msg, _C.MAV_MISSION_ERROR, mission_type)  # ArduPilot: not while receiving (MissionItemProtocol.cpp:35-38)
            return
        for each in types:
            self.store.clear(each)
        self._ack(link, msg, ACCEPTED, mission_type)

    def _on_set_current(self, msg: Any, link: Any) -> None:
        self.set_current(int(msg.seq), answer=self.behaviour.set_current_answered)

    def _on_partial(self, msg: Any, link: Any) -> None:
        self._ack(link, msg, _C.MAV_MISSION_UNSUPPORTED, _mission_type(msg))

    def _on_write_partial(self, msg: Any, link: Any) -> None:
        """MISSION_WRITE_PARTIAL_LIST: re-upload items start..end (ArduPilot; MAVProxy's "wp update").
        ArduPilot answers a range outside the stored list (one past the end may be appended) with
        MAV_MISSION_ERROR."""
        mission_type = _mission_type(msg)
        if not self.behaviour.partial_write or mission_type not in MISSION_TYPES:
            self._ack(link, msg, _C.MAV_MISSION_UNSUPPORTED, mission_type)
            return
        upload = self._upload
        if upload is not None and not self._is_partner(upload, msg, link):
            self._ack(link, msg, _C.MAV_MISSION_DENIED, mission_type)
            return
        self._upload = None
        start, end = int(msg.start_index), int(msg.end_index)
        stored = len(self.store.items(mission_type))
        if not (0 <= start <= end <= stored) or end + 1 > self.store.capacity(mission_type):
            self._status(_C.MAV_SEVERITY_WARNING, "Flight plan update rejected")
            self._ack(link, msg, _C.MAV_MISSION_ERROR, mission_type)
            return
        self._upload = _Upload(msg.get_srcSystem(), msg.get_srcComponent(), link, mission_type,
                               end - start + 1, last_progress_wall_s=self._wall_now(),
                               first_seq=start, partial=True)
        self._request_item(self._upload)

    # ------------------------------------------------------------------ helpers

    def _addressed_to_us(self, msg: Any) -> bool:
        # Spec (routing): 0 is broadcast for both target_system and target_component.
        target_system = getattr(msg, "target_system", 0)
        target_component = getattr(msg, "target_component", 0)
        return target_system in (0, self.sysid) and target_component in (0, self.compid)

    @staticmethod
    def _is_partner(upload: _Upload, msg: Any, link: Any) -> bool:
        return (upload.link is link and upload.sysid == msg.get_srcSystem()
                and upload.compid == msg.get_srcComponent())

    def _session_key(self, msg: Any, link: Any, mission_type: int) -> tuple[int, int, int, int]:
        # PX4's one transfer belongs to the partner's ids on any link (a mavlink instance)
        link_id = 0 if self.behaviour.one_transfer else id(link)
        return (msg.get_srcSystem(), msg.get_srcComponent(), link_id, mission_type)

    def _answered_type(self, msg: Any, transfer_type: int) -> int:
        """The mission_type of a MISSION_ACK answering ``msg`` during a transfer of ``transfer_type``."""
        return transfer_type if self.behaviour.acks_in_transfer_type else _mission_type(msg)

    def _ack(self, link: Any, msg: Any, result: int, mission_type: int) -> None:
        """MISSION_ACK to the sender of ``msg``; PX4 answers its transfer partner instead, whoever
        sent it (every send_mission_ack in mavlink_mission.cpp), once it has one."""
        if self.behaviour.one_transfer and self._partner is not None:
            self._ack_partner(result, mission_type)
            return
        link.send(mavlink2.MAVLink_mission_ack_message(
            msg.get_srcSystem(), msg.get_srcComponent(), result, mission_type & 0xFF))

    def _ack_partner(self, result: int, mission_type: int) -> None:
        self._partner_link.send(mavlink2.MAVLink_mission_ack_message(*self._partner, result, mission_type & 0xFF))

    def _status(self, severity: int, text: str) -> None:
        self._send_all(mavlink2.MAVLink_statustext_message(severity, text.encode("ascii", "replace")[:50]))


def _crc_fields(item: MissionItem) -> tuple:
    """What PX4's mission CRC covers of an item (mavlink_mission.cpp crc32_for_mission_item)."""
    return (item.frame, item.command, item.autocontinue, item.param1, item.param2, item.param3, item.param4,
            item.x, item.y, item.z)


def _same_crc(items, stored) -> bool:
    return len(items) == len(stored) and all(_crc_fields(a) == _crc_fields(b) for a, b in zip(items, stored))


def item_from_message(msg: Any) -> tuple[MissionItem, int, str]:
    """A MissionItem from MISSION_ITEM_INT or legacy MISSION_ITEM, with (result, reason) if the
    legacy float position cannot be represented (NaN, out of int32 degE7)."""
    mission_type = _mission_type(msg)
    frame, command = int(msg.frame), int(msg.command)
    result, reason = ACCEPTED, ""
    if msg.get_type() == "MISSION_ITEM_INT":
        x, y = int(msg.x), int(msg.y)
    else:
        scale = 1e7 if frame in GLOBAL_FRAMES else 1.0
        positional = command in POSITIONAL_COMMANDS
        x = _float_to_int(msg.x, scale)
        y = _float_to_int(msg.y, scale)
        if x is None:
            x = 0
            if positional:
                result, reason = _C.MAV_MISSION_INVALID_PARAM5_X, f"x {msg.x} is not a latitude"
        if y is None:
            y = 0
            if positional and result == ACCEPTED:
                result, reason = _C.MAV_MISSION_INVALID_PARAM6_Y, f"y {msg.y} is not a longitude"
    item = MissionItem(seq=int(msg.seq), frame=frame, command=command, current=int(msg.current),
                       autocontinue=int(msg.autocontinue), param1=float(msg.param1),
                       param2=float(msg.param2), param3=float(msg.param3), param4=float(msg.param4),
                       x=x, y=y, z=float(msg.z), mission_type=mission_type)
    return item, result, reason


def _float_to_int(value: float, scale: float) -> int | None:
    if not math.isfinite(value):
        return None
    scaled = round(value * scale)
    return scaled if INT32_MIN <= scaled <= INT32_MAX else None


def _clamp_int32(value: int) -> int:
    return max(INT32_MIN, min(INT32_MAX, value))


def _mission_type(msg: Any) -> int:
    return int(getattr(msg, "mission_type", MISSION) or 0)


def _home_tuple(home: Any) -> tuple[float, float, float]:
    if home is None:
        return 0.0, 0.0, 0.0
    if hasattr(home, "lat_deg"):
        values = (float(home.lat_deg), float(home.lon_deg), float(getattr(home, "alt_m", 0.0)))
    else:
        values = tuple(float(v) for v in tuple(home)[:3])
    if len(values) != 3 or not all(math.isfinite(v) for v in values):
        return 0.0, 0.0, 0.0  # no usable home yet: report zeros, as ArduPilot does before home is set
    return values
