"""Benchmark: a 60-second (simulated) mission flown at ``--speedup 50`` with telemetry streamed
at 10 Hz simulated time to a pymavlink ground station over TCP; prints the wall time.

    python -m sitl.bench [--autopilot ardupilot|px4] [--speedup 50] [--rate 10]
"""
from __future__ import annotations

import argparse
import os
import sys
import time

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import ardupilotmega as mavlink2  # noqa: E402

from sitl.mission_store import MissionItem  # noqa: E402
from sitl.personality import ARDUPILOT_MODES  # noqa: E402
from sitl.physics import ned_to_geodetic  # noqa: E402
from sitl.server import Emulator, SitlConfig  # noqa: E402

M = mavlink2
STREAMS = ("GLOBAL_POSITION_INT", "LOCAL_POSITION_NED", "ATTITUDE", "VFR_HUD", "SYS_STATUS",
           "GPS_RAW_INT", "EXTENDED_SYS_STATE", "BATTERY_STATUS")
# A box of four 50 m legs at 10 m and 8 m/s: with takeoff and landing about 60 s simulated.
LEGS_NE_M = ((50.0, 0.0), (50.0, 50.0), (0.0, 50.0), (0.0, 0.0))


def mission(emu: Emulator) -> list[MissionItem]:
    rel = M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    origin = emu.vehicle.origin

    def at(seq, n, e, cmd, alt):
        lat, lon, _ = ned_to_geodetic(n, e, 0.0, origin)
        return MissionItem(seq, rel, cmd, x=round(lat * 1e7), y=round(lon * 1e7), z=alt)

    items = [at(0, 0, 0, M.MAV_CMD_NAV_TAKEOFF, 10.0),
             MissionItem(1, M.MAV_FRAME_MISSION, M.MAV_CMD_DO_CHANGE_SPEED, param1=1, param2=8.0)]
    items += [at(2 + i, n, e, M.MAV_CMD_NAV_WAYPOINT, 10.0) for i, (n, e) in enumerate(LEGS_NE_M)]
    items.append(at(len(items), 0, 0, M.MAV_CMD_NAV_LAND, 0.0))
    if emu.config.autopilot == "ardupilot":
        items = [MissionItem(0, M.MAV_FRAME_GLOBAL, M.MAV_CMD_NAV_WAYPOINT)] + \
            [item.with_seq(item.seq + 1) for item in items]
    return items


def _wait(conn, msg_type: str, timeout_s: float = 10.0, condition=None):
    msg = conn.recv_match(type=msg_type, blocking=True, timeout=timeout_s, condition=condition)
    if msg is None:
        raise SystemExit(f"bench: no {msg_type} within {timeout_s} s")
    return msg


def _command(conn, command: int, *params: float):
    p = list(params) + [0.0] * (7 - len(params))
    conn.mav.command_long_send(1, 1, command, 0, *p)
    return _wait(conn, "COMMAND_ACK", condition=f"COMMAND_ACK.command == {command}")


def run(autopilot: str, speedup: float, rate_hz: float) -> dict:
    config = SitlConfig(autopilot=autopilot, listen="tcp:127.0.0.1:0", speedup=speedup,
                        prearm_delay_s=1.0)
    with Emulator(config) as emu:
        conn = mavutil.mavlink_connection(f"tcp:127.0.0.1:{emu.tcp_port}", source_system=255,
                                          source_component=190, autoreconnect=False)
        conn.wait_heartbeat(timeout=10)
        for name in STREAMS:
            _command(conn, M.MAV_CMD_SET_MESSAGE_INTERVAL, getattr(M, f"MAVLINK_MSG_ID_{name}"),
                     1e6 / rate_hz)
        items = mission(emu)
        conn.mav.mission_count_send(1, 1, len(items), 0)
        while True:
            msg = _wait(conn, ["MISSION_REQUEST", "MISSION_REQUEST_INT", "MISSION_ACK"])
            if msg.get_type() == "MISSION_ACK":
                break
            it = items[msg.seq]
            conn.mav.mission_item_int_send(1, 1, it.seq, it.frame, it.command, it.current,
                                           it.autocontinue, it.param1, it.param2, it.param3,
                                           it.param4, it.x, it.y, it.z, 0)
        while not emu.vehicle.prearm_ok():
            time.sleep(0.01)
        if autopilot == "ardupilot":
            _command(conn, M.MAV_CMD_DO_SET_MODE, 1, ARDUPILOT_MODES["GUIDED"])
        if _command(conn, M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result != M.MAV_RESULT_ACCEPTED:
            raise SystemExit("bench: arming refused")
        sim_start = emu.clock.now()
        wall_start = time.perf_counter()
        _command(conn, M.MAV_CMD_MISSION_START)
        counts: dict[str, int] = {}
        armed_seen = True
        while armed_seen:
            msg = conn.recv_match(blocking=True, timeout=30)
            if msg is None:
                raise SystemExit("bench: telemetry stopped")
            kind = msg.get_type()
            counts[kind] = counts.get(kind, 0) + 1
            if kind == "HEARTBEAT" and not msg.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED:
                armed_seen = False
        wall_s = time.perf_counter() - wall_start
        sim_s = emu.clock.now() - sim_start
        conn.close()
    return {"wall_s": wall_s, "sim_s": sim_s, "counts": counts}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m sitl.bench", description=__doc__.split("\n\n")[0])
    p.add_argument("--autopilot", choices=("ardupilot", "px4"), default="ardupilot")
    p.add_argument("--speedup", type=float, default=50.0)
    p.add_argument("--rate", type=float, default=10.0, help="telemetry rate in Hz (simulated time)")
    args = p.parse_args(argv)
    if args.speedup <= 0 or args.rate <= 0:
        print("bench: --speedup and --rate must be > 0", file=sys.stderr)
        return 2
    result = run(args.autopilot, args.speedup, args.rate)
    position = result["counts"].get("GLOBAL_POSITION_INT", 0)
    print(f"autopilot {args.autopilot}  speedup {args.speedup:g}  telemetry {args.rate:g} Hz sim")
    print(f"mission flown: {result['sim_s']:.1f} s simulated in {result['wall_s']:.2f} s wall "
          f"(x{result['sim_s'] / result['wall_s']:.1f})")
    print(f"messages received: {sum(result['counts'].values())} "
          f"(GLOBAL_POSITION_INT {position} = {position / result['sim_s']:.1f} Hz sim)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
