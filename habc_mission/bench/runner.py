"""run_bench(): build the tasks of an experiment, run the missing ones on an executor, record
them as they finish, then write summary.json, the figures and report.md."""
from __future__ import annotations

import itertools
import json
import math
import os
import platform
import time
from concurrent.futures import FIRST_COMPLETED, wait
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from .. import validate
from ..errors import InputError
from ..scenario import PAPER_SCENARIO, Scenario
from . import figures, report
from .executors import InlineExecutor, open_executor
from .stats import paper_results, summarise, sweep_table
from .store import ResultStore, row_key
from .tasks import CORE_ALGORITHMS, Task, Variant, derive_seed, run_chunk

SWEEPABLE = {"lp": float, "waypoints": int, "bees": int, "cycles": int}
PEER_ALGORITHMS = ("rrtstar", "informed_rrtstar", "bitstar")
MAX_CHUNK = 8  # tasks per submission: ~1 s of work with paper settings, keeps the progress bar live


@dataclass(frozen=True)
class BenchConfig:
    """One experiment. ``algorithms`` may include peers; 'exact' always runs once per case and margin
    as the reference. ``sweep`` is a grid: ((field, (values...)), ...)."""

    scenario: Scenario
    cases: tuple[str, ...]
    algorithms: tuple[str, ...] = ("abc", "habc", "lahc")
    runs: int = 30
    bees: int = 20
    cycles: int = 500
    waypoints: int | None = None
    lp: float = 0.03
    seed: int = 0
    margins_m: tuple[float, ...] = (0.0,)
    shortcuts: tuple[bool, ...] = (False, True)
    sweep: tuple[tuple[str, tuple], ...] = ()
    peer_time_s: float | None = None  # None: HABC's median time per plan at the same margin
    max_restarts: int | None = None  # plan()'s reruns when a path is not clear; None = its default
    paper: bool = False  # the paper's optimiser set-up (PlannerSettings.paper) for abc / habc / lahc

    def __post_init__(self):
        if self.runs < 1:
            raise InputError(f"--runs must be at least 1, got {self.runs}")
        validate.integer(self.seed, "", 0, 2 ** 63 - 1, what="--seed")  # numpy's SeedSequence takes no negative
        known = CORE_ALGORITHMS + PEER_ALGORITHMS
        for name in self.algorithms:
            if name not in known:
                raise InputError(f"--algorithms: unknown {name!r} (known: {', '.join(known)})")
        for name, values in self.sweep:
            if name not in SWEEPABLE:
                raise InputError(f"--sweep: cannot sweep {name!r} (sweepable: {', '.join(SWEEPABLE)})")
            if not values:
                raise InputError(f"--sweep {name}: no values")
        if not self.shortcuts:
            raise InputError("no shortcut setting to run")

    @property
    def optimisers(self) -> tuple[str, ...]:
        return tuple(a for a in self.algorithms if a in CORE_ALGORITHMS and a != "exact")

    @property
    def peers(self) -> tuple[str, ...]:
        return tuple(a for a in self.algorithms if a in PEER_ALGORITHMS)

    @property
    def all_algorithms(self) -> list[str]:
        return [*self.optimisers, *self.peers, "exact"]

    def combinations(self) -> list[tuple[tuple[str, float | int], ...]]:
        if not self.sweep:
            return [()]
        names = [name for name, _ in self.sweep]
        grids = [values for _, values in self.sweep]
        return [tuple(zip(names, combo)) for combo in itertools.product(*grids)]

    def variants(self) -> list[Variant]:
        return [Variant(m, s, o) for m in self.margins_m for o in self.combinations()
                for s in self.shortcuts]


def build_tasks(config: BenchConfig, *, peers: bool = False,
                peer_time_s: dict[float, float] | None = None) -> list[Task]:
    """The experiment's tasks: optimisers (or, with ``peers``, the OMPL planners) over cases,
    margins, sweep combinations and runs, plus one exact run per case and margin."""
    name = config.scenario.name
    tasks = []
    algorithms = config.peers if peers else config.optimisers
    for margin in config.margins_m:
        for combo in config.combinations():
            settings = {"bees": config.bees, "cycles": config.cycles, "waypoints": config.waypoints,
                        "lp": config.lp, **dict(combo)}
            for case in config.cases:
                for algorithm in algorithms:
                    for run in range(config.runs):
                        tasks.append(Task(
                            scenario=name, case=case, algorithm=algorithm, run=run,
                            seed=derive_seed(config.seed, name, case, algorithm, run, margin),
                            margin_m=margin, shortcuts=config.shortcuts, overrides=combo,
                            time_limit_s=(peer_time_s or {}).get(margin) if peers else None,
                            max_restarts=config.max_restarts, paper=config.paper, **settings))
        if not peers:
            for case in config.cases:
                tasks.append(Task(scenario=name, case=case, algorithm="exact", run=0,
                                  seed=derive_seed(config.seed, name, case, "exact", 0, margin),
                                  margin_m=margin, shortcuts=config.shortcuts, bees=config.bees,
                                  cycles=config.cycles, waypoints=config.waypoints, lp=config.lp,
                                  max_restarts=config.max_restarts, paper=config.paper))
    return tasks


@dataclass
class BenchOutcome:
    directory: Path
    summary: dict
    executed: int  # tasks run in this invocation
    rows: int  # rows in results.csv
    wall_time_s: float  # the runs (what the 60-s budget is about)
    notes: list[str] = field(default_factory=list)
    total_time_s: float = 0.0  # runs, summary, figures and report


class _Progress:
    """A rich progress bar on stderr (elapsed and remaining time), or nothing."""

    def __init__(self, enabled: bool):
        self.bar = None
        if enabled:
            from rich.console import Console
            from rich.progress import (BarColumn, MofNCompleteColumn, Progress, TextColumn,
                                       TimeElapsedColumn, TimeRemainingColumn)

            self.bar = Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                                TextColumn("elapsed"), TimeElapsedColumn(), TextColumn("remaining"),
                                TimeRemainingColumn(), console=Console(stderr=True), transient=False)

    def __enter__(self):
        if self.bar:
            self.bar.__enter__()
        return self

    def __exit__(self, *exc):
        if self.bar:
            self.bar.__exit__(*exc)

    def start(self, description: str, total: int):
        if self.bar:
            return self.bar.add_task(description, total=total)
        return None

    def advance(self, handle, n: int) -> None:
        if self.bar and handle is not None:
            self.bar.advance(handle, n)


def run_bench(config: BenchConfig, directory: Path | str, *, executor: str = "local",
              workers: int | None = None, scheduler: str | None = None, resume: bool = False,
              progress: bool = False, planner=None, command: str = "", figures_enabled: bool = True,
              chunk_size: int | None = None) -> BenchOutcome:
    """Run (or resume) an experiment into ``directory`` and write its outputs.

    ``planner`` defaults to ``planning.plan.plan``; tests inject a stand-in with the same
    signature (it must be picklable for the process pool and Dask)."""
    if planner is None:
        from ..planning.plan import plan as planner
    began = time.perf_counter()
    store = ResultStore(Path(directory))
    rows, traces = store.prepare(resume=resume)
    done = {row_key(r): r for r in rows}
    notes: list[str] = []
    executed = 0
    if executor == "local" and workers != 1:
        _warm_up(planner, config)
        if figures_enabled:
            figures.load_pyplot()  # before the pool forks: each worker drawing a figure inherits it
    with open_executor(executor, workers=workers, scheduler=scheduler) as (pool, slots), \
            _Progress(progress) as bar:
        phase = _pending(build_tasks(config), done)
        executed += _execute(pool, slots, planner, config.scenario, phase, store, rows, traces,
                             done, bar, "plans", chunk_size)
        if config.peers:
            peer_time = _peer_time(config, rows)
            try:
                from .peers import require_ompl

                require_ompl()
            except InputError as error:
                notes.append(f"Peers skipped: {error}")
            else:
                phase = _pending(build_tasks(config, peers=True, peer_time_s=peer_time), done)
                executed += _execute(pool, slots, planner, config.scenario, phase, store, rows,
                                     traces, done, bar, "peers", chunk_size)
                source = "--peer-time" if config.peer_time_s is not None else \
                    "HABC's median wall time per plan at the same margin, 0.1 s without HABC runs"
                budgets = ", ".join(f"{t:.3f} s at margin {m:g}" for m, t in peer_time.items())
                notes.append(f"Peers (OMPL) get {source} ({budgets}); their runs stop on wall "
                             "time, so they do not repeat exactly.")
        runs_wall = time.perf_counter() - began
        summary = summarise(rows, cases=list(config.cases), variants=config.variants(),
                            algorithms=config.all_algorithms,
                            paper_map=config.scenario.name == PAPER_SCENARIO)
        meta = _meta(config, command, executor, slots, executed, len(rows), runs_wall, notes)
        summary = {"meta": meta, **summary}
        summary["sweep"] = sweep_table(summary)
        _write_json(store.directory / "summary.json", summary)
        figure_pool = pool if executor == "local" else InlineExecutor()  # files are written here
        figure_paths = _figures(config, summary, rows, traces, store.directory, figure_pool) \
            if figures_enabled else {}
    text = report.render(summary, meta=meta, figures=figure_paths, scenario=config.scenario)
    (store.directory / "report.md").write_text(text)
    return BenchOutcome(store.directory, summary, executed, len(rows), runs_wall, notes,
                        time.perf_counter() - began)


def _warm_up(planner, config: BenchConfig) -> None:
    """One tiny plan per optimiser and margin before the pool forks, so its compiled kernels
    (numba, loaded from cache or compiled once) and the map's cached geometry (free space,
    visibility graph, obstacle arrays) are inherited by every worker instead of made by each."""
    from ..planning.plan import PlannerSettings

    for algorithm in config.optimisers:
        for margin in config.margins_m:
            settings = PlannerSettings(algorithm=algorithm, bees=4, cycles=2, shortcut=False,
                                       margin_m=margin, paper=config.paper)
            planner(config.scenario, config.cases[0], settings, 0)


def _pending(tasks: list[Task], done: dict) -> list[Task]:
    """Tasks not yet fully recorded; a recorded row must match its task (seed and settings)."""
    pending = []
    for task in tasks:
        recorded = [done.get(k) for k in task.keys()]
        for row in filter(None, recorded):
            expected = (task.seed, task.bees, task.cycles, task.waypoints, task.lp, task.max_restarts,
                        task.paper)
            found = (row["seed"], row["bees"], row["cycles"], row["waypoints"], row["lp"],
                     row["max_restarts"], row["paper"])
            if found != expected and task.algorithm != "exact":
                raise InputError(f"--resume: results.csv has {task.case} {task.algorithm} run "
                                 f"{task.run} with seed/bees/cycles/waypoints/lp/restarts/paper {found}, this bench "
                                 f"asks for {expected}; use the same options or another --out")
        if not all(recorded):
            missing = tuple(s for s, r in zip(task.shortcuts, recorded) if r is None)
            pending.append(replace(task, shortcuts=missing))
    return pending


def _execute(pool, slots: int, planner, scenario: Scenario, tasks: list[Task], store: ResultStore,
             rows: list, traces: list, done: dict, bar: _Progress, label: str,
             chunk_size: int | None) -> int:
    """Submit chunks with a bounded window, append each finished chunk's rows at once."""
    if not tasks:
        return 0
    if isinstance(pool, InlineExecutor):
        size, window = 1, 1  # in this process: record each run the moment it ends
    else:
        size = chunk_size or max(1, min(MAX_CHUNK, len(tasks) // (slots * 4)))
        window = slots * 2
    chunks = [tasks[i:i + size] for i in range(0, len(tasks), size)]
    handle = bar.start(label, len(tasks))
    pending, executed = set(), 0
    queue = iter(chunks)
    try:
        while True:
            while len(pending) < window:
                chunk = next(queue, None)
                if chunk is None:
                    break
                pending.add(pool.submit(run_chunk, planner, scenario, chunk))
            if not pending:
                break
            finished, pending = wait(pending, return_when=FIRST_COMPLETED)
            for future in finished:
                results = future.result()
                new_rows = [r for result in results for r in result.rows]
                new_traces = [t for result in results for t in result.traces]
                store.append(new_rows, new_traces)
                rows.extend(new_rows)
                traces.extend(new_traces)
                done.update((row_key(r), r) for r in new_rows)
                executed += len(results)
                bar.advance(handle, len(results))
    finally:
        for future in pending:
            future.cancel()
    return executed


def _peer_time(config: BenchConfig, rows: list[dict]) -> dict[float, float]:
    """Wall time per peer plan, per margin: --peer-time, else HABC's median at that margin."""
    out = {}
    for margin in config.margins_m:
        if config.peer_time_s is not None:
            out[margin] = config.peer_time_s
            continue
        times = [r["runtime_s"] for r in rows if r["algorithm"] == "habc" and r["margin_m"] == margin
                 and not r["shortcut"]] or \
                [r["runtime_s"] for r in rows if r["algorithm"] == "habc" and r["margin_m"] == margin]
        out[margin] = float(np.median(times)) if times else 0.1
    return out


def _figures(config: BenchConfig, summary: dict, rows, traces, directory: Path,
             pool) -> dict[str, str]:
    """Fig. 3 once; Fig. 4 per margin (the shortcut pass does not change convergence); Fig. 5 and 6
    per variant without sweep overrides. Rendered in parallel on ``pool``."""
    out_dir = directory / "figures"
    out_dir.mkdir(exist_ok=True)
    cases = list(config.cases)
    paper = paper_results()["table1"]["cases"]
    jobs = {"environment": (figures.environment, config.scenario, cases, max(config.margins_m),
                            out_dir / "fig3-environment.png")}
    drawn_convergence: dict[float, str] = {}
    for block in summary["variants"]:
        if block["overrides"]:
            continue
        label, margin = block["label"], block["margin_m"]
        slug = label.replace("=", "").replace(" ", "-")
        mine = [t for t in traces if t["variant"] == label]
        if margin not in drawn_convergence:
            drawn_convergence[margin] = label
            optima = {case: entry["optimum_m"] for case, entry in block["cases"].items()}
            jobs[f"convergence:{label}"] = (figures.convergence, mine, label, cases, optima,
                                            out_dir / f"fig4-convergence-margin{margin:g}.png")
        paper_sd = paper if margin == 0 and summary["paper_comparison"] else None
        jobs[f"sd:{label}"] = (figures.sd_per_case, block, paper_sd,
                               out_dir / f"fig5-sd-{slug}.png")
        exact_label = Variant(margin, block["shortcut"]).base.label
        jobs[f"paths:{label}"] = (figures.best_paths, config.scenario,
                                  [r for r in rows if r["variant"] in (label, exact_label)],
                                  [t for t in traces if t["variant"] in (label, exact_label)],
                                  label, exact_label, cases, config.all_algorithms, margin,
                                  out_dir / f"fig6-paths-{slug}.png")
    # The slowest first (Fig. 6 and Fig. 4, ~1 s each; Fig. 3 and 5 0.3-0.6 s), so the pool's
    # workers end together instead of one drawing a Fig. 6 alone at the end.
    slowest_first = sorted(jobs, key=lambda key: not key.startswith(("paths:", "convergence:")))
    futures = {key: pool.submit(*jobs[key]) for key in slowest_first}
    paths = {key: futures[key].result() for key in jobs}
    # Fig. 4 of a margin stands for both shortcut settings.
    for block in summary["variants"]:
        first = drawn_convergence.get(block["margin_m"])
        if first and not block["overrides"]:
            paths[f"convergence:{block['label']}"] = paths[f"convergence:{first}"]
    return {key: path.relative_to(directory).as_posix() for key, path in paths.items() if path}


def _meta(config: BenchConfig, command, executor, slots, executed, total, wall, notes) -> dict:
    return {
        "scenario": config.scenario.name, "cases": list(config.cases),
        "algorithms": config.all_algorithms, "runs": config.runs, "bees": config.bees,
        "cycles": config.cycles, "waypoints": config.waypoints, "lp": config.lp, "seed": config.seed, "max_restarts": config.max_restarts, "paper": config.paper,
        "margins_m": list(config.margins_m), "shortcuts": list(config.shortcuts),
        "sweep": {name: list(values) for name, values in config.sweep},
        "command": command, "executor": executor, "slots": slots, "executed": executed,
        "total_runs": total, "wall_time_s": wall, "notes": notes,
        "machine": f"{platform.machine()} {platform.system()}, {os.cpu_count()} CPU(s), "
                   f"Python {platform.python_version()}",
        "paper_citation": paper_results()["citation"],
    }


def _clean(value):
    """JSON without NaN: non-finite floats become null."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {str(k): _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    if isinstance(value, np.generic):
        return _clean(value.item())
    return value


def _write_json(path: Path, data: dict) -> None:
    path.write_text(json.dumps(_clean(data), indent=1) + "\n")
