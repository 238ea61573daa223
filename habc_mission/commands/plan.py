"""``habc-mission plan``: plan a collision-free waypoint path for one case of a scenario."""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from .. import validate
from ..errors import InputError
from ..geometry import nearest_obstacle
from ..planning.plan import ALGORITHMS, DEFAULT_RESTARTS, Plan, PlannerSettings, plan, require_feasible
from ..scenario import Scenario, resolve

AUTOPILOTS = ("ardupilot", "px4")
SUMMARY_HEAD, SUMMARY_TAIL = 12, 6  # waypoints listed by the summary when there are many


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "plan", help="plan a collision-free path (HABC, ABC, LAHC or the exact optimum)",
        description="Plan a collision-free waypoint path for one case of a scenario. "
                    "Exit codes: 0 planned, 2 bad input, 3 no collision-free path found.")
    add_plan_arguments(parser)
    parser.add_argument("--out", metavar="DIR",
                        help="also write DIR/plan.json and the mission as DIR/mission.plan (QGroundControl) "
                             "and DIR/mission.waypoints (WPL 110), with --autopilot, --end, --fence, --scale")
    parser.add_argument("--autopilot", choices=AUTOPILOTS, default="ardupilot",
                        help="with --out: mission layout of mission.plan (default ardupilot; "
                             "mission.waypoints is always ArduPilot's, home on line 0)")
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of a summary")
    from .upload import add_plan_upload_arguments  # --upload CONN (helper "link")
    add_plan_upload_arguments(parser)
    parser.set_defaults(func=run)


def add_plan_arguments(parser: argparse.ArgumentParser) -> None:
    """The options that choose a case and configure the planner (shared with commands that plan
    before they upload or fly)."""
    defaults = PlannerSettings()
    parser.add_argument("--scenario", required=True, metavar="SCENARIO",
                        help="a paper case (case1..case11), a bundled scenario name "
                             "(see `habc-mission scenarios`) or a path to a .toml file")
    parser.add_argument("--case", metavar="ID", help="case id within the scenario")
    parser.add_argument("--algorithm", default=defaults.algorithm, choices=ALGORITHMS,
                        help=f"planner (default {defaults.algorithm})")
    parser.add_argument("--seed", type=int, help="random seed (default: drawn and reported)")
    parser.add_argument("--bees", type=int, default=defaults.bees,
                        help=f"food sources (default {defaults.bees})")
    parser.add_argument("--cycles", type=int, default=defaults.cycles,
                        help=f"cycles (default {defaults.cycles})")
    parser.add_argument("--waypoints", type=int,
                        help=f"intermediate waypoints, 1..{validate.MAX_WAYPOINTS} (default: the planner's)")
    parser.add_argument("--margin", type=validate.finite_float(0.0, validate.MAX_MAP_EXTENT_M), metavar="M",
                        help="required clearance in metres (default: the scenario's; the paper used 0)")
    parser.add_argument("--no-shortcut", action="store_true",
                        help="skip the final shortcut pass (paper-faithful paths)")
    parser.add_argument("--paper", action="store_true",
                        help="the paper's optimiser: random initial colony, fixed waypoints, no shortcut "
                             "(as bench --paper; the default starts part of the colony on the map's routes)")
    parser.add_argument("--restarts", type=int, default=defaults.restarts, metavar="N",
                        help="rerun the optimiser from a derived seed at most N times while its path "
                             f"is not clear (default {defaults.restarts}; 0 = a single run, as in the paper)")


def settings_from_args(args) -> PlannerSettings:
    """PlannerSettings from parsed options (InputError naming the option when out of range)."""
    paper = bool(getattr(args, "paper", False))
    return PlannerSettings(algorithm=args.algorithm, bees=args.bees, cycles=args.cycles,
                           waypoints=args.waypoints, shortcut=not (args.no_shortcut or paper), paper=paper,
                           margin_m=args.margin, restarts=getattr(args, "restarts", DEFAULT_RESTARTS))


def run_plan(args) -> tuple[Scenario, Plan]:
    """Resolve the scenario and case, plan; the Plan may be infeasible (see require_feasible)."""
    settings = settings_from_args(args)
    if args.seed is not None and args.seed < 0:
        raise InputError(f"seed (--seed) must be an integer >= 0, got {args.seed}")
    scenario, case = resolve(args.scenario, args.case)
    return scenario, plan(scenario, case.id, settings, seed=args.seed)


def run(args) -> int:
    if args.upload:
        from .upload import upload_link_options
        upload_link_options(args)  # a bad connection string or key file: before planning
    if args.out:
        validate.writable_dir(args.out, "--out")
    scenario, result = run_plan(args)
    require_feasible(result)  # exit 3 with the reason; an infeasible path is never printed
    data = result.to_json()
    if args.out:
        out = Path(args.out)
        try:
            (out / "plan.json").write_text(json.dumps(data, indent=2) + "\n")
        except OSError as error:
            raise InputError(f"--out {args.out}: cannot write plan.json: {error.strerror or error}") from None
        written = [out / "plan.json", *write_mission(scenario, result, args, out)]
    if args.json:
        print(json.dumps(data))
    else:
        print(summary(scenario, result))
        if args.out:
            print(f"wrote {', '.join(str(path) for path in written)}")
    if getattr(args, "upload", None):
        from .upload import upload_plan
        upload_plan(scenario, result, args)
    return 0


def write_mission(scenario: Scenario, result: Plan, args, out: Path) -> tuple[Path, Path]:
    """--out: the plan as mission items in DIR/mission.plan and DIR/mission.waypoints."""
    from ..formats import write_mission_files
    from ..mission.items import plan_to_mission

    mission = plan_to_mission(result, scenario, autopilot=getattr(args, "autopilot", "ardupilot"),
                              end=getattr(args, "end", "land"), scale=getattr(args, "scale", 1.0),
                              fence=getattr(args, "fence", False))
    for note in mission.hold_notes():
        print(f"habc-mission: note: {note}", file=sys.stderr)
    return write_mission_files(out, mission)


def summary(scenario: Scenario, result: Plan, *, list_waypoints: bool = True) -> str:
    """A readable multi-line description of a feasible plan (``fly`` leaves out the waypoint list)."""
    name, _ = nearest_obstacle(scenario, result.waypoints)
    seed = "" if result.seed is None else f", seed {result.seed}"
    lines = [
        f"{result.scenario} {result.case}: {result.algorithm}{seed}, margin {result.margin_m:g} m, "
        f"shortcut {'on' if result.shortcut else 'off'}",
        f"  length         {result.length_m:.3f} m"
        + (f" ({result.unshortened_length_m:.3f} m before the shortcut)" if result.shortcut else ""),
        f"  min clearance  {result.min_clearance_m:.3f} m (to {name!r}, not inflated)",
        f"  runtime        {result.runtime_s * 1000:.1f} ms"
        + (f", {len(result.convergence)} cycles, final cost {result.convergence[-1]:.3f}"
           if result.convergence else "")
        + (f", {result.restarts} restart{'s' * (result.restarts != 1)}" if result.restarts else ""),
        f"  waypoints      {len(result.waypoints)} (local metres, x east, y north)",
    ]
    if not list_waypoints:
        return "\n".join(lines)
    last = len(result.waypoints) - 1
    for i, (x, y) in enumerate(result.waypoints):
        if SUMMARY_HEAD <= i < last - SUMMARY_TAIL + 1 and last + 1 > SUMMARY_HEAD + SUMMARY_TAIL + 1:
            if i == SUMMARY_HEAD:
                lines.append(f"    ...  {last + 1 - SUMMARY_HEAD - SUMMARY_TAIL} more (all with --json)")
            continue
        tag = "  start" if i == 0 else "  goal" if i == last else ""
        lines.append(f"    {i:3d}  {x:9.3f} {y:9.3f}{tag}")
    return "\n".join(lines)
