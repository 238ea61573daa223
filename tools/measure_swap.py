"""Measure what an autopilot does when its mission is replaced while it flies it (issue 14).

    python tools/measure_swap.py --autopilot ardupilot|px4 [--emulator] [--speedup S]
        [--leg-m 40] [--side-m 40] [--speed-m-s S] [--radius-m R] [--tlog FILE [--fixture FILE]] [--every-s 1]
    python tools/measure_swap.py --trim RAW.tlog --fixture FILE

It flies north towards waypoint A (40 m out), and half-way there uploads a mission whose same
item points to waypoint B (40 m west of A's leg). It prints, over vehicle time, MISSION_CURRENT
and where the vehicle heads (towards A, towards B, or stopped), first after the upload alone,
then after MISSION_SET_CURRENT re-sends the current item. With ``--emulator`` the same is run
against the bundled emulator's personality, so the two can be compared side by side.
``--speed-m-s`` adds a DO_CHANGE_SPEED (ground speed) before the takeoff, ``--radius-m`` sets the
waypoints' acceptance radius (param2; PX4's offtrack rule uses it too, docs/px4-sih.md), ``--tlog``
records the link (setpoints in POSITION_TARGET_LOCAL_NED), ``--every-s`` the print interval;
``--fixture FILE`` writes a trimmed copy of that tlog as a test fixture (the mission exchanges, texts,
MISSION_CURRENT, positions and setpoints from 2 s before the swap's upload to 3 s after), and
``--trim RAW.tlog --fixture FILE`` trims an earlier recording without flying.
The position where the upload's read-back completed is printed: on PX4 it is where the new first
leg's line starts (FlightTaskAuto.cpp:446-452, the triplet's previous waypoint invalid after
reset_triplets: the vehicle's position), which the track afterwards shows.

Needs HABC_ARDUCOPTER / HABC_PX4_BUILD (sitl/real.py) for the real autopilots.
"""
from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pymavlink.dialects.v20 import ardupilotmega as mavlink2  # noqa: E402

from habc_mission.link import commands, mission_protocol  # noqa: E402
from habc_mission.link.connection import connect  # noqa: E402
from habc_mission.link import steps  # noqa: E402
from habc_mission.link.client import PymavlinkClient  # noqa: E402
from habc_mission.link.items import MissionItem  # noqa: E402
from sitl import real  # noqa: E402
from sitl.server import Emulator, SitlConfig  # noqa: E402

HOME = (-35.363262, 149.165237, 584.0, 0.0)
ALT_M = 10.0
LEG_M = 40.0
SIDE_M = 40.0
SPEED_TYPE_GROUND = 1  # DO_CHANGE_SPEED param1
M_PER_DEG = 111_319.5
GCS_SYSID = 255  # pymavlink's source system: our MISSION_COUNTs
FIXTURE_BEFORE_S, FIXTURE_AFTER_S = 2.0, 3.0  # the fixture's window around the swap's MISSION_COUNT
FIXTURE_TYPES = {"MISSION_COUNT", "MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ITEM_INT", "MISSION_ACK",
                 "MISSION_REQUEST_LIST", "MISSION_CURRENT", "MISSION_SET_CURRENT", "STATUSTEXT", "HEARTBEAT",
                 "GLOBAL_POSITION_INT", "LOCAL_POSITION_NED", "POSITION_TARGET_LOCAL_NED"}


def offset(north_m: float, east_m: float) -> tuple[int, int]:
    lat = HOME[0] + north_m / M_PER_DEG
    lon = HOME[1] + east_m / (M_PER_DEG * math.cos(math.radians(HOME[0])))
    return round(lat * 1e7), round(lon * 1e7)


def mission(target: tuple[float, float], *, home_item: bool, speed_m_s: float | None = None,
            radius_m: float = 0.0) -> list[MissionItem]:
    rel = mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    x0, y0 = offset(0, 0)
    body = [MissionItem(0, rel, mavlink2.MAV_CMD_NAV_TAKEOFF, x=x0, y=y0, z=ALT_M),
            MissionItem(0, rel, mavlink2.MAV_CMD_NAV_WAYPOINT, param2=radius_m, x=offset(*target)[0],
                        y=offset(*target)[1], z=ALT_M),
            MissionItem(0, rel, mavlink2.MAV_CMD_NAV_WAYPOINT, param2=radius_m, x=offset(0, 0)[0],
                        y=offset(0, 0)[1], z=ALT_M),
            MissionItem(0, rel, mavlink2.MAV_CMD_NAV_LAND, x=x0, y=y0)]
    if speed_m_s is not None:
        body.insert(0, MissionItem(0, mavlink2.MAV_FRAME_MISSION, mavlink2.MAV_CMD_DO_CHANGE_SPEED,
                                   param1=SPEED_TYPE_GROUND, param2=speed_m_s, param3=-1))
    if home_item:
        body.insert(0, MissionItem(0, mavlink2.MAV_FRAME_GLOBAL, mavlink2.MAV_CMD_NAV_WAYPOINT, x=x0, y=y0,
                                   z=HOME[2]))
    return [item.with_seq(n) for n, item in enumerate(body)]


class Watch:
    """Latest position (north, east m from home), velocity, setpoint and MISSION_CURRENT, from the link."""

    def __init__(self, client):
        self.n = self.e = math.nan
        self.vn = self.ve = 0.0
        self.t_s = 0.0
        self.seq = -1
        self.client = client
        client.subscribe(["GLOBAL_POSITION_INT", "MISSION_CURRENT", "STATUSTEXT", "POSITION_TARGET_GLOBAL_INT",
                          "POSITION_TARGET_LOCAL_NED"], self._on)
        self.target = ""
        self.setpoint = ""

    def _on(self, msg) -> None:
        kind = msg.get_type()
        if kind == "MISSION_CURRENT":
            self.seq = msg.seq
        elif kind == "STATUSTEXT":
            print(f"  [t={self.t_s:7.1f}s {self.client.mode}] {msg.text}", flush=True)
        elif kind == "POSITION_TARGET_GLOBAL_INT":
            n = (msg.lat_int / 1e7 - HOME[0]) * M_PER_DEG
            e = (msg.lon_int / 1e7 - HOME[1]) * M_PER_DEG * math.cos(math.radians(HOME[0]))
            self.target = f"target N{n:6.1f} E{e:6.1f}" if msg.lat_int else ""
        elif kind == "POSITION_TARGET_LOCAL_NED":  # PX4: the trajectory's setpoint (its velocity)
            self.setpoint = f"sp v({msg.vx:5.2f},{msg.vy:5.2f})"
        elif msg.lat or msg.lon:
            self.n = (msg.lat / 1e7 - HOME[0]) * M_PER_DEG
            self.e = (msg.lon / 1e7 - HOME[1]) * M_PER_DEG * math.cos(math.radians(HOME[0]))
            self.vn, self.ve = msg.vx / 100.0, msg.vy / 100.0
            self.t_s = msg.time_boot_ms / 1000.0


def heading(watch: Watch, seconds: float, label: str, every_s: float = 1.0) -> None:
    """Print, every ``every_s`` of vehicle time, the item, the position, the velocity and the setpoint."""
    start = watch.t_s
    last = watch.t_s
    while watch.t_s - start < seconds:
        time.sleep(0.02)
        if watch.t_s - last >= every_s:
            speed = math.hypot(watch.vn, watch.ve)
            bearing = math.degrees(math.atan2(watch.ve, watch.vn)) % 360
            print(f"  {label} t+{watch.t_s - start:4.1f}s  current={watch.seq}  at N{watch.n:7.2f} E{watch.e:7.2f}"
                  f"  speed {speed:4.2f} m/s  bearing {bearing:5.1f}  {watch.client.mode}  {watch.target}"
                  f"  {watch.setpoint}", flush=True)
            last = watch.t_s


def measure(conn_str: str, args) -> None:
    client = connect(conn_str, timeout_s=120, tlog=args.tlog)
    with client:
        flight = PymavlinkClient(client)
        flight.request_telemetry()
        commands.set_message_interval(client, mavlink2.MAVLINK_MSG_ID_POSITION_TARGET_GLOBAL_INT, 2.0)
        commands.set_message_interval(client, mavlink2.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED, 10.0)
        watch = Watch(client)
        home_item = client.home_is_item_zero
        shape = dict(home_item=home_item, speed_m_s=args.speed_m_s, radius_m=args.radius_m)
        first = mission((args.leg_m, 0.0), **shape)
        print(mission_protocol.upload_verified(client, first), flush=True)
        steps.start_flight(flight, altitude_m=ALT_M)
        leg_seq = (2 if home_item else 1) + (args.speed_m_s is not None)
        while not (watch.seq == leg_seq and watch.n > args.leg_m / 2):
            time.sleep(0.02)
        print(f"half-way on item {leg_seq} towards A (N{args.leg_m:g} E0) at N{watch.n:.2f} E{watch.e:.2f} "
              f"v({watch.vn:.2f},{watch.ve:.2f}); uploading the mission with B (N{args.leg_m / 2:g} "
              f"E{-args.side_m:g}) as item {leg_seq}", flush=True)
        second = mission((args.leg_m / 2, -args.side_m), **shape)
        began = time.monotonic()
        result = mission_protocol.upload_verified(client, second)
        print(result, f"in {time.monotonic() - began:.2f} s wall; read back at t={watch.t_s:.2f} s "
              f"N{watch.n:.2f} E{watch.e:.2f} v({watch.vn:.2f},{watch.ve:.2f})", flush=True)
        heading(watch, args.watch_s, "after upload      ", args.every_s)
        mission_protocol.set_current(client, leg_seq)
        print(f"MISSION_SET_CURRENT {leg_seq} confirmed", flush=True)
        heading(watch, 6.0, "after set-current ", args.every_s)
        commands.return_to_launch(client)


def trim_to_fixture(raw: Path, out: Path) -> None:
    """The swap of a measure_swap recording, small enough to commit: FIXTURE_TYPES from
    FIXTURE_BEFORE_S before the swap's upload (our second MISSION_COUNT) to FIXTURE_AFTER_S after."""
    from pymavlink import mavutil

    def messages():
        log = mavutil.mavlink_connection(str(raw), dialect="ardupilotmega")
        while (msg := log.recv_match()) is not None:
            yield msg

    counts = [m._timestamp for m in messages() if m.get_type() == "MISSION_COUNT" and m.get_srcSystem() == GCS_SYSID]
    if len(counts) < 2:
        raise SystemExit(f"{raw}: no swap (fewer than two uploads of ours)")
    first, last = counts[1] - FIXTURE_BEFORE_S, counts[1] + FIXTURE_AFTER_S
    with out.open("wb") as sink:
        for msg in messages():
            if first <= msg._timestamp <= last and msg.get_type() in FIXTURE_TYPES:
                sink.write(int(msg._timestamp * 1e6).to_bytes(8, "big") + bytes(msg.get_msgbuf()))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--autopilot", choices=("ardupilot", "px4"))
    parser.add_argument("--emulator", action="store_true", help="the bundled emulator's personality instead")
    parser.add_argument("--speedup", type=float, default=1.0)
    parser.add_argument("--leg-m", type=float, default=LEG_M, help="A's distance north of home")
    parser.add_argument("--side-m", type=float, default=SIDE_M, help="B's distance west of the leg")
    parser.add_argument("--speed-m-s", type=float, default=None, help="DO_CHANGE_SPEED before the takeoff")
    parser.add_argument("--radius-m", type=float, default=0.0, help="the waypoints' acceptance radius (param2)")
    parser.add_argument("--tlog", default=None, help="record the link to this .tlog")
    parser.add_argument("--every-s", type=float, default=1.0, help="vehicle seconds between printed lines")
    parser.add_argument("--watch-s", type=float, default=6.0, help="vehicle seconds watched after the upload")
    parser.add_argument("--fixture", default=None, help="also write the swap, trimmed, to this .tlog (needs --tlog)")
    parser.add_argument("--trim", default=None, metavar="RAW", help="only trim RAW (a --tlog recording) to --fixture")
    args = parser.parse_args()
    if args.trim:
        if not args.fixture:
            parser.error("--trim needs --fixture")
        trim_to_fixture(Path(args.trim), Path(args.fixture))
        return 0
    if args.autopilot is None:
        parser.error("--autopilot is required")
    if args.fixture and not args.tlog:
        parser.error("--fixture needs --tlog")
    fly = run_emulator if args.emulator else run_real
    fly(args)
    if args.fixture:
        trim_to_fixture(Path(args.tlog), Path(args.fixture))
    return 0


def run_emulator(args) -> None:
    config = SitlConfig(autopilot=args.autopilot, home=HOME, speedup=args.speedup, listen="tcp:127.0.0.1:0")
    with Emulator(config) as emulator:
        measure(f"tcp:127.0.0.1:{emulator.tcp_port}", args)


def run_real(args) -> None:
    with real.start(args.autopilot, HOME, speedup=args.speedup) as sitl:
        measure(sitl.connection, args)


if __name__ == "__main__":
    raise SystemExit(main())
