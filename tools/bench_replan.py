"""Benchmark in-flight replanning (issue 14): pop-up zones across the planned path.

    python tools/bench_replan.py [--maps paper warehouse] [--fractions 0.3 0.6] [--seeds 20]
                                 [--ahead 3.0] [--radius 0.35] [--cold] [--autopilot px4] [--json FILE]
    python tools/bench_replan.py --making [--maps paper] [--fractions 0.3 0.6] [--seeds 20]
                                 [--against REV] [--calls FILE]
    python tools/bench_replan.py --fly [--autopilot ardupilot|px4] [--speedup 5] [--workers 1]
                                 [--acceptance-radius M] [--log FILE] [--seed-list K ...] [--stall-ms MS] ...

``--fly`` flies every case instead (habc_mission.popup.fly_popup: the flight pipeline on the
bundled emulator, the zone appearing when the vehicle is ``--ahead`` metres of path before it) and
prints per map and fraction how many flights passed verification (the map and the zone from the
moment it could be avoided), how many braked and how many of those brakes were avoidable (the
replan from the state at the event with an instant swap needed none: swap.SwapMonitor.brake_avoidable;
a zone inside the stopping distance, or too close ahead to turn at the vehicle's speed with the
autopilot's own fly-on, is not), the median replan time (ms, wall) and the median
event-to-new-mission and event-to-new-leg times (vehicle seconds: at a speed-up every wall second
of the swap is ``--speedup`` vehicle seconds). ``--acceptance-radius M`` flies the maps with that
[flight] acceptance_radius instead (the waypoints' param2, which PX4 switches at; issue 10).
``--log FILE`` writes every flight's swap messages there (the latency allowed for, each swap's
wall times, why each brake), flight by flight. ``--seed-list K ...`` flies only those seeds (seed k
is case k of the map, cycling), to iterate on a few cases. ``--stall-ms MS`` (a fault injected, for
iterating only: never for the figures) makes every in-flight mission take MS wall milliseconds longer
to make than it does (not the dry run's), as a loaded machine does: the late swap's handling, shown.

For each map and fraction, seed k plans case k (cycling through the map's cases) with plan() and
that seed, puts a circular zone of ``--radius`` metres centred on the planned path at that
fraction of its length, and puts the vehicle ``--ahead`` metres of path before the zone's centre,
flying along the path at the map's cruise speed. Then habc_mission.replan.replan() (HABC, warm
start) replans from there. Printed per map and fraction: median and worst replan time, the share
of replans that needed no brake, how many needed a lead-in point or plan() as the fallback, and
how many had no path. ``--cold`` runs the same with a random colony (no warm start) to compare; ``--autopilot px4``
replans as for PX4 (its stop and rejoin of the line, its corner model for the first leg: what
habc_mission.inflight sets for a PX4 vehicle).
``--making`` times the making of each replan's PX4 mission instead (mission.items.plan_to_mission
as InFlight makes a swap's: from where the vehicle is, on the map with the zone, no time polish, the
first waypoint kept, PX4's velocity integrator carried on), once with the placement's incremental
PX4 tracks (mission.flown_track.Px4Tracks) and once flying every try whole (``incremental=False``),
and prints per mission both CPU times, their ratio and whether the two missions are the same.
``--against REV`` compares git revision REV's tree (exported once into the temp directory, its
kernels compiled there on the first run; a process of its own, case after case with this tree's
so both share the machine's load) with this tree instead: a speed-up shown, and that it makes the
same missions, item by item. ``--calls FILE`` makes recorded plan_to_mission calls (a pickled list
of (plan, world, options, ...) tuples, e.g. every in-flight making of a few PX4 flights) instead
of the pop-up cases, printing only the missions that differ.
Replan times are wall-clock (Replan.runtime_s) and, next to them, the process's CPU time for the
same call, which a shared machine's load inflates far less; the load average is printed too.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import pickle
import statistics
import subprocess
import sys
import time
from pathlib import Path

from dataclasses import replace

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from concurrent.futures import ProcessPoolExecutor  # noqa: E402

from habc_mission.errors import NoPathError  # noqa: E402
from habc_mission.inflight import InFlight  # noqa: E402
from habc_mission.mission import items  # noqa: E402
from habc_mission.mission.flown_track import fit_flown_track  # noqa: E402
from habc_mission.mission.items import plan_to_mission, track_model  # noqa: E402
from habc_mission.mission.px4_track import PX4_DRAG_PER_S  # noqa: E402
from habc_mission.popup import fly_popup, popup_rows  # noqa: E402
from habc_mission.planning.plan import PlannerSettings, plan  # noqa: E402
from habc_mission.replan import ReplanSettings, VehicleState, replan  # noqa: E402
from habc_mission.scenario import Obstacle, bundled_scenarios, circle_to_polygon, load_scenario  # noqa: E402
from tools.bench_planner import exported_tree  # noqa: E402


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
              settings: ReplanSettings, autopilot: str = "ardupilot") -> list[dict]:
    scenario = load_scenario(bundled_scenarios().get(map_name, map_name))
    if autopilot == "px4":  # as habc_mission.inflight sets it for a PX4 vehicle
        settings = replace(settings, rejoin_line=True, track_model=track_model("px4", scenario.flight))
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


def making_cases(map_name: str, fraction: float, seeds: int, ahead_m: float, radius_m: float,
                 settings: ReplanSettings) -> list[dict]:
    """--making's inputs: per pop-up case (as run_cases), its row and what InFlight gives
    plan_to_mission for the replan's PX4 mission ("making": (plan, world, options)), or its row
    with "no_path"."""
    scenario = load_scenario(bundled_scenarios().get(map_name, map_name))
    settings = replace(settings, rejoin_line=True, track_model=track_model("px4", scenario.flight))
    rows = []
    for seed in range(seeds):
        case = scenario.cases[seed % len(scenario.cases)]
        planned = plan(scenario, case.id, PlannerSettings(), seed=seed)
        zone, vehicle, remaining = popup(scenario, np.asarray(planned.waypoints), fraction, ahead_m, radius_m)
        row = {"map": map_name, "case": case.id, "seed": seed, "fraction": fraction}
        try:
            result = replan(scenario, (zone,), vehicle, remaining, settings, seed=seed)
        except NoPathError as error:
            rows.append(row | {"no_path": str(error)})
            continue
        world = replace(scenario, obstacles=tuple(scenario.obstacles) + (zone,))
        swap = replace(planned, waypoints=tuple(result.path), case=f"{case.id}-swap")
        integrator = tuple(PX4_DRAG_PER_S * v for v in vehicle.velocity_m_s)  # PX4's at a steady cruise
        options = {"autopilot": "px4", "for_time": False, "takeoff": False, "integrator_m_s2": integrator,
                   "keep_first": True}
        rows.append(row | {"waypoints": len(result.path), "making": (swap, world, options)})
    return rows


def recorded_cases(path: Path) -> list[dict]:
    """--calls FILE: rows for recorded plan_to_mission calls (a pickled list of (plan, world,
    options, ...) tuples, e.g. every in-flight making of a few flights)."""
    with path.open("rb") as f:
        calls = pickle.load(f)
    return [{"map": path.name, "case": plan.case, "seed": k, "fraction": math.nan, "waypoints": len(plan.waypoints),
             "making": (plan, world, options)} for k, (plan, world, options, *_) in enumerate(calls)]


def timed_both(rows: list[dict], against: str | None) -> None:
    """Each row's making timed (CPU) both ways, side by side, into "whole_s"/"fast_s" and "same"
    (the two made the same, field by field): without ``against`` every placement try flown whole
    (incremental=False) vs the incremental placement, in this process; with it, git revision
    ``against``'s tree (in a process of its own) vs this one, case after case so both share the
    machine's load. The first making is made once untimed on each side (numba's kernels)."""
    made = [r for r in rows if "making" in r]
    if not made:
        return
    if against is None:
        old = lambda making: _timed_making(*making, incremental=False)  # noqa: E731
        new = lambda making: _timed_making(*making, incremental=True)  # noqa: E731
        old(made[0]["making"]), new(made[0]["making"])
        for r in made:
            (r["whole_s"], whole), (r["fast_s"], fast) = old(r["making"]), new(r["making"])
            r["same"] = _same(whole, fast)
        return
    commit, tree = exported_tree(against)
    with _MakingWorker(tree) as worker:
        worker.timed(made[0]["making"]), _timed_making(*made[0]["making"])
        for r in made:
            (r["whole_s"], whole), (r["fast_s"], fast) = worker.timed(r["making"]), _timed_making(*r["making"])
            r["same"] = _same(whole, fast)


def _timed_making(swap, world, options, incremental: bool = True):
    """(CPU seconds, what plan_to_mission made: _made's) with the placement's ``incremental``
    switch (items calls flown_track.fit_flown_track by name)."""
    items.fit_flown_track = lambda *a, **kw: fit_flown_track(*a, **kw, incremental=incremental)
    try:
        cpu = time.process_time()
        out = _made(swap, world, options)
        return time.process_time() - cpu, out
    finally:
        items.fit_flown_track = fit_flown_track


def _made(plan_, world, options):
    """What plan_to_mission makes, as the comparison sees it: (items, moved_m, predicted clearance,
    holds), or its refusal's message (_MAKING_WORKER does the same in the other tree)."""
    try:
        mission = plan_to_mission(plan_, world, **options)
        return mission.items, mission.moved_m, mission.predicted_clearance_m, mission.holds
    except NoPathError as error:
        return str(error)


def _same(a, b) -> bool:
    """a == b, field by field, NaN equal to NaN (a placement that moved nothing has a NaN clearance)."""
    if isinstance(a, float) and isinstance(b, float):
        return a == b or (math.isnan(a) and math.isnan(b))
    if isinstance(a, (tuple, list)) and isinstance(b, (tuple, list)):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    return a == b


# The other tree's side of --against: reads (plan, world, options) jobs (8-byte length, pickle) from
# stdin and answers each with (CPU seconds, what it made, as _made) the same way; stdout is the channel
_MAKING_WORKER = """
import pickle, sys, time
from habc_mission.errors import NoPathError
from habc_mission.mission.items import plan_to_mission
channel, sys.stdout = sys.stdout.buffer, sys.stderr
while len(header := sys.stdin.buffer.read(8)) == 8:
    plan, world, options = pickle.loads(sys.stdin.buffer.read(int.from_bytes(header, "little")))
    cpu = time.process_time()
    try:
        mission = plan_to_mission(plan, world, **options)
        out = (mission.items, mission.moved_m, mission.predicted_clearance_m, mission.holds)
    except NoPathError as error:
        out = str(error)
    reply = pickle.dumps((time.process_time() - cpu, out))
    channel.write(len(reply).to_bytes(8, "little") + reply)
    channel.flush()
"""


class _MakingWorker:
    """A python process importing habc_mission from ``tree`` that makes missions on request."""

    def __init__(self, tree: Path):
        env = {**os.environ, "PYTHONPATH": str(tree)}
        self.process = subprocess.Popen([sys.executable, "-c", _MAKING_WORKER], cwd=tree, env=env,
                                        stdin=subprocess.PIPE, stdout=subprocess.PIPE)

    def timed(self, making):
        job = pickle.dumps(making)
        self.process.stdin.write(len(job).to_bytes(8, "little") + job)
        self.process.stdin.flush()
        header = self.process.stdout.read(8)
        if len(header) < 8:
            raise RuntimeError(f"the --against tree's making process ended (exit {self.process.wait()})")
        return pickle.loads(self.process.stdout.read(int.from_bytes(header, "little")))

    def __enter__(self):
        return self

    def __exit__(self, *_):
        self.process.stdin.close()
        self.process.wait()


def making_summary(rows: list[dict], old: str, new: str) -> str:
    timed = [r for r in rows if "fast_s" in r]
    head = f"{rows[0]['map']:10s} {rows[0]['fraction']:4.0%}  n={len(rows):3d}"
    if not timed:
        return f"{head}  no path in every case"
    whole, fast = [1000 * r["whole_s"] for r in timed], [1000 * r["fast_s"] for r in timed]
    ratios = [r["whole_s"] / max(r["fast_s"], 1e-9) for r in timed]
    return (f"{head}  making (CPU) {old} median {statistics.median(whole):6.1f} ms worst {max(whole):6.1f} ms, "
            f"{new} median {statistics.median(fast):6.1f} ms worst {max(fast):6.1f} ms, "
            f"ratio median {statistics.median(ratios):.2f} (total {sum(whole) / max(sum(fast), 1e-9):.2f}), "
            f"same mission {sum(r['same'] for r in timed)}/{len(timed)}")


def making_all(args) -> int:
    old, new = ("whole", "incremental") if args.against is None else (args.against, "this tree")
    print(f"making PX4 swap missions: "
          + (f"recorded calls {args.calls}" if args.calls else
             f"zone radius {args.radius:g} m, vehicle {args.ahead:g} m of path before it, {args.seeds} seeds")
          + f"; CPU times, {old} vs {new}"
          + (" (whole = every placement try flown whole: incremental=False)" if args.against is None else
             f" ({args.against} in a process of its own, case after case)"), flush=True)
    groups = [recorded_cases(args.calls)] if args.calls else \
        [making_cases(m, f, args.seeds, args.ahead, args.radius, ReplanSettings(warm_start=not args.cold))
         for m in args.maps for f in args.fractions]
    every = []
    for rows in groups:
        timed_both(rows, args.against)
        for r in rows:
            r.pop("making", None)
            if not args.calls or not r.get("same", True):
                print(f"  {r['map']} {r['case']} seed {r['seed']} at {r['fraction']:.0%}: " +
                      (f"no path ({r['no_path'][:60]})" if "no_path" in r else
                       f"{r['waypoints']:2d} waypoints, {old} {1000 * r['whole_s']:7.1f} ms, {new} "
                       f"{1000 * r['fast_s']:7.1f} ms, x{r['whole_s'] / max(r['fast_s'], 1e-9):.2f}"
                       f"{'' if r['same'] else ', NOT THE SAME MISSION'}"), flush=True)
        print(making_summary(rows, old, new), flush=True)
        every.extend(rows)
    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    if args.json:
        args.json.write_text(json.dumps(every, indent=1))
    return 0 if all(r.get("same", True) for r in every) else 1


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


def fly_one(job: tuple) -> dict:
    """One pop-up flight (a process of its own with --workers): its row of popup_rows."""
    map_name, fraction, seed, autopilot, speedup, ahead_m, radius_m, warm, acceptance_m, keep_log, stall_ms = job
    if stall_ms:
        stall_missions(stall_ms / 1000.0)
    scenario = load_scenario(bundled_scenarios().get(map_name, map_name))
    if acceptance_m is not None:
        scenario = replace(scenario, flight=replace(scenario.flight, acceptance_radius_m=acceptance_m))
    case = scenario.cases[seed % len(scenario.cases)]
    lines: list[str] = []
    flight = fly_popup(scenario, case.id, fraction=fraction, seed=seed, autopilot=autopilot, speedup=speedup,
                       ahead_m=ahead_m, radius_m=radius_m, replan=ReplanSettings(warm_start=warm),
                       say=lines.append if keep_log else (lambda _: None))
    return popup_rows([flight])[0] | {"map": map_name, "log": lines}


def stall_missions(stall_s: float) -> None:
    """--stall-ms: InFlight's in-flight missions (made from where the vehicle is; not the dry run's,
    which name their zones) each take ``stall_s`` wall seconds longer, in this process."""
    made = InFlight.mission_items

    def stalled(self, path, first, here=None, *, zones=None):
        if zones is None and here is not None:
            time.sleep(stall_s)
        return made(self, path, first, here, zones=zones)

    InFlight.mission_items = stalled


def _median(values) -> float:
    values = [v for v in values if v is not None]
    return statistics.median(values) if values else float("nan")


def flown_summary(rows: list[dict]) -> str:
    head = f"{rows[0]['map']:10s} {rows[0]['fraction']:4.0%}  n={len(rows):3d}"
    passed = sum(r["passed"] for r in rows)
    braked = sum(bool(r["braked"]) for r in rows)
    avoidable = sum(bool(r["brake_avoidable"]) for r in rows)
    failures = "; ".join(f"{r['case']} seed {r['seed']}: exit {r['exit_code']} {r['error'][:90]}"
                         for r in rows if not r["passed"])
    return (f"{head}  passed {passed}/{len(rows)}  braked {braked} (avoidable {avoidable})  "
            f"replan median {1000 * _median(r['replan_s'] for r in rows):5.1f} ms  "
            f"new mission median {_median(r['upload_s'] for r in rows):4.2f} s  "
            f"new leg median {_median(r['swap_s'] for r in rows):4.2f} s (vehicle)"
            + (f"\n    failed: {failures}" if failures else ""))


def fly_all(args) -> int:
    jobs = [(m, f, seed, args.autopilot, args.speedup, args.ahead, args.radius, not args.cold,
             args.acceptance_radius, args.log is not None, args.stall_ms) for m in args.maps for f in args.fractions
            for seed in (args.seed_list if args.seed_list is not None else range(args.seeds))]
    began = time.perf_counter()
    print(f"pop-up flights: {len(jobs)} on the bundled emulator ({args.autopilot}, speed-up {args.speedup:g}, "
          f"{args.workers} at a time), zone radius {args.radius:g} m appearing {args.ahead:g} m of path before it, "
          f"{'' if args.acceptance_radius is None else f'acceptance radius {args.acceptance_radius:g} m, '}"
          f"{'random colony' if args.cold else 'HABC warm start'}"
          f"{f', every in-flight mission stalled {args.stall_ms:g} ms (fault injected)' if args.stall_ms else ''}",
          flush=True)
    rows = []
    log = None if args.log is None else args.log.open("w")
    with ProcessPoolExecutor(args.workers) as pool:
        for row in pool.map(fly_one, jobs):  # in order, each line as soon as its flight and those before it are done
            rows.append(row)
            if log is not None:
                log.write(f"== {row['map']} {row['case']} seed {row['seed']} at {row['fraction']:.0%}: "
                          f"exit {row['exit_code']} braked {row['braked']} avoidable {row['brake_avoidable']}\n")
                log.writelines(f"  {line}\n" for line in row.pop("log"))
                log.flush()
            print(f"  {row['map']} {row['case']} seed {row['seed']} at {row['fraction']:.0%}: exit {row['exit_code']}"
                  f"{(' braked (avoidable)' if row['brake_avoidable'] else ' braked (unavoidable)') if row['braked'] else ''}, replan {1000 * (row['replan_s'] or float('nan')):.0f} ms, "
                  f"new leg {row['swap_s'] if row['swap_s'] is not None else float('nan'):.2f} s "
                  f"({row['wall_s']:.0f} s wall){': ' + row['error'][:100] if row['error'] else ''}", flush=True)
    for m in args.maps:
        for f in args.fractions:
            print(flown_summary([r for r in rows if r["map"] == m and r["fraction"] == f]), flush=True)
    print(f"all        passed {sum(r['passed'] for r in rows)}/{len(rows)}  braked "
          f"{sum(bool(r['braked']) for r in rows)} (avoidable {sum(bool(r['brake_avoidable']) for r in rows)})  replan median {1000 * _median(r['replan_s'] for r in rows):.1f} ms  "
          f"new mission median {_median(r['upload_s'] for r in rows):.2f} s  new leg median "
          f"{_median(r['swap_s'] for r in rows):.2f} s (vehicle); load average {os.getloadavg()[0]:.1f} on "
          f"{os.cpu_count()} cores; {time.perf_counter() - began:.0f} s in all")
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1))
    return 0 if all(r["passed"] for r in rows) else 4


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--maps", nargs="+", default=["paper", "warehouse"], help="bundled map names or .toml files")
    parser.add_argument("--fractions", nargs="+", type=float, default=[0.3, 0.6])
    parser.add_argument("--seeds", type=int, default=20)
    parser.add_argument("--ahead", type=float, default=3.0, help="metres of path from the vehicle to the zone's centre")
    parser.add_argument("--radius", type=float, default=0.35, help="zone radius, metres")
    parser.add_argument("--cold", action="store_true", help="random colony instead of the warm start")
    parser.add_argument("--json", type=Path, help="write every replan's figures here")
    parser.add_argument("--fly", action="store_true", help="fly every case through the pipeline on the emulator")
    parser.add_argument("--making", action="store_true",
                        help="time the making of each replan's PX4 mission, incremental placement vs whole")
    parser.add_argument("--against", metavar="REV",
                        help="--making: git revision REV's tree vs this one instead (both missions compared)")
    parser.add_argument("--calls", type=Path, metavar="FILE",
                        help="--making: recorded plan_to_mission calls (pickled (plan, world, options, ...) list)")
    parser.add_argument("--autopilot", choices=("ardupilot", "px4"), default="ardupilot",
                        help="--fly: personality; else: replan as for this autopilot")
    parser.add_argument("--speedup", type=float, default=5.0, help="--fly: emulator speed-up (default 5)")
    parser.add_argument("--workers", type=int, default=1, help="--fly: flights at once (default 1)")
    parser.add_argument("--acceptance-radius", type=float, help="--fly: the maps' [flight] acceptance_radius, m")
    parser.add_argument("--log", type=Path, help="--fly: write every flight's swap messages to this file")
    parser.add_argument("--seed-list", type=int, nargs="+", help="--fly: only these seeds (seed k flies case k)")
    parser.add_argument("--stall-ms", type=float, default=0.0,
                        help="--fly: fault injected: every in-flight mission takes this much longer to make")
    args = parser.parse_args(argv)
    for option, path in (("--json", args.json), ("--log", args.log)):
        if path is not None and not path.parent.is_dir():  # known before the flights, not after them
            print(f"bench_replan: {option} {path}: no such directory {str(path.parent)!r}", file=sys.stderr)
            return 2
    if args.fly:
        return fly_all(args)
    if args.making:
        return making_all(args)
    settings = ReplanSettings(warm_start=not args.cold)
    began = time.perf_counter()
    every = []
    print(f"replan bench ({args.autopilot}): zone radius {args.radius:g} m, vehicle {args.ahead:g} m of path "
          f"before it, "
          f"{'random colony' if args.cold else 'HABC warm start'}, {args.seeds} seeds")
    for map_name in args.maps:
        for fraction in args.fractions:
            rows = run_cases(map_name, fraction, args.seeds, args.ahead, args.radius, settings, args.autopilot)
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
