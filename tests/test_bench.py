"""habc-mission bench: outputs, seed derivation, executors giving identical results, resumption,
the exact reference against the reconstruction, OMPL peers, and the command line."""
from __future__ import annotations

import csv
import json
import sys
from dataclasses import replace

import pytest

from habc_mission import cli
from habc_mission.bench import COLUMNS, BenchConfig, build_tasks, derive_seed, run_bench
from habc_mission.bench.store import ResultStore, row_key
from habc_mission.errors import InputError
from habc_mission.planning.plan import PlannerSettings, plan
from habc_mission.scenario import bundled_scenarios, load_scenario

# The exact shortest lengths of ../shared/paper/fig3-reconstruction.json ("exact_shortest_length_m"),
# three decimals, for the paper map at margins 0 and 0.2 m.
RECONSTRUCTION_OPTIMA = {
    0.0: {"case1": 11.181, "case2": 11.211, "case3": 10.057, "case4": 12.552, "case5": 12.728,
          "case6": 12.74, "case7": 11.655, "case8": 10.558, "case9": 10.735, "case10": 7.99,
          "case11": 5.82},
    0.2: {"case1": 11.365, "case2": 11.351, "case3": 10.086, "case4": 12.704, "case5": 12.734,
          "case6": 13.169, "case7": 12.355, "case8": 11.227, "case9": 11.111, "case10": 8.508,
          "case11": 6.099},
}


@pytest.fixture(scope="module")
def paper():
    return load_scenario(bundled_scenarios()["paper"])


def small(paper, **changes) -> BenchConfig:
    """2 cases x 3 runs x 30 cycles, ABC / HABC / LAHC, margin 0, with and without the shortcut."""
    settings = dict(scenario=paper, cases=("case1", "case3"), algorithms=("abc", "habc", "lahc"),
                    runs=3, bees=10, cycles=30, margins_m=(0.0,), shortcuts=(False, True))
    settings.update(changes)
    return BenchConfig(**settings)


def read_csv(path):
    with open(path, newline="") as handle:
        reader = csv.DictReader(handle)
        return reader.fieldnames, list(reader)


def comparable(rows):
    """Rows keyed by (case, algorithm, variant, run), without the wall time."""
    return {row_key(r): {k: v for k, v in r.items() if k != "runtime_s"} for r in rows}


# ------------------------------------------------------------------ seeds

def test_seed_derivation_is_stable_and_depends_on_every_field():
    seed = derive_seed(0, "paper", "case1", "habc", 0, 0.0)
    assert seed == derive_seed(0, "paper", "case1", "habc", 0, 0.0)
    assert seed == 8708490815020311746  # fixed forever: changing it changes every published run
    assert 0 <= seed < 2 ** 63
    others = {derive_seed(1, "paper", "case1", "habc", 0, 0.0),
              derive_seed(0, "slalom", "case1", "habc", 0, 0.0),
              derive_seed(0, "paper", "case2", "habc", 0, 0.0),
              derive_seed(0, "paper", "case1", "abc", 0, 0.0),
              derive_seed(0, "paper", "case1", "habc", 1, 0.0),
              derive_seed(0, "paper", "case1", "habc", 0, 0.2)}
    assert seed not in others and len(others) == 6


def test_seed_ignores_shortcut_and_sweeps_so_those_comparisons_are_paired(paper):
    config = small(paper, cases=("case1",), algorithms=("habc",), runs=1,
                   sweep=(("lp", (0.01, 0.1)),))
    tasks = [t for t in build_tasks(config) if t.algorithm == "habc"]
    assert [t.lp for t in tasks] == [0.01, 0.1]
    assert tasks[0].seed == tasks[1].seed
    assert tasks[0].shortcuts == (False, True)


# ------------------------------------------------------------------ outputs

def test_small_bench_writes_every_output(paper, tmp_path):
    outcome = run_bench(small(paper), tmp_path, workers=1)
    header, rows = read_csv(tmp_path / "results.csv")
    assert tuple(header) == COLUMNS
    # 2 cases x (3 optimisers x 3 runs + 1 exact) x 2 shortcut settings
    assert len(rows) == 2 * (3 * 3 + 1) * 2 == outcome.rows
    assert len({(r["case"], r["algorithm"], r["variant"], r["run"]) for r in rows}) == len(rows)
    assert {r["variant"] for r in rows} == {"margin=0 shortcut=off", "margin=0 shortcut=on"}
    for r in rows:
        assert float(r["length_m"]) > 0 and float(r["runtime_s"]) > 0
        assert r["feasible"] in ("true", "false")
        # the shortcut pass never lengthens a path, and the off row is the raw path itself
        assert float(r["length_m"]) <= float(r["unshortened_length_m"]) + 1e-9
        if r["shortcut"] == "false":
            assert float(r["length_m"]) == pytest.approx(float(r["unshortened_length_m"]))
        if r["algorithm"] != "exact":
            assert 1 <= int(r["cycles_to_converge"]) <= 30

    def no_nan(name):
        raise AssertionError(f"summary.json holds {name}, which is not JSON")

    summary = json.loads((tmp_path / "summary.json").read_text(), parse_constant=no_nan)
    labels = [v["label"] for v in summary["variants"]]
    assert labels == ["margin=0 shortcut=off", "margin=0 shortcut=on"]
    case1 = summary["variants"][0]["cases"]["case1"]
    assert case1["optimum_m"] == pytest.approx(RECONSTRUCTION_OPTIMA[0.0]["case1"], abs=2e-3)
    habc = case1["algorithms"]["habc"]
    assert habc["runs"] == 3 and habc["min_m"] <= habc["mean_m"]
    assert habc["mean_over_optimum"] >= 1 - 1e-6  # nothing beats the exact optimum
    assert summary["paper_comparison"]["variant"] == "margin=0 shortcut=off"
    assert summary["paper_comparison"]["cases"]["case1"]["paper"]["habc_mean_m"] == 11.682

    text = (tmp_path / "report.md").read_text()
    assert "### Table 1 (margin=0 shortcut=off)" in text and "### Table 2 (margin=0 shortcut=on)" in text
    assert "reconstruction" in text and "Shihab" in text
    figures = [line.split("](")[1].rstrip(")") for line in text.splitlines() if line.startswith("![")]
    assert any("fig3" in f for f in figures) and any("fig4" in f for f in figures)
    assert any("fig5" in f for f in figures) and any("fig6" in f for f in figures)
    for figure in figures:
        assert (tmp_path / figure).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_shortcut_row_equals_plans_own_shortcut_pass(paper, tmp_path):
    """The bench derives the shortcut row from the raw run; plan(shortcut=True) must agree."""
    run_bench(small(paper, cases=("case1",), algorithms=("habc",), runs=2), tmp_path, workers=1,
              figures_enabled=False)
    _, rows = read_csv(tmp_path / "results.csv")
    for row in (r for r in rows if r["algorithm"] == "habc" and r["shortcut"] == "true"):
        settings = PlannerSettings(algorithm="habc", bees=10, cycles=30, margin_m=0.0, shortcut=True)
        own = plan(paper, "case1", settings, seed=int(row["seed"]))
        assert float(row["length_m"]) == pytest.approx(own.length_m, abs=1e-9)
        assert float(row["unshortened_length_m"]) == pytest.approx(own.unshortened_length_m, abs=1e-9)


def test_paper_bench_runs_the_papers_optimiser(paper, tmp_path):
    """--paper rows are plan(paper=True) runs with the same seeds; the default rows are guided."""
    for mode in (True, False):
        out = tmp_path / str(mode)
        config = replace(small(paper, cases=("case7",), algorithms=("habc",), runs=2, shortcuts=(False,)),
                         paper=mode)
        run_bench(config, out, workers=1, figures_enabled=False)
        _, rows = read_csv(out / "results.csv")
        for row in (r for r in rows if r["algorithm"] == "habc"):
            assert row["paper"] == ("true" if mode else "false")
            settings = PlannerSettings(algorithm="habc", bees=10, cycles=30, margin_m=0.0, shortcut=False, paper=True)
            own = plan(paper, "case7", settings, seed=int(row["seed"]))
            assert (float(row["length_m"]) == own.length_m) == mode


def test_exact_reference_matches_the_reconstruction(paper, tmp_path):
    config = BenchConfig(scenario=paper, cases=tuple(RECONSTRUCTION_OPTIMA[0.0]), algorithms=(),
                         runs=1, margins_m=(0.0, 0.2), shortcuts=(False,))
    summary = run_bench(config, tmp_path, workers=1, figures_enabled=False).summary
    for block in summary["variants"]:
        expected = RECONSTRUCTION_OPTIMA[block["margin_m"]]
        for case, entry in block["cases"].items():
            # never shorter than the reference (rounded to 1 mm); at most 0.05 % longer, the cost of
            # circumscribing curves and arcs so that clearance is never optimistic
            assert expected[case] - 5e-4 <= entry["optimum_m"] <= expected[case] * 1.0005 + 5e-4, case


# ------------------------------------------------------------------ executors

def test_figure_pool_draws_the_figures_drawn_inline(paper, tmp_path):
    """The figures' own pool (forked after the plans, its inputs installed by its initializer)
    writes the same PNG files, byte for byte, as drawing them in this process."""
    config = small(paper, algorithms=("abc", "habc"), runs=2, cycles=20)
    run_bench(config, tmp_path / "inline", workers=1)
    run_bench(config, tmp_path / "pool", workers=2)
    names = sorted(p.name for p in (tmp_path / "inline" / "figures").iterdir())
    assert len(names) == 6 and names == sorted(p.name for p in (tmp_path / "pool" / "figures").iterdir())
    for name in names:
        assert (tmp_path / "pool" / "figures" / name).read_bytes() == \
            (tmp_path / "inline" / "figures" / name).read_bytes(), name


def test_inline_pool_and_dask_give_identical_results(paper, tmp_path):
    import distributed  # a test dependency (extra 'test')

    config = small(paper, algorithms=("abc", "habc"), runs=2, cycles=20)
    inline = run_bench(config, tmp_path / "inline", workers=1, figures_enabled=False)
    pool = run_bench(config, tmp_path / "pool", workers=2, chunk_size=2, figures_enabled=False)
    cluster = distributed.LocalCluster(n_workers=1, threads_per_worker=2, processes=False, protocol="tcp",
                                       host="127.0.0.1", scheduler_port=0, dashboard_address=None)
    try:
        dask = run_bench(config, tmp_path / "dask", executor="dask", scheduler=cluster.scheduler_address,
                         figures_enabled=False)
    finally:
        cluster.close()
    rows = [ResultStore(tmp_path / name).read_rows() for name in ("inline", "pool", "dask")]
    assert inline.executed == pool.executed == dask.executed == 2 * (2 * 2 + 1)
    assert comparable(rows[0]) == comparable(rows[1]) == comparable(rows[2])
    assert len(comparable(rows[0])) == 2 * (2 * 2 + 1) * 2


def test_dask_without_scheduler_is_a_one_line_input_error(paper, tmp_path):
    with pytest.raises(InputError, match="--scheduler"):
        run_bench(small(paper), tmp_path, executor="dask")


# ------------------------------------------------------------------ resumption

CALLS: list[tuple] = []


def counting_plan(scenario, case_id, settings, seed):
    CALLS.append((case_id, settings.algorithm, seed))
    return plan(scenario, case_id, settings, seed)


def failing_plan(scenario, case_id, settings, seed):
    if len(CALLS) >= 7:
        raise KeyboardInterrupt  # the user pressed Ctrl-C after 7 runs
    return counting_plan(scenario, case_id, settings, seed)


def test_resume_completes_an_interrupted_bench_without_repeating_runs(paper, tmp_path):
    config = small(paper)
    CALLS.clear()
    with pytest.raises(KeyboardInterrupt):
        run_bench(config, tmp_path, workers=1, planner=failing_plan, figures_enabled=False)
    _, partial = read_csv(tmp_path / "results.csv")
    assert len(partial) == 7 * 2  # 7 finished runs, each with and without the shortcut
    first = set(CALLS)

    CALLS.clear()
    outcome = run_bench(config, tmp_path, workers=1, resume=True, planner=counting_plan,
                        figures_enabled=False)
    total = len(build_tasks(config))
    assert outcome.executed == len(CALLS) == total - 7
    assert not first & set(CALLS)  # no finished run was planned again
    _, rows = read_csv(tmp_path / "results.csv")
    keys = [(r["case"], r["algorithm"], r["variant"], r["run"]) for r in rows]
    assert len(keys) == len(set(keys)) == total * 2

    fresh = run_bench(config, tmp_path / "fresh", workers=1, figures_enabled=False)
    assert comparable(ResultStore(tmp_path).read_rows()) == \
        comparable(ResultStore(tmp_path / "fresh").read_rows())
    assert fresh.executed == total


def test_resume_after_a_crash_mid_line_and_with_a_new_variant(paper, tmp_path):
    config = small(paper, algorithms=("habc",), runs=2, shortcuts=(False,))
    run_bench(config, tmp_path, workers=1, figures_enabled=False)
    total = len(build_tasks(config))  # 2 cases x (2 runs + exact)
    path = tmp_path / "results.csv"
    lines = path.read_text().splitlines(keepends=True)
    path.write_text("".join(lines[:3]) + lines[3][:20])  # header, two rows, a torn third row
    CALLS.clear()
    outcome = run_bench(config, tmp_path, workers=1, resume=True, planner=counting_plan,
                        figures_enabled=False)
    assert outcome.executed == len(CALLS) == total - 2
    _, rows = read_csv(path)
    assert len({row_key(r) for r in ResultStore(tmp_path).read_rows()}) == len(rows) == total

    # Asking for the shortcut rows too reruns every task but writes only the missing rows.
    CALLS.clear()
    both = small(paper, algorithms=("habc",), runs=2, shortcuts=(False, True))
    outcome = run_bench(both, tmp_path, workers=1, resume=True, planner=counting_plan,
                        figures_enabled=False)
    assert outcome.executed == len(CALLS) == total
    _, rows = read_csv(path)
    keys = [(r["case"], r["algorithm"], r["variant"], r["run"]) for r in rows]
    assert len(keys) == len(set(keys)) == total * 2


def test_refuses_to_overwrite_or_to_resume_other_settings(paper, tmp_path):
    config = small(paper, cases=("case1",), algorithms=("habc",), runs=1, shortcuts=(False,))
    run_bench(config, tmp_path, workers=1, figures_enabled=False)
    with pytest.raises(InputError, match="--resume"):
        run_bench(config, tmp_path, workers=1, figures_enabled=False)
    with pytest.raises(InputError, match="seed/bees/cycles"):
        run_bench(small(paper, cases=("case1",), algorithms=("habc",), runs=1, shortcuts=(False,),
                        seed=5), tmp_path, workers=1, resume=True, figures_enabled=False)


# ------------------------------------------------------------------ sweeps and peers

def test_sweep_reports_each_combination(paper, tmp_path):
    config = small(paper, cases=("case1",), algorithms=("habc",), runs=2, shortcuts=(True,),
                   sweep=(("lp", (0.0, 0.5)), ("waypoints", (2, 4))))
    outcome = run_bench(config, tmp_path, workers=1, figures_enabled=False)
    labels = {v["label"] for v in outcome.summary["variants"] if v["overrides"]}
    assert {line["variant"] for line in outcome.summary["sweep"]} == labels
    assert labels == {f"margin=0 shortcut=on lp={lp:g} waypoints={w}" for lp in (0.0, 0.5) for w in (2, 4)}
    text = (tmp_path / "report.md").read_text()
    assert "## Parameter sweep" in text
    for label in labels:
        assert f"| {label} | HABC |" in text


def test_ompl_peers_or_a_clear_skip(paper, tmp_path, monkeypatch):
    config = small(paper, cases=("case3",), algorithms=("habc", "rrtstar", "bitstar"), runs=1,
                   shortcuts=(False,), peer_time_s=0.05)
    try:
        import ompl  # noqa: F401
    except ImportError:
        outcome = run_bench(config, tmp_path, workers=1, figures_enabled=False)
        assert any("pip install -e '.[peers]'" in n for n in outcome.notes)
        return
    outcome = run_bench(config, tmp_path, workers=1, figures_enabled=False)
    stats = outcome.summary["variants"][0]["cases"]["case3"]["algorithms"]
    for peer in ("rrtstar", "bitstar"):
        assert stats[peer]["runs"] == 1
        if stats[peer]["feasible"]:
            assert stats[peer]["mean_over_optimum"] >= 1 - 1e-6
    monkeypatch.setitem(sys.modules, "ompl", None)  # as if not installed
    skipped = run_bench(config, tmp_path / "without", workers=1, figures_enabled=False)
    assert any("pip install -e '.[peers]'" in n for n in skipped.notes)
    assert all(r["algorithm"] not in ("rrtstar", "bitstar")
               for r in ResultStore(tmp_path / "without").read_rows())


# ------------------------------------------------------------------ command line

def test_command_line_runs_and_rejects_bad_input(tmp_path, capsys):
    out = tmp_path / "cli"
    code = cli.main(["bench", "--cases", "case1", "--runs", "1", "--cycles", "5", "--bees", "4",
                     "--algorithms", "habc", "--margin", "0", "scenario", "--shortcut", "on",
                     "--restarts", "0", "--workers", "1", "--quiet", "--no-figures", "--out", str(out)])
    assert code == 0
    _, rows = read_csv(out / "results.csv")
    assert {(r["max_restarts"], r["restarts"]) for r in rows if r["algorithm"] == "habc"} == {("0", "0")}
    assert {r["variant"] for r in rows} == {"margin=0 shortcut=on", "margin=0.2 shortcut=on"}
    meta = json.loads((out / "summary.json").read_text())["meta"]
    assert meta["command"].startswith("habc-mission bench --scenario paper --cases case1")
    for argv, words in ((["--sweep", "gamma=1"], "--sweep"), (["--cases", "case99"], "case99"),
                        (["--margin", "wide"], "--margin"), (["--algorithms", "pso"], "pso"),
                        (["--bees", "1"], "bees")):
        capsys.readouterr()
        assert cli.main(["bench", "--quiet", "--out", str(tmp_path / "bad"), *argv]) == 2
        error = capsys.readouterr().err
        assert words in error and error.count("\n") == 1


def test_other_maps_bench_without_the_paper_columns(tmp_path):
    warehouse = load_scenario(bundled_scenarios()["warehouse"])
    config = BenchConfig(scenario=warehouse, cases=(warehouse.cases[0].id,), algorithms=("habc",),
                         runs=2, bees=10, cycles=20, margins_m=(warehouse.margin_m,),
                         shortcuts=(True,))
    outcome = run_bench(config, tmp_path, workers=1, figures_enabled=False)
    assert outcome.summary["paper_comparison"] is None
    entry = outcome.summary["variants"][0]["cases"][warehouse.cases[0].id]
    assert entry["optimum_m"] > 0 and entry["algorithms"]["habc"]["runs"] == 2
    text = (tmp_path / "report.md").read_text()
    assert "Table 1" in text and "paper ABC" not in text and "reconstruction" not in text


def test_an_unreachable_case_is_an_infeasible_row_not_a_crash():
    from habc_mission.bench.tasks import Task, run_task
    from habc_mission.scenario import scenario_from_dict

    walled = scenario_from_dict({
        "name": "walled", "origin": {"lat": 0.0, "lon": 0.0, "alt": 0.0},
        "bounds": {"min": [0.0, 0.0], "max": [10.0, 6.0]}, "flight": {"margin": 0.2},
        "obstacles": [{"name": "wall", "polygon": [[4.0, 0.0], [5.0, 0.0], [5.0, 6.0], [4.0, 6.0]]}],
        "cases": [{"id": "across", "start": [1.0, 1.0], "goal": [9.0, 5.0]}],
    }, source="walled")
    for algorithm in ("habc", "exact"):
        task = Task(scenario="walled", case="across", algorithm=algorithm, run=0, seed=1, margin_m=0.2,
                    shortcuts=(False, True), bees=10, cycles=20, waypoints=None, lp=0.03)
        rows = run_task(plan, walled, task).rows
        assert [r["feasible"] for r in rows] == [False, False]
