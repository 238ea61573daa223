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


def test_versus_refuses_flights_of_different_missions(tmp_path):
    one = recorded_set(tmp_path / "a", "ardupilot-case1.tlog")
    other = recorded_set(tmp_path / "b", "ardupilot-case5-nodrift.tlog")
    with pytest.raises(SystemExit, match="flew different missions"):
        load_tool().main(["--autopilot", "ardupilot", "--replay", str(one), "--versus", str(other),
                          "--cases", "case1"])


@pytest.mark.parametrize("option", [["--keep-logs"], ["--missions-of", "flights"]])
def test_recording_options_without_record_are_an_input_error(capsys, option):
    assert load_tool().main(["--autopilot", "ardupilot", *option]) == 2
    assert option[0] in capsys.readouterr().err
