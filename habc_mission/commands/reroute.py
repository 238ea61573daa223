"""``habc-mission reroute MISSION --zones FILE``: an existing mission's legs that cross a no-fly
zone replaced by planned paths around it; every other item kept as it is.

Exit codes: 0 rerouted (and uploaded and verified with --upload), 2 bad input (a file, a
waypoint inside a zone, a DO_JUMP that cannot be kept), 3 a leg with no clear path, 5 link or
vehicle error.
"""
from __future__ import annotations

import sys
from dataclasses import replace
from pathlib import Path

from .. import validate
from ..airspace.plan_document import reroute_plan_document
from ..airspace.reroute import Reroute, reroute_mission
from ..airspace.route import DEFAULT_MARGIN_M
from ..airspace.sources import read_zone_files
from ..errors import InputError
from ..formats import read_mission_file, write_mission_files, write_waypoints
from ..link.client import BACKENDS
from ..mission.items import Mission
from ..missionfiles.qgc_plan import plan_json_to_mission
from ..missionfiles.qtjson import dumps_qt
from ..planning.plan import ALGORITHMS, PlannerSettings
from .plan import zone_lines
from .. import pipeline
from .upload import DEFAULT_CONNECT_TIMEOUT_S, TIMEOUT_S, open_link, upload_link_options


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "reroute", help="reroute a mission (.plan or .waypoints) around no-fly zones",
        description="Replace each leg of a mission that enters a zone (inflated by the margin) by a planned "
                    "path around it; every other item keeps its order and parameters. Exit codes: 0 rerouted, "
                    "2 bad input, 3 a leg has no clear path, 5 link or vehicle error.")
    parser.add_argument("mission", metavar="MISSION", help="mission.plan (QGroundControl) or mission.waypoints (WPL 110)")
    parser.add_argument("--zones", action="append", required=True, metavar="FILE",
                        help="no-fly zones: .geojson, .kml/.kmz, a .plan's geofence or an .osm.pbf's buildings "
                             "(repeatable)")
    parser.add_argument("--bbox", type=validate.lon_lat_box, metavar="W,S,E,N",
                        help="only the buildings of an .osm.pbf within MIN_LON,MIN_LAT,MAX_LON,MAX_LAT")
    parser.add_argument("--margin", type=validate.finite_float(0.0, validate.MAX_MAP_EXTENT_M), metavar="M",
                        default=DEFAULT_MARGIN_M, help=f"clearance from every zone (default {DEFAULT_MARGIN_M:g} m)")
    parser.add_argument("--move-inside", action="store_true",
                        help="move a waypoint inside a zone to the nearest clear point (default: refuse, exit 2)")
    parser.add_argument("--algorithm", default="habc", choices=[a for a in ALGORITHMS],
                        help="planner of the new legs (default habc; the exact optimum is printed beside it)")
    parser.add_argument("--seed", type=int, help="random seed (default: drawn and reported)")
    parser.add_argument("--out", metavar="DIR", help="write DIR/mission.plan (with the zones as its geofence) "
                                                     "and DIR/mission.waypoints")
    group = parser.add_argument_group("upload (reroute, upload, verify)")
    group.add_argument("--upload", metavar="CONN", help="upload the rerouted mission to the vehicle at CONN and "
                                                        "verify it item by item")
    group.add_argument("--fence", action="store_true", help="with --upload: also the zones (and the mission's "
                                                            "own fence) as the vehicle's fence")
    group.add_argument("--backend", choices=BACKENDS, default="pymavlink", help="with --upload: client library")
    group.add_argument("--signing-key-file", metavar="FILE", help="with --upload: MAVLink 2 signing passphrase file")
    group.add_argument("--connect-timeout", type=TIMEOUT_S, default=DEFAULT_CONNECT_TIMEOUT_S, metavar="S",
                       help=f"with --upload: heartbeat timeout (default {DEFAULT_CONNECT_TIMEOUT_S:g} s)")
    parser.set_defaults(func=run)


def run(args) -> int:
    options = upload_link_options(args) if args.upload else None  # a bad connection string: before the work
    if args.out:
        validate.writable_dir(args.out, "--out")
    if args.seed is not None and args.seed < 0:
        raise InputError(f"seed (--seed) must be an integer >= 0, got {args.seed}")
    original = read_mission_file(args.mission)
    if not original.items:
        raise InputError(f"{args.mission}: no mission items to reroute")
    found = read_zone_files(args.zones, args.bbox)
    result = reroute_mission(original, list(found.zones), margin_m=args.margin,
                             settings=PlannerSettings(algorithm=args.algorithm), seed=args.seed,
                             move_inside=args.move_inside, source=", ".join(args.zones))
    print(f"zones: {len(result.local.zones)} from {result.local.source}"
          + (f", {len(result.local.inclusions)} inclusion" if result.local.inclusions else "")
          + "; each leg checked at the heights it spans")
    for line in zone_lines(result.local, found, 0.0, args.margin)[1:]:
        print(line)
    print(result.summary(len(original.items)))
    mission = rerouted_mission(original, result)
    if args.out:
        written = write_outputs(Path(args.out), original, result, mission)
        print(f"wrote {', '.join(str(p) for p in written)}")
    if options is not None:
        if not args.fence and mission.fence_items:
            print(f"habc-mission: note: {len(mission.fence_items)} fence items (the zones) not uploaded "
                  "without --fence", file=sys.stderr)
            mission = replace(mission, fence_items=[])
        with open_link(options) as client:
            pipeline.upload(client, mission)
    return 0


def rerouted_mission(original: Mission, result: Reroute) -> Mission:
    """What is written and uploaded: from a .plan, the rerouted document read back (so the upload
    is exactly the file); from a .waypoints file, the rerouted items."""
    if original.source_plan is None:
        return result.mission
    document = reroute_plan_document(original.source_plan, original, result)
    return plan_json_to_mission(document, source="<rerouted plan>")


def write_outputs(out: Path, original: Mission, result: Reroute, mission: Mission) -> list[Path]:
    """DIR/mission.plan (the edited document for a .plan input) and DIR/mission.waypoints."""
    if original.source_plan is None:
        return list(write_mission_files(out, mission))
    try:
        out.mkdir(parents=True, exist_ok=True)
        plan_path = out / "mission.plan"
        plan_path.write_text(dumps_qt(mission.source_plan), encoding="utf-8")
        return [plan_path, write_waypoints(out / "mission.waypoints", mission)]
    except OSError as error:
        raise InputError(f"--out {out}: cannot write: {error.strerror or error}") from None
