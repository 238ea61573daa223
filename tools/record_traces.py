"""Record tlogs of real uploads, downloads and flights against a real ArduPilot SITL or PX4 SIH.

    python tools/record_traces.py --autopilot ardupilot --out tests/data/traces

Needs the variables of sitl/real.py. Writes, per autopilot:
    AUTOPILOT-catalogue.tlog   one upload of many commands with unusual params, read back; then one
                               upload per item in PROBES that the vehicle may refuse
    AUTOPILOT-case1.tlog       `habc-mission fly --scenario case1 --seed 1` (upload, verify, flight);
                               PX4: AUTOPILOT-case1-scale10.tlog, the same with `--scale 10
                               --anchor-at-home` (at scale 1 PX4 SIH's GPS noise fails the
                               verification, README "PX4 SIH")
Each tlog keeps only the messages the replay tests read (mission protocol, positions every 0.5 s,
home, heartbeats, reached items, status texts; PERIOD_S), so the files stay small.
"""
from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

from pymavlink import mavutil

from habc_mission import api, cli
from habc_mission.errors import HabcError
from habc_mission.link import connection, mission_protocol
from habc_mission.link.items import MissionItem
from habc_mission.mission.items import renumber
from habc_mission.scenario import resolve
from sitl import real

C = connection.mavlink2
KEPT_TYPES = {
    "HEARTBEAT", "MISSION_COUNT", "MISSION_REQUEST", "MISSION_REQUEST_INT", "MISSION_ITEM",
    "MISSION_ITEM_INT", "MISSION_ACK", "MISSION_REQUEST_LIST", "MISSION_CURRENT", "MISSION_ITEM_REACHED",
    "GLOBAL_POSITION_INT", "HOME_POSITION", "STATUSTEXT", "COMMAND_LONG", "COMMAND_INT", "COMMAND_ACK",
    "MISSION_SET_CURRENT", "MISSION_CLEAR_ALL", "EXTENDED_SYS_STATE",
}
# PX4 streams GLOBAL_POSITION_INT at 50 Hz on the GCS link: keep a position every PERIOD_S[0] s
# and a status message (heartbeat, current item, landed state, home) every PERIOD_S[1] s per sender
PERIOD_S = {"GLOBAL_POSITION_INT": 0.5, "HEARTBEAT": 2.0, "MISSION_CURRENT": 2.0, "EXTENDED_SYS_STATE": 2.0,
            "HOME_POSITION": 10.0}
FLIGHT_SCALE = {"ardupilot": 1, "px4": 10}
REL = C.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
NAN = float("nan")


def case1_home() -> tuple[float, float, float, float]:
    scenario, case = resolve("case1")
    return api.home_at(scenario, case.start)


def catalogue(home: tuple[float, ...], autopilot: str) -> list[MissionItem]:
    """Commands a mission file may hold, with params that show what each autopilot keeps."""
    lat7, lon7 = round(home[0] * 1e7), round(home[1] * 1e7)

    def at(k: int) -> dict:
        return {"x": lat7 + 20 * k, "y": lon7 + 20 * k}

    mission_frame = C.MAV_FRAME_MISSION
    items = [MissionItem(0, C.MAV_FRAME_GLOBAL_INT, C.MAV_CMD_NAV_WAYPOINT, current=1, x=lat7, y=lon7, z=home[2])] \
        if autopilot == "ardupilot" else []
    body = [
        MissionItem(0, mission_frame, C.MAV_CMD_DO_CHANGE_SPEED, param1=1, param2=2.5, param3=-1),
        MissionItem(0, REL, C.MAV_CMD_NAV_TAKEOFF, param1=3.7, param4=NAN, z=5.123, **at(0)),
        MissionItem(0, REL, C.MAV_CMD_NAV_WAYPOINT, param1=2.6, param2=0.3, param3=0.0, param4=-90.0, z=5.0, **at(1)),
        MissionItem(0, REL, C.MAV_CMD_NAV_WAYPOINT, param1=0.0, param2=1.5, param3=0.0, param4=NAN, z=6.005, **at(2)),
        MissionItem(0, C.MAV_FRAME_GLOBAL_INT, C.MAV_CMD_NAV_WAYPOINT, param4=45.0, z=home[2] + 7.0, **at(3)),
        MissionItem(0, REL, C.MAV_CMD_NAV_LOITER_TIME, param1=3.0, param2=1.0, param3=-2.0, param4=1.0, z=5.0, **at(4)),
        MissionItem(0, mission_frame, C.MAV_CMD_DO_SET_CAM_TRIGG_DIST, param1=12.5, param2=0.0, param3=1.0),
        MissionItem(0, mission_frame, C.MAV_CMD_CONDITION_DELAY, param1=1.5),
        MissionItem(0, mission_frame, C.MAV_CMD_DO_JUMP, param1=3, param2=2),
        MissionItem(0, REL, C.MAV_CMD_NAV_LOITER_UNLIM, param3=-7.0, param4=0.0, z=5.0, **at(5)),
        MissionItem(0, mission_frame, C.MAV_CMD_NAV_RETURN_TO_LAUNCH),
        MissionItem(0, REL, C.MAV_CMD_NAV_LAND, param1=0.0, param2=0.0, param4=0.0, z=0.0, **at(6)),
    ]
    return renumber(items + body)


def probes(home: tuple[float, ...], autopilot: str) -> list[list[MissionItem]]:
    """Single-change missions the vehicle may refuse: each shows one rule of its own."""
    lat7, lon7 = round(home[0] * 1e7), round(home[1] * 1e7)
    head = [MissionItem(0, C.MAV_FRAME_GLOBAL_INT, C.MAV_CMD_NAV_WAYPOINT, current=1, x=lat7, y=lon7,
                        z=home[2])] if autopilot == "ardupilot" else []
    takeoff = MissionItem(0, REL, C.MAV_CMD_NAV_TAKEOFF, x=lat7, y=lon7, z=5.0)
    odd = [
        MissionItem(0, REL, C.MAV_CMD_DO_CHANGE_SPEED, param1=1, param2=2.0, param3=-1),  # DO_ in a global frame
        MissionItem(0, C.MAV_FRAME_MISSION, C.MAV_CMD_DO_CHANGE_SPEED, param1=1, param2=NAN, param3=-1),
        MissionItem(0, C.MAV_FRAME_MISSION, C.MAV_CMD_NAV_WAYPOINT, x=lat7, y=lon7, z=5.0),  # nav without a frame
        MissionItem(0, REL, C.MAV_CMD_NAV_WAYPOINT, param1=NAN, x=lat7, y=lon7, z=5.0),
        MissionItem(0, REL, C.MAV_CMD_NAV_WAYPOINT, x=lat7, y=lon7, z=NAN),
        MissionItem(0, C.MAV_FRAME_LOCAL_NED, C.MAV_CMD_NAV_WAYPOINT, x=1, y=1, z=-5.0),
        MissionItem(0, C.MAV_FRAME_MISSION, C.MAV_CMD_DO_SET_RELAY, param1=0, param2=1),
    ]
    return [renumber(head + [takeoff, item]) for item in odd]


def filter_tlog(raw: Path, out: Path) -> None:
    log = mavutil.mavlink_connection(str(raw), dialect="ardupilotmega")
    last_s: dict[tuple[int, str], float] = {}
    with out.open("wb") as sink:
        while True:
            msg = log.recv_match()
            if msg is None:
                break
            kind = msg.get_type()
            period = PERIOD_S.get(kind)
            if period is not None:  # by the time the tlog stamped it (time_boot_ms is not in all)
                key, now = (msg.get_srcSystem(), kind), getattr(msg, "_timestamp", 0.0)
                if now < last_s.get(key, -1e18) + period - 1e-3:
                    continue
                last_s[key] = now
            if kind in KEPT_TYPES:
                stamp = int(getattr(msg, "_timestamp", 0.0) * 1e6)
                sink.write(stamp.to_bytes(8, "big") + bytes(msg.get_msgbuf()))


def record_catalogue(sitl: real.RealSitl, autopilot: str, raw: Path) -> None:
    with connection.connect(sitl.connection, timeout_s=30.0, tlog=raw) as client:
        home = sitl.home
        time.sleep(2.0)
        try:
            say(mission_protocol.upload_verified(client, catalogue(home, autopilot)))
        except HabcError as error:
            say(f"catalogue: {error}")
        for k, items in enumerate(probes(home, autopilot)):
            try:
                mission_protocol.upload(client, items)
                say(f"probe {k}: accepted")
                mission_protocol.download(client)
            except HabcError as error:
                say(f"probe {k}: {error}")
            time.sleep(0.5)


def say(text: str) -> None:
    print(text, flush=True)


def main(argv: list[str] | None = None) -> int:
    parser = real.recorder_arguments(__doc__.splitlines()[0])
    parser.add_argument("--skip-flight", action="store_true")
    parser.add_argument("--skip-catalogue", action="store_true")
    args = parser.parse_args(argv)
    if not real.ready_to_record("record_traces", args):
        return 2
    scratch = Path(tempfile.mkdtemp(prefix="habc-traces-"))
    home = case1_home()
    if not args.skip_catalogue:
        with real.start(args.autopilot, home) as sitl:
            raw = scratch / "catalogue.tlog"
            record_catalogue(sitl, args.autopilot, raw)
            filter_tlog(raw, args.out / f"{args.autopilot}-catalogue.tlog")
    if not args.skip_flight:
        scale = FLIGHT_SCALE[args.autopilot]
        with real.start(args.autopilot, home) as sitl:
            raw = scratch / "case1.tlog"
            scaled = ["--scale", str(scale), "--anchor-at-home"] if scale != 1 else []
            code = cli.main(["fly", "--scenario", "case1", "--seed", "1", "--connect", sitl.connection,
                             "--tlog", str(raw), *scaled])
            say(f"fly case1{' at scale %d' % scale if scaled else ''}: exit {code}")
            name = f"{args.autopilot}-case1{'-scale%d' % scale if scaled else ''}.tlog"
            filter_tlog(raw, args.out / name)
    return 0


if __name__ == "__main__":
    sys.exit(main())
