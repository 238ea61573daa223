"""tools/fidelity.py on recorded flights (no real SITL): --versus compares two recordings of the
same mission, refuses two different missions; --keep-logs and --missions-of need --record."""
from __future__ import annotations

import importlib.util
import shutil
import sys
import time
from pathlib import Path

import pytest

from habc_mission.errors import VehicleFailsafe
from habc_mission.link import steps

ROOT = Path(__file__).resolve().parents[1]
TOOL = ROOT / "tools" / "fidelity.py"
TRACES = ROOT / "tests" / "data" / "traces"


def load_tool():
    spec = importlib.util.spec_from_file_location("fidelity_tool", TOOL)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # its dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


def recorded_set(directory: Path, fixture: str) -> Path:
    """A --record directory holding ``fixture`` as the case1 flight."""
    directory.mkdir()
    shutil.copy(TRACES / fixture, directory / "ardupilot-case1-seed1.tlog")
    return directory


def test_versus_a_recording_itself_is_zero_apart_and_meets_every_target(tmp_path, capsys):
    flights = recorded_set(tmp_path / "a", "ardupilot-case1.tlog")
    assert load_tool().main(["--autopilot", "ardupilot", "--replay", str(flights), "--versus", str(flights),
                             "--cases", "case1"]) == 0
    text = capsys.readouterr().out
    assert "case1   rms 0.000 max 0.000" in text
    assert "cross-track within 0.03 m: 1 of 1" in text and "min clearance within 0.03 m: 1 of 1" in text


def test_versus_refuses_flights_of_different_missions(tmp_path, capsys):
    one = recorded_set(tmp_path / "a", "ardupilot-case1.tlog")
    other = recorded_set(tmp_path / "b", "ardupilot-case5-nodrift.tlog")
    with pytest.raises(SystemExit) as stopped:
        load_tool().main(["--autopilot", "ardupilot", "--replay", str(one), "--versus", str(other),
                          "--cases", "case1"])
    assert stopped.value.code == 2  # an input error
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "flew different missions" in err, err


@pytest.mark.parametrize("option", [["--keep-logs"], ["--missions-of", "flights"]])
def test_recording_options_without_record_are_an_input_error(capsys, option):
    assert load_tool().main(["--autopilot", "ardupilot", *option]) == 2
    assert option[0] in capsys.readouterr().err


@pytest.mark.parametrize("option", ["--replay", "--versus", "--missions-of"])
def test_a_recorded_flight_missing_is_an_input_error_before_any_real_sitl(tmp_path, capsys, monkeypatch, option):
    # one line naming the option and the file, exit 2, before a real SITL is started for it
    tool = load_tool()
    monkeypatch.setattr(tool.real, "start", lambda *a, **k: pytest.fail("a real SITL was started"))
    flights = recorded_set(tmp_path / "a", "ardupilot-case1.tlog")
    empty = tmp_path / "empty"
    empty.mkdir()
    options = {"--replay": ["--replay", str(empty)],
               "--versus": ["--replay", str(flights), "--versus", str(empty)],
               "--missions-of": ["--record", str(tmp_path / "new"), "--missions-of", str(empty)]}[option]
    assert tool.main(["--autopilot", "ardupilot", "--cases", "case1", *options]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and option in err and "ardupilot-case1-seed1.tlog" in err, err


def px4_set(directory: Path, case_id: str, fixture: str) -> Path:
    """A --record directory holding ``fixture`` as the PX4 flight of ``case_id``."""
    directory.mkdir(exist_ok=True)
    shutil.copy(TRACES / fixture, directory / f"px4-{case_id}-seed1.tlog")
    return directory


def test_a_replay_gives_the_same_figures_however_late_the_client_arms(tmp_path, monkeypatch):
    # The emulator streams its position at 10 Hz from boot and the flight starts when the client's
    # arming lands, so a replay read from that telemetry sampled each flight at another phase: case 8's
    # max moved 0.114-0.178 m between replays of one tlog on one code. Read from the emulator's ground
    # truth the figures are the same however late the client arms (here 5 ms of wall time later:
    # 0.05 s of the emulator's at its speed-up 10, half a telemetry sample).
    tool = load_tool()
    flights = px4_set(tmp_path / "a", "case10", "px4-quiet-case10-s10b.tlog")
    scenario = tool.api.load("paper")
    first, _ = tool.run_case(scenario, "case10", "px4", 1, 1.0, replay=flights)
    steady = steps.steady_position

    def steady_then_late(*args, **kwargs):
        event = steady(*args, **kwargs)
        time.sleep(0.005)
        return event

    monkeypatch.setattr(steps, "steady_position", steady_then_late)
    second, _ = tool.run_case(scenario, "case10", "px4", 1, 1.0, replay=flights)
    assert second == first


class FakeSitl:
    connection = "udpin:127.0.0.1:0"

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False


def test_a_real_flight_that_fails_skips_its_case_in_one_line_and_the_others_go_on(tmp_path, monkeypatch, capsys):
    # PX4 SIH under load once raised "Failsafe activated" 15 s into a --record flight: the tool
    # printed a traceback and recorded nothing more
    tool = load_tool()
    monkeypatch.setattr(tool.real, "missing", lambda autopilot: "")
    monkeypatch.setattr(tool.real, "start", lambda *a, **k: FakeSitl())

    def fly(conn, scenario, plan, *, time_scale=1.0, tlog=None, items=None):
        if tlog is not None:  # the real flight: case1 breaks off, case2 is a recorded one
            if "case1-" in tlog.name:
                tlog.write_bytes(b"")
                raise VehicleFailsafe("vehicle failsafe: Failsafe activated")
            shutil.copy(TRACES / "px4-quiet-case2.tlog", tlog)
            return None
        return tool_fly(conn, scenario, plan, time_scale=time_scale, tlog=tlog, items=items)

    tool_fly = tool.fly
    monkeypatch.setattr(tool, "fly", fly)
    record = tmp_path / "new"
    assert tool.main(["--autopilot", "px4", "--record", str(record), "--cases", "case1,case2"]) == 5
    out, err = capsys.readouterr()
    assert err == "fidelity: case1: the real px4 flight failed: vehicle failsafe: Failsafe activated; skipped\n"
    assert "case2   rms" in out and "skipped (their flights did not end): case1" in out
    # the half flight is kept aside: a later --replay names case1 missing instead of reading it
    assert (record / "px4-case1-seed1.tlog.failed").exists() and not (record / "px4-case1-seed1.tlog").exists()
