"""``habc-mission upload FILE --connect CONN [--fence] [--dry-run]``: put a saved mission (.plan,
.waypoints, or a fence / rally file) on a vehicle, read it back and compare item by item.
Exit 0 only if verified; 2 bad input (nothing is sent); 5 link or vehicle error."""
from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass, replace

from .. import pipeline, validate
from ..errors import InputError, LinkTimeout
from ..formats import read_mission_file
from ..link.client import BACKENDS, TLOG_NEEDS_PYMAVLINK, open_client
from ..link.connection import parse_connection, signing_key_from_file
from ..mission.items import ENDINGS
from ..missionfiles.qgc_plan import planned_for_warnings
from .show import describe

DEFAULT_CONNECT_TIMEOUT_S = 10.0
TIMEOUT_S = validate.finite_float(0.0, validate.MAX_TIMEOUT_S, low_open=True)  # every timeout option
SCALE = validate.SCALE


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "upload", help="upload a saved mission (.plan, .waypoints, fence or rally file) and verify it",
        description="Upload a mission file (QGroundControl .plan, QGC WPL 110 .waypoints, Mission Planner "
                    ".fen/.poly/.rally, KML/KMZ polygons) to a vehicle, download it back and compare item by "
                    "item. Survey, corridor and structure scans go up as the items they fly. "
                    "Exit codes: 0 verified, 2 bad input, 5 link or vehicle error.")
    parser.add_argument("file", metavar="FILE",
                        help="mission.plan, mission.waypoints, or a fence / rally file (.fen, .poly, .rally, "
                             ".kml, .kmz)")
    parser.add_argument("--fence", action="store_true",
                        help="also upload the file's fence (geoFence polygons, circles, breach return point); "
                             "rally points are always uploaded")
    parser.add_argument("--dry-run", action="store_true",
                        help="print what would be uploaded (as `habc-mission show`) and connect to nothing")
    add_link_arguments(parser, required=False, embedded=False)
    parser.set_defaults(func=run)


def add_link_arguments(parser: argparse.ArgumentParser, *, required: bool, embedded: bool = True) -> None:
    """--connect, --backend, --signing-key-file, --connect-timeout (shared by upload, fly, plan).
    ``embedded``: without --connect the command starts the bundled emulator (fly)."""
    parser.add_argument("--connect", metavar="CONN", required=required,
                        help="pymavlink connection string: udpin:0.0.0.0:14550, udpout:HOST:PORT, "
                             "tcp:127.0.0.1:5760, /dev/ttyACM0,115200"
                             + (" (default: start the bundled emulator)" if embedded and not required else ""))
    parser.add_argument("--backend", choices=BACKENDS, default="pymavlink",
                        help="MAVLink client library (default pymavlink)")
    parser.add_argument("--signing-key-file", metavar="FILE",
                        help="sign with MAVLink 2: FILE holds a passphrase, the key is its SHA-256 "
                             "(as MAVProxy's `signing setup`); pymavlink backend only")
    parser.add_argument("--connect-timeout", type=TIMEOUT_S, default=DEFAULT_CONNECT_TIMEOUT_S, metavar="S",
                        help=f"seconds to wait for the vehicle's heartbeat (default {DEFAULT_CONNECT_TIMEOUT_S:g})")
    parser.add_argument("--tlog", metavar="FILE",
                        help="record every MAVLink message sent and received to FILE (a tlog, as MAVProxy "
                             "writes; read it with mavlogdump.py); pymavlink backend only")


def add_mission_arguments(parser, *, when: str = "") -> None:
    """--end, --scale, --fence (shared by fly and plan; ``when`` prefixes each help text)."""
    parser.add_argument("--end", choices=ENDINGS, default="land",
                        help=when + "how the mission ends: land at the goal (default), rtl (fly the planned path "
                             "back to the start, then return to launch there: RTL alone flies straight home "
                             "through obstacles), or loiter at the goal")
    parser.add_argument("--scale", type=SCALE, default=1.0, metavar="K",
                        help=when + "fly the map K times larger (the paper's map is a 12 m room; at most "
                             f"{validate.MAX_SCALE:g}, and the scaled map at most "
                             f"{validate.MAX_MAP_EXTENT_M / 1000:g} km across)")
    parser.add_argument("--fence", action="store_true",
                        help=when + "also the inflated obstacles as exclusion fences and the bounds as inclusion")


@dataclass(frozen=True)
class LinkOptions:
    connect: str | None
    backend: str
    signing_key: bytes | None
    connect_timeout_s: float
    tlog: str | None = None


def link_options(args) -> LinkOptions:
    """Checked link options (InputError naming the option; the numbers were checked by argparse)."""
    if args.connect is not None:
        parse_connection(args.connect)
    key = signing_key_from_file(args.signing_key_file) if args.signing_key_file else None
    if key is not None and args.backend == "mavsdk":
        raise InputError("--signing-key-file needs --backend pymavlink: MAVSDK has no MAVLink 2 signing")
    if getattr(args, "tlog", None) and args.backend == "mavsdk":
        raise InputError(TLOG_NEEDS_PYMAVLINK)
    return LinkOptions(connect=args.connect, backend=args.backend, signing_key=key,
                       connect_timeout_s=args.connect_timeout, tlog=getattr(args, "tlog", None))


def open_link(options: LinkOptions, conn_str: str | None = None):
    return open_client(conn_str or options.connect, backend=options.backend,
                       timeout_s=options.connect_timeout_s, signing_key=options.signing_key, tlog=options.tlog)


def run(args) -> int:
    if args.connect is None and not args.dry_run:
        raise InputError("upload needs --connect CONN (or --dry-run to only print what would be uploaded)")
    options = link_options(args)
    mission = _selected(read_mission_file(args.file), args)
    if args.dry_run:
        print(describe(mission, args.file))
        return 0
    with open_link(options) as client:
        for warning in planned_for_warnings(mission, client.autopilot):
            print(f"habc-mission: warning: {args.file}: {warning}", file=sys.stderr)
        pipeline.upload(client, mission)
    return 0


def _selected(mission, args):
    """The parts of a file's mission that go up: the fence only with --fence (said so when left
    out); InputError if nothing is left to upload."""
    if mission.fence_items and not args.fence:
        print(f"habc-mission: note: {args.file} has {len(mission.fence_items)} fence items, not uploaded "
              "without --fence", file=sys.stderr)
        mission = replace(mission, fence_items=[])
    if not (mission.items or mission.fence_items or mission.rally_items):
        raise InputError(f"{args.file}: nothing to upload (its fence needs --fence)")
    return mission


# --------------------------------------------------------------------------- plan --upload

def add_plan_upload_arguments(parser: argparse.ArgumentParser) -> None:
    """`plan --upload CONN [--fence] [--end land|rtl|loiter] [--scale K]` (and the link options)."""
    group = parser.add_argument_group("upload (plan, validate, upload, verify)")
    group.add_argument("--upload", metavar="CONN", dest="upload",
                       help="upload the planned mission to the vehicle at CONN and verify it "
                            "(udpin:0.0.0.0:14550, tcp:127.0.0.1:5760, ...)")
    add_mission_arguments(group, when="with --upload or --out: ")
    group.add_argument("--backend", choices=BACKENDS, default="pymavlink", help="with --upload: client library")
    group.add_argument("--signing-key-file", metavar="FILE", help="with --upload: MAVLink 2 signing passphrase file")
    group.add_argument("--connect-timeout", type=TIMEOUT_S, default=DEFAULT_CONNECT_TIMEOUT_S, metavar="S",
                       help=f"with --upload: heartbeat timeout (default {DEFAULT_CONNECT_TIMEOUT_S:g} s)")


def upload_plan(scenario, plan, args, *, say=None) -> None:
    """The --upload step of `plan`: mission for the vehicle's autopilot, upload, read back, compare.
    Progress lines go to stderr when stdout carries --json."""
    if say is None:
        say = (lambda text: print(text, file=sys.stderr)) if getattr(args, "json", False) else print
    # The mission before connecting (a map scaled beyond the local-frame limit fails here).
    prepared = pipeline.prepare(scenario, plan, end=args.end, scale=args.scale, fence=args.fence)
    options = upload_link_options(args)
    with open_link(options) as client:
        prepared = pipeline.for_vehicle(prepared, client.autopilot)
        _warn_if_home_elsewhere(client, prepared)
        pipeline.upload(client, prepared.mission, say=say)


def upload_link_options(args) -> LinkOptions:
    """`plan --upload CONN`: the link options, checked (plan calls this before planning too)."""
    args.connect = args.upload
    return link_options(args)


def _warn_if_home_elsewhere(client, prepared: pipeline.Prepared) -> None:
    """The mission is placed at the scenario's coordinates; say so if the vehicle's home is not at
    the case's start (``fly --anchor-at-home`` moves the map instead)."""
    try:
        lat, lon, alt = client.home()
    except LinkTimeout:
        return
    off = pipeline.offset_from_start_m(prepared, pipeline.VehicleLocation(lat, lon, alt))
    if off > pipeline.HOME_TOLERANCE_M:
        print(f"habc-mission: warning: vehicle home is {off:.0f} m from the start of {prepared.plan.case}; "
              "the mission is placed at the scenario's coordinates", file=sys.stderr)
