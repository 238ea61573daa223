"""habc_mission.pipeline's pure steps: scaling once, the one start check, anchoring, the timeout."""
from __future__ import annotations

import math

import pytest

from habc_mission import pipeline
from habc_mission.errors import InputError
from habc_mission.planning.plan import plan, require_feasible
from habc_mission.scenario import resolve


@pytest.fixture(scope="module")
def case1():
    scenario, case = resolve("case1", None)
    return scenario, require_feasible(plan(scenario, case.id, seed=1))


def _at(prepared, x_m, y_m) -> pipeline.VehicleLocation:
    lat, lon, alt, _ = pipeline.home_at(prepared.world, (x_m, y_m))
    return pipeline.VehicleLocation(lat, lon, alt)


def test_end_rtl_refuses_a_home_whose_straight_leg_from_the_start_is_blocked(case1):
    scenario, p = case1
    prepared = pipeline.prepare(scenario, p, end="rtl")
    start = p.waypoints[0]
    pipeline.place(prepared, _at(prepared, start[0] + 0.05, start[1]))  # a few cm off: fine
    with pytest.raises(InputError, match=r"--end rtl: .*not clear"):
        pipeline.place(prepared, _at(prepared, *p.waypoints[-1]), tolerance_m=100.0)  # "home" across the map


def test_the_start_check_has_one_tolerance_and_names_the_way_out(case1):
    scenario, p = case1
    prepared = pipeline.prepare(scenario, p)
    start = p.waypoints[0]
    assert pipeline.place(prepared, _at(prepared, start[0] + 1.9, start[1])) is prepared
    with pytest.raises(InputError, match=r"the vehicle is 2\.5 m from the start of case1 .*tolerance 2 m\): do X"):
        pipeline.place(prepared, _at(prepared, start[0], start[1] + 2.5), remedy="do X")


def test_anchoring_moves_the_map_so_the_start_is_where_the_vehicle_stands(case1):
    scenario, p = case1
    prepared = pipeline.prepare(scenario, p, scale=10.0)
    elsewhere = _at(prepared, 300.0, -200.0)
    anchored = pipeline.place(prepared, elsewhere, anchor=True)
    assert anchored.anchored and anchored.scale == 10.0
    assert pipeline.offset_from_start_m(anchored, elsewhere) == pytest.approx(0.0, abs=0.01)
    assert anchored.mission.home[:2] == pytest.approx((elsewhere.lat_deg, elsewhere.lon_deg), abs=1e-7)


def test_the_map_is_scaled_once_for_everything_that_flies(case1):
    scenario, p = case1
    prepared = pipeline.prepare(scenario, p, scale=10.0)
    assert prepared.flown_plan.length_m == pytest.approx(10.0 * p.length_m)
    assert prepared.world.margin_m == pytest.approx(10.0 * scenario.margin_m)
    assert prepared.mission.scale == 10.0
    assert pipeline.verify_margin(prepared.flown_plan) == pytest.approx(10.0 * pipeline.verify_margin(p))


def test_the_flight_timeout_counts_vehicle_time_at_the_speedup(case1):
    scenario, p = case1
    prepared = pipeline.prepare(scenario, p)
    real = pipeline.flight_timeout_s(prepared)
    assert pipeline.flight_timeout_s(prepared, speedup=10.0) - pipeline.WALL_SLACK_S == \
        pytest.approx((real - pipeline.WALL_SLACK_S) / 10.0)
    assert pipeline.flight_timeout_s(prepared, vehicle_s=300.0, speedup=20.0) == 300.0 / 20.0 + pipeline.WALL_SLACK_S
    assert math.isfinite(real) and real > pipeline.TAKEOFF_LANDING_S


def test_a_planned_mission_is_made_again_for_the_autopilot_the_vehicle_runs(case1):
    # The corner checks follow the autopilot (mission.corner_cut.TrackModel): a mission planned for
    # ArduPilot and flown on PX4 gets PX4's holds, not ArduPilot's with PX4's layout.
    scenario, p = case1
    for_ardupilot = pipeline.prepare(scenario, p)
    on_px4 = pipeline.for_vehicle(for_ardupilot, "px4")
    made_for_px4 = pipeline.prepare(scenario, p, autopilot="px4")
    assert on_px4.mission.autopilot == "px4" and on_px4.mission.items == made_for_px4.mission.items
    assert on_px4.mission.corners == made_for_px4.mission.corners
    handed = pipeline.prepare(scenario, p, mission=for_ardupilot.mission)  # a test's own mission: laid out only
    assert pipeline.for_vehicle(handed, "px4").mission.corners == for_ardupilot.mission.corners
