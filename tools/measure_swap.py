"""Measure what an autopilot does when its mission is replaced while it flies it (issue 14).

    python tools/measure_swap.py --autopilot ardupilot|px4 [--emulator] [--speedup S]

It flies north towards waypoint A (40 m out), and half-way there uploads a mission whose same
item points to waypoint B (40 m west of A's leg). It prints, over vehicle time, MISSION_CURRENT
and where the vehicle heads (towards A, towards B, or stopped), first after the upload alone,
then after MISSION_SET_CURRENT re-sends the current item. With ``--emulator`` the same is run
against the bundled emulator's personality, so the two can be compared side by side.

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
M_PER_DEG = 111_319.5


def offset(north_m: float, east_m: float) -> tuple[int, int]:
    lat = HOME[0] + north_m / M_PER_DEG
    lon = HOME[1] + east_m / (M_PER_DEG * math.cos(math.radians(HOME[0])))
    return round(lat * 1e7), round(lon * 1e7)


def mission(target: tuple[float, float], *, home_item: bool) -> list[MissionItem]:
    rel = mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    x0, y0 = offset(0, 0)
    body = [MissionItem(0, rel, mavlink2.MAV_CMD_NAV_TAKEOFF, x=x0, y=y0, z=ALT_M),
            MissionItem(0, rel, mavlink2.MAV_CMD_NAV_WAYPOINT, x=offset(*target)[0], y=offset(*target)[1], z=ALT_M),
            MissionItem(0, rel, mavlink2.MAV_CMD_NAV_WAYPOINT, x=offset(0, 0)[0], y=offset(0, 0)[1], z=ALT_M),
            MissionItem(0, rel, mavlink2.MAV_CMD_NAV_LAND, x=x0, y=y0)]
    if home_item:
        body.insert(0, MissionItem(0, mavlink2.MAV_FRAME_GLOBAL, mavlink2.MAV_CMD_NAV_WAYPOINT, x=x0, y=y0,
                                   z=HOME[2]))
    return [item.with_seq(n) for n, item in enumerate(body)]


class Watch:
    """Latest position (north, east m from home) and MISSION_CURRENT, from the link's stream."""

    def __init__(self, client):
        self.n = self.e = math.nan
        self.t_s = 0.0
        self.seq = -1
        self.client = client
        client.subscribe(["GLOBAL_POSITION_INT", "MISSION_CURRENT", "STATUSTEXT", "POSITION_TARGET_GLOBAL_INT"],
                         self._on)
        self.target = ""

    def _on(self, msg) -> None:
        if msg.get_type() == "MISSION_CURRENT":
            self.seq = msg.seq
        elif msg.get_type() == "STATUSTEXT":
            print(f"  [t={self.t_s:7.1f}s {self.client.mode}] {msg.text}", flush=True)
        elif msg.get_type() == "POSITION_TARGET_GLOBAL_INT":
            n = (msg.lat_int / 1e7 - HOME[0]) * M_PER_DEG
            e = (msg.lon_int / 1e7 - HOME[1]) * M_PER_DEG * math.cos(math.radians(HOME[0]))
            self.target = f"target N{n:6.1f} E{e:6.1f}" if msg.lat_int else ""
        elif msg.lat or msg.lon:
            self.n = (msg.lat / 1e7 - HOME[0]) * M_PER_DEG
            self.e = (msg.lon / 1e7 - HOME[1]) * M_PER_DEG * math.cos(math.radians(HOME[0]))
            self.t_s = msg.time_boot_ms / 1000.0


def heading(watch: Watch, seconds: float, label: str) -> None:
    """Print, once a second of vehicle time, the item and the direction of motion."""
    start = watch.t_s
    last = (watch.t_s, watch.n, watch.e)
    while watch.t_s - start < seconds:
        time.sleep(0.05)
        if watch.t_s - last[0] >= 1.0:
            dn, de = watch.n - last[1], watch.e - last[2]
            speed = math.hypot(dn, de) / (watch.t_s - last[0])
            bearing = math.degrees(math.atan2(de, dn)) % 360
            print(f"  {label} t+{watch.t_s - start:4.1f}s  current={watch.seq}  at N{watch.n:6.1f} E{watch.e:6.1f}"
                  f"  speed {speed:4.1f} m/s  bearing {bearing:5.1f}  {watch.client.mode}  {watch.target}", flush=True)
            last = (watch.t_s, watch.n, watch.e)


def measure(conn_str: str) -> None:
    client = connect(conn_str, timeout_s=120)
    with client:
        flight = PymavlinkClient(client)
        flight.request_telemetry()
        commands.set_message_interval(client, mavlink2.MAVLINK_MSG_ID_POSITION_TARGET_GLOBAL_INT, 2.0)
        watch = Watch(client)
        home_item = client.home_is_item_zero
        first = mission((LEG_M, 0.0), home_item=home_item)
        print(mission_protocol.upload_verified(client, first), flush=True)
        steps.start_flight(flight, altitude_m=ALT_M)
        leg_seq = 2 if home_item else 1
        while not (watch.seq == leg_seq and watch.n > LEG_M / 2):
            time.sleep(0.05)
        print(f"half-way on item {leg_seq} towards A (N{LEG_M:g} E0); uploading the mission with B "
              f"(N{LEG_M / 2:g} E{-SIDE_M:g}) as item {leg_seq}", flush=True)
        second = mission((LEG_M / 2, -SIDE_M), home_item=home_item)
        began = time.monotonic()
        print(mission_protocol.upload_verified(client, second), f"in {time.monotonic() - began:.2f} s wall",
              flush=True)
        heading(watch, 6.0, "after upload      ")
        mission_protocol.set_current(client, leg_seq)
        print(f"MISSION_SET_CURRENT {leg_seq} confirmed", flush=True)
        heading(watch, 6.0, "after set-current ")
        commands.return_to_launch(client)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--autopilot", choices=("ardupilot", "px4"), required=True)
    parser.add_argument("--emulator", action="store_true", help="the bundled emulator's personality instead")
    parser.add_argument("--speedup", type=float, default=1.0)
    args = parser.parse_args()
    if args.emulator:
        config = SitlConfig(autopilot=args.autopilot, home=HOME, speedup=args.speedup, listen="tcp:127.0.0.1:0")
        with Emulator(config) as emulator:
            measure(f"tcp:127.0.0.1:{emulator.tcp_port}")
        return 0
    with real.start(args.autopilot, HOME, speedup=args.speedup) as sitl:
        measure(sitl.connection)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
