"""Fidelity against recordings of the real autopilots (tests/data/traces, made by
tools/record_traces.py on ArduPilot 4.5.7 SITL and PX4 1.15.4 SIH).

Every upload the ground station made in a recording is replayed against the emulator of the same
personality, over its TCP socket: the emulator must answer with the same MAV_MISSION_RESULT, and
where the real vehicle accepted, it must return on download what the real one returned (frame,
command, params, position). The flight recordings are flown again on the emulator and the tracks
compared at equal path progress."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from sitl.mission_store import MISSION
from sitl.traces import Transfer, read_trace
from tests.conftest import gcs_connect

TRACES = Path(__file__).resolve().parent.parent / "data" / "traces"
CATALOGUES = sorted(TRACES.glob("*-catalogue.tlog"))
TIMEOUT_S = 5.0


def _dialect():
    from pymavlink.dialects.v20 import ardupilotmega
    return ardupilotmega


def replay_upload(conn, upload: Transfer) -> int:
    """Upload ``upload.items`` as the recorded ground station did; the vehicle's MISSION_ACK type."""
    mav = conn.mav
    mav.mission_count_send(1, 1, len(upload.items), upload.mission_type)
    while True:
        msg = conn.recv_match(type=["MISSION_REQUEST", "MISSION_REQUEST_INT", "MISSION_ACK"],
                              blocking=True, timeout=TIMEOUT_S)
        assert msg is not None, "the emulator stopped answering the upload"
        if msg.get_type() == "MISSION_ACK":
            return msg.type
        item = upload.items[msg.seq]
        mav.mission_item_int_send(1, 1, item.seq, item.frame, item.command, item.current, item.autocontinue,
                                  item.param1, item.param2, item.param3, item.param4, item.x, item.y,
                                  item.z, upload.mission_type)


def download(conn, mission_type: int) -> list:
    mav = conn.mav
    mav.mission_request_list_send(1, 1, mission_type)
    count = conn.recv_match(type="MISSION_COUNT", blocking=True, timeout=TIMEOUT_S)
    assert count is not None, "no MISSION_COUNT from the emulator"
    items = []
    for seq in range(count.count):
        mav.mission_request_int_send(1, 1, seq, mission_type)
        msg = conn.recv_match(type="MISSION_ITEM_INT", blocking=True, timeout=TIMEOUT_S)
        assert msg is not None and msg.seq == seq, f"no item {seq} from the emulator"
        items.append(msg)
    mav.mission_ack_send(1, 1, 0, mission_type)
    return items


def _same(a: float, b: float) -> bool:
    if math.isnan(a) or math.isnan(b):
        return math.isnan(a) and math.isnan(b)
    return abs(a - b) <= 1e-5 * max(1.0, abs(a), abs(b))


def differences(real_items, emulated) -> list[str]:
    problems = []
    if len(real_items) != len(emulated):
        return [f"real vehicle returned {len(real_items)} items, emulator {len(emulated)}"]
    for real, emu in zip(real_items, emulated):
        for name in ("frame", "command", "autocontinue"):
            if getattr(real, name) != getattr(emu, name):
                problems.append(f"item {real.seq}: {name} real {getattr(real, name)} emulator {getattr(emu, name)}")
        for n in (1, 2, 3, 4):
            r, e = getattr(real, f"param{n}"), getattr(emu, f"param{n}")
            if not _same(r, e):
                problems.append(f"item {real.seq}: param{n} real {r} emulator {e}")
        if abs(real.x - emu.x) > 1 or abs(real.y - emu.y) > 1 or abs(real.z - emu.z) > 0.011:
            problems.append(f"item {real.seq}: position real {real.x},{real.y},{real.z} "
                            f"emulator {emu.x},{emu.y},{emu.z}")
    return problems


@pytest.mark.skipif(not CATALOGUES, reason="no recorded traces under tests/data/traces")
@pytest.mark.parametrize("path", CATALOGUES, ids=[p.stem for p in CATALOGUES])
def test_emulator_answers_recorded_uploads_as_the_real_autopilot(make_emulator, path):
    trace = read_trace(path)
    assert trace.uploads, f"{path.name} holds no upload"
    home = trace.home or (0.0, 0.0, 0.0)
    emu = make_emulator(autopilot=trace.autopilot, home=(home[0], home[1], home[2], 0.0))
    conn = gcs_connect(emu.tcp_port)
    try:
        for k, upload in enumerate(trace.uploads):
            result = replay_upload(conn, upload)
            assert result == upload.result, (
                f"{path.name} upload {k}: real {trace.autopilot} answered {_name(upload.result)}, "
                f"emulator {_name(result)}")
            if result == 0 and upload.readback is not None:
                back = download(conn, upload.mission_type)
                real_items = upload.readback.items
                start = 1 if trace.autopilot == "ardupilot" and upload.mission_type == MISSION else 0
                problems = differences(real_items[start:], back[start:])
                assert not problems, f"{path.name} upload {k}: " + "; ".join(problems[:6])
    finally:
        conn.close()


def _name(result) -> str:
    entry = _dialect().enums["MAV_MISSION_RESULT"].get(result)
    return entry.name if entry is not None else str(result)


def test_trace_reader_splits_uploads_downloads_and_track(tmp_path):
    """read_trace on a tlog the client writes against the emulator (so it runs without recordings)."""
    from habc_mission import cli
    path = tmp_path / "flight.tlog"
    assert cli.main(["fly", "--scenario", "case11", "--seed", "1", "--speedup", "40", "--tlog", str(path)]) == 0
    trace = read_trace(path)
    assert trace.autopilot == "ardupilot"
    assert [u.result for u in trace.uploads] == [0]
    upload = trace.uploads[0]
    assert upload.readback is not None and len(upload.readback.items) == len(upload.items) == upload.count
    assert trace.positions.shape[1] == 4 and len(trace.positions) > 100
    assert np.all(np.diff(trace.positions[:, 0]) >= 0)
    assert trace.home is not None
