"""The corner-cut model against real flights: per bend of each recorded mission, the real track's
closest approach to the waypoint beside the model's (mission/corner_cut.py).

    python tools/corner_cut_fit.py [--flights DIR] [--autopilot ardupilot] [--safety-factor F]
    python tools/corner_cut_fit.py --times [--flights DIR]      (the flown time of the waypoint legs)

DIR holds tlogs written by ``tools/fidelity.py --record`` (``{autopilot}-{case}-seed{N}.tlog``, paper
cases). For each: the last accepted MISSION upload gives the path flown (the takeoff point, then
the NAV_WAYPOINTs after ArduPilot's home item), the airborne GLOBAL_POSITION_INT samples the track.
Printed per interior waypoint without a hold: turn (deg), the legs before and after (m), the real
closest approach and the model's (m); then how often and by how much the model is below the real.
With --times, per case instead: the plan's length, the vehicle time from leaving the start to
reaching the goal (verify.legs_duration_s, as the campaign reports it), its ratio to the planned
length at the cruise speed (issue 15: <= 1.3), and mission.flown_time's model of the same legs
(which counts the whole first acceleration and last stop, so it runs about 2 s longer).
"""
from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np
import shapely

from habc_mission import api
from habc_mission.frames import geodetic_to_local
from habc_mission.mission import corner_cut, flown_time
from habc_mission.verify import Track, legs_duration_s
from sitl.traces import read_trace

NAV_WAYPOINT, NAV_TAKEOFF, ACCEPTED = 16, 22, 0
AIRBORNE_SHARE = 0.8  # of the mission altitude: samples above it are the flight


def flown_mission(path: Path, scenario, autopilot: str):
    """(waypoints (n, 2) local m with the takeoff point first, hold flags, track (m, 2) local m)."""
    trace = read_trace(path)
    upload = [u for u in trace.uploads if u.result == ACCEPTED and u.mission_type == 0][-1]
    items = list(upload.items)
    if autopilot == "ardupilot":
        items = items[1:]  # the home placeholder
    nav = [it for it in items if it.command in (NAV_TAKEOFF, NAV_WAYPOINT)]
    x, y = geodetic_to_local(np.array([it.x for it in nav]) / 1e7, np.array([it.y for it in nav]) / 1e7,
                             scenario.origin)
    held = [it.command == NAV_WAYPOINT and it.param1 > 0 for it in nav]
    rows = trace.positions[(trace.positions[:, 1] != 0) | (trace.positions[:, 2] != 0)]
    rows = rows[rows[:, 3] > AIRBORNE_SHARE * scenario.flight.altitude_m]
    tx, ty = geodetic_to_local(rows[:, 1], rows[:, 2], scenario.origin)
    return np.column_stack([x, y]), held, np.column_stack([tx, ty]), rows[:, 0]


def print_times(args, scenario) -> int:
    """The --times table: one row per recorded case (cases without a tlog are left out)."""
    speed = scenario.flight.speed_m_s
    print("| case | planned (m) | waypoints | start to goal (s) | / (planned / cruise) | model (s) |")
    print("|---|---:|---:|---:|---:|---:|")
    for case in scenario.cases:
        tlog = args.flights / f"{args.autopilot}-{case.id}-seed{args.seed}.tlog"
        if not tlog.exists():
            continue
        path, held, track, t_s = flown_mission(tlog, scenario, args.autopilot)
        planned = api.plan_case(scenario, case.id, seed=args.seed)
        planned_m = float(np.hypot(*np.diff(np.asarray(planned.waypoints, float), axis=0).T).sum())
        flown = Track(t_s=t_s - t_s[0], x_m=track[:, 0], y_m=track[:, 1], alt_m=np.zeros(len(track)))
        legs_s = legs_duration_s(flown, path[[0, -1]], scenario.flight.acceptance_radius_m)
        model_s = flown_time.path_time_s(path, speed, stops=[i for i, h in enumerate(held) if h])
        print(f"| {case.id} | {planned_m:.2f} | {len(path) - 1} | {legs_s:.1f} | {legs_s * speed / planned_m:.3f} "
              f"| {model_s:.2f} |")
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--flights", type=Path, default=Path("/root/autopilots/flights-issue15"))
    parser.add_argument("--autopilot", default="ardupilot")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--safety-factor", type=float, default=corner_cut.CUT_SAFETY_FACTOR)
    parser.add_argument("--times", action="store_true", help="the flown time of the waypoint legs per case")
    args = parser.parse_args(argv)
    scenario = api.load("paper")
    if args.times:
        return print_times(args, scenario)
    speed = scenario.flight.speed_m_s
    below = []
    print("| case | waypoint | turn (deg) | legs (m) | real (m) | model (m) |")
    print("|---|---:|---:|---:|---:|---:|")
    for case in scenario.cases:
        tlog = args.flights / f"{args.autopilot}-{case.id}-seed{args.seed}.tlog"
        if not tlog.exists():
            print(f"corner_cut_fit: no {tlog}", file=sys.stderr)
            return 2
        path, held, track, _ = flown_mission(tlog, scenario, args.autopilot)
        real_line = shapely.LineString(track)
        _, model = corner_cut.predicted_track(path, speed, stops=[i for i, h in enumerate(held) if h],
                                              safety_factor=args.safety_factor)
        model_line = shapely.LineString(model)
        for i in range(1, len(path) - 1):
            if held[i]:
                continue
            corner = shapely.Point(path[i])
            real, predicted = real_line.distance(corner), model_line.distance(corner)
            turn = math.degrees(corner_cut.turn_angle_rad(path[i - 1], path[i], path[i + 1]))
            legs = np.hypot(*np.diff(path[i - 1:i + 2], axis=0).T)
            print(f"| {case.id} | {i} | {turn:.1f} | {legs[0]:.2f}, {legs[1]:.2f} | {real:.3f} | {predicted:.3f} |")
            below.append(predicted - real)
    gap = np.array(below)
    under = gap[gap < 0]
    print(f"\n{len(gap)} bends, safety factor {args.safety_factor:g}: model - real mean {gap.mean():+.3f} m, "
          f"smallest {gap.min():+.3f} m; model below real at {len(under)}"
          + (f" (by at most {-under.min():.3f} m)" if len(under) else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main())
