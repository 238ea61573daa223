"""Campaigns: the report (markdown, JSON, CSV, PNG) and its exit code from synthetic rows, the
CLI's options, and real campaigns on the bundled emulator (all 11 paper cases)."""
from __future__ import annotations

import csv
import io
import json
import math
import socket

import matplotlib.image
import pytest

from habc_mission import api, pipeline
from habc_mission.campaign import Campaign, CampaignReport, CampaignSettings, CaseResult
from habc_mission.cli import build_parser, main
from habc_mission.errors import InputError, ScenarioError


def synthetic_report(*results: CaseResult) -> CampaignReport:
    return CampaignReport(scenario=api.load("paper"), target="test", settings=CampaignSettings(),
                          results=list(results))


GOOD = CaseResult(case="case1", passed=True, verdict="pass", exit_code=0, planned_length_m=11.4,
                  flown_length_m=11.9, min_clearance_m=0.18, max_cross_track_m=0.07, duration_s=21.5,
                  planned=((0.0, 5.0), (8.0, -2.0)), track=((0.0, 5.0), (4.0, 1.6), (8.0, -2.0)))
CLOSE = CaseResult(case="case2", passed=False, verdict="track entered the verify margin", exit_code=4,
                   planned_length_m=9.0, flown_length_m=9.2, min_clearance_m=0.05, max_cross_track_m=0.3,
                   duration_s=19.0, legs_duration_s=10.4, planned=((2.0, 5.0), (6.0, -5.0)),
                   track=((2.0, 5.0), (6.0, -5.0)))
LINK = CaseResult(case="case3", passed=False, verdict="no heartbeat", exit_code=5)
NOPATH = CaseResult(case="case4", passed=False, verdict="no path", exit_code=3)


def test_report_files_have_one_row_per_case(tmp_path):
    report = synthetic_report(GOOD, CLOSE, LINK)
    paths = report.write(tmp_path / "out")
    assert [p.name for p in paths] == ["campaign.md", "campaign.json", "campaign.csv", "campaign.png"]
    rows = list(csv.DictReader(io.StringIO(paths[2].read_text())))
    assert [r["case"] for r in rows] == ["case1", "case2", "case3"]
    assert rows[0]["min_clearance_m"] == "0.18" and rows[0]["passed"] == "True"
    assert rows[2]["flown_length_m"] == "-"  # never flew
    data = json.loads(paths[1].read_text())
    assert [c["case"] for c in data["cases"]] == ["case1", "case2", "case3"]
    assert data["passed"] is False and data["cases"][2]["min_clearance_m"] is None
    assert data["cases"][0]["track"][1] == [4.0, 1.6]
    markdown = paths[0].read_text()
    table = [line for line in markdown.splitlines() if line.startswith("| case") and "planned" not in line]
    assert len(table) == 3
    assert "| case2 | 9.00 | 9.20 | 0.05 | 0.30 | 19.0 | 10.4 | FAIL: track entered the verify margin |" in markdown
    assert rows[1]["legs_duration_s"] == "10.40" and rows[0]["legs_duration_s"] == "-"
    assert "![flown tracks](campaign.png)" in markdown
    image = matplotlib.image.imread(paths[3])
    assert image.shape[0] > 300 and image.shape[1] > 300


@pytest.mark.parametrize("results, code", [
    ((GOOD,), 0),
    ((GOOD, CLOSE), 4),
    ((GOOD, CLOSE, LINK), 5),
    ((GOOD, NOPATH), 3),
    ((NOPATH, CLOSE), 4),
    ((), 2),
])
def test_exit_code_is_the_most_serious_failure(results, code):
    report = synthetic_report(*results)
    assert report.exit_code == code
    assert report.passed == (code == 0)


def test_summary_names_the_failed_cases():
    assert synthetic_report(GOOD, CLOSE, LINK).summary() == \
        "campaign paper on test: 1 of 3 cases passed (failed: case2, case3)"


def test_campaign_checks_case_ids_and_settings_up_front():
    with pytest.raises(ScenarioError, match="case99"):
        Campaign("paper", cases=["case1", "case99"])
    with pytest.raises(InputError, match="speedup"):
        CampaignSettings(speedup=0)
    with pytest.raises(InputError, match="end must be"):
        CampaignSettings(end="crash")
    assert Campaign("paper").cases == [f"case{i}" for i in range(1, 12)]


def test_cli_options_reach_the_settings():
    args = build_parser().parse_args(["campaign", "--scenario", "paper", "--cases", "case1", "case7",
                                      "--connect", "tcp:127.0.0.1:5760", "--speedup", "5",
                                      "--anchor-at-vehicle", "--out", "x"])
    assert args.cases == ["case1", "case7"] and args.connect == "tcp:127.0.0.1:5760"
    assert args.speedup == 5.0 and args.anchor_at_vehicle and args.out == "x"
    assert build_parser().parse_args(["campaign"]).connect == "emulator"


def test_cli_bad_case_is_one_line_exit_2(capsys):
    assert main(["campaign", "--cases", "case99"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "case99" in err[0]


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_no_vehicle_is_one_line_exit_5(capsys):
    port = free_udp_port()
    code = main(["campaign", "--connect", f"udpin:127.0.0.1:{port}", "--connect-timeout", "0.5",
                 "--cases", "case1"])
    assert code == 5
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"habc-mission: error: no heartbeat from udpin:127.0.0.1:{port} within 0.5 s"]


# ---------------------------------------------------------------------------- on the emulator

SPEEDUP = "50"


@pytest.mark.timeout(120)
def test_all_11_paper_cases_fly_and_pass_on_the_emulator(tmp_path, capsys):
    code = main(["campaign", "--scenario", "paper", "--speedup", SPEEDUP, "--out", str(tmp_path)])
    out = capsys.readouterr().out
    assert code == 0, out
    rows = list(csv.DictReader(io.StringIO((tmp_path / "campaign.csv").read_text())))
    assert [r["case"] for r in rows] == [f"case{i}" for i in range(1, 12)]
    data = json.loads((tmp_path / "campaign.json").read_text())
    for case in data["cases"]:
        report = case["report"]
        assert case["passed"] and report["passed"] and report["violations"] == []
        assert case["min_clearance_m"] >= report["verify_margin_m"] == pytest.approx(0.1)
        assert case["flown_length_m"] == pytest.approx(case["planned_length_m"], rel=0.15)
        assert len(case["track"]) == report["samples"] > 100  # 10 Hz telemetry
        start, goal = case["planned"][0], case["planned"][-1]
        assert math.dist(case["track"][0], start) < 0.3 and math.dist(case["track"][-1], goal) < 0.5
    assert "11 of 11 cases passed" in out and (tmp_path / "campaign.png").stat().st_size > 10_000


def test_a_case_that_violates_clearance_fails_alone_and_the_campaign_goes_on(monkeypatch):
    """case7's verify margin made larger than any flight can keep: the live guard brakes and
    the row fails with exit 4; the airborne vehicle is reset and case10 still flies and passes."""
    real = pipeline.verify_margin
    monkeypatch.setattr(pipeline, "verify_margin",
                        lambda plan, margin=None: 2.5 if plan.case == "case7" else real(plan, margin))
    report = Campaign("paper", cases=["case7", "case10"], speedup=50.0).run()
    first, second = report.results
    assert (first.passed, first.exit_code) == (False, 4)
    assert "guard 2.5 m" in first.verdict
    assert first.track  # what it flew before the guard stopped it is kept (here: its start)
    assert second.passed, second.verdict
    assert report.exit_code == 4


def test_px4_personality_flies_a_case(tmp_path):
    # case3: real PX4 SIH keeps 0.17-0.18 m from the obstacles there; in case2 it swings outside a
    # bend to 0.05 m of one in one of two noise-free flights, and so does the emulator's PX4
    # (docs/px4-sih.md, "SIH without its noise")
    report = Campaign("paper", cases=["case3"], speedup=50.0, autopilot="px4").run()
    assert report.passed, report.summary()
    assert report.target == "the bundled emulator (px4, speed-up 50)"


def test_scale_flies_each_case_on_the_larger_map_and_reports_it_so(tmp_path, capsys):
    plan = pipeline.plan_case(api.load("paper"), "case11", seed=1)
    assert main(["campaign", "--cases", "case11", "--scale", "3", "--speedup", "50", "--out", str(tmp_path)]) == 0
    (row,) = json.loads((tmp_path / "campaign.json").read_text())["cases"]
    assert row["passed"]
    assert row["planned_length_m"] == pytest.approx(3 * plan.length_m)
    assert row["flown_length_m"] > 2.5 * plan.length_m
    with pytest.raises(InputError, match=r"scale \(--scale\)"):
        CampaignSettings(scale=math.inf)
    capsys.readouterr()
    with pytest.raises(SystemExit) as exit_:
        main(["campaign", "--scale", "0"])
    assert exit_.value.code == 2 and "--scale" in capsys.readouterr().err


@pytest.fixture()
def sitl_at_cmac():
    """An emulator standing in for a real SITL: home at the paper's origin, not at any start."""
    from sitl.server import Emulator, SitlConfig

    origin = api.load("paper").origin
    config = SitlConfig(home=(origin.lat_deg, origin.lon_deg, origin.alt_m, 0.0), speedup=50.0,
                        listen="tcp:127.0.0.1:0")
    with Emulator(config) as emulator:
        yield f"tcp:127.0.0.1:{emulator.tcp_port}"


def test_real_vehicle_campaign_re_anchors_each_case_at_the_vehicle(sitl_at_cmac):
    report = Campaign("paper", cases=["case1", "case7"], connect=sitl_at_cmac,
                      anchor_at_vehicle=True).run()
    assert report.passed, report.summary()
    assert report.target == f"ArduPilot at {sitl_at_cmac}"
    for result in report.results:  # tracks are in each case's own (re-anchored) map
        assert math.dist(result.track[0], result.planned[0]) < 0.3


def test_real_vehicle_away_from_the_start_is_refused_without_anchoring(sitl_at_cmac):
    report = Campaign("paper", cases=["case1"], connect=sitl_at_cmac).run()
    (result,) = report.results
    assert (result.passed, result.exit_code) == (False, 2), result.verdict
    assert "5.0 m from the start of case1" in result.verdict and "--anchor-at-vehicle" in result.verdict


def test_real_vehicle_is_landed_after_a_failed_case_and_the_next_case_flies(sitl_at_cmac, monkeypatch):
    real = pipeline.verify_margin
    monkeypatch.setattr(pipeline, "verify_margin",
                        lambda plan, margin=None: 2.5 if plan.case == "case7" else real(plan, margin))
    report = Campaign("paper", cases=["case7", "case10"], connect=sitl_at_cmac, anchor_at_vehicle=True).run()
    first, second = report.results
    assert (first.passed, first.exit_code) == (False, 4)
    assert second.passed, second.verdict


@pytest.mark.parametrize("backend", ["pymavlink", "mavsdk"])
def test_each_case_on_one_vehicle_flies_at_the_missions_speed(sitl_at_cmac, backend):
    """ArduPilot resumes a second mission past its DO_CHANGE_SPEED unless item 1 is made current
    (link/steps.py ARDUPILOT_FIRST_ITEM; recorded on real ArduCopter 4.5.7): the emulator's
    WPNAV_SPEED is 10 m/s, the missions' 1 m/s."""
    report = Campaign("paper", cases=["case1", "case4"], connect=sitl_at_cmac, anchor_at_vehicle=True,
                      scale=10.0, backend=backend).run()  # legs long enough to reach WPNAV_SPEED
    assert report.passed, report.summary()
    speed_m_s = api.load("paper").flight.speed_m_s
    for result in report.results:
        assert result.flown_length_m / result.legs_duration_s < 1.2 * speed_m_s, result.case


def test_a_refused_tcp_connection_is_retried_until_the_timeout(capsys):
    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    code = main(["campaign", "--connect", f"tcp:127.0.0.1:{port}", "--connect-timeout", "2.5",
                 "--cases", "case1"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 5 and len(err) == 1 and f"cannot open tcp:127.0.0.1:{port}" in err[0]


def test_a_sitl_that_starts_late_is_waited_for():
    """The compose file starts the campaign and the SITL together: the SITL may listen later."""
    import threading

    from sitl.server import Emulator, SitlConfig

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    origin = api.load("paper").origin
    config = SitlConfig(home=(origin.lat_deg, origin.lon_deg, origin.alt_m, 0.0), speedup=50.0,
                        listen=f"tcp:127.0.0.1:{port}")
    emulator = Emulator(config)
    starter = threading.Timer(1.5, emulator.start)
    starter.start()
    try:
        report = Campaign("paper", cases=["case11"], connect=f"tcp:127.0.0.1:{port}",
                          anchor_at_vehicle=True, connect_timeout_s=20.0).run()
        assert report.passed, report.summary()
    finally:
        starter.join()
        emulator.stop()


def test_the_mavsdk_backend_flies_a_campaign_case():
    report = Campaign("paper", cases=["case11"], speedup=50.0, backend="mavsdk").run()
    assert report.passed, report.summary()
    assert report.target.endswith(", mavsdk)")


def test_the_mavsdk_backend_re_anchors_a_campaign_on_a_vehicle_at_a_connection(sitl_at_cmac):
    """Campaigns on a vehicle read it only through the client interface, so MAVSDK serves too."""
    report = Campaign("paper", cases=["case1", "case7"], connect=sitl_at_cmac, anchor_at_vehicle=True,
                      backend="mavsdk").run()
    assert report.passed, report.summary()
    assert report.target == f"ArduPilot at {sitl_at_cmac} (mavsdk)"


def test_cases_may_be_given_comma_separated_as_bench_takes_them():
    from habc_mission.commands.campaign import _case_ids

    assert _case_ids(["case1,case7"]) == _case_ids(["case1", "case7"]) == ["case1", "case7"]
    assert _case_ids(None) is None


def test_anchor_at_home_is_the_name_fly_uses_too():
    from habc_mission import cli

    parser = cli.build_parser()
    for command in (["campaign"], ["fly", "--scenario", "case1"]):
        for flag in ("--anchor-at-home", "--anchor-at-vehicle"):
            args = parser.parse_args(command + [flag])
            assert getattr(args, "anchor_at_vehicle", getattr(args, "anchor_at_home", None)) is True


def test_two_workers_give_the_same_per_case_results_as_one():
    """Each case flies on its own emulator in its own process; the plans (same seed) are the same
    and so are the verdicts; the flown figures agree to the emulator's timing jitter."""
    cases = ["case2", "case11", "case6"]
    serial = Campaign("paper", cases=cases, speedup=50.0).run(workers=1)
    parallel = Campaign("paper", cases=cases, speedup=50.0).run(workers=2)
    assert [r.case for r in parallel.results] == cases
    assert parallel.passed and serial.passed, (serial.summary(), parallel.summary())
    assert parallel.target.endswith("one per case")
    for one, two in zip(serial.results, parallel.results):
        assert (one.case, one.passed, one.exit_code, one.planned) == (two.case, two.passed, two.exit_code, two.planned)
        assert one.planned_length_m == two.planned_length_m
        assert two.flown_length_m == pytest.approx(one.flown_length_m, abs=0.1)
        assert two.min_clearance_m == pytest.approx(one.min_clearance_m, abs=0.05)


def test_parallel_campaigns_refuse_a_real_vehicle_and_an_unknown_executor():
    with pytest.raises(InputError, match="bundled emulator only"):
        Campaign("paper", cases=["case1"], connect="tcp:127.0.0.1:5760").run(workers=2)
    with pytest.raises(InputError, match="--executor"):
        Campaign("paper", cases=["case1"]).run(executor="ray")
    with pytest.raises(InputError, match="--scheduler"):
        Campaign("paper", cases=["case1"]).run(executor="dask")


def test_a_dask_cluster_flies_the_cases_as_the_bench_runs_its_tasks():
    distributed = pytest.importorskip("distributed")
    cluster = distributed.LocalCluster(n_workers=1, threads_per_worker=2, processes=False, protocol="tcp",
                                       host="127.0.0.1", scheduler_port=0, dashboard_address=None)
    try:
        report = Campaign("paper", cases=["case2", "case11"], speedup=50.0).run(
            executor="dask", scheduler=cluster.scheduler_address)
    finally:
        cluster.close()
    assert [r.case for r in report.results] == ["case2", "case11"]
    assert report.passed, report.summary()
