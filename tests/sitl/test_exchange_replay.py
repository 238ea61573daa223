"""Scripted mission-protocol exchanges recorded on the real autopilots (tools/record_exchanges.py,
ArduPilot 4.5.7 SITL and PX4 1.15.4 SIH, session 12), replayed against the emulator of the same
personality: each ground-station message is sent again from the same component and the emulator
must answer it as the real vehicle did (sitl/traces.py describe: counts, items, acks, the mission's
status texts), silence included."""
from __future__ import annotations

import time
from pathlib import Path

import pytest
from pymavlink import mavutil

from sitl.traces import GCS_SYSTEM_ID, RequestRepeats, describe, read_exchange, read_trace
from tests.conftest import gcs_connect
from tests.sitl.test_replay import download, replay_upload

TRACES = Path(__file__).resolve().parent.parent / "data" / "traces"
ANSWER_TIMEOUT_S = 5.0
# A recording's pause after a message longer than this (its steps are SETTLE_S = 0.5 s apart) is
# replayed as a pause: the vehicle's timeouts run in it (tools/record_exchanges.py ack-lost-then-upload).
LINGER_FROM_S = 1.0

# PX4 keeps one transfer and one partner (mavlink_mission.cpp _state, _transfer_partner_*): a second
# MISSION_REQUEST_LIST of the same type restarts the download for whoever sent it (:733-758), so the
# first component's next request gets "partner id mismatch" (:883-885) and the same component's request
# out of the restarted order ends the transfer with MISSION_ACK(ERROR) (:836-846); a fence list asked
# for mid-download is ignored (:767-771). ArduPilot answers every request from its store
# (MissionItemProtocol.cpp:103-160): both downloads are served.
# tools/record_exchanges.py EXCHANGES but current-after-upload (its own test below)
SCRIPTED = ("overlapping-downloads", "overlapping-transfers", "ack-lost-then-upload", "request-past-end",
            "upload-during-download", "unknown-types")
EXCHANGES = sorted(path for name in SCRIPTED for path in TRACES.glob(f"*-{name}.tlog"))


def _home(trace) -> tuple[float, float, float, float]:
    """The emulator's home: the first uploaded item's position (the exchanges keep no HOME_POSITION;
    the recordings ran at paper case 1's start)."""
    first = trace.uploads[0].items[0]
    return first.x / 1e7, first.y / 1e7, first.z if trace.autopilot == "ardupilot" else 0.0, 0.0


def _retargeted(msg, target_system: int):
    """The recorded message addressed to the emulator's system id (the real PX4 ran as instance N)."""
    fields = {name: getattr(msg, name) for name in msg.get_fieldnames()}
    fields["target_system"] = target_system
    return type(msg)(**fields)


def emulator_answers(conn, msg, component: int, marker: int, repeats: RequestRepeats,
                     until_s: float = 0.0) -> list[str]:
    """Send ``msg`` from ``component`` (None: nothing), then a TIMESYNC: the emulator answers in
    order on a link, so what it said before the TIMESYNC's answer is its whole answer to ``msg``
    (its retry timer's repeats of a request left out, as in the recording). Where the recording
    waited (until ``until_s``, time.monotonic(), e.g. for a vehicle's timeout), what the emulator
    says until then is part of the answer too."""
    conn.mav.srcComponent = component
    if msg is not None:
        conn.mav.send(msg)
    conn.mav.timesync_send(0, marker)
    repeats.next_step()
    said = []
    while True:
        answer = conn.recv_match(blocking=True, timeout=ANSWER_TIMEOUT_S)
        assert answer is not None, f"the emulator went silent after {msg.get_type()}"
        if answer.get_type() == "TIMESYNC" and answer.ts1 == marker:
            break
        if (words := describe(answer)) is not None and not repeats.is_repeat(words):
            said.append(words)
    while (left := until_s - time.monotonic()) > 0:
        answer = conn.recv_match(blocking=True, timeout=left)
        if answer is not None and (words := describe(answer)) is not None and not repeats.is_repeat(words):
            said.append(words)
    return said


@pytest.mark.skipif(not EXCHANGES, reason="no recorded exchanges under tests/data/traces")
@pytest.mark.parametrize("path", EXCHANGES, ids=[p.stem for p in EXCHANGES])
def test_emulator_answers_each_recorded_exchange_as_the_real_autopilot(make_emulator, path):
    trace = read_trace(path)
    emu = make_emulator(autopilot=trace.autopilot, speedup=1.0, home=_home(trace))
    conn = gcs_connect(emu.tcp_port)
    try:
        assert replay_upload(conn, trace.uploads[0]) == trace.uploads[0].result == 0
        repeats = RequestRepeats()
        emulator_answers(conn, None, 190, marker=1, repeats=repeats)  # what followed the upload's ACK
        steps = read_exchange(path)
        anchor = None  # (replay, recorded) send time of the step before a run of pauses
        for k, step in enumerate(steps):
            sent = _retargeted(step.sent, emu.config.sysid)
            if k == 0 or steps[k - 1].listened_s <= LINGER_FROM_S:
                anchor = (time.monotonic(), step.sent_s) if k == 0 else anchor_next
            anchor_next = (time.monotonic(), step.sent_s)
            until_s = 0.0
            if step.listened_s > LINGER_FROM_S:
                # the next message as long after the anchor as in the recording: the steps between
                # are replayed without their 0.5 s, so time since the anchor is what the recording had
                until_s = anchor[0] + (step.sent_s + step.listened_s - anchor[1])
            emulated = emulator_answers(conn, sent, step.component, marker=k + 2, repeats=repeats,
                                        until_s=until_s)
            assert sorted(set(emulated)) == sorted(set(step.answers)), (
                f"{path.name} step {k} ({step.component}: {step.sent}): real {step.answers}, emulator {emulated}")
    finally:
        conn.close()


# ArduPilot reports MISSION_CURRENT 0 after an upload on a fresh boot and after a second one: its
# _nav_cmd.index is AP_MISSION_CMD_INDEX_NONE until a mission starts, which get_current_nav_index()
# reports as 0 (AP_Mission.h:569-572, GCS_Common.cpp:5362), and an upload does not set it; a
# MISSION_SET_CURRENT on the ground does (2 here). A read-back flags no item current, also after that
# set-current: get_item compares the item's command id, not its seq, with the nav index
# (MissionItemProtocol_Waypoints.cpp:97-102).
CURRENT_AFTER_UPLOAD = TRACES / "ardupilot-current-after-upload.tlog"


def recorded_current(path: Path) -> list[tuple[str, set[int]]]:
    """Each upload and MISSION_SET_CURRENT of the recording, with the MISSION_CURRENT seqs the
    vehicle sent after it (an upload: after its ACCEPTED) until the next one."""
    log = mavutil.mavlink_connection(str(path), dialect="ardupilotmega")
    events: list[tuple[str, set[int]]] = []
    while (msg := log.recv_match()) is not None:
        kind, from_gcs = msg.get_type(), msg.get_srcSystem() == GCS_SYSTEM_ID
        if kind == "MISSION_ACK" and not from_gcs and msg.type == 0 and msg.mission_type == 0:
            events.append(("upload", set()))
        elif kind == "MISSION_SET_CURRENT" and from_gcs:
            events.append((f"set current {msg.seq}", set()))
        elif kind == "MISSION_CURRENT" and events:
            events[-1][1].add(msg.seq)
    return events


def emulated_current(conn, seconds: float = 1.0) -> set[int]:
    """The MISSION_CURRENT seqs the emulator sends within ``seconds`` (wall) of now."""
    seen, deadline = set(), time.monotonic() + seconds
    while (left := deadline - time.monotonic()) > 0:
        msg = conn.recv_match(type="MISSION_CURRENT", blocking=True, timeout=left)
        if msg is not None:
            seen.add(msg.seq)
    assert seen, "no MISSION_CURRENT from the emulator"
    return seen


def test_ardupilot_reports_mission_current_0_until_a_mission_starts(make_emulator):
    trace = read_trace(CURRENT_AFTER_UPLOAD)
    events = recorded_current(CURRENT_AFTER_UPLOAD)
    assert [(kind, seqs) for kind, seqs in events] == [("upload", {0}), ("upload", {0}), ("set current 2", {2})]
    assert len(trace.downloads) == len(events) and not any(it.current for d in trace.downloads for it in d.items)
    emu = make_emulator(autopilot="ardupilot", home=_home(trace))
    conn = gcs_connect(emu.tcp_port)
    try:
        conn.mav.command_long_send(1, 1, mavutil.mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                   mavutil.mavlink.MAVLINK_MSG_ID_MISSION_CURRENT, 200_000, 0, 0, 0, 0, 0)
        uploads = iter(trace.uploads)
        for (kind, real_seqs), real_download in zip(events, trace.downloads):
            if kind == "upload":
                assert replay_upload(conn, next(uploads)) == 0
            else:
                conn.mav.mission_set_current_send(1, 1, int(kind.split()[-1]))
            assert emulated_current(conn) == real_seqs, f"after the {kind}: real MISSION_CURRENT {real_seqs}"
            flagged = [item.seq for item in download(conn, 0) if item.current]
            assert flagged == [it.seq for it in real_download.items if it.current], (
                f"after the {kind}: the emulator's read-back flags {flagged} current, the real one none")
    finally:
        conn.close()


# PX4 confirms a MISSION_SET_CURRENT only with its next 1 Hz MISSION_CURRENT: the set-current stores
# the seq (mavlink_mission.cpp:687-697 -> update_active_mission, :163), so the navigator's result
# that follows equals it and nothing goes out at once (:501-509). Recorded on PX4 1.15.4 SIH: six
# set-currents at other points of its second were confirmed 0.2-0.9 s later, every MISSION_CURRENT
# 1.0 s after the one before; a read-back flags the seq current (:369, :382), and so it does the
# item an upload flags current (:1235, :1256). The emulator had answered each set-current at once.
SET_CURRENT = TRACES / "px4-set-current.tlog"
PERIOD_GAP_S = 0.9  # the least gap between two of PX4's 1 Hz MISSION_CURRENTs (recorded: 1.006 s)


def recorded_set_currents(path: Path) -> tuple[list[tuple[int, float]], float]:
    """Each MISSION_SET_CURRENT of the recording (its seq, the seconds to the first MISSION_CURRENT
    showing it), and the least gap between two MISSION_CURRENTs."""
    log = mavutil.mavlink_connection(str(path), dialect="ardupilotmega")
    tries: list[tuple[int, float]] = []
    pending, last_current_s, least_gap_s = None, None, float("inf")
    while (msg := log.recv_match()) is not None:
        if msg.get_type() == "MISSION_SET_CURRENT" and msg.get_srcSystem() == GCS_SYSTEM_ID:
            pending = (msg.seq, msg._timestamp)
        elif msg.get_type() == "MISSION_CURRENT":
            if last_current_s is not None:
                least_gap_s = min(least_gap_s, msg._timestamp - last_current_s)
            last_current_s = msg._timestamp
            if pending is not None and msg.seq == pending[0]:
                tries.append((pending[0], msg._timestamp - pending[1]))
                pending = None
    return tries, least_gap_s


def _set_current_answer(conn, seq: int, marker: int) -> tuple[bool, float]:
    """MISSION_SET_CURRENT ``seq`` then a TIMESYNC: whether MISSION_CURRENT ``seq`` came before the
    TIMESYNC's answer (at once), and the wall seconds until it came."""
    sent_s = time.monotonic()
    conn.mav.mission_set_current_send(1, 1, seq)
    conn.mav.timesync_send(0, marker)
    synced = False
    while time.monotonic() - sent_s < ANSWER_TIMEOUT_S:
        msg = conn.recv_match(type=["MISSION_CURRENT", "TIMESYNC"], blocking=True, timeout=ANSWER_TIMEOUT_S)
        assert msg is not None, "the emulator went silent after MISSION_SET_CURRENT"
        if msg.get_type() == "TIMESYNC":
            synced = synced or msg.ts1 == marker
        elif msg.seq == seq:
            return not synced, time.monotonic() - sent_s
    raise AssertionError(f"no MISSION_CURRENT {seq} within {ANSWER_TIMEOUT_S:g} s of MISSION_SET_CURRENT")


def test_px4_confirms_a_set_current_with_its_next_periodic_mission_current(make_emulator):
    trace = read_trace(SET_CURRENT)
    tries, least_gap_s = recorded_set_currents(SET_CURRENT)
    assert len(tries) == 6 and least_gap_s >= PERIOD_GAP_S and max(s for _, s in tries) > 0.5, tries
    emu = make_emulator(autopilot="px4", speedup=1.0, home=_home(trace))
    conn = gcs_connect(emu.tcp_port)
    try:
        assert replay_upload(conn, trace.uploads[0]) == 0
        answers = []
        for k, (seq, _) in enumerate(tries):
            time.sleep(0.17 * k)  # at other points of the emulator's second, as recorded
            answers.append(_set_current_answer(conn, seq, marker=100 + k))
            flagged = [item.seq for item in download(conn, 0) if item.current]
            assert flagged == [seq], f"after MISSION_SET_CURRENT {seq} the read-back flags {flagged}, the real one [{seq}]"
        # one may fall on the periodic message by chance; the real PX4 answered none at once
        assert sum(at_once for at_once, _ in answers) <= 1, f"answered at once: {answers}"
        assert all(took_s <= 1.0 + 0.2 for _, took_s in answers), answers
        # the upload flagging its last item current: the read-back flags it, as the real one's
        upload = trace.uploads[1]
        flagged_up = [item.seq for item in upload.items if item.current]
        assert replay_upload(conn, upload) == 0 and flagged_up == [3]
        assert [item.seq for item in download(conn, 0) if item.current] == flagged_up
        assert [item.seq for item in upload.readback.items if item.current] == flagged_up
    finally:
        conn.close()
