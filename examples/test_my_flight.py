"""Your own flight tests, written with pytest and the habc_mission Python API.

    python -m pytest examples/                                  (the bundled emulator)
    python -m pytest examples/ --connect tcp:127.0.0.1:5760     (ArduPilot SITL, or any autopilot)

Each test plans a case, uploads the mission, flies it and asserts on what the vehicle's own
telemetry shows: the flight report's minimum clearance, cross-track error and flown length.
"""
import habc_mission
from habc_mission.scenario import scenario_from_dict


def test_paper_case1_keeps_its_clearance(flight_options):
    scenario = habc_mission.load("paper")
    result = habc_mission.fly_case(scenario, "case1", **flight_options)

    assert result.passed, result.verdict
    # The flown track (not only the plan) stays outside every obstacle grown by half the margin.
    assert result.min_clearance_m >= scenario.margin_m / 2
    # It followed the planned path closely and did not wander off.
    assert result.max_cross_track_m < 0.5
    assert result.flown_length_m < 1.5 * result.planned_length_m


def test_a_map_of_my_own(flight_options):
    """A map defined in the test itself: one pillar between start and goal."""
    scenario = scenario_from_dict({
        "name": "pillar",
        "description": "one round pillar in a 10 m room",
        "origin": {"lat": -35.363261, "lon": 149.165230, "alt": 584.0},
        "bounds": {"min": [-1.0, -3.0], "max": [9.0, 3.0]},
        "flight": {"altitude": 2.0, "speed": 1.0, "margin": 0.4, "acceptance_radius": 0.2},
        "obstacles": [{"name": "pillar", "circle": {"center": [4.0, 0.0], "radius": 1.0}}],
        "cases": [{"id": "across", "start": [0.0, 0.0], "goal": [8.0, 0.0]}],
    })
    plan = habc_mission.plan_case(scenario, "across", algorithm="habc", seed=7)
    assert plan.min_clearance_m >= 0.4  # the planner went around the pillar

    result = habc_mission.fly_case(scenario, "across", plan=plan, **flight_options)
    assert result.passed, result.verdict
    assert result.min_clearance_m >= 0.2


def test_two_paper_cases_in_one_campaign(flight_options, tmp_path):
    report = habc_mission.Campaign("paper", cases=["case7", "case10"], **flight_options).run()
    paths = report.write(tmp_path)

    assert report.passed, report.summary()
    assert [r.case for r in report.results] == ["case7", "case10"]
    assert all(p.exists() for p in paths)
