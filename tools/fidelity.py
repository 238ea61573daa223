"""Fly the same missions on the bundled emulator and on a real SITL, and say how far apart they fly.

    python tools/fidelity.py --autopilot ardupilot [--cases case1,case2] [--seed 1] [--speedup 1]
                             [--record DIR | --replay DIR] [--param NAME=VALUE ...]
                             [--gust M_S --emulator-seed N] [--versus DIR]
                             [--record DIR --keep-logs --missions-of DIR] [--bends]

For each case of the paper's map: one plan (same seed), flown on the emulator (personality
--autopilot, home at the case's start) and on a real SITL started there (sitl/real.py; the
variables it names must be set). Printed per case, with sitl/fidelity.py's measures:
    rms / max   distance between the two tracks at equal path progress (m)
    cut         corner cut per bend of the mission, emulator - real (largest difference, m)
    xtrack      largest cross-track error from the mission's path, emulator and real (m)
    clear       minimum clearance to the obstacles, emulator and real (m)
    legs        largest |leg duration ratio - 1|, and the ratio of the waypoint legs' total time
and a last line with the worst of each over all cases. --json FILE writes the rows; --bends prints
each bend's closest approach below its case. A case whose flight does not end (a real PX4 SIH that
raises "Failsafe activated" under load) is skipped with one line naming it, the others go on, and
the tool then exits 5.

The emulator's flight is read from its ground truth, a row per 20 ms tick (``emulator_track``), so a
replay of the same tlogs on the same code prints the same figures every time.

PX4 SIH is started with its groundtruth streamed (HIL_STATE_QUATERNION, sitl/real.py), so its
tlogs hold the vehicle's true track beside the estimate it reports in GLOBAL_POSITION_INT; for
such flights a second table compares the emulator with the true track (``truth``), the first
with the estimate, which SIH's GPS noise (0.2 m, hard-coded) moves off the vehicle. For flights
without that noise point HABC_PX4_BUILD at the local variant of docs/px4-sih.md and set
PX4_SIH_NOISE_SCALE=0 (recorded so: /root/autopilots/flights-px4-quiet, flights-px4-quiet-b).

--gust M_S flies the emulator in seeded gusts (habc-sitl --gust, seed --emulator-seed): a stand-in
for what moves SIH's vehicle off its line (no wind in SIH: its sensor noise), which PX4 answers by
heading for the line and slowing (sitl/modes.py, AutoMode._px4_follow_track). --versus DIR compares
the recorded real flights of DIR with those of --replay instead of the emulator's: how far two
real flights of the same plan are apart.
"""
from __future__ import annotations

import argparse
import json
import sys
import tempfile
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from types import SimpleNamespace
from typing import NoReturn

import numpy as np

from habc_mission import api, pipeline
from habc_mission.errors import HabcError
from habc_mission.pipeline import fly_uploaded, upload_mission
from habc_mission.frames import geodetic_to_local
from habc_mission.link.client import open_client
from habc_mission.verify import Track, verify_track
from sitl import fidelity, real
from sitl.traces import read_trace
from sitl.server import Emulator, SitlConfig

FLIGHT_TIMEOUT_S = 300.0
GROUNDTRUTH_HZ = 25.0  # PX4 SIH's HIL_STATE_QUATERNION rate on the ground-station link
NAV_WAYPOINT = 16
MAV_MISSION_ACCEPTED = 0
LIFTOFF_M = 0.001  # the emulator's track is timed from the tick its altitude first rises this much
LINK_OR_VEHICLE_EXIT = 5  # the CLI's exit code for a link or vehicle failure (README, exit codes)


@dataclass
class Row:
    case: str
    rms_m: float
    max_m: float
    cut_diff_m: float
    xtrack_emulator_m: float
    xtrack_real_m: float
    clearance_emulator_m: float
    clearance_real_m: float
    worst_leg_ratio: float
    total_ratio: float
    # per bend of the mission: (closest approach to its corner, emulator m, real m)
    bends: tuple[tuple[float, float], ...] = ()

    def line(self) -> str:
        return (f"{self.case:7s} rms {self.rms_m:.3f} max {self.max_m:.3f}  cut {self.cut_diff_m:+.3f}  "
                f"xtrack {self.xtrack_emulator_m:.3f}/{self.xtrack_real_m:.3f}  "
                f"clear {self.clearance_emulator_m:.3f}/{self.clearance_real_m:.3f}  "
                f"legs {self.worst_leg_ratio:.2f} total {self.total_ratio:.3f}")

    def bend_lines(self) -> list[str]:
        """One line per bend: how close each flight came to its corner, and the difference."""
        return [f"  bend {i}: emulator {emu:.3f} real {real:.3f} m from the corner ({emu - real:+.3f})"
                for i, (emu, real) in enumerate(self.bends, start=1)]


def worst_row(rows: list[Row]) -> Row:
    """The worst of each column: the largest distance, cut and error, the smallest clearance, the
    total-time ratio furthest from 1."""
    def worst(name: str) -> float:
        values = [getattr(r, name) for r in rows]
        if name.startswith("clearance"):
            return min(values)
        if name == "total_ratio":
            return max(values, key=lambda v: abs(v - 1.0))
        return max(values, key=abs)

    return Row("worst", *(worst(name) for name in list(asdict(rows[0]))[1:] if name != "bends"))


def fly(conn_str: str, scenario, plan, *, time_scale: float = 1.0, tlog: Path | None = None,
        items: list | None = None):
    """Fly the mission to its end; the flight (FlightResult). The mission is the plan's, or the
    recorded ``items`` (a replay flies what the real vehicle flew, whatever the planner makes
    today). Without the live guard: a simulator has no obstacles to hit, and the comparison needs
    the whole track, also where it strays too close."""
    with open_client(conn_str, timeout_s=30.0,
                     tlog=str(tlog) if tlog else None) as client:
        if items is None:
            mission = upload_mission(client, plan, scenario)
        else:
            mission = recorded_as_mission(scenario, plan, client.autopilot, items)
            pipeline.upload(client, mission, say=lambda _: None)
        flight, _report = fly_uploaded(client, scenario, plan, mission, timeout_s=FLIGHT_TIMEOUT_S, guard=False)
    return flight


def input_error(message: str) -> NoReturn:
    """Stop with ``message`` on one line and exit 2, the input error's code (SystemExit of a
    message alone exits 1)."""
    print(message, file=sys.stderr)
    raise SystemExit(2)


def recorded_mission(path: Path) -> list:
    """The MISSION items a tlog's vehicle flew: the last upload it accepted (just after boot
    ArduPilot may refuse the first, NO_SPACE "Only 0 items are supported", and the client sends it
    again)."""
    accepted = [u for u in read_trace(path).uploads if u.result == MAV_MISSION_ACCEPTED and u.mission_type == 0]
    if not accepted:
        input_error(f"fidelity: {path} holds no mission upload the vehicle accepted")
    return list(accepted[-1].items)


def recorded_as_mission(scenario, plan, autopilot: str, items: list):
    """``plan``'s mission for ``autopilot`` with the recorded items in place of today's."""
    mission = pipeline.prepare(scenario, plan, autopilot=autopilot).mission
    return replace(mission, items=list(items), corners=(), moved_m=(),
                   waypoint_seqs=tuple(it.seq for it in items if _is_waypoint(it)))


def _is_waypoint(item) -> bool:
    """A NAV_WAYPOINT of the way (not ArduPilot's home item, seq 0; PX4's seq 0 is DO_CHANGE_SPEED)."""
    return item.command == NAV_WAYPOINT and item.seq > 0


def mission_path(scenario, plan, items: list) -> np.ndarray:
    """The start and the recorded mission's waypoints in local metres: the path the vehicle was told
    to fly (legs and cross-track are measured on it)."""
    points = [tuple(plan.waypoints[0])]
    for it in filter(_is_waypoint, items):
        x, y = geodetic_to_local(it.x / 1e7, it.y / 1e7, scenario.origin)
        points.append((float(x), float(y)))
    return np.asarray(points, float)


def recorded_flight(path: Path, scenario, autopilot: str, *, truth: bool = False):
    """The real flight of a tlog written by --record, with t_s, x_m, y_m, alt_m like ``fly``'s: the
    track the vehicle reported (GLOBAL_POSITION_INT) or, with ``truth``, PX4 SIH's groundtruth (None
    if the tlog has none)."""
    trace = read_trace(path)
    if truth and not len(trace.truth):
        return None
    rows = trace.truth if truth else trace.positions
    rows = rows[(rows[:, 1] != 0) | (rows[:, 2] != 0)]
    x, y = geodetic_to_local(rows[:, 1], rows[:, 2], scenario.origin)
    return SimpleNamespace(t_s=rows[:, 0] - rows[0, 0], x_m=np.asarray(x), y_m=np.asarray(y), alt_m=rows[:, 3])


def emulator_track(rows: np.ndarray, scenario, home_alt_m: float):
    """The emulator's flight from its ground truth (sitl/truth.py rows, one per tick), with t_s,
    x_m, y_m, alt_m like ``fly``'s. Not the GLOBAL_POSITION_INT the client received: the emulator
    streams that at 10 Hz from boot, and the flight starts when the client's arming lands (PX4:
    retried until the 38 s pre-arm delay is over, each try as late as the link and the machine let
    it be), so the samples fall at another phase of the flight in every replay, and the track's corner samples with them: case 8's
    max moved 0.114-0.178 m between replays of one tlog on one code. The vehicle's motion from
    takeoff is the same tick for tick (the emulator's estimate is its truth here: no GPS noise)."""
    x, y = geodetic_to_local(rows[:, 1], rows[:, 2], scenario.origin)
    alt_m = rows[:, 3] - home_alt_m
    # seconds from liftoff, in whole microseconds: the same figures for every replay, not only up to
    # the last bits of differences between times since a boot the flight starts at another time after
    up = np.nonzero(alt_m > alt_m[0] + LIFTOFF_M)[0]
    t_s = np.round(rows[:, 0] - rows[up[0] if len(up) else 0, 0], 6)
    return SimpleNamespace(t_s=t_s, x_m=np.asarray(x), y_m=np.asarray(y), alt_m=alt_m)


def airborne(flight, altitude_m: float):
    """The flight from takeoff to touchdown (sitl.fidelity.airborne)."""
    keep = fidelity.airborne(flight.alt_m, altitude_m)
    return SimpleNamespace(t_s=np.asarray(flight.t_s)[keep], x_m=np.asarray(flight.x_m)[keep],
                           y_m=np.asarray(flight.y_m)[keep], alt_m=np.asarray(flight.alt_m)[keep])


def _verified(scenario, plan, flight):
    track = Track(t_s=flight.t_s, x_m=flight.x_m, y_m=flight.y_m, alt_m=flight.alt_m)
    return verify_track(scenario, plan, track, margin_m=api.verify_margin(plan))


def commanded_path(scenario, plan, autopilot: str) -> np.ndarray:
    """The start and the mission's waypoints in local metres: the path both vehicles were told to
    fly. The flown-track placement (mission/flown_track.py) moves and merges the plan's waypoints,
    so legs and cross-track are measured on the mission, not on the plan."""
    mission = pipeline.prepare(scenario, plan, autopilot=autopilot).mission
    by_seq = {item.seq: item for item in mission.items}
    points = [tuple(plan.waypoints[0])]
    for seq in mission.waypoint_seqs:
        x, y = geodetic_to_local(by_seq[seq].x / 1e7, by_seq[seq].y / 1e7, scenario.origin)
        points.append((float(x), float(y)))
    return np.asarray(points, float)


def compare(scenario, case_id: str, plan, emulated, flown, path: np.ndarray) -> Row:
    """One row: the emulated and the real flight of ``plan`` (told to fly ``path``), each over its
    airborne part."""
    f_emu, f_real = airborne(emulated, scenario.flight.altitude_m), airborne(flown, scenario.flight.altitude_m)
    r_emu, r_real = _verified(scenario, plan, f_emu), _verified(scenario, plan, f_real)
    xy_emu = np.column_stack([f_emu.x_m, f_emu.y_m])
    xy_real = np.column_stack([f_real.x_m, f_real.y_m])
    rms, worst = fidelity.distance_at_equal_progress(path, xy_emu, xy_real)
    cut_emu, cut_real = fidelity.corner_cuts_m(path, xy_emu), fidelity.corner_cuts_m(path, xy_real)
    cuts = cut_emu - cut_real
    legs_emu = fidelity.leg_durations_s(path, f_emu.t_s, xy_emu)
    legs_real = fidelity.leg_durations_s(path, f_real.t_s, xy_real)
    with np.errstate(divide="ignore", invalid="ignore"):  # a leg the noisy PX4 track skips: 0 s
        ratios = legs_emu / legs_real
        worst_leg = float(np.nanmax(np.abs(ratios - 1.0))) if len(ratios) else 0.0
    return Row(case=case_id, rms_m=rms, max_m=worst,
               cut_diff_m=float(cuts[np.argmax(np.abs(cuts))]) if len(cuts) else 0.0,
               xtrack_emulator_m=fidelity.cross_track_m(path, xy_emu),
               xtrack_real_m=fidelity.cross_track_m(path, xy_real),
               clearance_emulator_m=api.report_value(r_emu, "min_clearance_m"),
               clearance_real_m=api.report_value(r_real, "min_clearance_m"),
               worst_leg_ratio=worst_leg,
               total_ratio=fidelity.total_duration_ratio(legs_emu, legs_real),
               bends=tuple(zip(cut_emu.tolist(), cut_real.tolist())))


def flight_name(autopilot: str, case_id: str, seed: int) -> str:
    """The file a case's flight is recorded in (--record) and read from (--replay, --versus, --missions-of)."""
    return f"{autopilot}-{case_id}-seed{seed}.tlog"


def missing_flight(args, cases: list[str]) -> str:
    """Why the recorded flights the options read are not all there ("" if they are): checked before
    any real SITL starts (pymavlink opens a missing file as a serial port: a traceback, mid-run)."""
    for option, directory in (("--replay", args.replay), ("--versus", args.versus), ("--missions-of", args.missions_of)):
        for case_id in cases if directory is not None else ():
            path = directory / flight_name(args.autopilot, case_id, args.seed)
            if not path.is_file():
                return f"{option} {directory}: no recorded flight of {case_id} ({path.name})"
    return ""


class FlightFailed(Exception):
    """One case's flight (real or emulated) did not fly to its end: the case is skipped."""


def record_real_flight(autopilot: str, home, scenario, plan, tlog: Path, *, speedup: float, params, extra: dict,
                       items: list | None) -> None:
    """Fly ``plan`` (or the recorded ``items``) on a real SITL started at ``home``, logged to ``tlog``.
    A flight the vehicle broke off (PX4 SIH under load: "vehicle failsafe: Failsafe activated" 15 s
    in) is FlightFailed, its tlog moved aside to ``*.failed`` so that a later --replay of the
    directory names the case missing instead of comparing with half a flight."""
    try:
        with real.start(autopilot, home, speedup=speedup, params=params, **extra) as sitl:
            fly(sitl.connection, scenario, plan, time_scale=speedup, tlog=tlog, items=items)
    except HabcError as error:
        if tlog.exists():
            tlog.replace(tlog.with_name(tlog.name + ".failed"))
        raise FlightFailed(f"the real {autopilot} flight failed: {error}") from error


def run_case(scenario, case_id: str, autopilot: str, seed: int, speedup: float, *,
             record: Path | None = None, replay: Path | None = None, params: dict | None = None,
             gust_m_s: float = 0.0, emulator_seed: int | None = None,
             versus: Path | None = None, keep_logs: bool = False,
             missions_of: Path | None = None) -> tuple[Row, Row | None]:
    """(emulator vs the real vehicle's reported track, emulator vs its groundtruth or None);
    with ``versus`` the flight recorded there stands for the emulator's; with ``keep_logs`` the
    real SITL runs in ``record``/work-CASE and its logs (ArduPilot's dataflash log) stay there;
    with ``missions_of`` the real vehicle flies the mission recorded there, not today's plan."""
    case = scenario.case(case_id)
    plan = api.plan_case(scenario, case_id, seed=seed)
    home = api.home_at(scenario, case.start)
    name = flight_name(autopilot, case_id, seed)
    if replay is None:
        # the flight is always logged: the groundtruth is read back from its tlog
        replay = record or Path(tempfile.mkdtemp(prefix="habc-fidelity-"))
        extra = {"groundtruth_hz": GROUNDTRUTH_HZ} if autopilot == "px4" else {}
        if keep_logs:
            extra["workdir"] = replay / f"work-{case_id}"
        record_real_flight(autopilot, home, scenario, plan, replay / name, speedup=speedup, params=params,
                           extra=extra, items=recorded_mission(missions_of / name) if missions_of is not None else None)
    items = recorded_mission(replay / name)
    if versus is not None:
        if [(i.x, i.y) for i in recorded_mission(versus / name) if _is_waypoint(i)] != \
                [(i.x, i.y) for i in items if _is_waypoint(i)]:
            input_error(f"fidelity: {versus / name} and {replay / name} flew different missions")
        emulated = recorded_flight(versus / name, scenario, autopilot)
        emulated_truth = recorded_flight(versus / name, scenario, autopilot, truth=True)
    else:
        config = SitlConfig(autopilot=autopilot, home=home, speedup=max(speedup, 10.0), listen="tcp:127.0.0.1:0",
                            gust_m_s=gust_m_s, seed=emulator_seed)
        with Emulator(config) as emulator:
            try:
                fly(f"tcp:127.0.0.1:{emulator.tcp_port}", scenario, plan, time_scale=config.speedup, items=items)
            except HabcError as error:
                raise FlightFailed(f"the emulator's flight failed: {error}") from error
            with emulator.lock:
                emulated = emulator_track(emulator.vehicle.truth_track.array(), scenario, home[2])
        emulated_truth = emulated  # the emulator's reported track is its true one
    path = mission_path(scenario, plan, items)
    flown = recorded_flight(replay / name, scenario, autopilot)
    truth = recorded_flight(replay / name, scenario, autopilot, truth=True)
    return (compare(scenario, case_id, plan, emulated, flown, path),
            compare(scenario, case_id, plan, emulated if emulated_truth is None else emulated_truth, truth, path)
            if truth is not None else None)


# Issue 10's targets at 1 m/s: (name, the row's value, the largest allowed)
TARGETS = (
    ("track rms <= 0.05 m", lambda r: r.rms_m, 0.05),
    ("track max <= 0.15 m", lambda r: r.max_m, 0.15),
    ("cross-track within 0.03 m", lambda r: abs(r.xtrack_emulator_m - r.xtrack_real_m), 0.03),
    ("min clearance within 0.03 m", lambda r: abs(r.clearance_emulator_m - r.clearance_real_m), 0.03),
    ("total duration within 10 %", lambda r: abs(r.total_ratio - 1.0), 0.10),
)


def target_lines(rows: list[Row]) -> list[str]:
    """One line per target: how many cases meet it, and those that do not."""
    lines = []
    for name, value, limit in TARGETS:
        missed = [f"{r.case} {value(r):.3f}" for r in rows if not value(r) <= limit]
        tail = f" (not: {', '.join(missed)})" if missed else ""
        lines.append(f"{name}: {len(rows) - len(missed)} of {len(rows)}{tail}")
    return lines


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--autopilot", choices=real.AUTOPILOTS, required=True)
    parser.add_argument("--cases", default="", help="comma list (default: every paper case)")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--speedup", type=float, default=1.0)
    parser.add_argument("--json", metavar="FILE")
    parser.add_argument("--record", type=Path, metavar="DIR", help="keep each real flight as a tlog in DIR")
    parser.add_argument("--replay", type=Path, metavar="DIR",
                        help="take the real flights from DIR (written by --record) instead of flying them")
    parser.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                        help="set this parameter on the real SITL at boot (repeatable)")
    parser.add_argument("--gust", type=float, default=0.0, metavar="M_S",
                        help="fly the emulator in seeded gusts of this size (default 0)")
    parser.add_argument("--emulator-seed", type=int, default=1, help="the emulator's seed for --gust")
    parser.add_argument("--versus", type=Path, metavar="DIR",
                        help="compare the recorded flights of DIR, not the emulator's, with the real ones")
    parser.add_argument("--missions-of", type=Path, metavar="DIR",
                        help="with --record: fly the missions recorded in DIR, not today's plans "
                             "(a second real flight of an older set's missions)")
    parser.add_argument("--bends", action="store_true",
                        help="print each bend's closest approach to its corner, emulator and real, below its case")
    parser.add_argument("--keep-logs", action="store_true",
                        help="with --record: run each real SITL in DIR/work-CASE and keep its logs there")
    args = parser.parse_args(argv)
    try:
        params = {name: float(value) for name, value in (p.split("=", 1) for p in args.param)}
    except ValueError:
        print(f"fidelity: --param takes NAME=VALUE with a number, got {args.param}", file=sys.stderr)
        return 2
    if not 0.0 <= args.gust < 50.0:
        print(f"fidelity: --gust takes metres per second in [0, 50), got {args.gust}", file=sys.stderr)
        return 2
    if (args.keep_logs or args.missions_of) and args.record is None:
        print("fidelity: --keep-logs and --missions-of go with --record DIR", file=sys.stderr)
        return 2
    if args.versus is not None and args.replay is None:
        print("fidelity: --versus compares with the flights of --replay DIR: give both", file=sys.stderr)
        return 2
    scenario = api.load("paper")
    cases = [c for c in args.cases.split(",") if c] or [c.id for c in scenario.cases]
    why = missing_flight(args, cases) or (real.missing(args.autopilot) if args.replay is None else None)
    if why:
        print(f"fidelity: {why}", file=sys.stderr)
        return 2
    if args.record:
        args.record.mkdir(parents=True, exist_ok=True)
    rows, truth_rows, skipped = [], [], []
    for case_id in cases:
        try:
            row, truth_row = run_case(scenario, case_id, args.autopilot, args.seed, args.speedup,
                                      record=args.record, replay=args.replay, params=params, gust_m_s=args.gust,
                                      emulator_seed=args.emulator_seed, versus=args.versus,
                                      keep_logs=args.keep_logs, missions_of=args.missions_of)
        except FlightFailed as failed:
            print(f"fidelity: {case_id}: {failed}; skipped", file=sys.stderr, flush=True)
            skipped.append(case_id)
            continue
        rows.append(row)
        truth_rows += [truth_row] if truth_row is not None else []
        print(row.line(), flush=True)
        for line in row.bend_lines() if args.bends else ():
            print(line)
    if not rows:
        print(f"fidelity: no case flew to its end ({', '.join(skipped)})", file=sys.stderr)
        return LINK_OR_VEHICLE_EXIT
    print_table_end(rows)
    if truth_rows:
        print("against the real vehicle's groundtruth (SIH's HIL_STATE_QUATERNION), not its estimate:")
        for row in truth_rows:
            print(row.line())
        print_table_end(truth_rows)
    if args.json:
        with open(args.json, "w") as out:
            json.dump({"estimate": [asdict(r) for r in rows], "truth": [asdict(r) for r in truth_rows],
                       "skipped": skipped}, out, indent=1)
    if skipped:
        print(f"skipped (their flights did not end): {', '.join(skipped)}")
        return LINK_OR_VEHICLE_EXIT
    return 0


def print_table_end(rows: list[Row]) -> None:
    print(worst_row(rows).line())
    for line in target_lines(rows):
        print(line)


if __name__ == "__main__":
    sys.exit(main())
