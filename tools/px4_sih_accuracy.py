"""Fly one case on a real PX4 SIH with its groundtruth streamed, and say how far the estimate PX4
flies on, and the vehicle itself, stray from the mission (docs/px4-sih.md).

    python tools/px4_sih_accuracy.py [--case case1] [--seed 1] [--scale K] [--defaults]
                                     [--param NAME=VALUE ...] [--tlog FILE] [--acceptance-radius M]
    python tools/px4_sih_accuracy.py --offtrack TLOG [TLOG ...]

PX4 SIH starts at the case's start with sitl/real.py's EKF2 tuning (--defaults: without it) plus
each --param, and SIH's groundtruth on the ground-station link (HIL_STATE_QUATERNION, 25 Hz). The
mission is flown to its end without the live guard (tools/fidelity.py's flight), then printed for
the estimate (GLOBAL_POSITION_INT) and the truth: largest cross-track from the mission's path,
minimum clearance, and the estimate's distance from the truth at equal time (mean / p95 / max).
``--acceptance-radius`` flies the mission with that waypoint acceptance radius (param2, paper
metres, the scenario's [flight] acceptance_radius; 0.2 m by default) instead; the flight's time over
the legs (verify.legs_duration_s) and, per waypoint, how far from it the estimate was when
MISSION_CURRENT moved on are printed too (issue 10: PX4's offtrack rule uses the same radius).
Needs HABC_PX4_BUILD (sitl/real.py).

--offtrack reads recorded PX4 flights instead and says how PX4's mid-leg slow-downs go with its
"offtrack" state (FlightTaskAuto.cpp:626-684, docs/px4-sih.md): per tlog, the share of mid-leg
time the estimate (LOCAL_POSITION_NED) was farther than the waypoint's acceptance radius from the
leg's line, how many mid-leg setpoint samples (POSITION_TARGET_LOCAL_NED) moved slower than
SLOW_M_S, and the share of those within OFFTRACK_WINDOW_S of an offtrack sample.
"""
from __future__ import annotations

import argparse
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path
from types import SimpleNamespace

import numpy as np
from pymavlink import mavutil

sys.path.insert(0, str(Path(__file__).resolve().parent))

import fidelity  # noqa: E402  (tools/fidelity.py: the flight and the measures)
from habc_mission import api, pipeline  # noqa: E402
from habc_mission.frames import geodetic_to_local  # noqa: E402
from habc_mission.verify import Track, legs_duration_s  # noqa: E402
from sitl import fidelity as measures, real  # noqa: E402

GROUNDTRUTH_HZ = 25.0
SLOW_M_S = 0.35          # a setpoint this slow mid-leg is a slow-down (cruise 1 m/s)
SPEED_WINDOW_S = 0.25    # the setpoint's speed: its displacement over this long
MID_LEG_M = (0.4, 0.6)   # mid-leg: this far past the leg's start and before its end
OFFTRACK_WINDOW_S = 1.5  # a slow-down goes with an offtrack sample this recent (re-acceleration ~1 s)
EARTH_RADIUS_M = 6378137.0
NAV_WAYPOINT = 16


def tracks(tlog: Path, world) -> tuple[SimpleNamespace, SimpleNamespace]:
    """(estimate, truth) of a tlog, both on the tlog's clock, altitude above the ground."""
    log = mavutil.mavlink_connection(str(tlog), dialect="ardupilotmega")
    est, truth = [], []
    while (m := log.recv_match(type=["GLOBAL_POSITION_INT", "HIL_STATE_QUATERNION"])) is not None:
        if m.get_srcSystem() == 255:
            continue
        if m.get_type() == "GLOBAL_POSITION_INT":
            est.append((m._timestamp, m.lat / 1e7, m.lon / 1e7, m.relative_alt / 1e3))
        else:
            truth.append((m._timestamp, m.lat / 1e7, m.lon / 1e7, m.alt / 1e3))
    est, truth = np.asarray(est), np.asarray(truth)
    truth[:, 3] -= truth[:20, 3].mean()  # AMSL -> above the ground it stood on
    return tuple(_track(rows, world) for rows in (est, truth))


def _track(rows: np.ndarray, world) -> SimpleNamespace:
    x, y = geodetic_to_local(rows[:, 1], rows[:, 2], world.origin)
    return SimpleNamespace(t_s=rows[:, 0], x_m=np.asarray(x), y_m=np.asarray(y), alt_m=rows[:, 3])


def _setpoint_rows(tlog: Path):
    """(waypoints {seq: (north, east, radius)} in PX4's local frame, rows of t, setpoint n/e,
    estimate n/e, current seq) of a PX4 tlog."""
    log = mavutil.mavlink_connection(str(tlog), dialect="ardupilotmega")
    origin, items, rows, est, current = None, {}, [], None, -1
    kinds = ["GPS_GLOBAL_ORIGIN", "MISSION_ITEM_INT", "LOCAL_POSITION_NED", "MISSION_CURRENT",
             "POSITION_TARGET_LOCAL_NED"]
    while (m := log.recv_match(type=kinds)) is not None:
        kind = m.get_type()
        if kind == "GPS_GLOBAL_ORIGIN":
            origin = (m.latitude / 1e7, m.longitude / 1e7)
        elif kind == "MISSION_ITEM_INT" and m.command == NAV_WAYPOINT:
            items[m.seq] = m
        elif kind == "LOCAL_POSITION_NED":
            est = m
        elif kind == "MISSION_CURRENT":
            current = m.seq
        elif est is not None and np.isfinite(m.x):
            rows.append((m._timestamp, m.x, m.y, est.x, est.y, current))
    if origin is None:
        raise SystemExit(f"px4_sih_accuracy: {tlog} has no GPS_GLOBAL_ORIGIN (not a PX4 flight?)")
    lat0 = np.radians(origin[0])
    waypoints = {seq: (np.radians(it.x / 1e7 - origin[0]) * EARTH_RADIUS_M,
                       np.radians(it.y / 1e7 - origin[1]) * EARTH_RADIUS_M * np.cos(lat0), it.param2)
                 for seq, it in items.items()}
    return waypoints, np.asarray(rows, float).reshape(-1, 6)


def offtrack_slowdowns(tlog: Path) -> dict:
    """How the mid-leg slow-downs of one PX4 flight go with its offtrack state (see --offtrack)."""
    waypoints, rows = _setpoint_rows(tlog)
    t = rows[:, 0]
    back = np.searchsorted(t, t - SPEED_WINDOW_S)
    span = t - t[back]
    speed = np.hypot(*(rows[:, 1:3] - rows[back, 1:3]).T) / np.where(span > 0, span, 1.0)
    mid, off = np.zeros(len(t), bool), np.zeros(len(t), bool)
    for i, seq in enumerate(rows[:, 5].astype(int)):
        if seq not in waypoints or seq - 1 not in waypoints:
            continue  # the first leg's previous point is the takeoff's
        a, b = np.array(waypoints[seq - 1][:2]), np.array(waypoints[seq][:2])
        length = np.linalg.norm(b - a)
        u = (b - a) / length
        normal = np.array([-u[1], u[0]])
        off[i] = abs((rows[i, 3:5] - a) @ normal) > waypoints[seq][2]
        along = (rows[i, 1:3] - a) @ u
        mid[i] = MID_LEG_M[0] < along < length - MID_LEG_M[1]
    last_off = np.maximum.accumulate(np.where(off, t, -np.inf))
    near = t - last_off < OFFTRACK_WINDOW_S
    slow = mid & (span > 0.1) & (speed < SLOW_M_S)
    return {"mid_samples": int(mid.sum()), "offtrack_share": float(off[mid].mean()) if mid.any() else 0.0,
            "slow_samples": int(slow.sum()),
            "slow_near_offtrack_share": float(near[slow].mean()) if slow.any() else float("nan")}


def print_offtrack(tlogs: list[Path]) -> int:
    for tlog in tlogs:
        r = offtrack_slowdowns(tlog)
        print(f"{tlog.name}: mid-leg offtrack {r['offtrack_share']:.0%} of {r['mid_samples']} samples; "
              f"{r['slow_samples']} slow samples (< {SLOW_M_S} m/s), {r['slow_near_offtrack_share']:.0%} "
              f"within {OFFTRACK_WINDOW_S} s of offtrack")
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--case", default="case1")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--scale", type=float, default=1.0)
    parser.add_argument("--defaults", action="store_true", help="PX4's EKF2 defaults, not sitl/real.py's tuning")
    parser.add_argument("--param", action="append", default=[], metavar="NAME=VALUE")
    parser.add_argument("--tlog", type=Path, help="keep the flight's tlog here")
    parser.add_argument("--acceptance-radius", type=float, default=None, metavar="M",
                        help="the waypoints' acceptance radius (param2), paper metres")
    parser.add_argument("--offtrack", type=Path, nargs="+", metavar="TLOG",
                        help="analyse these recorded PX4 flights' mid-leg slow-downs instead of flying")
    args = parser.parse_args(argv)
    if args.offtrack:
        missing = [str(p) for p in args.offtrack if not p.is_file()]
        if missing:
            print(f"px4_sih_accuracy: no such tlog: {', '.join(missing)}", file=sys.stderr)
            return 2
        return print_offtrack(args.offtrack)
    why = real.missing("px4")
    if why:
        print(f"px4_sih_accuracy: {why}", file=sys.stderr)
        return 2
    params = {name: float(value) for name, value in (p.split("=", 1) for p in args.param)}
    scenario = api.load("paper")
    if args.acceptance_radius is not None:
        scenario = replace(scenario, flight=replace(scenario.flight, acceptance_radius_m=args.acceptance_radius))
    plan = api.plan_case(scenario, args.case, seed=args.seed)
    prepared = pipeline.prepare(scenario, plan, autopilot="px4", scale=args.scale)
    home = api.home_at(prepared.world, prepared.flown_plan.waypoints[0])
    tlog = args.tlog or Path(tempfile.mkdtemp(prefix="px4-accuracy-")) / "flight.tlog"
    started = time.monotonic()
    with real.start("px4", home, params=params, ekf2_tuned=not args.defaults,
                    groundtruth_hz=GROUNDTRUTH_HZ) as sitl:
        with fidelity.open_client(sitl.connection, timeout_s=30.0, tlog=str(tlog)) as client:
            pipeline.upload(client, prepared.mission, say=lambda _: None)
            flight = pipeline.fly(client, prepared, timeout_s=fidelity.FLIGHT_TIMEOUT_S, guard_m=None, guard=False)
    path = fidelity.commanded_path(prepared.world, prepared.flown_plan, "px4")
    margin = pipeline.verify_margin(prepared.flown_plan)
    print(f"{args.case} scale {args.scale:g} (verify margin {margin:.2f} m), "
          f"{'defaults' if args.defaults else 'tuned EKF2'} {params or ''}, {time.monotonic() - started:.0f} s wall")
    estimate, truth = (fidelity.airborne(t, prepared.world.flight.altitude_m) for t in tracks(tlog, prepared.world))
    for name, track in (("estimate", estimate), ("truth", truth)):
        report = fidelity._verified(prepared.world, prepared.flown_plan, track)
        xy = np.column_stack([track.x_m, track.y_m])
        print(f"  {name:8s} cross-track {measures.cross_track_m(path, xy):.3f} m, "
              f"min clearance {api.report_value(report, 'min_clearance_m'):.3f} m")
    gap = np.hypot(estimate.x_m - np.interp(estimate.t_s, truth.t_s, truth.x_m),
                   estimate.y_m - np.interp(estimate.t_s, truth.t_s, truth.y_m))
    print(f"  estimate - truth: mean {gap.mean():.3f} p95 {np.percentile(gap, 95):.3f} max {gap.max():.3f} m")
    radius = prepared.world.flight.acceptance_radius_m
    waypoints = np.asarray(prepared.flown_plan.waypoints, float)
    flown = Track(t_s=flight.t_s, x_m=flight.x_m, y_m=flight.y_m, alt_m=flight.alt_m)
    legs_s = legs_duration_s(flown, waypoints[[0, -1]], radius)
    print(f"  acceptance radius {radius:.2f} m (flown map): legs {legs_s:.1f} s, "
          f"{legs_s / (prepared.flown_plan.length_m / prepared.world.flight.speed_m_s):.3f} x planned length / cruise")
    print("  switched at (m from the waypoint): " + ", ".join(f"{d:.2f}" for d in switch_distances_m(tlog, prepared.world)))
    return 0


def switch_distances_m(tlog: Path, world) -> list[float]:
    """Per waypoint the vehicle moved on from, the estimate's horizontal distance from it when
    MISSION_CURRENT first named the next item (the last upload's items, flown map metres)."""
    log = mavutil.mavlink_connection(str(tlog), dialect="ardupilotmega")
    items, pos, current, out = {}, None, -1, []
    while (m := log.recv_match(type=["MISSION_ITEM_INT", "GLOBAL_POSITION_INT", "MISSION_CURRENT"])) is not None:
        kind = m.get_type()
        if kind == "MISSION_ITEM_INT" and m.command == NAV_WAYPOINT and m.mission_type == 0:
            items[m.seq] = np.asarray(geodetic_to_local(m.x / 1e7, m.y / 1e7, world.origin), float)
        elif kind == "GLOBAL_POSITION_INT" and m.get_srcSystem() != 255:
            pos = np.asarray(geodetic_to_local(m.lat / 1e7, m.lon / 1e7, world.origin), float)
        elif kind == "MISSION_CURRENT" and m.seq != current:
            if current in items and pos is not None and m.seq > current:
                out.append(float(np.hypot(*(pos - items[current]))))
            current = m.seq
    return out


if __name__ == "__main__":
    sys.exit(main())
