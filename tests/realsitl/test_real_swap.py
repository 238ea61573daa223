"""The in-flight swap (issue 14) against real autopilots through the pipeline: ``habc-mission fly
--events`` with a zone that appears across the planned path mid-flight, on real ArduPilot Copter
SITL and PX4 SIH. Skipped where the binaries are not configured (see sitl/real.py)."""
from __future__ import annotations

import json

import numpy as np
import pytest

from habc_mission import api, cli, pipeline
from habc_mission.popup import point_at
from habc_mission.scenario import resolve

pytestmark = pytest.mark.timeout(900)
AUTOPILOTS = ["ardupilot", "px4"]
# PX4 SIH strays 0.3-0.7 m from the path on GPS: flown at --scale 5 (verify margin 0.5 m), as
# test_real_autopilots.py flies case1 (docs/px4-sih.md)
SCALE = {"ardupilot": [], "px4": ["--scale", "5", "--anchor-at-home"]}
AHEAD_M = 3.0  # the zone appears when the vehicle is this much of path (paper metres) before its centre
FRACTION = 0.3  # where on the planned path the zone is centred
RADIUS_M = 0.35


def events_file(path, plan) -> None:
    """One [[events]] table: a circle across the planned path at FRACTION of it, known AHEAD_M before."""
    centre = point_at(np.asarray(plan.waypoints, float), FRACTION * plan.length_m)
    at = FRACTION - AHEAD_M / plan.length_m
    path.write_text(f"""[[events]]
at_fraction = {at:.6f}
action = "add"
[events.zone]
name = "popup"
circle = {{ center = [{centre[0]:.6f}, {centre[1]:.6f}], radius = {RADIUS_M} }}
""")


@pytest.mark.parametrize("autopilot", AUTOPILOTS)
def test_a_zone_across_the_path_is_flown_round_on_the_real_autopilot(start_real_sitl, capsys, tmp_path, autopilot):
    scenario, case = resolve("case1")
    plan = pipeline.plan_case(scenario, "case1", seed=1)
    events = tmp_path / "events.toml"
    events_file(events, plan)
    sitl = start_real_sitl(autopilot, api.home_at(scenario, case.start))
    report_path = tmp_path / "report.json"
    code = cli.main(["fly", "--scenario", "case1", "--seed", "1", "--connect", sitl.connection,
                     "--events", str(events), "--report", str(report_path), *SCALE[autopilot]])
    captured = capsys.readouterr()
    out = captured.out + captured.err
    print(out)  # the swap's lines, for the record (pytest -s)
    assert code == 0, out
    report = json.loads(report_path.read_text())
    assert report["passed"] is True, out
    (entry,) = report["events"]
    assert entry["zone"] == "popup" and entry["action"] == "add" and entry["passed"] is True, entry
    # the swap happened: a new mission was uploaded, verified, made current, and flown onto
    assert entry["replan_s"] is not None and entry["upload_s"] is not None and entry["swap_s"] is not None, entry
    assert "new mission on the vehicle" in out
    assert entry["clearance_after_m"] >= report["verify_margin_m"]
    assert report["min_clearance_m"] >= report["verify_margin_m"]
