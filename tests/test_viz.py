"""Pictures: the .rrd recording holds the streams logged, the PNG is written."""
from __future__ import annotations

import numpy as np
import pytest

from habc_mission import viz
from habc_mission.errors import InputError
from habc_mission.mission.corner_cut import predicted_track
from habc_mission.planning.exact import shortest_path
from habc_mission.planning.plan import Plan
from habc_mission.scenario import bundled_scenarios, load_scenario
from habc_mission.verify import Track, verify_track


@pytest.fixture(scope="module")
def flight():
    paper = load_scenario(bundled_scenarios()["paper"])
    path = shortest_path(paper, paper.case("case5"), paper.margin_m)
    plan = Plan(scenario="paper", case="case5", algorithm="exact", seed=None, waypoints=tuple(map(tuple, path)),
                length_m=0.0, min_clearance_m=0.0, feasible=True, runtime_s=0.0, convergence=(),
                margin_m=paper.margin_m, shortcut=True, unshortened_length_m=0.0)
    s, xy = predicted_track(path, paper.flight.speed_m_s)
    track = Track(t_s=s / paper.flight.speed_m_s, x_m=xy[:, 0], y_m=xy[:, 1], alt_m=np.full(len(s), 2.0))
    return paper, plan, track, verify_track(paper, plan, track)


def test_recording_holds_every_stream(tmp_path, flight, monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr(viz.sys, "platform", "linux")
    paper, plan, track, report = flight
    progress = (track.t_s, np.minimum(np.arange(len(track)) // 20, 7), 8)
    path = viz.write_recording(tmp_path / "flight.rrd", paper, plan, track=track, progress=progress,
                               report=report, spawn=True)  # no display: spawn is skipped, the file written
    assert path.stat().st_size > 1000
    entities = viz.recording_entities(path)
    expected = {"/world/plan", "/world/plan/waypoints", "/world/track", "/world/track/line",
                "/plots/clearance", "/plots/mission_item", "/mission/log", "/report"}
    expected |= {f"/world/obstacles/{o.name}" for o in paper.obstacles}
    expected |= {f"/world/margins/{o.name}" for o in paper.obstacles}
    assert expected <= entities
    from rerun.chunk import RrdReader

    chunks = RrdReader(str(path)).stream().to_chunks()
    (plan_chunk,) = [c for c in chunks if c.entity_path == "/world/plan"]
    strips = plan_chunk.to_record_batch().column("LineStrips2D:strips").to_pylist()
    assert np.allclose(np.array(strips[0][0]), np.array(plan.waypoints), atol=1e-5)
    track_batches = [c.to_record_batch() for c in chunks if c.entity_path == "/world/track"]
    assert sum(b.num_rows for b in track_batches) == len(track)
    assert all("sim_time" in b.schema.names for b in track_batches)


def test_streaming_api_writes_live_samples(tmp_path, flight):
    paper, plan, track, _ = flight
    rec = viz.open_recording(tmp_path / "live.rrd")
    viz.log_obstacles(rec, paper)
    viz.log_plan(rec, plan.waypoints)
    for t, x, y in zip(track.t_s[:20], track.x_m[:20], track.y_m[:20]):
        viz.log_position(rec, t, x, y)
        viz.log_clearance(rec, t, 1.0)
        viz.log_progress(rec, t, 3, total=8)
    viz.close_recording(rec)
    entities = viz.recording_entities(tmp_path / "live.rrd")
    assert {"/world/track", "/plots/clearance", "/plots/mission_item", "/world/plan"} <= entities


def test_unreadable_recording_is_an_input_error(tmp_path):
    bad = tmp_path / "bad.rrd"
    bad.write_bytes(b"not a recording")
    with pytest.raises(InputError, match="bad.rrd"):
        viz.recording_entities(bad)


def test_display_detection(monkeypatch):
    monkeypatch.setattr(viz.sys, "platform", "linux")
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert not viz.display_available()
    monkeypatch.setenv("DISPLAY", ":0")
    assert viz.display_available()


def test_png_written(tmp_path, flight):
    paper, plan, track, report = flight
    path = viz.write_png(tmp_path / "flight.png", paper, plan, track, report=report)
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000
    scaled = viz.write_png(tmp_path / "plan.png", paper, plan, scale=3.0)
    assert scaled.read_bytes()[:4] == b"\x89PNG"
