"""The whole job against real autopilots: upload verified, fly, campaign, MAVSDK backend, fence.

Each test starts its own SITL at the case's start (or elsewhere, for --anchor-at-vehicle) and
stops it. Skipped where the binaries are not configured (see sitl/real.py)."""
from __future__ import annotations

import json

import pytest

from habc_mission import cli
from habc_mission import mission as M
from habc_mission.scenario import resolve

AUTOPILOTS = ["ardupilot", "px4"]
pytestmark = pytest.mark.timeout(900)


def case_home(case_id: str, heading_deg: float = 0.0) -> tuple[float, float, float, float]:
    scenario, case = resolve(case_id)
    lat, lon, alt = M.local_to_geodetic(*case.start, scenario.origin)
    return float(lat), float(lon), float(alt), heading_deg


@pytest.mark.parametrize("autopilot", AUTOPILOTS)
def test_plan_upload_is_verified(start_real_sitl, capsys, autopilot):
    sitl = start_real_sitl(autopilot, case_home("case1"))
    code = cli.main(["plan", "--scenario", "case1", "--seed", "1", "--upload", sitl.connection,
                     "--autopilot", autopilot])
    out = capsys.readouterr().out
    assert code == 0, out
    assert "verified" in out


@pytest.mark.parametrize("backend", ["pymavlink", "mavsdk"])
@pytest.mark.parametrize("autopilot", AUTOPILOTS)
def test_fly_case1_passes(start_real_sitl, capsys, tmp_path, autopilot, backend):
    sitl = start_real_sitl(autopilot, case_home("case1"))
    report_path = tmp_path / "report.json"
    code = cli.main(["fly", "--scenario", "case1", "--seed", "1", "--connect", sitl.connection,
                     "--backend", backend, "--report", str(report_path)])
    out = capsys.readouterr().out
    assert code == 0, out
    report = json.loads(report_path.read_text())
    assert report["passed"] is True
    assert report["min_clearance_m"] >= report["verify_margin_m"]
