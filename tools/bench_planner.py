"""Measure plan() on bundled scenarios: feasibility, mean length against the exact optimum, runtime.

    /work/venv/bin/python tools/bench_planner.py --seeds 30 [--algorithm habc] [--margin 0.2]
        [--no-shortcut] [--waypoints N] [--cases case1,case2] [--scenario paper,warehouse,slalom|all]
        [--restarts N]

Prints one line per case (feasible runs / seeds, mean length, excess over exact %, restarts used in
total and at most, median wall and CPU time of one plan() call) and a summary line per scenario.
Plan.runtime_s excludes loading the compiled kernels (plan() warms them up first); the times here
are measured around plan() and include that once, for the first plan of the process.
"""
from __future__ import annotations

import argparse
import statistics
import time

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
    args = ap.parse_args()
    bundled = bundled_scenarios()
    names = list(bundled) if args.scenario == "all" else args.scenario.split(",")
    for name in names:
        bench(load_scenario(bundled[name]), args)


def bench(scenario, args) -> None:
    margin = scenario.margin_m if args.margin is None else args.margin
    extra = {} if args.restarts is None else {"restarts": args.restarts}
    settings = PlannerSettings(algorithm=args.algorithm, bees=args.bees, cycles=args.cycles,
                               waypoints=args.waypoints, shortcut=not args.no_shortcut, margin_m=margin,
                               **extra)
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


if __name__ == "__main__":
    main()
