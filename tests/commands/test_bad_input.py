"""Every user mistake at the command line is one line on stderr, exit 2, and never a traceback:
scenario files, connection strings, option values, signing key files and saved mission files
(.plan, .waypoints, Mission Planner fence and rally files, KML)."""
from __future__ import annotations

import argparse
import math
import subprocess
import sys
from pathlib import Path

import hostile
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from habc_mission import cli

pytestmark = pytest.mark.timeout(60)
SLALOM = (Path(__file__).parents[2] / "scenarios" / "slalom.toml").read_text()
CONN = "tcp:127.0.0.1:9"  # never reached: every case fails before connecting

FILES = {
    "bad.toml": "this is [not toml",
    "partial.toml": "[origin]\nlat = 1\n",
    "radius.toml": SLALOM + '\n[[obstacles]]\nname = "disc"\ncircle = { center = [1.0, 1.0], radius = -2.0 }\n',
    "latitude.toml": SLALOM.replace("lat = -35.363261", "lat = 135.0"),
    "speed.toml": SLALOM.replace("speed = 1.0", 'speed = "fast"'),
    "garbage.plan": "garbage\n",
    "empty.plan": "",
    "broken.plan": '{"fileType": "Plan", "mission": {"items": [',
    "noversion.plan": '{"fileType": "Plan", "mission": {"items": [{"type": "SimpleItem"}]}}',
    "letters.waypoints": "QGC WPL 110\n0\t1\t0\t16\t0\t0\t0\t0\t-35.3\t149.1\t584\t1\n1\t0\t3\t16\tx\t0\t0\t0\t-35.3\t149.1\t10\t1\n",
    "short.waypoints": "QGC WPL 110\n0\t1\t0\t16\t0\t0\n",
    "noitems.plan": ('{"fileType": "Plan", "version": 1, "mission": {"firmwareType": 3, "plannedHomePosition": '
                     '[-35.3, 149.1, 584], "items": [{"type": "ComplexItem", "complexItemType": "survey", '
                     '"TransectStyleComplexItem": {}}]}}'),
    "spiral.plan": ('{"fileType": "Plan", "version": 1, "mission": {"firmwareType": 3, "plannedHomePosition": '
                    '[-35.3, 149.1, 584], "items": [{"type": "ComplexItem", "complexItemType": "spiral"}]}}'),
    "nullpos.plan": ('{"fileType": "Plan", "version": 1, "mission": {"firmwareType": 12, "plannedHomePosition": '
                     '[-35.3, 149.1, 584], "items": [{"type": "SimpleItem", "command": 16, "frame": 3, '
                     '"autoContinue": true, "params": [0, 0, 0, null, null, 149.1, 10]}]}}'),
    "two.poly": "-35.1 149.1\n-35.2 149.2\n",
    "short.rally": "RALLY -35.1 149.1\n",
    "broken.kml": "<kml><Document>",
    "empty.key": "\n",
    "good.key": "a passphrase\n",
}

CASES = {
    # scenario files and names
    "scenario file missing": ["plan", "--scenario", "{tmp}/nope.toml"],
    "scenario not TOML": ["plan", "--scenario", "{tmp}/bad.toml"],
    "scenario field missing": ["plan", "--scenario", "{tmp}/partial.toml"],
    "scenario negative radius": ["plan", "--scenario", "{tmp}/radius.toml"],
    "scenario latitude out of range": ["plan", "--scenario", "{tmp}/latitude.toml"],
    "scenario value wrong type": ["plan", "--scenario", "{tmp}/speed.toml"],
    "scenario is a directory": ["plan", "--scenario", "{tmp}"],
    "unknown case": ["plan", "--scenario", "paper", "--case", "case99"],
    "unknown scenario name": ["fly", "--scenario", "nosuchscenario"],
    # connection strings
    "connection without port": ["upload", "{tmp}/noversion.plan", "--connect", "tcp:127.0.0.1"],
    "connection port out of range": ["fly", "--scenario", "case1", "--connect", "udp:127.0.0.1:99999"],
    "connection as URL": ["fly", "--scenario", "case1", "--connect", "tcp://127.0.0.1:5760"],
    "connection garbage": ["plan", "--scenario", "case1", "--upload", "foo bar"],
    "connection unknown scheme": ["upload", "{tmp}/noversion.plan", "--connect", "ftp:127.0.0.1:21"],
    # option values
    "speedup zero": ["fly", "--scenario", "case1", "--speedup", "0"],
    "speedup not a number": ["fly", "--scenario", "case1", "--speedup", "abc"],
    "scale negative": ["fly", "--scenario", "case1", "--scale", "-1"],
    "timeout zero": ["fly", "--scenario", "case1", "--timeout", "0"],
    "guard negative": ["fly", "--scenario", "case1", "--guard", "-1"],
    "home tolerance zero": ["fly", "--scenario", "case1", "--home-tolerance", "0"],
    "connect timeout zero": ["upload", "{tmp}/noversion.plan", "--connect", CONN, "--connect-timeout", "0"],
    "end unknown": ["fly", "--scenario", "case1", "--end", "crash"],
    "backend unknown": ["fly", "--scenario", "case1", "--backend", "dronekit"],
    "bees zero": ["plan", "--scenario", "case1", "--bees", "0"],
    "margin negative": ["plan", "--scenario", "case1", "--margin", "-1"],
    "seed not an integer": ["plan", "--scenario", "case1", "--seed", "abc"],
    "unknown option": ["plan", "--scenario", "case1", "--frobnicate"],
    "no command": [],
    # signing key files
    "key file missing": ["upload", "{tmp}/noversion.plan", "--connect", CONN, "--signing-key-file", "{tmp}/nokey"],
    "key file empty": ["upload", "{tmp}/noversion.plan", "--connect", CONN, "--signing-key-file", "{tmp}/empty.key"],
    "key with mavsdk": ["fly", "--scenario", "case1", "--backend", "mavsdk", "--signing-key-file", "{tmp}/good.key"],
    # saved mission files
    "mission file missing": ["upload", "{tmp}/none.plan", "--connect", CONN],
    "mission file garbage": ["upload", "{tmp}/garbage.plan", "--connect", CONN],
    "mission file empty": ["upload", "{tmp}/empty.plan", "--connect", CONN],
    "mission plan truncated JSON": ["upload", "{tmp}/broken.plan", "--connect", CONN],
    "mission plan missing field": ["upload", "{tmp}/noversion.plan", "--connect", CONN],
    "mission waypoints letters": ["upload", "{tmp}/letters.waypoints", "--connect", CONN],
    "mission waypoints short line": ["upload", "{tmp}/short.waypoints", "--connect", CONN],
    "mission plan complex item without Items": ["upload", "{tmp}/noitems.plan", "--connect", CONN],
    "mission plan unknown complex item": ["upload", "{tmp}/spiral.plan", "--connect", CONN],
    "mission plan null position": ["upload", "{tmp}/nullpos.plan", "--connect", CONN],
    "fence poly of two vertices": ["upload", "{tmp}/two.poly", "--connect", CONN, "--fence"],
    "rally line too short": ["upload", "{tmp}/short.rally", "--connect", CONN],
    "kml not XML": ["upload", "{tmp}/broken.kml", "--connect", CONN, "--fence"],
    "show of a bad file": ["show", "{tmp}/spiral.plan"],
    "upload without --connect": ["upload", "{tmp}/two.poly"],
}


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("bad")
    for name, text in FILES.items():
        (tmp / name).write_text(text)
    return tmp


@pytest.mark.parametrize("argv", list(CASES.values()), ids=list(CASES))
def test_user_mistake_is_one_line_and_exit_2(argv, files, capsys):
    argv = [a.replace("{tmp}", str(files)) for a in argv]
    try:
        code = cli.main(argv)
    except SystemExit as exit_:  # argparse's own errors
        code = exit_.code
    captured = capsys.readouterr()
    lines = captured.err.splitlines()
    assert code == 2, captured.err
    assert len(lines) == 1, captured.err
    assert "error" in lines[0] and "Traceback" not in captured.err
    assert lines[0].startswith("habc-mission")


def test_the_installed_command_prints_one_line_too(files):
    done = subprocess.run([sys.executable, "-m", "habc_mission.cli", "upload", str(files / "letters.waypoints"),
                           "--connect", CONN], capture_output=True, text=True, timeout=60)
    assert done.returncode == 2
    assert done.stderr.count("\n") == 1 and "Traceback" not in done.stderr
    assert "letters.waypoints:3" in done.stderr  # names the file and the line


@pytest.mark.parametrize("argv, text", [
    (["--loss", "2"], "argument --loss: must be a finite number in [0, 1], got '2'"),
    (["--latency-ms-up", "-5"], "argument --latency-ms-up: must be a finite number in [0, 60000]"),
    (["--signing-key-file", "/nonexistent/key"], "signing key file /nonexistent/key"),
    (["--listen", "tcp:127.0.0.1:notaport"], "port 'notaport' is not a number"),
])
def test_emulator_bad_options_are_one_line_and_exit_2(argv, text, capsys):
    from sitl.server import main
    try:
        code = main(argv)
    except SystemExit as exit_:  # refused by argparse (sitl/cli_checks.py)
        code = exit_.code
    assert code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and text in err


# ------------------------------------------------------------------ hostile values (issue 12)

def _subparsers():
    parser = cli.build_parser()
    return next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction)).choices


def _float_options() -> list[tuple[str, str]]:
    """(command, option) of every float option: all parse through validate.finite_float."""
    found = []
    for command, parser in _subparsers().items():
        for action in parser._actions:
            assert action.type is not float, f"{command} {action.option_strings}: a bare float option"
            if getattr(action.type, "__name__", "") == "finite number":
                found.append((command, action.option_strings[0]))
    return found


FLOAT_OPTIONS = _float_options()
REQUIRED = {"plan": ["--scenario", "case1"], "fly": ["--scenario", "case1"], "upload": ["m.plan", "--connect", CONN],
            "reroute": ["m.plan", "--zones", "z.geojson"]}


def test_every_float_option_is_found():
    assert {("fly", "--connect-timeout"), ("fly", "--speedup"), ("fly", "--scale"), ("plan", "--margin"),
            ("campaign", "--flight-timeout"), ("bench", "--lp")} <= set(FLOAT_OPTIONS)


@hostile.SURFACE
@given(where=st.sampled_from(FLOAT_OPTIONS), text=hostile.option_text)
def test_float_options_are_finite_and_in_range_or_one_line(capsys, where, text):
    command, option = where
    argv = [command, *REQUIRED.get(command, []), f"{option}={text}"]
    try:
        args = cli.build_parser().parse_args(argv)
    except SystemExit as exit_:
        err = capsys.readouterr().err
        assert exit_.code == 2 and err.count("\n") == 1 and "Traceback" not in err
        assert f"argument {option}: must be a finite number" in err or "expected one value" in err
        return
    value = getattr(args, option.lstrip("-").replace("-", "_"), None)
    if value is None:  # dest differs (--margin of the MAVProxy-like names): find it among the values
        value = next(v for v in vars(args).values() if isinstance(v, float))
    assert math.isfinite(value)


@settings(max_examples=60, deadline=None, database=None, suppress_health_check=list(HealthCheck))
@given(margin=hostile.option_text, waypoints=st.one_of(st.none(), hostile.option_text))
def test_plan_with_hostile_numbers_exits_with_a_documented_code(capsys, margin, waypoints):
    argv = ["plan", "--scenario", "case1", "--algorithm", "exact", f"--margin={margin}"]
    if waypoints is not None:
        argv.append(f"--waypoints={waypoints}")
    try:
        code = cli.main(argv)
    except SystemExit as exit_:
        code = exit_.code
    out, err = capsys.readouterr()
    assert code in (0, 2, 3) and "Traceback" not in err
    assert (code == 0) == (err == "")
    if code:
        assert err.count("\n") == 1 and out == ""


@pytest.mark.parametrize("argv, words", [
    (["plan", "--scenario", "case1", "--upload", "udpout:256.1.1.1:14550"], "host '256.1.1.1'"),
    (["fly", "--scenario", "case1", "--connect", "udpout:256.1.1.1:14550"], "host '256.1.1.1'"),
    (["fly", "--scenario", "case1", "--connect-timeout", "nan"], "argument --connect-timeout: must be a finite"),
    (["fly", "--scenario", "case1", "--scale", "1e9"], "argument --scale: must be a finite number > 0 and <= 1000"),
    (["fly", "--scenario", "warehouse", "--case", "dock-to-bay", "--scale", "1000"],
     "larger than the local-frame limit of 20 km"),
    (["fly", "--scenario", "case1", "--report", "{tmp}/no/such/dir/r.json"], "--report"),
    (["fly", "--scenario", "case1", "--rrd", "{tmp}"], "--rrd"),
    (["plan", "--scenario", "case1", "--waypoints", "65"], "waypoints (--waypoints) must be an integer from 1 to 64"),
])
def test_refused_before_planning_or_flying(argv, words, tmp_path, capsys):
    argv = [a.replace("{tmp}", str(tmp_path)) for a in argv]
    try:
        code = cli.main(argv)
    except SystemExit as exit_:
        code = exit_.code
    out, err = capsys.readouterr()
    assert code == 2 and err.count("\n") == 1 and words in err, err
    assert "bundled emulator" not in out and "uploaded" not in out


def test_start_equal_to_goal_is_bad_input_for_plan_and_fly(tmp_path, capsys):
    path = tmp_path / "same.toml"
    path.write_text(SLALOM.split("[[cases]]")[0] + '[[cases]]\nid = "here"\nstart = [1.0, 1.0]\ngoal = [1.0, 1.0]\n')
    for command in ("plan", "fly"):
        assert cli.main([command, "--scenario", str(path)]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "start and goal are the same point" in err


@pytest.mark.parametrize("argv", [
    ["plan", "--scenario", "x" * 5000],
    ["plan", "--scenario", "x" * 5000 + ".toml"],
    ["upload", "x" * 5000, "--connect", CONN],
    ["upload", "{tmp}/binary.key", "--connect", CONN],
    ["plan", "--scenario", "{tmp}/binary.key"],
    ["upload", "{tmp}/noversion.plan", "--connect", CONN, "--signing-key-file", "{tmp}/binary.key"],
], ids=["long scenario name", "long scenario file", "long mission file", "binary mission file",
        "binary scenario file", "binary key file"])
def test_file_names_and_contents_no_file_can_have_are_one_line(argv, files, capsys):
    (files / "binary.key").write_bytes(b"\xff\xfe\x00\x81" * 64)
    code = cli.main([a.replace("{tmp}", str(files)) for a in argv])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "Traceback" not in err, err
