"""The ground-truth track stays bounded in memory, reads like the list it replaced, and can be
streamed to CSV completely."""
from __future__ import annotations

import numpy as np
import pytest

from sitl.server import Emulator, SitlConfig
from sitl.truth import COLUMNS, DEFAULT_MAX_ROWS, TruthTrack

pytestmark = pytest.mark.timeout(60)


def rows(n, start=0):
    return [tuple(float(i * 10 + k) for k in range(len(COLUMNS))) for i in range(start, start + n)]


def test_memory_is_bounded_and_the_newest_rows_are_kept():
    track = TruthTrack(max_rows=1000, chunk_rows=100)
    sent = rows(10_000)
    for row in sent:
        track.append(row)
    assert len(track) <= 1000 + 100 - 1
    assert track.dropped + len(track) == len(sent)
    kept = sent[-len(track):]
    assert list(track) == kept
    assert track[-1] == sent[-1] and track[0] == kept[0] and track[len(track) - 1] == sent[-1]
    assert track[-3:] == kept[-3:] and track[5:8] == kept[5:8]
    assert track.array().shape == (len(track), len(COLUMNS))
    with pytest.raises(IndexError):
        track[len(track)]
    track.clear()
    assert len(track) == 0 and not track and list(track) == []


def test_reads_like_a_list_of_tuples_below_the_cap():
    track = TruthTrack(max_rows=8, chunk_rows=4)
    sent = rows(6)
    for row in sent:
        track.append(row)
    assert len(track) == 6 and list(track) == sent and [r[4:7] for r in track] == [r[4:7] for r in sent]
    assert max(r[1] for r in track) == sent[-1][1]


def test_csv_stream_keeps_every_row_beyond_the_memory_cap(tmp_path):
    path = tmp_path / "truth.csv"
    track = TruthTrack(max_rows=50, chunk_rows=10)
    sent = rows(5)
    for row in sent[:2]:
        track.append(row)
    track.stream_csv(str(path))  # rows already held go first
    more = rows(500, start=5)
    for row in sent[2:] + more:
        track.append(row)
    track.close()
    lines = path.read_text().splitlines()
    assert lines[0] == ",".join(COLUMNS)
    assert len(lines) == 1 + 505 and len(track) < 60
    back = np.loadtxt(path, delimiter=",", skiprows=1)
    assert back[-1] == pytest.approx(more[-1]) and back[0] == pytest.approx(sent[0])


def test_the_vehicle_records_into_a_bounded_track():
    with Emulator(SitlConfig(speedup=0, listen="tcp:127.0.0.1:0")) as emu:
        track = emu.vehicle.truth_track
        assert isinstance(track, TruthTrack) and track.max_rows == DEFAULT_MAX_ROWS
        assert DEFAULT_MAX_ROWS * len(COLUMNS) * 8 < 20e6  # at most ~14 MB per vehicle
        emu.vehicle.truth_track = TruthTrack(max_rows=200, chunk_rows=50)
        emu.step(10.0)  # 500 ticks
        small = emu.vehicle.truth_track
        assert 200 <= len(small) <= 249 and small.dropped + len(small) == 500
        assert small[-1][0] == pytest.approx(emu.clock.now())
