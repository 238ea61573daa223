"""habc-mission campaign: fly every case of a scenario in turn and write one report.

    habc-mission campaign --scenario paper [--cases case1 case7] [--connect CONN | emulator]
                          [--speedup N] [--backend pymavlink|mavsdk] [--out DIR]
                          [--workers N | --executor dask --scheduler tcp://HOST:8786]

On the bundled emulator (the default) the vehicle is landed, disarmed and moved to the next case's
start between cases; with ``--workers N`` (or a Dask cluster) N cases fly at once, each on its own
emulator. On a real autopilot (ArduPilot or PX4 SITL) the vehicle cannot be moved, so
``--anchor-at-vehicle`` re-anchors each case's map at the vehicle's position before it flies.
Exit 0 when every case passes, 4 when a flown track violated clearance, 5 on a link error,
3 when a case has no collision-free path.
"""
from __future__ import annotations

import argparse

from .. import validate
from ..bench.executors import EXECUTORS
from ..campaign import Campaign, CampaignSettings
from ..link.client import BACKENDS
from .outputs import write_late
from .upload import SCALE, TIMEOUT_S

EMULATOR = "emulator"


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "campaign", help="fly every case of a scenario and write one report",
        description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="paper",
                        help="bundled scenario name or a .toml file (default: paper)")
    parser.add_argument("--cases", nargs="+", metavar="CASE", default=None,
                        help="case ids to fly, in order, space- or comma-separated (default: every case)")
    parser.add_argument("--connect", default=EMULATOR, metavar="CONN",
                        help="pymavlink connection string of the autopilot, or 'emulator' "
                             "(default: start the bundled emulator)")
    parser.add_argument("--speedup", type=validate.finite_float(0.0, validate.MAX_SPEEDUP, low_open=True), default=20.0,
                        help="emulator only: simulated seconds per wall-clock second (default: 20)")
    parser.add_argument("--autopilot", default="ardupilot", choices=["ardupilot", "px4"],
                        help="emulator only: the autopilot it behaves as (default: ardupilot)")
    parser.add_argument("--backend", default="pymavlink", choices=BACKENDS,
                        help="the client library (default: pymavlink)")
    parser.add_argument("--out", default="results/campaign", metavar="DIR",
                        help="directory for campaign.md, campaign.json, campaign.csv and "
                             "campaign.png (default: results/campaign)")
    parser.add_argument("--algorithm", default="habc", choices=["habc", "abc", "lahc", "exact"],
                        help="planner (default: habc)")
    parser.add_argument("--seed", type=int, default=1, help="planner seed (default: 1)")
    parser.add_argument("--fence", action="store_true",
                        help="also upload the obstacles as a geofence")
    parser.add_argument("--scale", type=SCALE, default=1.0, metavar="K",
                        help="fly every case on the map K times larger (PX4 SIH's GPS noise needs K >= 5 "
                             "on the paper map; at most {:g})".format(validate.MAX_SCALE))
    parser.add_argument("--anchor-at-home", "--anchor-at-vehicle", dest="anchor_at_vehicle", action="store_true",
                        help="real autopilot: put each case's start at the vehicle's position")
    parser.add_argument("--connect-timeout", type=TIMEOUT_S, default=30.0, metavar="S",
                        help="seconds to wait for the autopilot's heartbeat (default: 30)")
    parser.add_argument("--flight-timeout", type=TIMEOUT_S, default=300.0, metavar="S",
                        help="simulated seconds a case may take before it fails (default: 300)")
    parser.add_argument("--workers", type=int,
                        default=1, metavar="N",
                        help="bundled emulator: fly N cases at once, each on its own emulator (default: 1)")
    parser.add_argument("--executor", default="local", choices=EXECUTORS,
                        help="where parallel cases run: local processes, or a Dask cluster (default: local)")
    parser.add_argument("--scheduler", metavar="ADDRESS",
                        help="--executor dask: the scheduler, e.g. tcp://127.0.0.1:8786")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    settings = CampaignSettings(
        connect=None if args.connect == EMULATOR else args.connect,
        speedup=args.speedup,
        autopilot=args.autopilot,
        backend=args.backend,
        algorithm=args.algorithm,
        seed=args.seed,
        fence=args.fence,
        scale=args.scale,
        anchor_at_vehicle=args.anchor_at_vehicle,
        connect_timeout_s=args.connect_timeout,
        flight_timeout_s=args.flight_timeout,
    )
    campaign = Campaign(args.scenario, cases=_case_ids(args.cases), settings=settings)
    validate.writable_dir(args.out, "--out")  # before the first case flies, not after the last
    report = campaign.run(progress=print, workers=args.workers, executor=args.executor,
                          scheduler=args.scheduler)
    print(report.summary())
    write_late("--out", args.out, lambda: report.write(args.out), say=print)
    return report.exit_code


def _case_ids(values: list[str] | None) -> list[str] | None:
    """``--cases case1 case7`` and ``--cases case1,case7`` (as ``bench`` takes them) mean the same."""
    if values is None:
        return None
    return [case for value in values for case in value.split(",") if case]
