"""bench.generated: seeded hard maps whose every case has an exact optimum, and their ratio table."""
from __future__ import annotations

import numpy as np
import pytest

from habc_mission.bench.generated import (CLUTTER_OBSTACLES, GENERATORS, family_tables, generated_maps, ratio_table,
                                          render_table)
from habc_mission.geometry import path_is_clear
from habc_mission.planning.exact import connected, shortest_path


@pytest.fixture(scope="module")
def maps():
    return generated_maps(0, per_family=2)


def test_maps_of_each_kind_the_same_for_the_same_seed(maps):
    assert [m.name for m in maps] == [f"generated-{kind}-{k}" for kind in GENERATORS for k in (1, 2)]
    again = generated_maps(0, per_family=2)
    assert [m.obstacles for m in maps] == [m.obstacles for m in again]
    assert [m.cases for m in maps] == [m.cases for m in again]
    assert [m.obstacles for m in generated_maps(1, per_family=2)] != [m.obstacles for m in maps]
    # the cluttered fields span the family's obstacle counts
    assert [len(m.obstacles) for m in maps if "clutter" in m.name] == list(CLUTTER_OBSTACLES)


def test_the_default_family_has_at_least_100_cases():
    from habc_mission.bench.generated import MAPS_PER_FAMILY, CASES

    assert len(GENERATORS) * MAPS_PER_FAMILY * CASES >= 100


def test_every_case_has_an_exact_optimum(maps):
    for scenario in maps:
        assert len(scenario.cases) >= 2 and scenario.obstacles
        for case in scenario.cases:
            assert connected(scenario, case)
            path = shortest_path(scenario, case)
            assert path is not None and path_is_clear(scenario, path, scenario.margin_m)


def test_clutter_has_convex_and_concave_obstacles():
    clutter = GENERATORS["clutter"](np.random.default_rng(3))
    convex = [o.geometry.convex_hull.area - o.geometry.area < 1e-9 for o in clutter.obstacles]
    assert any(convex) and not all(convex)


def test_ratio_table_against_the_exact_rows():
    variant = "margin=0.2 shortcut=on"
    rows = [{"algorithm": "exact", "case": "a", "variant": variant, "length_m": 10.0},
            {"algorithm": "exact", "case": "b", "variant": variant, "length_m": 20.0}]
    for case, length, restarts, feasible in (("a", 10.1, 0, True), ("a", 10.3, 1, True), ("b", 20.0, 0, True),
                                             ("b", 99.0, 2, False)):
        rows.append({"algorithm": "habc", "case": case, "variant": variant, "length_m": length,
                     "restarts": restarts, "feasible": feasible, "runtime_s": 0.01})
    (row,) = ratio_table(rows, "m")
    assert row["mean_ratio"] == pytest.approx((1.01 + 1.03 + 1.0) / 3)
    assert row["worst_ratio"] == pytest.approx(1.03) and row["worst_case_mean_ratio"] == pytest.approx(1.02)
    assert row["feasible"] == 0.75 and row["restarted"] == 0.5 and row["runs"] == 4
    assert "| m | habc |" in render_table([row])
    # two maps with the same case ids: each run against its own map's optimum, per family and all
    other = [{**r, "length_m": 2 * r["length_m"]} for r in rows]
    table = family_tables({"generated-clutter-1": rows, "generated-clutter-2": other, "generated-maze-1": rows})
    assert [t["map"] for t in table] == ["clutter", "maze", "all"]
    assert table[0]["mean_ratio"] == pytest.approx(row["mean_ratio"]) and table[0]["cases"] == 4
    assert table[2]["runs"] == 12 and table[2]["cases"] == 6


def test_bench_maps_generated_writes_a_table_per_map(tmp_path, capsys):
    from habc_mission import cli

    code = cli.main(["bench", "--maps", "generated", "--maps-per-family", "1", "--runs", "1", "--algorithms", "habc", "--cycles", "20",
                     "--margin", "scenario", "--shortcut", "on", "--no-figures", "--quiet", "--workers", "1",
                     "--out", str(tmp_path)])
    assert code == 0
    table = (tmp_path / "generated.md").read_text()
    for kind in GENERATORS:
        assert (tmp_path / f"generated-{kind}-1" / "results.csv").exists()
        assert f"| {kind} | habc |" in table
    assert "| all | habc |" in table
    assert table in capsys.readouterr().out
