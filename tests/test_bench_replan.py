"""tools/bench_replan.py: one seed per map and fraction prints the figures the issue asks for."""
from __future__ import annotations

import importlib.util
import json
from pathlib import Path

TOOL = Path(__file__).resolve().parents[1] / "tools" / "bench_replan.py"


def load_tool():
    spec = importlib.util.spec_from_file_location("bench_replan", TOOL)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_one_seed_prints_median_worst_and_no_brake_share(tmp_path, capsys):
    tool = load_tool()
    out = tmp_path / "rows.json"
    assert tool.main(["--maps", "paper", "--fractions", "0.3", "--seeds", "1", "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "paper" in text and "median" in text and "worst" in text and "no brake 1/1" in text
    (row,) = json.loads(out.read_text())
    assert row["map"] == "paper" and row["fraction"] == 0.3 and row["min_clearance_m"] >= 0.2
    assert 0 < row["cpu_s"] and 0 < row["runtime_s"] < 10


def test_an_output_file_in_a_missing_directory_is_an_input_error_before_any_flight(tmp_path, capsys):
    tool = load_tool()
    for option in ("--json", "--log"):
        where = tmp_path / "missing" / "out"
        assert tool.main(["--fly", option, str(where)]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and option in err and "missing" in err, err


def test_making_compares_both_ways_of_making_one_case_and_a_recorded_call(tmp_path, capsys):
    # --making prints the two CPU times side by side and whether the missions are the same; --calls
    # makes recorded calls (here the case's own inputs) the same way
    import pickle

    from habc_mission.replan import ReplanSettings

    tool = load_tool()
    assert tool.main(["--making", "--maps", "paper", "--fractions", "0.3", "--seeds", "1"]) == 0
    text = capsys.readouterr().out
    assert "whole" in text and "incremental" in text and "same mission 1/1" in text
    (row,) = tool.making_cases("paper", 0.3, 1, 3.0, 0.35, ReplanSettings(warm_start=True))
    calls = tmp_path / "calls.pkl"
    calls.write_bytes(pickle.dumps([row["making"] + (0.0,)]))
    assert tool.main(["--making", "--calls", str(calls)]) == 0
    assert "same mission 1/1" in capsys.readouterr().out
    assert tool._same((1.0, float("nan"), "x"), (1.0, float("nan"), "x")) and not tool._same((1.0,), (2.0,))
