"""``habc-mission fly``: plan a case, upload and verify the mission, fly it, and prove from the
vehicle's own telemetry that the flown track stayed clear of every obstacle.

With no ``--connect`` it starts the bundled emulator in-process with home at the case's start (the
embedded default); otherwise it flies the vehicle at CONN, whose home must be at the case's start
(or ``--anchor-at-home`` moves the map there). Exit codes: 0 verified clear, 2 bad input, 3 no
collision-free path, 4 clearance violated in flight, 5 link or vehicle error.
"""
from __future__ import annotations

import sys
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from .. import pipeline, validate, viz
from ..errors import ClearanceViolation, LinkError, NoPathError
from ..formats import write_mission_files
from ..planning.plan import Plan, require_feasible
from ..scenario import Scenario
from ..verify import require_clear
from .outputs import write_late
from .plan import AUTOPILOTS, add_plan_arguments, run_plan, summary
from .upload import TIMEOUT_S, LinkOptions, add_link_arguments, add_mission_arguments, link_options, open_link

DEFAULT_SPEEDUP = 10.0  # of the bundled emulator
HOME_TOLERANCE_M = pipeline.HOME_TOLERANCE_M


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
    parser.add_argument("--events", metavar="FILE",
                        help="zone events ([[events]] tables) to replan around in flight (default: the "
                             "scenario file's own [[events]])")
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
    events: tuple = ()  # habc_mission.events.ZoneEvent, replanned in flight
    seed: int | None = pipeline.DEFAULT_SEED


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
    events = pipeline.events_of(scenario, args.events)
    if events:
        pipeline.check_swap_end(options.end)
        options = replace(options, events=events, seed=result.seed)
    require_feasible(result)
    print(summary(scenario, result, list_waypoints=False))
    return fly_plan(scenario, result, options)


# --------------------------------------------------------------------------- the flight

def fly_plan(scenario: Scenario, plan: Plan, options: FlyOptions, *, mission=None, say=print) -> int:
    """Fly ``plan`` and verify the track; returns 0 or raises (exit 4 ClearanceViolation, 5 LinkError).

    ``mission`` (tests only) replaces the mission made from the plan, e.g. a straight line through an
    obstacle that the planner would never produce."""
    prepared = pipeline.prepare(scenario, plan, autopilot=options.autopilot, end=options.end,
                                scale=options.scale, fence=options.fence, mission=mission)
    if options.link.connect is not None:
        with open_link(options.link) as client:
            prepared = pipeline.for_vehicle(prepared, client.autopilot)
            prepared = pipeline.place(prepared, pipeline.locate(client), anchor=options.anchor_at_home,
                                      tolerance_m=options.home_tolerance_m, say=say)
            return _fly_with(client, prepared, options, say=say, speedup=1.0)
    home = pipeline.home_at(prepared.world, prepared.flown_plan.waypoints[0])
    with pipeline.bundled_emulator(autopilot=options.autopilot, home=home, speedup=options.speedup,
                                   signing_key=options.link.signing_key) as emulator:
        conn = pipeline.emulator_connection(emulator)
        say(f"bundled emulator ({options.autopilot}, speedup {options.speedup:g}) on {conn}")
        with open_link(options.link, conn) as client:
            return _fly_with(client, prepared, options, say=say, speedup=options.speedup)


def _fly_with(client, prepared: pipeline.Prepared, options: FlyOptions, *, say, speedup: float) -> int:
    pipeline.upload(client, prepared.mission, say=say)
    if options.out:
        write_late("--out", options.out, lambda: write_mission_files(options.out, prepared.mission), say=say)
    timeout_s = options.timeout_s or pipeline.flight_timeout_s(prepared, speedup=speedup)
    progress = _ProgressPrinter(say)
    swap = pipeline.in_flight(client, prepared, options.events, seed=options.seed, speedup=speedup, say=say) \
        if options.events else None
    try:
        result = pipeline.fly(client, prepared, timeout_s=timeout_s, guard_m=options.guard_m, on_progress=progress,
                              swap=swap)
    except (ClearanceViolation, NoPathError, LinkError) as error:
        progress.close()
        # A flight that ended on a zone (went home, or holds) or the guard: its report still shows the track.
        if getattr(error, "flight", None) is not None and (swap is not None or isinstance(error, ClearanceViolation)):
            _report(prepared, error.flight, options, say=say, swap=swap)
        raise
    finally:
        progress.close()
    say(f"flight ended ({result.ended}) after {result.duration_s:.1f} s vehicle time, "
        f"{len(result.t_s)} positions")
    require_clear(_report(prepared, result, options, say=say, swap=swap))
    return 0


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


def _report(prepared: pipeline.Prepared, flight, options: FlyOptions, *, say, swap=None):
    report = pipeline.verify(prepared, flight, swap=swap)
    say(report.summary())
    if options.report:
        write_late("--report", options.report, lambda: Path(options.report).write_text(report.to_json_text() + "\n"),
                   say=say)
    if options.rrd or options.spawn or options.out:
        _visualise(prepared, pipeline.track_of(flight), flight, report, options, say=say, swap=swap)
    return report


def _visualise(prepared: pipeline.Prepared, track, flight, report, options: FlyOptions, *, say, swap=None) -> None:
    scenario, plan, scale = prepared.scenario, prepared.plan, prepared.scale
    if options.rrd or options.spawn:
        progress = None
        if flight.progress:
            progress = (np.array([p.t_s for p in flight.progress]), np.array([p.seq for p in flight.progress]),
                        flight.progress[-1].last_seq)
        write_late("--rrd", options.rrd, lambda: viz.write_recording(
            options.rrd, scenario, plan, track=track, progress=progress, report=report, scale=scale,
            spawn=options.spawn, replans=None if swap is None else swap.pictures()), say=say if options.rrd else None)
    if options.out:
        path = Path(options.out) / "flight.png"
        write_late("--out", path, lambda: viz.write_png(path, scenario, plan, track, report=report, scale=scale),
                   say=say)
