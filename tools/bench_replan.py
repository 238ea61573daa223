"""Benchmark in-flight replanning (issue 14): pop-up zones across the planned path.

    python tools/bench_replan.py [--maps paper warehouse] [--fractions 0.3 0.6] [--seeds 20]
                                 [--ahead 3.0] [--radius 0.35] [--cold] [--json FILE]

For each map and fraction, seed k plans case k (cycling through the map's cases) with plan() and
that seed, puts a circular zone of ``--radius`` metres centred on the planned path at that
fraction of its length, and puts the vehicle ``--ahead`` metres of path before the zone's centre,
flying along the path at the map's cruise speed. Then habc_mission.replan.replan() (HABC, warm
start) replans from there. Printed per map and fraction: median and worst replan time, the share
of replans that needed no brake, how many needed a lead-in point or plan() as the fallback, and
how many had no path. ``--cold`` runs the same with a random colony (no warm start) to compare.
Replan times are wall-clock (Replan.runtime_s) and, next to them, the process's CPU time for the
same call, which a shared machine's load inflates far less; the load average is printed too.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from habc_mission.errors import NoPathError  # noqa: E402
from habc_mission.planning.plan import PlannerSettings, plan  # noqa: E402
from habc_mission.replan import ReplanSettings, VehicleState, replan  # noqa: E402
from habc_mission.scenario import Obstacle, bundled_scenarios, circle_to_polygon, load_scenario  # noqa: E402


def point_at(path: np.ndarray, s_m: float) -> tuple[np.ndarray, int]:
    """The point at arc length ``s_m`` of a polyline and the index of the waypoint after it."""
    along = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(path, axis=0).T))])
    s_m = min(max(s_m, 0.0), along[-1])
    j = int(min(max(np.searchsorted(along, s_m, side="right"), 1), len(path) - 1))
    return np.array([np.interp(s_m, along, path[:, 0]), np.interp(s_m, along, path[:, 1])]), j


def popup(scenario, path: np.ndarray, fraction: float, ahead_m: float, radius_m: float):
    """(zone, vehicle, remaining waypoints) of one pop-up case."""
    length = float(np.sum(np.hypot(*np.diff(path, axis=0).T)))
    centre, _ = point_at(path, fraction * length)
    position, j = point_at(path, fraction * length - ahead_m)
    direction = path[j] - path[j - 1]
    velocity = direction / np.hypot(*direction) * scenario.flight.speed_m_s
    zone = Obstacle(name="popup", kind="circle", geometry=circle_to_polygon(tuple(centre), radius_m),
                    center=tuple(centre), radius_m=radius_m)
    return zone, VehicleState(tuple(position), tuple(velocity)), path[j:]


def run_cases(map_name: str, fraction: float, seeds: int, ahead_m: float, radius_m: float,
              settings: ReplanSettings) -> list[dict]:
    scenario = load_scenario(bundled_scenarios().get(map_name, map_name))
    rows = []
    for seed in range(seeds):
        case = scenario.cases[seed % len(scenario.cases)]
        planned = np.asarray(plan(scenario, case.id, PlannerSettings(), seed=seed).waypoints)
        zone, vehicle, remaining = popup(scenario, planned, fraction, ahead_m, radius_m)
        row = {"map": map_name, "case": case.id, "seed": seed, "fraction": fraction}
        cpu = time.process_time()
        try:
            result = replan(scenario, (zone,), vehicle, remaining, settings, seed=seed)
        except NoPathError as error:
            rows.append(row | {"no_path": str(error)})
            continue
        rows.append(row | {"runtime_s": result.runtime_s, "cpu_s": time.process_time() - cpu,
                           "brake": result.brake, "reason": result.reason,
                           "lead_in": result.lead_in, "fallback": result.fallback,
                           "length_m": result.length_m, "min_clearance_m": result.min_clearance_m})
    return rows


def summary(rows: list[dict]) -> str:
    timed = [r for r in rows if "runtime_s" in r]
    ms = [1000 * r["runtime_s"] for r in timed]
    cpu_ms = [1000 * r["cpu_s"] for r in timed]
    no_brake = sum(not r["brake"] for r in timed)
    head = f"{rows[0]['map']:10s} {rows[0]['fraction']:4.0%}  n={len(rows):3d}"
    if not timed:
        return f"{head}  no path in every case"
    return (f"{head}  median {statistics.median(ms):6.1f} ms  worst {max(ms):6.1f} ms  "
            f"(CPU median {statistics.median(cpu_ms):5.1f} ms)  "
            f"no brake {no_brake}/{len(timed)} ({no_brake / len(timed):.0%})  "
            f"lead-in {sum(r['lead_in'] for r in timed)}  fallback {sum(r['fallback'] for r in timed)}  "
            f"no path {len(rows) - len(timed)}")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--maps", nargs="+", default=["paper", "warehouse"], help="bundled map names or .toml files")
    parser.add_argument("--fractions", nargs="+", type=float, default=[0.3, 0.6])
    parser.add_argument("--seeds", type=int, default=20)
    parser.add_argument("--ahead", type=float, default=3.0, help="metres of path from the vehicle to the zone's centre")
    parser.add_argument("--radius", type=float, default=0.35, help="zone radius, metres")
    parser.add_argument("--cold", action="store_true", help="random colony instead of the warm start")
    parser.add_argument("--json", type=Path, help="write every replan's figures here")
    args = parser.parse_args(argv)
    settings = ReplanSettings(warm_start=not args.cold)
    began = time.perf_counter()
    every = []
    print(f"replan bench: zone radius {args.radius:g} m, vehicle {args.ahead:g} m of path before it, "
          f"{'random colony' if args.cold else 'HABC warm start'}, {args.seeds} seeds")
    for map_name in args.maps:
        for fraction in args.fractions:
            rows = run_cases(map_name, fraction, args.seeds, args.ahead, args.radius, settings)
            print(summary(rows), flush=True)
            every.extend(rows)
    timed = [1000 * r["runtime_s"] for r in every if "runtime_s" in r]
    cpu_ms = [1000 * r["cpu_s"] for r in every if "cpu_s" in r]
    if timed:
        print(f"all        median {statistics.median(timed):.1f} ms  worst {max(timed):.1f} ms "
              f"(CPU median {statistics.median(cpu_ms):.1f} ms, worst {max(cpu_ms):.1f} ms) over {len(timed)} "
              f"replans; load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores; "
              f"{time.perf_counter() - began:.0f} s in all")
    if args.json:
        args.json.write_text(json.dumps(every, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
