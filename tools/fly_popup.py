"""Fly one pop-up case on the bundled emulator: a zone appears, the mission is swapped in flight.

    python tools/fly_popup.py [--scenario paper] [--case case1] [--autopilot ardupilot|px4]
                              [--fraction 0.3] [--ahead 3.0] [--radius 0.35] [--speedup 10] [--seed 1]
                              [--acceptance-radius M]

The zone is centred on the planned path at ``--fraction`` of it and appears when the vehicle is
``--ahead`` metres of path before its centre; the case flies through the flight pipeline
(habc_mission.popup.fly_popup, the same steps as ``habc-mission fly --events``). Prints the swap
as it happens and the zone's replan, upload and swap times (vehicle seconds) and its clearance once
the vehicle could avoid it; the exit code is the flight's (0 pass, 3 no path, 4 clearance, 5 vehicle).
``--acceptance-radius M``: the map's [flight] acceptance_radius instead (the waypoints' param2).
"""
from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from habc_mission import pipeline  # noqa: E402
from habc_mission.popup import fly_popup  # noqa: E402
from habc_mission.verify import event_line  # noqa: E402


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="paper")
    parser.add_argument("--case", default="case1")
    parser.add_argument("--autopilot", choices=("ardupilot", "px4"), default="ardupilot")
    parser.add_argument("--fraction", type=float, default=0.3, help="where on the planned path the zone is")
    parser.add_argument("--ahead", type=float, default=3.0, help="metres of path before the zone when it appears")
    parser.add_argument("--radius", type=float, default=0.35)
    parser.add_argument("--speedup", type=float, default=10.0)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--acceptance-radius", type=float, help="the map's [flight] acceptance_radius, m")
    args = parser.parse_args(argv)
    scenario = pipeline.load(args.scenario)
    if args.acceptance_radius is not None:
        scenario = replace(scenario, flight=replace(scenario.flight, acceptance_radius_m=args.acceptance_radius))
    flight = fly_popup(scenario, args.case, fraction=args.fraction, seed=args.seed,
                       autopilot=args.autopilot, speedup=args.speedup, ahead_m=args.ahead, radius_m=args.radius,
                       say=print)
    if flight.report is not None:
        print(flight.report.summary())
    else:
        print(f"exit {flight.exit_code}: {flight.error}")
        for entry in flight.events:
            print(f"  zone {entry['zone']!r}: {event_line(entry)}")
    return flight.exit_code


if __name__ == "__main__":
    sys.exit(main())
