"""``habc-mission fly``: plan a case, upload and verify the mission, fly it, and prove from the
vehicle's own telemetry that the flown track stayed clear of every obstacle.

With no ``--connect`` it starts the bundled emulator in-process with home at the case's start (the
embedded default); otherwise it flies the vehicle at CONN, whose home must be at the case's start
(or ``--anchor-at-home`` moves the map there). Exit codes: 0 verified clear, 2 bad input, 3 no
collision-free path, 4 clearance violated in flight, 5 link or vehicle error.
"""
from __future__ import annotations

import math
import sys
from dataclasses import dataclass, replace
from pathlib import Path

from .. import validate
from ..errors import ClearanceViolation, InputError
from ..geometry import nearest_obstacle
from ..planning.plan import Plan, require_feasible
from ..scenario import Origin, Scenario
from .outputs import write_late
from .plan import AUTOPILOTS, add_plan_arguments, run_plan, summary
from .upload import TIMEOUT_S, LinkOptions, add_link_arguments, add_mission_arguments, link_options, \
    open_link, upload_mission

DEFAULT_SPEEDUP = 10.0  # of the bundled emulator
HOME_TOLERANCE_M = 2.0  # vehicle home vs the case's start (GNSS home is rarely better than ~1 m)


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "fly", help="plan, upload, fly a case and verify the flown track is clear",
        description="Plan a case, upload and verify the mission, fly it (the bundled emulator unless "
                    "--connect), and verify from telemetry that the track stayed clear. Exit codes: 0 "
                    "verified clear, 2 bad input, 3 no path, 4 clearance violated, 5 link or vehicle error.")
    add_plan_arguments(parser)
    add_link_arguments(parser, required=False)
    add_mission_arguments(parser)
    parser.add_argument("--speedup", type=validate.finite_float(0.0, validate.MAX_SPEEDUP, low_open=True),
                        default=DEFAULT_SPEEDUP, metavar="N",
                        help=f"bundled emulator: simulated seconds per wall second (default {DEFAULT_SPEEDUP:g})")
    parser.add_argument("--autopilot", choices=AUTOPILOTS, default="ardupilot",
                        help="bundled emulator: which autopilot it behaves as (default ardupilot)")
    parser.add_argument("--anchor-at-home", "--anchor-at-vehicle", dest="anchor_at_home", action="store_true",
                        help="put the case's start at the vehicle's home instead of requiring it there")
    parser.add_argument("--home-tolerance", type=validate.finite_float(0.0, validate.MAX_MAP_EXTENT_M, low_open=True),
                        default=HOME_TOLERANCE_M, metavar="M",
                        help=f"allowed distance of the vehicle's home from the start (default {HOME_TOLERANCE_M:g} m)")
    parser.add_argument("--timeout", type=TIMEOUT_S, metavar="S",
                        help="give up the flight after S wall seconds (default: from the path length and speed)")
    parser.add_argument("--guard", type=validate.finite_float(0.0, validate.MAX_MAP_EXTENT_M), metavar="M",
                        help="live guard: brake and RTL when closer than M to an obstacle "
                             "(default: the verify margin)")
    parser.add_argument("--report", metavar="FILE", help="write the flight report as JSON")
    parser.add_argument("--rrd", metavar="FILE", help="save a rerun recording of the flight")
    parser.add_argument("--spawn", action="store_true", help="open the rerun viewer (needs a display)")
    parser.add_argument("--out", metavar="DIR", help="write mission.plan, mission.waypoints and flight.png")
    parser.set_defaults(func=run)


@dataclass(frozen=True)
class FlyOptions:
    link: LinkOptions
    speedup: float = DEFAULT_SPEEDUP
    autopilot: str = "ardupilot"
    end: str = "land"
    scale: float = 1.0
    fence: bool = False
    anchor_at_home: bool = False
    home_tolerance_m: float = HOME_TOLERANCE_M
    timeout_s: float | None = None
    guard_m: float | None = None
    report: str | None = None
    rrd: str | None = None
    spawn: bool = False
    out: str | None = None


def options_from_args(args) -> FlyOptions:
    """The checked options (the numbers by argparse): the link, and every output file writable now,
    before anything is planned, uploaded or flown."""
    for option, path in (("--report", args.report), ("--rrd", args.rrd)):
        if path:
            validate.writable_file(path, option)
    if args.out:
        validate.writable_dir(args.out, "--out")
    return FlyOptions(link=link_options(args), speedup=args.speedup, autopilot=args.autopilot,
                      end=args.end, scale=args.scale, fence=args.fence, anchor_at_home=args.anchor_at_home,
                      home_tolerance_m=args.home_tolerance, timeout_s=args.timeout, guard_m=args.guard,
                      report=args.report, rrd=args.rrd, spawn=args.spawn, out=args.out)


def run(args) -> int:
    options = options_from_args(args)
    scenario, result = run_plan(args)
    require_feasible(result)
    print(summary(scenario, result, list_waypoints=False))
    return fly_plan(scenario, result, options)


# --------------------------------------------------------------------------- the flight

def fly_plan(scenario: Scenario, plan: Plan, options: FlyOptions, *, mission=None, say=print) -> int:
    """Fly ``plan`` and verify the track; returns 0 or raises (exit 4 ClearanceViolation, 5 LinkError).

    ``mission`` (tests only) replaces the mission made from the plan, e.g. a straight line through an
    obstacle that the planner would never produce."""
    from ..mission.items import plan_to_mission
    if mission is None:
        mission = plan_to_mission(plan, scenario, autopilot=options.autopilot, end=options.end,
                                  scale=options.scale, fence=options.fence)
    if options.link.connect is None:
        return _fly_embedded(scenario, plan, mission, options, say=say)
    with open_link(options.link) as client:
        scenario, mission = _check_home(client, scenario, plan, mission, options, say=say)
        return _fly_with(client, scenario, plan, mission, options, say=say)


def _fly_embedded(scenario, plan, mission, options: FlyOptions, *, say) -> int:
    try:
        from sitl.server import Emulator, SitlConfig
    except ImportError as error:  # pragma: no cover - the emulator ships with the package
        raise InputError(f"the bundled emulator is not installed ({error}); pass --connect") from None
    lat, lon, alt = mission.home
    signing = {"signing_key": options.link.signing_key} if options.link.signing_key else {}
    config = SitlConfig(autopilot=options.autopilot, home=(lat, lon, alt, 0.0), speedup=options.speedup,
                        listen="tcp:127.0.0.1:0", **signing)
    with Emulator(config) as emulator:
        say(f"bundled emulator ({options.autopilot}, speedup {options.speedup:g}) on tcp:127.0.0.1:{emulator.tcp_port}")
        with open_link(options.link, f"tcp:127.0.0.1:{emulator.tcp_port}", time_scale=options.speedup) as client:
            return _fly_with(client, scenario, plan, mission, options, say=say, time_scale=options.speedup)


def _check_home(client, scenario: Scenario, plan: Plan, mission, options: FlyOptions, *, say):
    """The vehicle's home must be at the case's start; --anchor-at-home moves the map there instead."""
    from ..frames import geodetic_to_local, local_to_geodetic, scale_point
    from ..mission.items import plan_to_mission
    lat, lon, alt = client.home()
    start_x, start_y = scale_point(plan.waypoints[0], options.scale)
    if options.anchor_at_home:
        home_origin = Origin(lat, lon, alt)
        o_lat, o_lon, _ = local_to_geodetic(-start_x, -start_y, home_origin)
        scenario = replace(scenario, origin=Origin(float(o_lat), float(o_lon), alt))
        say(f"anchored the map at the vehicle's home {lat:.7f}, {lon:.7f}")
        return scenario, plan_to_mission(plan, scenario, autopilot=client.autopilot, end=options.end,
                                         scale=options.scale, fence=options.fence)
    x, y = geodetic_to_local(lat, lon, scenario.origin)
    off = math.hypot(float(x) - start_x, float(y) - start_y)
    if off > options.home_tolerance_m:
        raise InputError(f"vehicle home {lat:.7f}, {lon:.7f} is {off:.1f} m from the start of "
                         f"{plan.case} (tolerance {options.home_tolerance_m:g} m): move the vehicle "
                         "or pass --anchor-at-home")
    if options.end == "rtl" and off > 0:
        _check_rtl_leg(scenario, plan, (start_x, start_y), (float(x), float(y)), options)
    return scenario, mission


def _check_rtl_leg(scenario: Scenario, plan: Plan, start_xy, home_xy, options: FlyOptions) -> None:
    """--end rtl: the mission flies back to the start, then RTL flies straight to the real home; that
    last leg must keep the verify margin too."""
    from ..frames import flown_case
    from ..geometry import first_conflict
    from ..verify import default_verify_margin_m
    world, flown_plan = flown_case(scenario, plan, options.scale)
    margin = default_verify_margin_m(flown_plan.margin_m)
    why = first_conflict(world, [start_xy, home_xy], margin)
    if why is not None:
        raise InputError(f"--end rtl: the vehicle's home is off the start of {plan.case} and the straight "
                         f"RTL leg from the start to it is not clear ({why}): move the vehicle, pass "
                         "--anchor-at-home, or use --end land")


def _fly_with(client, scenario: Scenario, plan: Plan, mission, options: FlyOptions, *, say,
              time_scale: float = 1.0) -> int:
    from ..frames import flown_case, geodetic_to_local
    from ..link.flight import Guard, fly_mission
    from ..mission.items import for_autopilot
    from ..verify import default_verify_margin_m
    mission = for_autopilot(mission, client.autopilot)
    world, flown_plan = flown_case(scenario, plan, options.scale)
    verify_margin = default_verify_margin_m(flown_plan.margin_m)
    upload_mission(client, mission, say=say)
    if options.out:
        _write_mission_files(options.out, mission, say=say)

    def to_local(lat_deg: float, lon_deg: float) -> tuple[float, float]:
        x, y = geodetic_to_local(lat_deg, lon_deg, world.origin)
        return float(x), float(y)

    def clearance(x: float, y: float):
        return nearest_obstacle(world, [(x, y)])

    guard = Guard(clearance, verify_margin if options.guard_m is None else options.guard_m * options.scale)
    timeout_s = options.timeout_s or _default_timeout_s(flown_plan, world, time_scale,
                                                        legs=2 if options.end == "rtl" else 1)
    link = client.flight()
    link.request_telemetry()
    progress = _ProgressPrinter(say)
    try:
        result = fly_mission(link, items=list(mission.items), to_local=to_local,
                             altitude_m=world.flight.altitude_m, timeout_s=timeout_s, guard=guard,
                             on_progress=progress, end=options.end)
    except ClearanceViolation as error:
        progress.close()
        if getattr(error, "flight", None) is not None:
            _report(scenario, plan, error.flight, options, say=say)
        raise
    finally:
        progress.close()
    say(f"flight ended ({result.ended}) after {result.duration_s:.1f} s vehicle time, "
        f"{len(result.t_s)} positions")
    report = _report(scenario, plan, result, options, say=say)
    from ..verify import require_clear
    require_clear(report)
    return 0


def _default_timeout_s(plan: Plan, world: Scenario, time_scale: float, *, legs: int = 1) -> float:
    """Wall seconds: three times the planned flight at cruise speed (out and back for --end rtl),
    plus takeoff and landing."""
    vehicle_s = 3.0 * legs * plan.length_m / max(world.flight.speed_m_s, 0.1) + 120.0
    return vehicle_s / max(time_scale, 1.0) + 30.0


class _ProgressPrinter:
    """Prints "item k of n, d m to go" when the item changes; on a terminal also a live rich status
    line with the distance to go."""

    def __init__(self, say):
        self.say = say
        self.seq = None
        self._status = None
        if say is print and sys.stdout.isatty():
            from rich.console import Console
            self._status = Console().status("starting the mission")
            self._status.start()

    def __call__(self, progress) -> None:
        if self._status is not None:
            self._status.update(f"{progress} (t={progress.t_s:.1f} s)")
        if progress.seq != self.seq:
            self.seq = progress.seq
            self.say(f"  {progress} (t={progress.t_s:.1f} s)")

    def close(self) -> None:
        if self._status is not None:
            self._status.stop()
            self._status = None


def _report(scenario, plan, flight, options: FlyOptions, *, say):
    from ..verify import Track, verify_track
    track = Track(t_s=flight.t_s, x_m=flight.x_m, y_m=flight.y_m, alt_m=flight.alt_m)
    report = verify_track(scenario, plan, track, scale=options.scale)
    say(report.summary())
    if options.report:
        write_late("--report", options.report, lambda: Path(options.report).write_text(report.to_json_text() + "\n"),
                    say=say)
    if options.rrd or options.spawn or options.out:
        _visualise(scenario, plan, track, flight, report, options, say=say)
    return report


def _write_mission_files(out: str, mission, *, say) -> None:
    from ..formats import write_mission_files
    write_late("--out", out, lambda: write_mission_files(out, mission), say=say)


def _visualise(scenario, plan, track, flight, report, options: FlyOptions, *, say) -> None:
    import numpy as np

    from .. import viz
    if options.rrd or options.spawn:
        progress = None
        if flight.progress:
            progress = (np.array([p.t_s for p in flight.progress]), np.array([p.seq for p in flight.progress]),
                        flight.progress[-1].last_seq)
        write_late("--rrd", options.rrd, lambda: viz.write_recording(
            options.rrd, scenario, plan, track=track, progress=progress, report=report, scale=options.scale,
            spawn=options.spawn), say=say if options.rrd else None)
    if options.out:
        path = Path(options.out) / "flight.png"
        write_late("--out", path, lambda: viz.write_png(path, scenario, plan, track, report=report,
                                                         scale=options.scale), say=say)
