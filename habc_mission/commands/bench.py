"""habc-mission bench: the paper's experiment (and sweeps) on a process pool or a Dask cluster."""
from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path

from .. import validate
from ..bench import SWEEPABLE, BenchConfig, run_bench
from ..bench.generated import family_tables, generated_maps, render_table
from ..bench.store import ResultStore
from ..errors import InputError
from ..planning.plan import PlannerSettings
from ..scenario import bundled_scenarios, load_scenario

PEER_TIME_S = validate.finite_float(0.0, validate.MAX_TIMEOUT_S, low_open=True)  # as every timeout option

DEFAULT_OUT = "results/bench"


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "bench", help="reproduce the paper's experiment: ABC / HABC / LAHC vs the exact optimum",
        description="Run every case x algorithm x run as an independent seeded task, append each "
                    "to DIR/results.csv as it finishes, then write DIR/summary.json, DIR/report.md "
                    "and DIR/figures/. Paper defaults: 11 cases, 30 runs, 20 bees, 500 cycles.")
    p.add_argument("--scenario", default="paper", help="bundled scenario name or a .toml file (default paper)")
    p.add_argument("--maps", choices=("generated",), default=None,
                   help="instead of --scenario: one seeded map of each generated kind (corridor maze, "
                        "slalom, cluttered field, city grid; habc_mission.bench.generated), each "
                        "into DIR/<map>, and DIR/generated.md with the ratios to the optimum"),
    p.add_argument("--maps-per-family", type=int, default=7, metavar="K",
                   help="--maps generated: maps of each kind (default 7: 112 cases; the cluttered "
                        "fields from 50 to 500 obstacles)")
    p.add_argument("--cases", default="all", help="'all' or a comma list, e.g. case1,case3")
    p.add_argument("--runs", type=int, default=30, help="runs per case and algorithm (default 30)")
    p.add_argument("--algorithms", default="abc,habc,lahc",
                   help="comma list of abc, habc, lahc, exact, and the OMPL peers rrtstar, "
                        "informed_rrtstar, bitstar (default abc,habc,lahc; exact always runs once "
                        "per case and margin as the reference)")
    p.add_argument("--bees", type=int, default=20, help="food sources (default 20)")
    p.add_argument("--cycles", type=int, default=500, help="cycles per run (default 500)")
    p.add_argument("--waypoints", type=int, default=None, help="intermediate waypoints (default: the planner's)")
    p.add_argument("--lp", type=validate.finite_float(0.0, 1.0), default=0.03, help="HABC: LAHC probability per cycle (default 0.03)")
    p.add_argument("--restarts", type=int, default=None, metavar="N",
                   help="plan()'s reruns when a run's path is not clear (default: the planner's; "
                        "0 = the bare algorithm, as in the paper)")
    p.add_argument("--paper", action="store_true",
                   help="the paper's optimiser set-up: random initial colony and the fixed default "
                        "waypoint count instead of the roadmap start and the map's count (the "
                        "README's paper tables; use with --shortcut off for the paper's exact setting)")
    p.add_argument("--seed", type=int, default=0, help="base seed; each run's seed derives from it (default 0)")
    p.add_argument("--margin", nargs="+", default=["0", "scenario"], metavar="M",
                   help="safety margins in metres, or 'scenario' (default: 0 scenario; 0 is the "
                        "paper's own setting)")
    p.add_argument("--shortcut", choices=("on", "off", "both"), default="both",
                   help="report runs with the shortcut pass, without it, or both from the same "
                        "runs (default both)")
    p.add_argument("--sweep", action="append", default=[], metavar="FIELD=V1,V2",
                   help="grid over lp, waypoints, bees or cycles; repeat for more fields")
    p.add_argument("--peer-time", type=PEER_TIME_S, default=None, metavar="S",
                   help="wall time per OMPL plan (default: HABC's median time per plan)")
    p.add_argument("--workers", type=int, default=None, help="local processes (default: all cores)")
    p.add_argument("--executor", choices=("local", "dask"), default="local")
    p.add_argument("--scheduler", default=None, help="Dask scheduler address, e.g. tcp://HOST:8786")
    p.add_argument("--resume", action="store_true", help="skip runs already in DIR/results.csv")
    p.add_argument("--out", default=DEFAULT_OUT, metavar="DIR", help=f"output directory (default {DEFAULT_OUT})")
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def load_bench_scenario(argument: str):
    bundled = bundled_scenarios()
    if argument in bundled:
        return load_scenario(bundled[argument])
    path = Path(argument)
    if path.suffix == ".toml" or validate.is_file(path):
        if not validate.is_file(path):
            raise InputError(f"--scenario {argument}: no such file")
        return load_scenario(path)
    raise InputError(f"--scenario {argument}: not a bundled scenario ({', '.join(bundled)}) or a .toml file")


def parse_cases(argument: str, scenario) -> tuple[str, ...]:
    if argument == "all":
        return tuple(c.id for c in scenario.cases)
    cases = tuple(c.strip() for c in argument.split(",") if c.strip())
    if not cases:
        raise InputError("--cases: give 'all' or a comma list of case ids")
    for case in cases:
        scenario.case(case)  # ScenarioError listing the valid ids
    return cases


def parse_margins(values: list[str], scenario) -> tuple[float, ...]:
    margins: list[float] = []
    for item in (v for value in values for v in value.split(",") if v):
        if item == "scenario":
            margin = scenario.margin_m
        else:
            try:
                margin = float(item)
            except ValueError:
                raise InputError(f"--margin: {item!r} is not a number of metres or 'scenario'") from None
            if not 0 <= margin < float("inf"):
                raise InputError(f"--margin: {item} must be a finite number >= 0")
        if margin not in margins:
            margins.append(margin)
    return tuple(margins)


def parse_sweep(values: list[str]) -> tuple[tuple[str, tuple], ...]:
    grid = []
    for value in values:
        name, sep, items = value.partition("=")
        name = name.strip()
        if not sep or name not in SWEEPABLE:
            raise InputError(f"--sweep {value!r}: expected FIELD=V1,V2 with FIELD one of {', '.join(SWEEPABLE)}")
        try:
            parsed = tuple(SWEEPABLE[name](v) for v in items.split(",") if v.strip())
        except ValueError:
            raise InputError(f"--sweep {value!r}: values must be {SWEEPABLE[name].__name__}s") from None
        if not parsed:
            raise InputError(f"--sweep {value!r}: no values")
        if any(name == n for n, _ in grid):
            raise InputError(f"--sweep: {name} given twice")
        grid.append((name, parsed))
    return tuple(grid)


def run(args: argparse.Namespace) -> int:
    if args.maps == "generated":
        return run_generated(args)
    outcome = run_one(args, load_bench_scenario(args.scenario), args.out)
    print(f"{outcome.executed} runs executed, {outcome.rows} rows in {outcome.directory / 'results.csv'}, "
          f"runs {outcome.wall_time_s:.1f} s, total {outcome.total_time_s:.1f} s; "
          f"report: {outcome.directory / 'report.md'}")
    return 0


def run_generated(args: argparse.Namespace) -> int:
    """The bench on each generated map (at its margin), then the table of ratios to the optimum."""
    validate.integer(args.maps_per_family, "", 1, 100, what="--maps-per-family")
    rows = {}
    for scenario in generated_maps(args.seed, args.maps_per_family):
        outcome = run_one(args, scenario, str(Path(args.out) / scenario.name), cases="all")
        print(f"{scenario.name}: {len(scenario.obstacles)} obstacles, {outcome.executed} runs, "
              f"{outcome.wall_time_s:.1f} s", flush=True)
        rows[scenario.name] = ResultStore(outcome.directory).read_rows()
    text = render_table(family_tables(rows))
    (Path(args.out) / "generated.md").write_text(text)
    print(text, end="")
    return 0


def run_one(args: argparse.Namespace, scenario, out: str, cases: str | None = None):
    """The bench of one scenario into ``out`` (``cases`` overrides --cases); its BenchOutcome."""
    algorithms = tuple(a.strip() for a in args.algorithms.split(",") if a.strip())
    config = BenchConfig(
        scenario=scenario, cases=parse_cases(cases or args.cases, scenario), algorithms=algorithms,
        runs=args.runs, bees=args.bees, cycles=args.cycles, waypoints=args.waypoints, lp=args.lp,
        seed=args.seed, margins_m=parse_margins(args.margin, scenario),
        shortcuts={"on": (True,), "off": (False,), "both": (False, True)}[args.shortcut],
        sweep=parse_sweep(args.sweep), peer_time_s=args.peer_time, max_restarts=args.restarts,
        paper=args.paper)
    _check_settings(config)
    try:
        outcome = run_bench(config, out, executor=args.executor, workers=args.workers,
                            scheduler=args.scheduler, resume=args.resume,
                            progress=not args.quiet and sys.stderr.isatty(),
                            command=_command_line(args), figures_enabled=not args.no_figures)
    except KeyboardInterrupt:
        print(f"habc-mission bench: interrupted; finished runs are in {Path(out) / 'results.csv'}, "
              "rerun the same command with --resume to complete it", file=sys.stderr)
        raise
    for note in outcome.notes:
        print(f"note: {note}", file=sys.stderr)
    return outcome


def _command_line(args: argparse.Namespace) -> str:
    """The invocation as a command a reader can rerun (options in canonical form)."""
    where = ["--maps", args.maps, "--maps-per-family", str(args.maps_per_family)] if args.maps else ["--scenario", args.scenario, "--cases", args.cases]
    parts = ["habc-mission", "bench", *where,
             "--runs", str(args.runs), "--algorithms", args.algorithms, "--bees", str(args.bees),
             "--cycles", str(args.cycles), "--seed", str(args.seed), "--margin", *args.margin,
             "--shortcut", args.shortcut]
    if args.waypoints is not None:
        parts += ["--waypoints", str(args.waypoints)]
    if args.restarts is not None:
        parts += ["--restarts", str(args.restarts)]
    if args.paper:
        parts += ["--paper"]
    if args.lp != 0.03:
        parts += ["--lp", f"{args.lp:g}"]
    for sweep in args.sweep:
        parts += ["--sweep", sweep]
    if args.peer_time is not None:
        parts += ["--peer-time", f"{args.peer_time:g}"]
    if args.workers is not None:
        parts += ["--workers", str(args.workers)]
    if args.executor != "local":
        parts += ["--executor", args.executor, "--scheduler", str(args.scheduler)]
    parts += ["--out", args.out]
    return " ".join(shlex.quote(p) for p in parts)


def _check_settings(config) -> None:
    """Fail before any run on settings the planner would refuse (one line, exit 2)."""
    for combo in config.combinations():
        values = {"bees": config.bees, "cycles": config.cycles, "waypoints": config.waypoints,
                  "lp": config.lp, **dict(combo)}
        for algorithm in config.optimisers or ("habc",):
            restarts = {} if config.max_restarts is None else {"restarts": config.max_restarts}
            PlannerSettings(algorithm=algorithm, margin_m=config.margins_m[0], **values, **restarts)
    if config.peer_time_s is not None and not config.peer_time_s > 0:
        raise InputError(f"--peer-time must be > 0 seconds, got {config.peer_time_s}")
