"""``habc-mission plan``: plan a collision-free waypoint path for one case of a scenario."""
from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path

from .. import validate
from ..airspace.local import LocalZones, add_zone_obstacles, zone_source_obstacles, zones_to_local
from ..airspace.route import DEFAULT_ALTITUDE_M, DEFAULT_MARGIN_M, Route, plan_route
from ..airspace.sources import ZoneSet, read_zone_files
from ..errors import InputError
from ..geometry import nearest_obstacle
from ..planning.plan import ALGORITHMS, DEFAULT_RESTARTS, Plan, PlannerSettings, plan, require_feasible
from ..scenario import Scenario, resolve

AUTOPILOTS = ("ardupilot", "px4")
NEGATIVE_LAT_LON = re.compile(r"^-\d+$|^-\d*\.\d+$|^-\d*\.?\d*,-?\d*\.?\d*$")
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
    parser.add_argument("--scenario", metavar="SCENARIO",
                        help="a paper case (case1..case11), a bundled scenario name "
                             "(see `habc-mission scenarios`) or a path to a .toml file "
                             "(required unless --zones)")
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
    add_zone_arguments(parser)


def add_zone_arguments(parser: argparse.ArgumentParser) -> None:
    """--zones FILE (repeatable) and the geodetic case: --from, --via, --to, --altitude, --bbox."""
    # "--from -35.36,149.16": argparse takes a value starting with "-" for an option unless it looks
    # like a negative number; a southern latitude must pass as one (argparse's own matcher, widened).
    parser._negative_number_matcher = NEGATIVE_LAT_LON
    group = parser.add_argument_group("real airspace (instead of --scenario, or added to its obstacles)")
    group.add_argument("--zones", action="append", metavar="FILE",
                       help="no-fly zones: .geojson, .kml/.kmz, a .plan's geofence or an .osm.pbf's buildings "
                            "(repeatable)")
    group.add_argument("--from", dest="from_deg", type=validate.lat_lon, metavar="LAT,LON", help="start (degrees)")
    group.add_argument("--to", dest="to_deg", type=validate.lat_lon, metavar="LAT,LON", help="goal (degrees)")
    group.add_argument("--via", dest="via_deg", type=validate.lat_lon, action="append", metavar="LAT,LON",
                       help="a point to pass on the way, in order (repeatable)")
    group.add_argument("--altitude", type=validate.finite_float(0.0, validate.MAX_ALTITUDE_M, low_open=True),
                       metavar="M", help=f"flight altitude above home (default {DEFAULT_ALTITUDE_M:g} m with "
                                         "--zones): zones whose band does not hold it do not block")
    group.add_argument("--bbox", type=validate.lon_lat_box, metavar="W,S,E,N",
                       help="only the buildings of an .osm.pbf within MIN_LON,MIN_LAT,MAX_LON,MAX_LAT")


def settings_from_args(args) -> PlannerSettings:
    """PlannerSettings from parsed options (InputError naming the option when out of range)."""
    paper = bool(getattr(args, "paper", False))
    return PlannerSettings(algorithm=args.algorithm, bees=args.bees, cycles=args.cycles,
                           waypoints=args.waypoints, shortcut=not (args.no_shortcut or paper), paper=paper,
                           margin_m=args.margin, restarts=getattr(args, "restarts", DEFAULT_RESTARTS))


def run_plan(args, *, say=print) -> tuple[Scenario, Plan]:
    """Resolve the scenario and case (or the zones and geodetic points), plan; the Plan may be
    infeasible (see require_feasible). ``say`` gets the zones' summary lines."""
    settings = settings_from_args(args)
    if args.seed is not None and args.seed < 0:
        raise InputError(f"seed (--seed) must be an integer >= 0, got {args.seed}")
    geodetic = [name for name, value in (("--from", args.from_deg), ("--to", args.to_deg),
                                         ("--via", args.via_deg)) if value]
    if args.scenario is None and not args.zones:
        raise InputError("give --scenario, or --zones FILE with --from LAT,LON --to LAT,LON")
    if args.scenario is None or geodetic:
        if args.scenario is not None:
            raise InputError(f"{geodetic[0]} plans on the zones alone: drop --scenario, or use --case with it")
        route = plan_on_zones(args, settings, say=say)
        return route.scenario, route.plan
    scenario, case = resolve(args.scenario, args.case, zone_obstacles=zone_source_obstacles)
    if args.zones:
        scenario = with_zones(scenario, args, say=say)
    return scenario, plan(scenario, case.id, settings, seed=args.seed)


def plan_on_zones(args, settings: PlannerSettings, *, say=print) -> Route:
    """--zones FILE --from --to [--via]: the map from the zones, one route through the points."""
    if args.from_deg is None or args.to_deg is None:
        raise InputError("--zones without --scenario needs --from LAT,LON and --to LAT,LON")
    if args.case is not None:
        raise InputError("--case picks a case of --scenario; with --zones the case is --from/--to")
    found = read_zone_files(args.zones, args.bbox)
    points = [args.from_deg, *(args.via_deg or []), args.to_deg]
    names = ["--from", *[f"--via {n + 1}" for n in range(len(args.via_deg or []))], "--to"]
    local = zones_to_local(found.zones, points_deg=points, point_names=names, source=", ".join(args.zones))
    altitude = DEFAULT_ALTITUDE_M if args.altitude is None else args.altitude
    margin = DEFAULT_MARGIN_M if args.margin is None else args.margin
    for line in zone_lines(local, found, altitude, margin):
        say(line)
    return plan_route(local, points, names, altitude_m=altitude, margin_m=margin, settings=settings, seed=args.seed)


def with_zones(scenario: Scenario, args, *, say=print) -> Scenario:
    """--scenario with --zones: the zones converted at the scenario's origin, added to its obstacles."""
    found = read_zone_files(args.zones, args.bbox)
    margin = scenario.margin_m if args.margin is None else args.margin
    altitude = scenario.flight.altitude_m if args.altitude is None else args.altitude
    local = zones_to_local(found.zones, origin=scenario.origin, source=", ".join(args.zones))
    for line in zone_lines(local, found, altitude, margin):
        say(line)
    return add_zone_obstacles(scenario, local, altitude_m=altitude, margin_m=margin)


def zone_lines(local: LocalZones, found: ZoneSet, altitude_m: float, margin_m: float) -> list[str]:
    """What the zones became: counts, the origin, the conversion error, the readers' notes."""
    blocking = len(local.blocking(altitude_m, altitude_m, margin_m))
    o = local.origin
    lines = [f"zones: {len(local.zones)} from {local.source}, {blocking} block at {altitude_m:g} m"
             + (f", {len(local.inclusions)} inclusion" if local.inclusions else ""),
             f"  local frame    origin {o.lat_deg:.7f}, {o.lon_deg:.7f}; map "
             f"{local.bounds_max[0] - local.bounds_min[0]:.0f} x {local.bounds_max[1] - local.bounds_min[1]:.0f} m; "
             f"largest conversion error {local.conversion_error_m:.2g} m"]
    lines += [f"  note: {note}" for note in found.notes]
    return lines


def run(args) -> int:
    if args.upload:
        from .upload import upload_link_options
        upload_link_options(args)  # a bad connection string or key file: before planning
    if args.out:
        validate.writable_dir(args.out, "--out")
    say = (lambda text: print(text, file=sys.stderr)) if args.json else print
    scenario, result = run_plan(args, say=say)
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
