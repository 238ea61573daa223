"""Every user mistake at the command line is one line on stderr, exit 2, and never a traceback:
scenario files, connection strings, option values, signing key files and saved mission files
(.plan, .waypoints, Mission Planner fence and rally files, KML)."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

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
    (["--loss", "2"], "fault loss must be in [0, 1]"),
    (["--latency-ms-up", "-5"], "fault latency_ms must be in"),
    (["--signing-key-file", "/nonexistent/key"], "signing key file /nonexistent/key"),
    (["--listen", "tcp:127.0.0.1:notaport"], "port 'notaport' is not a number"),
])
def test_emulator_bad_options_are_one_line_and_exit_2(argv, text, capsys):
    from sitl.server import main
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and text in err
