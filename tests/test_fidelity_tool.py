"""tools/fidelity.py on recorded flights (no real SITL): --versus compares two recordings of the
same mission, refuses two different missions; --keep-logs and --missions-of need --record."""
from __future__ import annotations

import importlib.util
import shutil
import sys
from pathlib import Path

import pytest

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
