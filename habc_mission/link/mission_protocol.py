"""The client side of the MAVLink mission protocol (mavlink.io/en/services/mission.html).

    upload(client, items, mission_type=MISSION)       MISSION_COUNT -> requests -> MISSION_ACK
    download(client, mission_type=MISSION) -> items   MISSION_REQUEST_LIST -> COUNT -> items -> ACK
    upload_verified(client, items, mission_type)      upload, read back, compare -> "uploaded 9 items, verified"
    readback_verdict(items, back, ...)                that comparison and its verdict (both backends use it)
    compare_items(sent, received, home_at_zero=...)   list of differences (empty = equal)
    clear_all(client, mission_type), set_current(client, seq)

Every step has a timeout (1.5 s, the spec's default for the whole-transfer and ack timeouts) and is
retried (5 times) before LinkTimeout. Requests are answered by the seq they ask for, so duplicated
and reordered requests are harmless; both MISSION_REQUEST_INT and the legacy MISSION_REQUEST are
answered, always with MISSION_ITEM_INT (ArduPilot uses the legacy request for every item, PX4 mixes
them). A MISSION_ACK other than ACCEPTED raises MissionRejected with the MAV_MISSION_RESULT name.
"""
from __future__ import annotations

import contextlib
import math
import re
import time
from dataclasses import replace

from mavwire import frames

from .. import validate
from ..errors import LinkError, LinkTimeout, MissionRejected
from .connection import MavlinkClient, mavlink2
from .items import FENCE, MISSION, RALLY, MissionItem
from .readback import expected_readback, plain_frame

ITEM_TIMEOUT_S = 1.5
RETRIES = 5
RESTART_EVERY = 3  # consecutive upload timeouts after which MISSION_COUNT is sent again
NO_SPACE_WAIT_S = 6.0  # ArduPilot answers NO_SPACE just after boot until its storage is ready
EMPTY_DOWNLOAD_RETRIES = 3  # PX4 once answered a download right after an upload with count 0
EMPTY_DOWNLOAD_DELAY_S = 0.5
# PX4 ends a download asked out of its order (a request duplicated or reordered on a lossy link:
# MISSION_ACK(ERROR), mavlink_mission.cpp:825-846) and then ignores every request (:866-872): when
# an item does not come, the list is asked for again, at most this many times.
DOWNLOAD_RESTARTS = 2
ANSWER_ERROR_POLL_S = 0.05  # how soon an upload notices that answering a request failed
# PX4 answers MISSION_COUNT with MISSION_ACK(ERROR), sent to its transfer partner, while a transfer
# is open on that link: "IGN MISSION_COUNT: Busy" during a download (mavlink_mission.cpp:1012-1018),
# "REJ. CMD: Busy" during an upload past its first item (:1001-1007). A download whose final
# MISSION_ACK was lost stays open until PX4's protocol timeout, 5 s after its last request
# (MAVLINK_MISSION_PROTOCOL_TIMEOUT_DEFAULT, mavlink_mission.h:72; "Operation timeout" came 5.06 s
# after it on real PX4 1.15.4, tests/data/traces/px4-ack-lost-then-upload.tlog). When the refusal is
# addressed to us, the open transfer is ours: MISSION_ACK(OPERATION_CANCELLED) ends it (a download
# :634-650, an upload :665-669) and the upload is tried again at once; otherwise (or if that was not
# enough) once more after the partner's timeout has passed.
BUSY_RETRY_AFTER_S = 6.0

ACCEPTED = mavlink2.MAV_MISSION_ACCEPTED
INVALID_SEQUENCE = mavlink2.MAV_MISSION_INVALID_SEQUENCE
# What a vehicle answers to an upload item: right after an upload they are late answers to its
# items (a doubled or repeated item, see _upload_once), and a download skips them. A refusal of
# MISSION_REQUEST_LIST is DENIED (ArduPilot mid-upload, MissionItemProtocol.cpp:112-116) or
# UNSUPPORTED (PX4 ignores one while busy, mavlink_mission.cpp:770). A request for an item is
# refused with these too: past the end of the list (its length changed: on ArduPilot another's
# upload lands mid-download) ArduPilot answers MISSION_COUNT and ERROR (MissionItemProtocol_
# Waypoints.cpp:72-83), PX4 ERROR (tests/data/traces/*-request-past-end.tlog). Skipped: the item's
# timeout then asks for the list again (_download_restarting).
_ITEM_ANSWERS = (ACCEPTED, mavlink2.MAV_MISSION_ERROR, INVALID_SEQUENCE)
TYPE_NAMES = {MISSION: "mission", FENCE: "fence", RALLY: "rally"}

# Frames that mean the same position: the non-_INT frame and its _INT variant (ArduPilot reports
# downloaded items without the _INT variant: 6 comes back as 3).
_FRAME_CLASS = {
    mavlink2.MAV_FRAME_GLOBAL: 0, mavlink2.MAV_FRAME_GLOBAL_INT: 0,
    mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT: 3, mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT: 3,
    mavlink2.MAV_FRAME_GLOBAL_TERRAIN_ALT: 10, mavlink2.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT: 10,
}


# What a refusal means for the user, where the name alone does not say it.
_RESULT_MEANINGS = {
    "MAV_MISSION_DENIED": "another upload is in progress, or the vehicle refuses uploads now",
    "MAV_MISSION_NO_SPACE": "the vehicle has no room for that many items",
}


def mission_result_name(result: int) -> str:
    entry = mavlink2.enums["MAV_MISSION_RESULT"].get(result)
    return entry.name if entry is not None else f"MAV_MISSION_RESULT({result})"


def explained(name: str) -> str:
    """A MAV_MISSION_RESULT name with what it means, when the name alone does not say it."""
    meaning = _RESULT_MEANINGS.get(name)
    return f"{name} ({meaning})" if meaning else name


def _type_name(mission_type: int) -> str:
    return TYPE_NAMES.get(mission_type, f"mission type {mission_type}")


def item_to_message(client: MavlinkClient, item: MissionItem):
    return client.conn.mav.mission_item_int_encode(
        client.target_system, client.target_component, item.seq, item.frame, item.command,
        item.current, item.autocontinue, item.param1, item.param2, item.param3, item.param4,
        int(item.x), int(item.y), float(item.z), item.mission_type)


def message_to_item(msg, mission_type: int) -> MissionItem:
    """MISSION_ITEM_INT or legacy MISSION_ITEM (float lat/lon degrees) to a MissionItem."""
    if msg.get_type() == "MISSION_ITEM" and msg.frame in _FRAME_CLASS:
        x, y = int(round(msg.x * 1e7)), int(round(msg.y * 1e7))
    else:
        x, y = int(round(msg.x)), int(round(msg.y))
    return MissionItem(seq=msg.seq, frame=msg.frame, command=msg.command, current=msg.current,
                       autocontinue=msg.autocontinue, param1=msg.param1, param2=msg.param2,
                       param3=msg.param3, param4=msg.param4, x=x, y=y, z=msg.z,
                       mission_type=getattr(msg, "mission_type", mission_type))


def _of_type(mission_type: int):
    return lambda m: getattr(m, "mission_type", MISSION) == mission_type


def upload(client: MavlinkClient, items: list[MissionItem], *, mission_type: int = MISSION,
           timeout_s: float = ITEM_TIMEOUT_S, retries: int = RETRIES,
           no_space_wait_s: float = NO_SPACE_WAIT_S, transfer_timeout_s: float | None = None) -> None:
    """Upload ``items`` (seq 0..n-1) of ``mission_type``; returns when the vehicle ACKs ACCEPTED.
    ``transfer_timeout_s`` bounds the whole transfer (a link that still trickles never stalls).

    Items that do not fit MAVLink (habc_mission.validate.mission_items), and more items than the
    vehicle said it takes (``client.mission_capacity``, learnt from an earlier NO_SPACE), are refused
    before anything is sent. Every failure of a started transfer but the vehicle's own refusal (which ends it), an
    unexpected exception and KeyboardInterrupt included, cancels it on the vehicle: otherwise the
    vehicle keeps it open and denies the next upload until its own timeout."""
    items = validate.mission_items(items, _type_name(mission_type))  # sent with seq 0..n-1, of mission_type
    capacity = client.mission_capacity.get(mission_type)
    if capacity is not None and len(items) > capacity:
        raise MissionRejected(f"{_type_name(mission_type)} of {len(items)} items not sent: the vehicle takes at "
                              f"most {capacity} (it said \"Only {capacity} items are supported\" to an "
                              f"earlier upload)", "MAV_MISSION_NO_SPACE")
    with client.transfer_lock:
        try:
            _upload_retrying(client, items, mission_type, timeout_s, retries, no_space_wait_s, transfer_timeout_s)
        except MissionRejected:
            raise
        except BaseException:
            _cancel_upload(client, mission_type)
            raise


def _upload_retrying(client, items, mission_type, timeout_s, retries, no_space_wait_s, transfer_timeout_s) -> None:
    """upload() under the transfer lock: one transfer, again after NO_SPACE at boot, and a read-back
    when only the final ack went missing."""
    deadline_no_space = time.monotonic() + no_space_wait_s
    deadline = None if transfer_timeout_s is None else (time.monotonic() + transfer_timeout_s, transfer_timeout_s)
    busy = _BusyRetries()
    while True:
        try:
            _upload_once(client, items, mission_type, timeout_s, retries, deadline=deadline)
            return
        except _Busy as refused:
            busy.before_retry(client, refused, mission_type, deadline)
        except (_AckLost, _AnsweredAfterTheEnd) as unsure:
            # Every item went out but the final MISSION_ACK never came (a lossy link), or an ERROR
            # came that may answer a late copy of the last item: the vehicle may well have the
            # mission. Read it back; only an equal copy counts.
            try:
                back = _download_restarting(client, mission_type, timeout_s, retries)
            except LinkError as error:
                # The read-back failed too: say both, or the vehicle's answer would be lost.
                raise _unsure_and_unread(unsure, error) from None
            if not compare_items(_numbered(items, mission_type), back, home_at_zero=client.home_is_item_zero,
                                 autopilot=client.autopilot):
                return
            if isinstance(unsure, _AnsweredAfterTheEnd):
                raise unsure.refusal from None
            raise LinkTimeout(str(unsure)) from None
        except MissionRejected as error:
            # NO_SPACE before any item was requested and without a capacity that explains it
            # ("Only 0 items are supported"): ArduPilot's storage is not ready yet.
            if (error.result_name == "MAV_MISSION_NO_SPACE" and getattr(error, "before_items", False)
                    and getattr(error, "capacity", None) is None
                    and items and time.monotonic() < deadline_no_space):
                time.sleep(0.5)
                continue
            raise


def _numbered(items: list[MissionItem], mission_type: int) -> list[MissionItem]:
    """The items as uploaded: seq 0..n-1, all of ``mission_type``."""
    return [replace(item, seq=i, mission_type=mission_type) for i, item in enumerate(items)]


def _unsure_and_unread(unsure: Exception, error: LinkError) -> LinkError:
    """The error for an upload that ended unsure and whose read-back failed: both causes in one line."""
    message = f"{unsure}; reading the mission back to check failed: {error}"
    if isinstance(unsure, _AnsweredAfterTheEnd):
        return MissionRejected(message, unsure.refusal.result_name)
    return LinkTimeout(message)


class _Busy(Exception):
    """Internal: MISSION_ACK(ERROR) to MISSION_COUNT before any item was asked for (PX4 busy with
    another transfer, see BUSY_RETRY_AFTER_S); ``ours`` if it was addressed to this client."""

    def __init__(self, refusal: MissionRejected, *, ours: bool) -> None:
        super().__init__(str(refusal))
        self.refusal, self.ours = refusal, ours


class _BusyRetries:
    """What to do before trying an upload again that the vehicle refused as busy: end our own
    open transfer and try at once, then wait out the partner's timeout once; then give up."""

    def __init__(self) -> None:
        self.cancelled = self.waited = False

    def before_retry(self, client, refused: _Busy, mission_type: int, deadline) -> None:
        if refused.ours and not self.cancelled:
            self.cancelled = True
            _cancel_upload(client, mission_type)
            return
        ready_s = time.monotonic() + BUSY_RETRY_AFTER_S
        if self.waited or (deadline is not None and ready_s > deadline[0]):
            raise MissionRejected(f"{refused.refusal}: the vehicle is busy with another mission transfer",
                                  refused.refusal.result_name) from None
        self.waited = True
        time.sleep(BUSY_RETRY_AFTER_S)


class _AckLost(LinkTimeout):
    """Internal: the upload sent every item but saw no final MISSION_ACK."""


class _AnsweredAfterTheEnd(Exception):
    """Internal: MISSION_ACK(ERROR) once every item went out; ``refusal`` if the read-back differs."""

    def __init__(self, refusal: MissionRejected) -> None:
        super().__init__(str(refusal))
        self.refusal = refusal


def _cancel_upload(client: MavlinkClient, mission_type: int, copies: int = 3) -> None:
    """Giving up an upload: MISSION_ACK(OPERATION_CANCELLED) (mavlink.io mission protocol,
    "Canceling Operations") so the vehicle drops the transfer and keeps its old list at once,
    instead of denying reads until its own timeout (PX4 drops a download of ours the same way).
    Best effort, a few copies for a lossy link."""
    msg = client.conn.mav.mission_ack_encode(client.target_system, client.target_component,
                                             mavlink2.MAV_MISSION_OPERATION_CANCELLED, mission_type)
    for _ in range(copies):
        try:
            client.send(msg)
        except LinkError:
            return


_ITEM_INT = mavlink2.MAVLink_mission_item_int_message
_REQUESTS = (mavlink2.MAVLink_mission_request_int_message, mavlink2.MAVLink_mission_request_message)


class _RequestLayout:
    """Where seq and mission_type sit in a request's payload, from pymavlink's definition of it."""

    def __init__(self, message_class):
        self.unpack = message_class.unpacker.unpack
        self.size = message_class.unpacker.size
        names = list(message_class.ordered_fieldnames)
        self.seq_at, self.type_at = names.index("seq"), names.index("mission_type")

    def seq_and_type(self, payload: bytes) -> tuple[int, int]:
        # MAVLink 2 strips trailing zero bytes (a mission_type of 0 is not sent); a longer payload
        # (a newer dialect's extensions) is cut to the fields this one knows, as pymavlink does.
        fields = self.unpack(payload[:self.size].ljust(self.size, b"\x00"))
        return fields[self.seq_at], fields[self.type_at]


_REQUEST_LAYOUTS = {cls.id: _RequestLayout(cls) for cls in _REQUESTS}


def item_templates(client: MavlinkClient, items: list[MissionItem], mission_type: int) -> list[frames.FrameTemplate]:
    """Each item's MISSION_ITEM_INT (seq = its index) as a frame made before the transfer:
    answering a request then only puts the packet sequence in (MavlinkClient.send_template).
    The fields in wire order, as pymavlink's MAVLink_mission_item_int_message.pack has them (a
    test holds the frames to pymavlink's, byte for byte)."""
    pack = _ITEM_INT.unpacker.pack
    target_system, target_component = client.target_system, client.target_component
    return [client.frame_template(_ITEM_INT, pack(
        item.param1, item.param2, item.param3, item.param4, int(item.x), int(item.y), float(item.z), seq,
        item.command, target_system, target_component, item.frame, item.current, item.autocontinue, mission_type))
        for seq, item in enumerate(items)]


class _Upload:
    """One transfer: the items, ready to send, and where it stands. The receive thread moves it on
    as it answers each request (MavlinkClient.answering, or the subscription on a signed link)."""

    requests = {cls.id: cls.crc_extra for cls in _REQUESTS}  # what it answers (connection.Responder)

    def __init__(self, client: MavlinkClient, items: list[MissionItem], mission_type: int):
        self.client, self.items, self.mission_type = client, items, mission_type
        self.count = len(items)
        # Templates make unsigned frames; on a signed link pymavlink packs and signs each answer.
        self.templates = None if client.is_signed else item_templates(client, items, mission_type)
        self.last_seq = -1  # the item last asked for
        self.highest_sent = -1
        self.misses = 0  # silences of timeout_s in a row
        self.heard_s = time.monotonic()  # when the vehicle last asked for an item (or the COUNT went out)
        self.error: BaseException | None = None  # raised while answering, for the waiting thread to raise

    def send_item(self, seq: int) -> None:
        if self.templates is not None:
            self.client.send_template(self.templates[seq])
        else:
            self.client.send(item_to_message(self.client, replace(self.items[seq], seq=seq,
                                                                   mission_type=self.mission_type)))

    def answer(self, msg_id: int, payload: bytes) -> bool:
        """A request straight from its bytes (on the receive thread); False for another mission type."""
        seq, mission_type = _REQUEST_LAYOUTS[msg_id].seq_and_type(payload)
        if mission_type != self.mission_type:
            return False
        self._answer_seq(seq)
        return True

    def on_request(self, msg) -> None:
        """A request pymavlink parsed (a signed link, or one the byte path declined)."""
        self._answer_seq(msg.seq)

    def _answer_seq(self, seq: int) -> None:
        if not 0 <= seq < self.count:
            return  # a request for an item that does not exist: ignore, it will re-request
        try:
            self.send_item(seq)
        except BaseException as error:  # noqa: BLE001 - the waiting thread raises it (and cancels)
            self.error = self.error or error
            return
        self.last_seq, self.misses = seq, 0
        self.highest_sent = max(self.highest_sent, seq)
        self.heard_s = time.monotonic()


def _upload_once(client, items, mission_type, timeout_s, retries, *, deadline=None) -> None:
    """One transfer. The receive thread answers each MISSION_REQUEST(_INT) the moment it arrives,
    from its bytes with the item packed beforehand (no hand-over to this thread per item, no
    pymavlink message object: see tools/upload_bench.py); this thread waits for the MISSION_ACK and
    resends after a silence."""
    what = _type_name(mission_type)
    upload = _Upload(client, items, mission_type)
    count = upload.count
    count_msg = client.conn.mav.mission_count_encode(client.target_system, client.target_component,
                                                      count, mission_type)
    of_type = _of_type(mission_type)
    with client.listen(["MISSION_ACK"], of_type) as inbox, client.answering(upload), \
            _subscribed(client, ["MISSION_REQUEST_INT", "MISSION_REQUEST"], upload.on_request, of_type):
        texts = client.statustext_mark()  # a NO_SPACE comes after "Only N items are supported"
        upload.heard_s = time.monotonic()
        client.send(count_msg)
        while True:
            if deadline is not None and time.monotonic() > deadline[0]:
                where = (f"all {count} items sent but no MISSION_ACK: the vehicle may hold the new list"
                         if count and upload.highest_sent == count - 1 else f"at item {upload.last_seq} of {count}")
                raise LinkTimeout(f"{what} upload to {client.endpoint.text} did not finish within its "
                                  f"{deadline[1]:g} s timeout ({where})")
            if upload.error is not None:
                raise upload.error
            quiet_s = upload.heard_s + timeout_s - time.monotonic()
            if quiet_s > 0:
                try:
                    msg = inbox.get(min(quiet_s, ANSWER_ERROR_POLL_S), what=f"{what} upload answer")
                except LinkTimeout:
                    continue  # the silence is judged against the latest request, above
            else:
                _after_silence(client, upload, count_msg, what=what, timeout_s=timeout_s, retries=retries)
                continue
            if upload.error is not None:
                raise upload.error  # an answer failed, though the vehicle re-asked and went on
            if msg.type == ACCEPTED:
                # A stale ACCEPTED (duplicate of an earlier transfer) must not end this one early.
                if count == 0 or upload.highest_sent == count - 1:
                    return
                continue
            if msg.type == INVALID_SEQUENCE:
                # ArduPilot's answer to an item it did not ask for (a copy the link doubled or
                # delayed, or our repeat after a lost request): the upload stays open and it asks
                # again for the one it wants (MissionItemProtocol.cpp:248-251).
                continue
            refusal = _refusal(client, msg, upload.last_seq, count=count, what=what, texts=texts,
                               mission_type=mission_type)
            if msg.type == mavlink2.MAV_MISSION_ERROR and upload.last_seq < 0:
                ours = (msg.target_system, msg.target_component) == (client.conn.mav.srcSystem,
                                                                     client.conn.mav.srcComponent)
                raise _Busy(refusal, ours=ours)
            if msg.type == mavlink2.MAV_MISSION_ERROR and count and upload.highest_sent == count - 1:
                # The last item went out: this ERROR may answer a second copy of it that reached
                # ArduPilot after the upload had ended (GCS_Common.cpp:940-943), its ACCEPTED lost
                # or still on its way. Only a read-back tells whether the vehicle has the list.
                raise _AnsweredAfterTheEnd(refusal)
            raise refusal


def _after_silence(client, upload: _Upload, count_msg, *, what, timeout_s, retries) -> None:
    """No request for ``timeout_s``: resend what the vehicle last asked for; every third silence
    restart the transfer with MISSION_COUNT (the vehicle may have dropped it: cancelled, timed out)."""
    upload.misses += 1
    upload.heard_s = time.monotonic()
    count = upload.count
    if upload.misses > retries:
        if count and upload.highest_sent == count - 1:
            raise _AckLost(f"{what} upload to {client.endpoint.text}: all {count} items sent "
                           f"but no MISSION_ACK within {retries + 1} tries of {timeout_s:g} s")
        where = f"after item {upload.last_seq} of {count}" if upload.last_seq >= 0 else "to MISSION_COUNT"
        raise LinkTimeout(f"{what} upload to {client.endpoint.text} stalled: no answer "
                          f"{where} within {retries + 1} tries of {timeout_s:g} s")
    if upload.last_seq < 0 or upload.misses % RESTART_EVERY == 0:
        client.send(count_msg)
    else:
        upload.send_item(upload.last_seq)


def _refusal(client, msg, last_seq: int, *, count, what, texts, mission_type) -> MissionRejected:
    """The MissionRejected for a MISSION_ACK other than ACCEPTED (with the capacity, if it said)."""
    name = mission_result_name(msg.type)
    capacity = None
    if last_seq >= 0:
        text = f"vehicle rejected {what} item {last_seq}: {explained(name)}"
    else:
        text = f"vehicle rejected the {what} ({count} items): {explained(name)}"
        if msg.type == mavlink2.MAV_MISSION_NO_SPACE:
            capacity = _stated_capacity(client.statustexts_since(texts), count)
        if capacity is not None:
            client.mission_capacity[mission_type] = capacity
            text += f": it takes at most {capacity}"
    error = MissionRejected(text, name)
    error.before_items = last_seq < 0
    error.capacity = capacity
    return error


@contextlib.contextmanager
def _subscribed(client: MavlinkClient, kinds, callback, predicate):
    subscription = client.subscribe(kinds, callback, predicate=predicate)
    try:
        yield subscription
    finally:
        client.unsubscribe(subscription)


_CAPACITY_TEXT = re.compile(r"\bOnly (\d+) items are supported")


def _stated_capacity(texts: list[str], count: int) -> int | None:
    """N of the last "Only N items are supported" (ArduPilot's words with NO_SPACE) if it explains
    the refusal of ``count`` items (0 < N < count); None for "Only 0", which means storage not ready."""
    for text in reversed(texts):
        found = _CAPACITY_TEXT.search(text)
        if found:
            stated = int(found.group(1))
            return stated if 0 < stated < count else None
    return None


def download(client: MavlinkClient, *, mission_type: int = MISSION, timeout_s: float = ITEM_TIMEOUT_S,
             retries: int = RETRIES, expect_count: int | None = None) -> list[MissionItem]:
    """Read the vehicle's list of ``mission_type``. With ``expect_count`` > 0, a count of 0 is
    retried a few times (PX4 once answered a download right after an upload with count 0)."""
    with client.transfer_lock:
        for attempt in range(EMPTY_DOWNLOAD_RETRIES + 1):
            items = _download_restarting(client, mission_type, timeout_s, retries)
            if items or not expect_count or attempt == EMPTY_DOWNLOAD_RETRIES:
                return items
            time.sleep(EMPTY_DOWNLOAD_DELAY_S)
    return items  # pragma: no cover


def _download_restarting(client, mission_type, timeout_s, retries) -> list[MissionItem]:
    """The list read from its MISSION_REQUEST_LIST, asked for again (DOWNLOAD_RESTARTS) where an
    item does not come; a count that does not come is the link's timeout at once."""
    for _ in range(DOWNLOAD_RESTARTS):
        count = _request_count(client, mission_type, timeout_s, retries)
        try:
            return _request_items(client, mission_type, count, timeout_s, retries)
        except LinkTimeout:
            continue  # PX4 may have ended the download: ask for the list again
    count = _request_count(client, mission_type, timeout_s, retries)
    return _request_items(client, mission_type, count, timeout_s, retries)


def _request_count(client, mission_type, timeout_s, retries) -> int:
    what = _type_name(mission_type)
    mav = client.conn.mav
    tsys, tcomp = client.target_system, client.target_component
    with client.listen(["MISSION_COUNT", "MISSION_ACK"], _of_type(mission_type)) as inbox:
        request_list = mav.mission_request_list_encode(tsys, tcomp, mission_type)
        count = None
        for _ in range(retries + 1):
            client.send(request_list)
            msg = _count_or_refusal(inbox, timeout_s, what)
            if msg is None:
                continue
            if msg.get_type() == "MISSION_ACK":
                name = mission_result_name(msg.type)
                raise MissionRejected(f"vehicle refused to send its {what}: {name}", name)
            count = msg.count
            break
        if count is None:
            raise LinkTimeout(f"no {what} count from {client.endpoint.text} within {retries + 1} "
                              f"tries of {timeout_s:g} s")
    return count


def _request_items(client, mission_type, count: int, timeout_s, retries) -> list[MissionItem]:
    what = _type_name(mission_type)
    mav = client.conn.mav
    tsys, tcomp = client.target_system, client.target_component
    items: list[MissionItem] = []
    with client.listen(["MISSION_ITEM_INT", "MISSION_ITEM", "MISSION_ACK"], _of_type(mission_type)) as inbox:
        for seq in range(count):
            request = mav.mission_request_int_encode(tsys, tcomp, seq, mission_type)
            item = None
            for _ in range(retries + 1):
                client.send(request)
                deadline = time.monotonic() + timeout_s
                while item is None and time.monotonic() < deadline:
                    try:
                        msg = inbox.get(max(0.0, deadline - time.monotonic()), what=f"{what} item {seq}")
                    except LinkTimeout:
                        break
                    if msg.get_type() == "MISSION_ACK":
                        if msg.type not in _ITEM_ANSWERS:
                            name = mission_result_name(msg.type)
                            raise MissionRejected(f"vehicle refused {what} item {seq}: {name}", name)
                        continue  # a late answer to an upload item
                    if msg.seq == seq:
                        item = message_to_item(msg, mission_type)
                if item is not None:
                    break
            if item is None:
                raise LinkTimeout(f"no {what} item {seq} of {count} from {client.endpoint.text} "
                                  f"within {retries + 1} tries of {timeout_s:g} s")
            items.append(item)
    client.send(mav.mission_ack_encode(tsys, tcomp, ACCEPTED, mission_type))
    return items


def _count_or_refusal(inbox, timeout_s: float, what: str):
    """The vehicle's MISSION_COUNT, or its refusal of the read, within ``timeout_s``; None if
    neither came. An answer to an upload item (_ITEM_ANSWERS) does not answer MISSION_REQUEST_LIST:
    it is a late one to the upload just finished (PX4 re-acks ACCEPTED every repeat of the last
    item once idle, ArduPilot answers it with ERROR; the vehicle re-requested that item while our
    answer was on its way, and each request got an answer). It is skipped and the wait goes on to
    the end of this try: a burst of them must not use up every try at once."""
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            msg = inbox.get(max(0.0, deadline - time.monotonic()), what=f"{what} count")
        except LinkTimeout:
            return None
        if not (msg.get_type() == "MISSION_ACK" and msg.type in _ITEM_ANSWERS):
            return msg


def _close(a: float, b: float, tol: float) -> bool:
    if math.isnan(a) or math.isnan(b):
        return math.isnan(a) == math.isnan(b) or (a if math.isnan(b) else b) == 0.0  # NaN may be kept as 0
    return abs(a - b) <= tol * max(1.0, abs(a), abs(b))


# Altitudes read back from ArduPilot are whole centimetres (float32 rounding on top of that).
_ALT_TOLERANCE_M = {"ardupilot": 0.0101}


def compare_items(sent: list[MissionItem], received: list[MissionItem], *,
                  home_at_zero: bool = False, autopilot: str | None = None) -> list[str]:
    """Differences between what was uploaded and what was read back (empty list = same mission).

    Each sent item is first turned into what ``autopilot`` returns for it (``readback``: the
    fields the autopilot stores, in its own frame); that prediction must then match the download
    up to float32 params, frames with or without the _INT suffix, and the ``current`` flag. With
    ``home_at_zero`` (ArduPilot) item 0 is skipped: the vehicle replaces it with its home."""
    problems = []
    if len(sent) != len(received):
        problems.append(f"uploaded {len(sent)} items, vehicle has {len(received)}")
    for a, b in zip(sent, received):
        if home_at_zero and a.seq == 0 and a.mission_type == MISSION:
            continue
        problems.extend(_item_differences(expected_readback(a, autopilot), b, autopilot))
    return problems


def _item_differences(want: MissionItem, got: MissionItem, autopilot: str | None) -> list[str]:
    where = f"item {want.seq}"
    if want.command != got.command:
        return [f"{where}: command {want.command} != {got.command}"]
    problems = []
    if plain_frame(want.frame) != plain_frame(got.frame):
        problems.append(f"{where}: frame {want.frame} != {got.frame}")
    if want.autocontinue != got.autocontinue:
        problems.append(f"{where}: autocontinue {want.autocontinue} != {got.autocontinue}")
    for n in (1, 2, 3, 4):
        field = f"param{n}"
        if not _close(getattr(want, field), getattr(got, field), 1e-5):
            problems.append(f"{where}: {field} {getattr(want, field)} != {getattr(got, field)}")
    if abs(int(want.x) - int(got.x)) > 1 or abs(int(want.y) - int(got.y)) > 1:
        problems.append(f"{where}: position {want.x},{want.y} != {got.x},{got.y}")
    tolerance_m = _ALT_TOLERANCE_M.get(autopilot or "")
    z_ok = abs(want.z - got.z) <= tolerance_m if tolerance_m is not None else _close(want.z, got.z, 1e-4)
    if not z_ok:
        problems.append(f"{where}: z {want.z} != {got.z}")
    return problems


def upload_verified(client: MavlinkClient, items: list[MissionItem], *, mission_type: int = MISSION,
                    timeout_s: float = ITEM_TIMEOUT_S, retries: int = RETRIES,
                    transfer_timeout_s: float | None = None) -> str:
    """Upload, download back, compare on a raw link (link.steps.upload_verified is the same over a
    VehicleClient); ``transfer_timeout_s`` bounds the upload. See :func:`readback_verdict`."""
    upload(client, items, mission_type=mission_type, timeout_s=timeout_s, retries=retries,
           transfer_timeout_s=transfer_timeout_s)
    back = download(client, mission_type=mission_type, timeout_s=timeout_s, retries=retries,
                    expect_count=len(items))
    return readback_verdict(items, back, mission_type=mission_type, home_at_zero=client.home_is_item_zero,
                            autopilot=client.autopilot)


def readback_verdict(items: list[MissionItem], back: list[MissionItem], *, mission_type: int,
                     home_at_zero: bool, autopilot: str | None) -> str:
    """"uploaded 9 items, verified" if ``back`` (downloaded) is ``items`` as the vehicle keeps them,
    else MissionRejected("... read back from the vehicle differs: ...", "VERIFY_MISMATCH")."""
    what = _type_name(mission_type)
    problems = compare_items(_numbered(items, mission_type), back, home_at_zero=home_at_zero, autopilot=autopilot)
    if problems:
        raise MissionRejected(f"{what} read back from the vehicle differs: {'; '.join(problems[:3])}",
                              "VERIFY_MISMATCH")
    noun = "item" if len(items) == 1 else "items"
    return f"uploaded {len(items)} {what} {noun}, verified" if mission_type != MISSION else \
        f"uploaded {len(items)} {noun}, verified"


def clear_all(client: MavlinkClient, *, mission_type: int = MISSION, timeout_s: float = ITEM_TIMEOUT_S,
              retries: int = RETRIES) -> None:
    """MISSION_CLEAR_ALL, retried until MISSION_ACK; MissionRejected if refused."""
    what = _type_name(mission_type)
    msg = client.conn.mav.mission_clear_all_encode(client.target_system, client.target_component,
                                                   mission_type)
    with client.transfer_lock, client.listen(["MISSION_ACK"], _of_type(mission_type)) as inbox:
        for _ in range(retries + 1):
            client.send(msg)
            try:
                ack = inbox.get(timeout_s, what=f"{what} clear ack")
            except LinkTimeout:
                continue
            if ack.type != ACCEPTED:
                name = mission_result_name(ack.type)
                raise MissionRejected(f"vehicle refused to clear its {what}: {name}", name)
            return
    raise LinkTimeout(f"no ack to {what} clear from {client.endpoint.text} within {retries + 1} "
                      f"tries of {timeout_s:g} s")


def set_current(client: MavlinkClient, seq: int, *, timeout_s: float = ITEM_TIMEOUT_S,
                retries: int = RETRIES) -> None:
    """MISSION_SET_CURRENT, confirmed by MISSION_CURRENT showing ``seq``."""
    msg = client.conn.mav.mission_set_current_encode(client.target_system, client.target_component, seq)
    with client.listen(["MISSION_CURRENT"], lambda m: m.seq == seq) as inbox:
        for _ in range(retries + 1):
            client.send(msg)
            try:
                inbox.get(timeout_s, what=f"MISSION_CURRENT {seq}")
                return
            except LinkTimeout:
                continue
    raise LinkTimeout(f"vehicle {client.endpoint.text} did not make item {seq} current within "
                      f"{retries + 1} tries of {timeout_s:g} s")
