"""The whole job against real autopilots: upload verified, fly, campaign, MAVSDK backend, fence.

Each test starts its own SITL at the case's start (or elsewhere, for --anchor-at-vehicle) and
stops it. Skipped where the binaries are not configured (see sitl/real.py)."""
from __future__ import annotations

import json
import os

import pytest

from habc_mission import api, cli
from habc_mission.frames import scale_point
from habc_mission.mission.items import plan_to_mission
from habc_mission.scenario import resolve
from sitl import real

AUTOPILOTS = ["ardupilot", "px4"]
pytestmark = pytest.mark.timeout(900)


def case_home(case_id: str) -> tuple[float, float, float, float]:
    scenario, case = resolve(case_id)
    return api.home_at(scenario, case.start)


@pytest.mark.parametrize("autopilot", AUTOPILOTS)
def test_plan_upload_is_verified(start_real_sitl, capsys, autopilot):
    sitl = start_real_sitl(autopilot, case_home("case1"))
    code = cli.main(["plan", "--scenario", "case1", "--seed", "1", "--upload", sitl.connection,
                     "--autopilot", autopilot])
    out = capsys.readouterr().out
    assert code == 0, out
    assert "verified" in out


# PX4 SIH cannot fly the paper map at its own size (docs/px4-sih.md): its simulated GPS has 0.2 m
# white noise (SensorGpsSim.cpp:110-112, no parameter), and even with EKF2 told SIH's real sensor
# noise (sitl/real.py PX4_SIH_EKF2: the estimate then within ~0.1 m of SIH's groundtruth) the
# vehicle strays 0.3-0.7 m from the path (a sideways drift in the takeoff climb, hunting for the
# 0.2 m acceptance radius). habc_mission/autopilot_accuracy.py's rule: a verify margin of at least
# 0.5 m, i.e. --scale 5 on the paper map, where every measured flight passed (min clearance
# 0.704-0.755 m against 0.5 m); --scale 2 failed (0.191 m against 0.2 m).
CASE1_SCALE = {"ardupilot": [], "px4": ["--scale", "5", "--anchor-at-home"]}
MAVPROXY_UPLOAD = {"ardupilot": [], "px4": ["--scale", "5", "--anchor-at-vehicle"]}  # habc upload's spelling


@pytest.mark.parametrize("backend", ["pymavlink", "mavsdk"])
@pytest.mark.parametrize("autopilot", AUTOPILOTS)
def test_fly_case1_passes(start_real_sitl, capsys, tmp_path, autopilot, backend):
    sitl = start_real_sitl(autopilot, case_home("case1"))
    report_path = tmp_path / "report.json"
    code = cli.main(["fly", "--scenario", "case1", "--seed", "1", "--connect", sitl.connection,
                     "--backend", backend, "--report", str(report_path), *CASE1_SCALE[autopilot]])
    out = capsys.readouterr().out
    assert code == 0, out
    report = json.loads(report_path.read_text())
    assert report["passed"] is True
    assert report["min_clearance_m"] >= report["verify_margin_m"]


@pytest.mark.parametrize("autopilot", AUTOPILOTS)
def test_fly_case1_at_scale_10_passes(start_real_sitl, capsys, autopilot):
    # PX4 SIH strays 0.3-0.7 m from the path on GPS (docs/px4-sih.md): on the 12 m paper map that
    # leaves the 0.1 m verify margin; ten times larger, the margins are 1-2 m.
    sitl = start_real_sitl(autopilot, case_home("case1"))
    code = cli.main(["fly", "--scenario", "case1", "--seed", "1", "--connect", sitl.connection,
                     "--scale", "10", "--anchor-at-home"])
    out = capsys.readouterr().out
    assert code == 0, out
    assert "PASS" in out


@pytest.mark.parametrize("autopilot", AUTOPILOTS)
def test_the_real_fence_stops_a_mission_through_an_obstacle(start_real_sitl, autopilot):
    from dataclasses import replace

    from habc_mission.commands.fly import FlyOptions, fly_plan
    from habc_mission.commands.upload import LinkOptions
    from habc_mission.errors import VehicleFailsafe
    from habc_mission.planning.plan import plan, require_feasible
    from tests.commands.test_fly import _straight_line_mission

    scenario, case = resolve("case1")
    sitl = start_real_sitl(autopilot, case_home("case1"))
    p = require_feasible(plan(scenario, case.id, seed=1))
    bad = replace(_straight_line_mission(scenario, p),
                  fence_items=plan_to_mission(p, scenario, fence=True).fence_items)
    options = FlyOptions(link=LinkOptions(connect=sitl.connection, backend="pymavlink", signing_key=None,
                                          connect_timeout_s=30.0), guard_m=0.0)
    with pytest.raises(VehicleFailsafe, match=r"[Ff]ence") as info:
        fly_plan(scenario, p, options, mission=bad, say=print)
    assert info.value.exit_code == 5


def test_campaign_anchored_at_the_vehicle_passes_all_11_cases(start_real_sitl, capsys, tmp_path):
    _anchored_campaign(start_real_sitl("ardupilot", case_home("case1"), speedup=4.0), capsys, tmp_path)


def _anchored_campaign(sitl, capsys, tmp_path, *extra: str) -> None:
    """`campaign --scenario paper --anchor-at-vehicle` on one SITL for all 11 cases, each re-anchored."""
    code = cli.main(["campaign", "--scenario", "paper", "--connect", sitl.connection, "--anchor-at-vehicle",
                     *extra, "--out", str(tmp_path)])
    out = capsys.readouterr().out
    assert code == 0, out
    assert "11 of 11 cases passed" in out


@pytest.mark.parametrize("autopilot", AUTOPILOTS)
def test_the_mavproxy_module_uploads_and_flies_through_mavproxy(start_real_sitl, tmp_path, autopilot):
    from tests.mavproxy_session import MavproxySession

    sitl = start_real_sitl(autopilot, case_home("case1"))
    with MavproxySession(sitl.connection, tmp_path) as mavproxy:  # MAVProxy takes pymavlink strings
        mavproxy.expect(r"Detected vehicle", timeout_s=60)
        mavproxy.run("module load habc_mission.mavproxy_habc", r"^Loaded module habc_mission\.mavproxy_habc$")
        mavproxy.run("habc plan case1 --seed 1", r"^habc: planned case1", timeout_s=60)
        # PX4 through the module's own options, as CASE1_SCALE flies it: `habc upload --scale 5
        # --anchor-at-vehicle` (SIH's home wanders ~1 m after boot, docs/px4-sih.md).
        mavproxy.run(f"habc upload {' '.join(MAVPROXY_UPLOAD[autopilot])}".rstrip(),
                     r"^habc: uploaded \d+ items, verified$", timeout_s=120)
        mark = mavproxy.send("habc fly")  # the default timeout: from the flown path, as `fly`
        verdict = mavproxy.expect(r"^habc: (PASS|FAIL|error|internal error)", since=mark, timeout_s=600)
        assert verdict.group(1) == "PASS", "\n".join(line for line in mavproxy.transcript(mark)
                                                     if line.startswith("habc:"))


@pytest.mark.timeout(3600)  # 11 flights of 30-65 m on one SIH in real time
def test_campaign_on_px4_at_scale_5_anchored_at_the_vehicle_passes_all_11_cases(start_real_sitl, capsys, tmp_path):
    # PX4 SIH needs the paper map at 5x (see CASE1_SCALE)
    _anchored_campaign(start_real_sitl("px4", case_home("case1")), capsys, tmp_path, "--scale", "5")


# The noise-free SIH variant (docs/px4-sih.md, "SIH without its noise"): PX4 1.15.4 with SIH's sensor
# noise scaled by PX4_SIH_NOISE_SCALE, its estimator, controllers and parameters unchanged.
PX4_QUIET_BUILD_ENV = "HABC_PX4_QUIET_BUILD"


@pytest.fixture
def noise_free_px4(monkeypatch):
    """The noise-free SIH variant in place of the stock build for this test (skips without it)."""
    build = os.environ.get(PX4_QUIET_BUILD_ENV, "")
    if not build:
        pytest.skip(f"noise-free PX4 SIH not available: {PX4_QUIET_BUILD_ENV} is not set (docs/px4-sih.md)")
    monkeypatch.setenv(real.PX4_BUILD_ENV, build)
    monkeypatch.setenv("PX4_SIH_NOISE_SCALE", "0")


@pytest.mark.timeout(3600)  # 11 flights of 6-14 m on one SIH in real time, and its boot
def test_campaign_on_noise_free_px4_at_the_papers_scale_passes_all_11_cases(start_real_sitl, capsys, tmp_path,
                                                                            noise_free_px4):
    """The paper map at its own size on PX4: stock SIH's 0.2 m GPS noise (no parameter) is more than
    its margins hold (CASE1_SCALE), so this flies the variant with SIH's noise at zero."""
    _anchored_campaign(start_real_sitl("px4", case_home("case1")), capsys, tmp_path)


# The campaign's scale per autopilot (CASE1_SCALE's reason), and ArduPilot's SITL speedup (the anchored test's).
CAMPAIGN_SCALE = {"ardupilot": 1.0, "px4": 5.0}
CAMPAIGN_SPEEDUP = {"ardupilot": {"speedup": 4.0}, "px4": {}}


@pytest.mark.timeout(3600)  # PX4: 11 boots of ~40 s and flights of 30-65 m in real time
@pytest.mark.parametrize("autopilot", AUTOPILOTS)
def test_campaign_with_the_home_at_each_cases_start_passes_all_11_cases(start_real_sitl, capsys, tmp_path, autopilot):
    """`campaign` with the vehicle at each case's start, as on the emulator, but without moving it: a
    real vehicle cannot be moved between cases, so each case gets a fresh SITL at its start (scaled
    with the map) and `campaign --cases CASE` checks the vehicle stands there (no anchoring)."""
    _campaign_per_case_home(start_real_sitl, capsys, tmp_path, autopilot, CAMPAIGN_SCALE[autopilot],
                            **CAMPAIGN_SPEEDUP[autopilot])


@pytest.mark.timeout(3600)  # 11 boots of ~40 s and flights of 6-14 m in real time
def test_campaign_on_noise_free_px4_with_the_home_at_each_cases_start_passes_all_11_cases(
        start_real_sitl, capsys, tmp_path, noise_free_px4):
    """The same at the paper's own size, on the noise-free SIH variant (the anchored test's reason)."""
    _campaign_per_case_home(start_real_sitl, capsys, tmp_path, "px4", 1.0)


def _campaign_per_case_home(start_real_sitl, capsys, tmp_path, autopilot: str, scale: float, **sitl_kwargs) -> None:
    scenario = api.load("paper")
    verdicts = {}
    for case in scenario.cases:
        sitl = start_real_sitl(autopilot, api.home_at(scenario, scale_point(case.start, scale)), **sitl_kwargs)
        code = cli.main(["campaign", "--scenario", "paper", "--cases", case.id, "--connect", sitl.connection,
                         "--scale", f"{scale:g}", "--out", str(tmp_path / case.id)])
        sitl.stop()
        out = capsys.readouterr().out
        with capsys.disabled():
            print(out)  # every case's lines, for the log (pytest -s)
        verdicts[case.id] = (code, "1 of 1 cases passed" in out)
    failed = {case: code for case, (code, passed) in verdicts.items() if code != 0 or not passed}
    assert not failed, f"cases that failed (exit code): {failed}"
    assert len(verdicts) == 11


@pytest.mark.timeout(3600)  # 11 flights of 60-130 m: ArduPilot at --speedup 4, PX4 in real time (~30 min)
@pytest.mark.parametrize("autopilot", AUTOPILOTS)
def test_campaign_at_scale_10_anchored_at_the_vehicle_passes_all_11_cases(start_real_sitl, capsys, tmp_path, autopilot):
    sitl = start_real_sitl(autopilot, case_home("case1"), **CAMPAIGN_SPEEDUP[autopilot])
    _anchored_campaign(sitl, capsys, tmp_path, "--scale", "10")
