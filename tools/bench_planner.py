"""Measure plan() on bundled scenarios: feasibility, mean length against the exact optimum, runtime.

    python tools/bench_planner.py --seeds 30 [--algorithm habc] [--margin 0.2]
        [--no-shortcut] [--waypoints N] [--cases case1,case2] [--scenario paper,warehouse,slalom|all]
        [--restarts N] [--paper]
    python tools/bench_planner.py --speed-against REV [--rounds 3] [--bench-only]
    python tools/bench_planner.py --scale 10,100,1000,5000 [--scale-seeds 3]

``--speed-against`` compares this tree with git revision REV (exported once with ``git archive``
into the temp directory, so its numba cache persists) in one run, alternating the two trees round
after round so that both see the same machine load: the median wall and CPU time of one HABC plan
on the paper map at the paper's settings (20 bees, 500 cycles, margin 0, 11 cases x 5 seeds), and
the wall and CPU time (its processes together) of the paper's experiment (``habc-mission bench
--algorithms abc,habc --margin 0``): on a shared machine the CPU times are the fairer figures.

``--scale`` measures plan time and peak memory as the obstacle count grows, on
``bench.generated.building_blocks`` maps (seed 0, margin 3 m, the corner-to-corner case): per
count, one process runs the exact planner (visibility graph built and searched: the first plan on
a map) and another HABC (default settings: its first plan, which builds the same graph for its
guided start, then the median of ``--scale-seeds`` more); each reports its peak resident memory
(``ru_maxrss``, the interpreter and libraries included) and the lengths, so the table shows HABC's
length over the exact optimum.

Prints one line per case (feasible runs / seeds, mean length, excess over exact %, restarts used in
total and at most, median wall and CPU time of one plan() call) and a summary line per scenario.
Plan.runtime_s excludes loading the compiled kernels (plan() warms them up first); the times here
are measured around plan() and include that once, for the first plan of the process.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from habc_mission.geometry import path_length_m
from habc_mission.planning.exact import shortest_path
from habc_mission.planning.plan import PlannerSettings, plan
from habc_mission.scenario import load_scenario, bundled_scenarios


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=30)
    ap.add_argument("--first-seed", type=int, default=0)
    ap.add_argument("--algorithm", default="habc")
    ap.add_argument("--margin", type=float, default=None)
    ap.add_argument("--no-shortcut", action="store_true")
    ap.add_argument("--waypoints", type=int, default=None)
    ap.add_argument("--cycles", type=int, default=500)
    ap.add_argument("--bees", type=int, default=20)
    ap.add_argument("--cases", default="")
    ap.add_argument("--scenario", default="paper", help="comma-separated bundled names, or all")
    ap.add_argument("--restarts", type=int, default=None, help="default: PlannerSettings' default")
    ap.add_argument("--paper", action="store_true", help="the paper's optimiser set-up (PlannerSettings.paper)")
    ap.add_argument("--speed-against", metavar="REV", default=None,
                    help="compare plan and bench times with git revision REV, side by side")
    ap.add_argument("--rounds", type=int, default=3, help="--speed-against: rounds per tree")
    ap.add_argument("--bench-only", action="store_true",
                    help="--speed-against: the experiment's default mode only, no plan times (a round "
                         "in ~20 s instead of ~90 s, so more rounds fit where other work shares the machine)")
    ap.add_argument("--scale", metavar="N,N,...", default=None,
                    help="plan time and peak memory on generated maps of N buildings")
    ap.add_argument("--scale-seeds", type=int, default=3, help="--scale: HABC plans after the first")
    args = ap.parse_args()
    if args.scale:
        scale([int(n) for n in args.scale.split(",")], args.scale_seeds)
        return
    if args.speed_against:
        speed_against(args.speed_against, args.rounds, args.bench_only)
        return
    bundled = bundled_scenarios()
    names = list(bundled) if args.scenario == "all" else args.scenario.split(",")
    for name in names:
        bench(load_scenario(bundled[name]), args)


def bench(scenario, args) -> None:
    margin = scenario.margin_m if args.margin is None else args.margin
    extra = {} if args.restarts is None else {"restarts": args.restarts}
    settings = PlannerSettings(algorithm=args.algorithm, bees=args.bees, cycles=args.cycles,
                               waypoints=args.waypoints, shortcut=not args.no_shortcut, margin_m=margin,
                               paper=args.paper, **extra)
    cases = [c for c in scenario.cases if not args.cases or c.id in args.cases.split(",")]
    runtimes, cpu_times, excesses, feasible_total, runs = [], [], [], 0, 0
    for case in cases:
        exact = shortest_path(scenario, case, margin)
        optimum = path_length_m(exact)
        lengths, times, cpus, restarts, ok = [], [], [], [], 0
        for seed in range(args.first_seed, args.first_seed + args.seeds):
            began, cpu = time.perf_counter(), time.process_time()
            result = plan(scenario, case.id, settings, seed=seed)
            times.append(time.perf_counter() - began)
            cpus.append(time.process_time() - cpu)
            restarts.append(result.restarts)
            ok += result.feasible
            if result.feasible:
                lengths.append(result.length_m)
        runs += args.seeds
        feasible_total += ok
        runtimes += times
        cpu_times += cpus
        mean = statistics.fmean(lengths) if lengths else float("nan")
        excess = 100.0 * (mean / optimum - 1.0)
        excesses.append(excess)
        worst = 100.0 * (max(lengths) / optimum - 1.0) if lengths else float("nan")
        print(f"{scenario.name:8s} {case.id:18s} feasible {ok:3d}/{args.seeds}  mean {mean:7.3f} m  "
              f"exact {optimum:7.3f} m  excess {excess:6.2f} %  worst {worst:6.2f} %  "
              f"restarts {sum(restarts)} (max {max(restarts)})  median {1e3 * statistics.median(times):6.1f} ms "
              f"(cpu {1e3 * statistics.median(cpus):5.1f} ms)", flush=True)
    print(f"{scenario.name:8s} ALL     feasible {feasible_total}/{runs}  max excess {max(excesses):.2f} %  "
          f"mean excess {statistics.fmean(excesses):.2f} %  median runtime {1e3 * statistics.median(runtimes):.1f} ms "
          f"(cpu {1e3 * statistics.median(cpu_times):.1f} ms)")


PLAN_TIMES = """
import statistics, sys, time
from habc_mission.planning.plan import PlannerSettings, plan
from habc_mission.scenario import bundled_scenarios, load_scenario
scenario = load_scenario(bundled_scenarios()["paper"])
extra = {"paper": True} if sys.argv[2] == "paper" else {}
settings = PlannerSettings(bees=20, cycles=500, margin_m=0.0, shortcut=False, **extra)
plan(scenario, "case1", settings, seed=0)  # load the compiled kernels
wall, cpu = [], []
for seed in range(int(sys.argv[1])):
    for case in scenario.cases:
        began, cpu_began = time.perf_counter(), time.process_time()
        plan(scenario, case.id, settings, seed=seed)
        wall.append(time.perf_counter() - began)
        cpu.append(time.process_time() - cpu_began)
print(statistics.median(wall or [0]), statistics.median(cpu or [0]))
"""
HAS_PAPER_MODE = "from habc_mission.planning.plan import PlannerSettings as P; print('paper' in P.__dataclass_fields__)"


def exported_tree(revision: str) -> tuple[str, Path]:
    """(the commit of git revision ``revision`` of this repository, its tree exported with ``git
    archive`` into the temp directory: once per commit, so its numba cache persists)."""
    here = Path(__file__).resolve().parents[1]
    commit = subprocess.run(["git", "-C", str(here), "rev-parse", revision], check=True,
                            capture_output=True, text=True).stdout.strip()
    old = Path(tempfile.gettempdir()) / f"habc-bench-{commit[:12]}"
    if not old.exists():
        old.mkdir()
        archive = subprocess.run(["git", "-C", str(here), "archive", commit], check=True, capture_output=True)
        subprocess.run(["tar", "-x", "-C", str(old)], input=archive.stdout, check=True)
    return commit, old


def speed_against(revision: str, rounds: int, bench_only: bool = False) -> None:
    """Median plan time and the paper experiment's wall time, REV's tree against this one, round
    after round; a tree with a paper mode is measured in both modes (its default is REV's only
    mode when REV has none); ``bench_only``: the experiment in the default mode only. Besides the
    ratio of the medians, the median of the per-round ratios (each round's runs follow each other,
    so they share the machine's load best)."""
    here = Path(__file__).resolve().parents[1]
    commit, old = exported_tree(revision)
    runs = []  # (label, tree, mode)
    for name, tree in ((f"{revision} ({commit[:8]})", old), ("this tree", here)):
        paper = not bench_only and _run(tree, ["-c", HAS_PAPER_MODE]).strip() == "True"
        modes = ("default", "paper") if paper else ("default",)
        runs += [(f"{name} {mode}", tree, mode) for mode in modes]
    began_load = _load()
    figures: dict[str, list[tuple[float, float, float, float]]] = {label: [] for label, _, _ in runs}
    for _, tree, mode in runs:  # untimed: compile or load each tree's kernels
        _run(tree, ["-c", PLAN_TIMES, "0", mode])
    for _ in range(rounds):
        for label, tree, mode in runs:
            wall, cpu = (math.nan, math.nan) if bench_only else \
                map(float, _run(tree, ["-c", PLAN_TIMES, "5", mode]).split())
            with tempfile.TemporaryDirectory() as out:
                began, cpu_began = time.perf_counter(), _children_cpu_s()
                _run(tree, ["-m", "habc_mission.cli", "bench", "--algorithms", "abc,habc", "--margin", "0",
                            "--quiet", "--out", out] + (["--paper"] if mode == "paper" else []))
                bench_s, bench_cpu_s = time.perf_counter() - began, _children_cpu_s() - cpu_began
            figures[label].append((wall, cpu, bench_s, bench_cpu_s))
            plan_cells = "" if bench_only else f"median plan {1e3 * wall:6.1f} ms (cpu {1e3 * cpu:6.1f} ms)  "
            print(f"{label:30s} {plan_cells}paper experiment {bench_s:5.1f} s wall ({bench_cpu_s:5.1f} s cpu)",
                  flush=True)
    reference = figures[runs[0][0]]
    print(f"medians over {rounds} round(s), ratios to {runs[0][0]}; load average (1, 5, 15 min) at the "
          f"start {began_load}, at the end {_load()}:")
    for label, rows in figures.items():
        cells = []
        columns = ((0, "ms", 1e3), (1, "ms cpu", 1e3), (2, "s bench", 1.0), (3, "s bench cpu", 1.0))
        for i, unit, scale in columns[2:] if bench_only else columns:
            value = statistics.median(r[i] for r in rows)
            paired = statistics.median(r[i] / q[i] for r, q in zip(rows, reference))
            cells.append(f"{scale * value:6.1f} {unit} ({value / statistics.median(r[i] for r in reference):.2f}, "
                         f"per round {paired:.2f})")
        print(f"  {label:30s} " + "   ".join(cells))


SCALE_RUN = """
import json, resource, statistics, sys, time
import numpy as np
from habc_mission.bench.generated import building_blocks
from habc_mission.geometry import path_is_clear, path_length_m
from habc_mission.planning import exact
from habc_mission.planning.registry import warm_up
from habc_mission.planning.plan import PlannerSettings, plan
count, algorithm, seeds = int(sys.argv[1]), sys.argv[2], int(sys.argv[3])
scenario = building_blocks(np.random.default_rng(0), count)
case = scenario.case("diagonal")
warm_up()
exact.shortest_path(scenario, scenario.case("across"), 0.0)  # load the graph kernels on another map
if algorithm == "exact":
    began = time.perf_counter()
    path = exact.shortest_path(scenario, case)
    times, lengths = [time.perf_counter() - began], [path_length_m(path)]
    clear, arcs = path_is_clear(scenario, path, scenario.margin_m), exact.graph_arcs(scenario, scenario.margin_m)
else:
    times, lengths, clear, restarts = [], [], True, 0
    for seed in range(seeds + 1):
        result = plan(scenario, case.id, PlannerSettings(), seed=seed)
        times.append(result.runtime_s)
        lengths.append(result.length_m)
        clear &= result.feasible and path_is_clear(scenario, result.waypoints, scenario.margin_m)
        restarts += result.restarts
    arcs = restarts
peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
print(json.dumps({"times": times, "lengths": lengths, "clear": bool(clear), "extra": arcs, "peak_mb": peak_mb}))
"""


def scale(counts: list[int], seeds: int) -> None:
    """The scaling table (module docstring), as Markdown."""
    here = Path(__file__).resolve().parents[1]
    print("| obstacles | exact: first plan | exact: peak RSS | graph arcs | HABC: first plan | HABC: median "
          f"of {seeds} more | HABC: peak RSS | HABC / exact | restarts | all clear |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for count in counts:
        exact = json.loads(_run(here, ["-c", SCALE_RUN, str(count), "exact", "0"]))
        habc = json.loads(_run(here, ["-c", SCALE_RUN, str(count), "habc", str(seeds)]))
        ratio = statistics.fmean(habc["lengths"]) / exact["lengths"][0]
        print(f"| {count:,} | {exact['times'][0]:.2f} s | {exact['peak_mb']:.0f} MB | {exact['extra']} | "
              f"{habc['times'][0]:.2f} s | {statistics.median(habc['times'][1:]) if seeds else float('nan'):.2f} s | "
              f"{habc['peak_mb']:.0f} MB | {ratio:.4f} | {habc['extra']} | "
              f"{'yes' if exact['clear'] and habc['clear'] else 'NO'} |", flush=True)


def _load() -> str:
    """The machine's load average (1, 5 and 15 minutes): the times above depend on it."""
    return "/".join(f"{v:.1f}" for v in os.getloadavg())


def _children_cpu_s() -> float:
    """CPU seconds (user + system) of the finished child processes and theirs (the bench's pool)."""
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def _run(tree: Path, arguments: list[str]) -> str:
    """python ARGUMENTS with ``tree`` first on the path, in ``tree``; its stdout."""
    env = {**os.environ, "PYTHONPATH": str(tree)}
    return subprocess.run([sys.executable, *arguments], cwd=tree, env=env, check=True,
                          capture_output=True, text=True).stdout


if __name__ == "__main__":
    main()
