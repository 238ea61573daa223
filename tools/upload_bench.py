"""Upload the same mission with our pymavlink client and with MAVSDK's MissionRaw, side by side.

    python tools/upload_bench.py --items 500 --repeat 5 [--autopilot ardupilot] [--connect CONN]

Without --connect, the bundled emulator runs in-process at speed-up 1 (real time), one instance per
client so neither sees the other's traffic. Prints the median, best and worst wall time of an upload
(MISSION_COUNT to the final MISSION_ACK, no read-back) for each client and their ratio.
"""
from __future__ import annotations

import argparse
import statistics
import sys
import time

from habc_mission.link import connection, mission_protocol
from habc_mission.link.mavsdk_client import MavsdkClient
from habc_mission.link.items import MissionItem
from sitl.server import Emulator, SitlConfig

M = connection.mavlink2
HOME = (-35.363262, 149.165237, 584.0, 0.0)


def mission(n_items: int, variant: int) -> list[MissionItem]:
    lat7, lon7 = round(HOME[0] * 1e7), round(HOME[1] * 1e7)
    rel = M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    items = [MissionItem(0, M.MAV_FRAME_GLOBAL_INT, M.MAV_CMD_NAV_WAYPOINT, current=1, x=lat7, y=lon7, z=HOME[2]),
             MissionItem(1, rel, M.MAV_CMD_NAV_TAKEOFF, x=lat7, y=lon7, z=10.0)]
    items += [MissionItem(seq, rel, M.MAV_CMD_NAV_WAYPOINT, x=lat7 + 11 * seq + variant, y=lon7 + 7 * seq, z=10.0)
              for seq in range(2, n_items)]
    return items


def time_uploads(upload, n_items: int, repeat: int) -> list[float]:
    times = []
    for k in range(repeat):
        items = mission(n_items, k)
        start = time.perf_counter()
        upload(items)
        times.append(time.perf_counter() - start)
    return times


def bench(conn_str: str, backend: str, n_items: int, repeat: int) -> list[float]:
    if backend == "pymavlink":
        with connection.connect(conn_str, timeout_s=10.0) as client:
            return time_uploads(lambda items: mission_protocol.upload(client, items), n_items, repeat)
    client = MavsdkClient.connect(conn_str, timeout_s=10.0)
    try:
        return time_uploads(client.upload, n_items, repeat)
    finally:
        client.close()


def summary(name: str, times: list[float]) -> str:
    return (f"{name:9s} median {statistics.median(times):.3f} s  best {min(times):.3f} s  "
            f"worst {max(times):.3f} s  ({len(times)} uploads)")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--items", type=int, default=500)
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--autopilot", choices=("ardupilot", "px4"), default="ardupilot")
    parser.add_argument("--connect", metavar="CONN", help="a running vehicle instead of the emulator")
    args = parser.parse_args(argv)
    results = {}
    for backend in ("pymavlink", "mavsdk"):
        if args.connect:
            results[backend] = bench(args.connect, backend, args.items, args.repeat)
            continue
        config = SitlConfig(autopilot=args.autopilot, home=HOME, speedup=1.0, listen="tcp:127.0.0.1:0")
        with Emulator(config) as emulator:
            results[backend] = bench(f"tcp:127.0.0.1:{emulator.tcp_port}", backend, args.items, args.repeat)
    print(f"{args.items} items, {args.autopilot}")
    for backend, times in results.items():
        print(summary(backend, times))
    ratio = statistics.median(results["pymavlink"]) / statistics.median(results["mavsdk"])
    print(f"ours / MAVSDK: {ratio:.2f}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
