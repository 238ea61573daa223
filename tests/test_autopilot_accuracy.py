"""habc_mission.autopilot_accuracy: the note before a PX4 flight whose verify margin is under what
PX4 on GPS was measured to keep (docs/px4-sih.md), said by the pipeline's start check."""
from __future__ import annotations

import pytest

from habc_mission import autopilot_accuracy, pipeline
from habc_mission.planning.plan import plan, require_feasible
from habc_mission.scenario import resolve


@pytest.fixture(scope="module")
def case1():
    scenario, case = resolve("case1", None)
    return scenario, require_feasible(plan(scenario, case.id, seed=1))


def test_the_note_names_the_scale_that_gives_px4_its_margin():
    note = autopilot_accuracy.margin_note("px4", 0.1, scale=1.0)
    assert "exit 4" in note and "--scale 5 or more" in note and "0.10 m" in note
    assert "--scale 10 or more" in autopilot_accuracy.margin_note("px4", 0.1, scale=2.0)
    assert autopilot_accuracy.margin_note("px4", autopilot_accuracy.PX4_MIN_VERIFY_MARGIN_M) is None
    assert autopilot_accuracy.margin_note("ardupilot", 0.1) is None


@pytest.mark.parametrize("autopilot, scale, noted", [("px4", 1.0, True), ("px4", 5.0, False),
                                                     ("ardupilot", 1.0, False)])
def test_the_start_check_says_it_once_for_the_vehicle_it_found(case1, autopilot, scale, noted):
    scenario, p = case1
    prepared = pipeline.prepare(scenario, p, autopilot=autopilot, scale=scale)
    lat, lon, alt, _ = pipeline.home_at(prepared.world, prepared.flown_plan.waypoints[0])
    said = []
    pipeline.place(prepared, pipeline.VehicleLocation(lat, lon, alt), say=said.append)
    assert [line for line in said if line.startswith("note: PX4")] == ([said[0]] if noted else [])
