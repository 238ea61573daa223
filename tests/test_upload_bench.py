"""tools/upload_bench.py: both clients upload the same mission to the in-process emulator, and the
tool prints each one's times side by side with their ratio and the machine's load."""
from __future__ import annotations

import importlib.util
import re
from pathlib import Path

import pytest

TOOL = Path(__file__).resolve().parents[1] / "tools" / "upload_bench.py"

pytestmark = pytest.mark.timeout(120)


def load_tool():
    spec = importlib.util.spec_from_file_location("upload_bench", TOOL)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_both_clients_upload_and_the_ratio_is_of_their_medians(capsys):
    assert load_tool().main(["--items", "100", "--rounds", "1", "--per-round", "2"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == "100 items, ardupilot"
    medians = {}
    for line, name in zip(lines[1:3], ("pymavlink", "mavsdk")):
        found = re.fullmatch(rf"{name} +median (\d+\.\d+) s  best \d+\.\d+ s  worst \d+\.\d+ s  "
                             r"CPU median \d+\.\d+ s  \(2 uploads\)", line)
        assert found, line
        medians[name] = float(found.group(1))
    found = re.fullmatch(r"ours / MAVSDK: (\d+\.\d+)x  \(load average \d+\.\d+ before, \d+\.\d+ after\)", lines[3])
    assert found, lines[3]
    assert float(found.group(1)) == pytest.approx(medians["pymavlink"] / medians["mavsdk"], rel=0.05)  # (3-decimal medians)


def test_together_pairs_the_uploads_of_each_round(capsys):
    assert load_tool().main(["--items", "100", "--rounds", "3", "--together"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == "100 items, ardupilot, together"
    assert all(line.endswith("(3 uploads)") for line in lines[1:3])
    assert re.fullmatch(r"median of the 3 rounds' ratios: \d+\.\d+x", lines[4]), lines[4]
