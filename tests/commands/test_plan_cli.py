"""`habc-mission plan` and `habc-mission scenarios`: output, --json, --out, exit codes, one-line errors."""
from __future__ import annotations

import json
import subprocess
import sys

import pytest

from habc_mission.cli import main

JSON_FIELDS = ("scenario", "case", "algorithm", "seed", "waypoints", "length_m", "min_clearance_m",
               "feasible", "runtime_s", "convergence")


def run_cli(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_plan_summary(capsys):
    code, out, err = run_cli(capsys, "plan", "--scenario", "case3", "--algorithm", "exact")
    assert code == 0 and err == ""
    assert out.startswith("paper case3: exact, margin 0.2 m, shortcut on")
    for words in ("length         10.08", "min clearance  0.200 m", "runtime", "waypoints",
                  "5.000     6.000  start", "6.000    -4.000  goal"):
        assert words in out


def test_plan_json_and_out(capsys, tmp_path):
    out_dir = tmp_path / "results" / "c5"
    code, out, err = run_cli(capsys, "plan", "--scenario", "paper", "--case", "case5", "--algorithm",
                             "exact", "--margin", "0", "--json", "--out", str(out_dir))
    assert code == 0 and err == ""
    data = json.loads(out)
    assert all(key in data for key in JSON_FIELDS)
    assert (data["scenario"], data["case"], data["algorithm"], data["feasible"]) == ("paper", "case5", "exact", True)
    assert data["waypoints"][0] == [7.0, -4.0] and data["waypoints"][-1] == [-2.0, 5.0]
    assert data["length_m"] == pytest.approx(12.728, abs=1e-3) and data["margin_m"] == 0.0
    assert json.loads((out_dir / "plan.json").read_text()) == data


def test_no_shortcut_flag(capsys):
    code, out, _ = run_cli(capsys, "plan", "--scenario", "case1", "--algorithm", "exact", "--no-shortcut", "--json")
    assert code == 0 and json.loads(out)["shortcut"] is False


@pytest.mark.parametrize("argv, words", [
    (["--scenario", "case1", "--bees", "1"], "bees (--bees) must be an integer from 2 to 100000, got 1"),
    (["--scenario", "case1", "--seed", "-3"], "seed (--seed) must be an integer >= 0"),
    (["--scenario", "nowhere"], "--scenario 'nowhere': not a bundled scenario"),
    (["--scenario", "warehouse"], "pick a case with --case (valid: dock-to-bay"),
    (["--scenario", "warehouse", "--case", "x"], "unknown case 'x' (valid: dock-to-bay"),
    (["--scenario", "missing.toml", "--case", "a"], "missing.toml: cannot read"),
])
def test_bad_input_exits_2_with_one_line(capsys, argv, words):
    code, out, err = run_cli(capsys, "plan", "--algorithm", "exact", *argv)
    assert code == 2 and out == ""
    assert err.count("\n") == 1 and err.startswith("habc-mission: error: ") and words in err


@pytest.mark.parametrize("value", ["-1", "nan", "inf", "1e999", "20001"])
def test_float_options_are_checked_by_argparse(capsys, value):
    # Issue 12: every float option parses through validate.finite_float (NaN passed `< 0` before).
    with pytest.raises(SystemExit) as caught:
        main(["plan", "--scenario", "case1", "--margin", value])
    err = capsys.readouterr().err
    assert caught.value.code == 2 and err.count("\n") == 1
    assert f"argument --margin: must be a finite number in 0..20000, got '{value}'" in err


def test_bad_scenario_file_names_file_and_field(capsys, tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text('name = "bad"\n[origin]\nlat = 0.0\nlon = 0.0\nalt = 0.0\n[bounds]\nmin = [0.0, 0.0]\n'
                    'max = [5.0, 5.0]\n[[obstacles]]\nname = "pole"\ncircle = { center = [2.0, 2.0], radius = -1 }\n'
                    '[[cases]]\nid = "a"\nstart = [1.0, 1.0]\ngoal = [4.0, 4.0]\n')
    code, _, err = run_cli(capsys, "plan", "--scenario", str(path))
    assert code == 2
    assert err == f"habc-mission: error: {path}: obstacles[0] ('pole').circle.radius: must be positive, got -1\n"


def test_unwritable_out_is_bad_input(capsys, tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("")
    code, _, err = run_cli(capsys, "plan", "--scenario", "case1", "--algorithm", "exact", "--out", str(blocker))
    assert code == 2 and "--out" in err and err.count("\n") == 1


WALLED = """name = "walled"
[origin]
lat = -35.363261
lon = 149.16523
alt = 584.0
[bounds]
min = [0.0, 0.0]
max = [10.0, 10.0]
[flight]
margin = 0.2
[[obstacles]]
name = "wall"
polygon = [[4.0, 0.0], [6.0, 0.0], [6.0, 10.0], [4.0, 10.0]]
[[cases]]
id = "across"
start = [1.0, 5.0]
goal = [9.0, 5.0]
"""


def test_no_path_exits_3_and_prints_no_path(capsys, tmp_path):
    path = tmp_path / "walled.toml"
    path.write_text(WALLED)
    code, out, err = run_cli(capsys, "plan", "--scenario", str(path), "--algorithm", "exact",
                             "--json", "--out", str(tmp_path / "o"))
    assert code == 3 and out == ""
    assert err.startswith("habc-mission: error: walled across: no collision-free path with exact (margin 0.2 m)")
    assert err.count("\n") == 1
    assert not (tmp_path / "o" / "plan.json").exists()


def test_margin_too_large_for_the_case_is_bad_input_as_in_the_file(capsys, tmp_path):
    # One rule (scenario.check_case), whether the margin comes from --margin or from the TOML (issue 12).
    code, out, err = run_cli(capsys, "plan", "--scenario", "case11", "--algorithm", "exact", "--margin", "0.3",
                             "--json", "--out", str(tmp_path / "o"))
    assert code == 2 and out == ""
    assert err.endswith("case 'case11'.start: [3.5, 5.0] is 0.224 m from obstacle 'pentagon', "
                        "closer than the margin (--margin) 0.3 m\n")
    assert not (tmp_path / "o" / "plan.json").exists()


def test_argparse_errors_exit_2(capsys):
    with pytest.raises(SystemExit) as caught:
        main(["plan", "--scenario", "case1", "--bees", "many"])
    assert caught.value.code == 2
    assert "--bees: invalid int value: 'many'" in capsys.readouterr().err


def test_scenarios_lists_every_bundled_case(capsys):
    code, out, _ = run_cli(capsys, "scenarios")
    assert code == 0
    for words in ("paper:", "warehouse:", "case11", "dock-to-bay", "14 obstacles"):
        assert words in out
    code, out, _ = run_cli(capsys, "scenarios", "--json")
    data = json.loads(out)
    assert list(data["paper"]["cases"]) == [f"case{i}" for i in range(1, 12)]
    assert data["paper"]["cases"]["case4"] == {"start": [8.0, 7.0], "goal": [2.0, -4.0]}


def test_console_entry_point_end_to_end():
    ok = subprocess.run([sys.executable, "-m", "habc_mission.cli", "plan", "--scenario", "case9", "--algorithm",
                         "exact", "--json"], capture_output=True, text=True, timeout=60)
    assert ok.returncode == 0, ok.stderr
    assert json.loads(ok.stdout)["case"] == "case9"
    bad = subprocess.run([sys.executable, "-m", "habc_mission.cli", "plan", "--scenario", "case9", "--cycles", "0"],
                         capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "Traceback" not in bad.stderr
    assert bad.stderr.strip().count("\n") == 0 and "cycles (--cycles)" in bad.stderr


def test_habc_options_reach_the_planner(capsys):
    code, out, _ = run_cli(capsys, "plan", "--scenario", "case3", "--seed", "4", "--bees", "10", "--cycles", "50",
                           "--waypoints", "6", "--no-shortcut", "--json")
    assert code == 0
    data = json.loads(out)
    assert (data["algorithm"], data["seed"], data["feasible"], data["shortcut"]) == ("habc", 4, True, False)
    assert len(data["convergence"]) == 50 and len(data["waypoints"]) == 6 + 2
    assert data["length_m"] == pytest.approx(data["convergence"][-1], rel=1e-6)  # a clear path costs L
    code, again, _ = run_cli(capsys, "plan", "--scenario", "case3", "--seed", "4", "--bees", "10", "--cycles", "50",
                             "--waypoints", "6", "--no-shortcut", "--json")
    assert json.loads(again)["waypoints"] == data["waypoints"]


@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_out_writes_mission_files_that_load_back(capsys, tmp_path, autopilot):
    from habc_mission.formats import read_plan, read_waypoints
    from habc_mission.mission.items import for_autopilot, plan_to_mission
    from habc_mission.planning.plan import Plan
    from habc_mission.scenario import resolve

    code, out, _ = run_cli(capsys, "plan", "--scenario", "case4", "--algorithm", "exact", "--out", str(tmp_path),
                           "--autopilot", autopilot, "--fence", "--end", "loiter")
    assert code == 0
    assert f"wrote {tmp_path / 'plan.json'}, {tmp_path / 'mission.plan'}, {tmp_path / 'mission.waypoints'}" in out
    data = json.loads((tmp_path / "plan.json").read_text())
    fields = {k: tuple(map(tuple, v)) if k == "waypoints" else tuple(v) if k == "convergence" else v
              for k, v in data.items()}
    scenario, _ = resolve("case4", None)
    mission = plan_to_mission(Plan(**fields), scenario, autopilot=autopilot, end="loiter", fence=True)
    saved = read_plan(tmp_path / "mission.plan")
    assert saved.items == mission.items and saved.fence_items == mission.fence_items
    assert saved.items[-1].command == 17  # MAV_CMD_NAV_LOITER_UNLIM
    assert (saved.items[0].command == 16) == (autopilot == "ardupilot")  # home at seq 0 on ArduPilot
    assert read_waypoints(tmp_path / "mission.waypoints").items == for_autopilot(mission, "ardupilot").items


def test_plan_paper_is_the_papers_optimiser(capsys):
    """--paper on the command line plans as PlannerSettings(paper=True) without the shortcut, the
    set-up `bench --paper` reproduces the paper's table with."""
    from habc_mission.planning.plan import PlannerSettings, plan
    from habc_mission.scenario import resolve

    code, out, _ = run_cli(capsys, "plan", "--scenario", "case8", "--seed", "3", "--paper", "--json")
    assert code == 0
    printed = json.loads(out)
    scenario, case = resolve("case8", None)
    expected = plan(scenario, case.id, seed=3, settings=PlannerSettings(paper=True, shortcut=False))
    assert printed["shortcut"] is False
    assert printed["length_m"] == pytest.approx(expected.length_m, abs=1e-9)
    assert printed["waypoints"] == [list(map(float, w)) for w in expected.waypoints]
