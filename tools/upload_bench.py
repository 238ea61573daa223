"""Upload the same mission with our pymavlink client and with MAVSDK's MissionRaw, side by side.

    python tools/upload_bench.py --items 500 --rounds 5 [--autopilot ardupilot] [--connect CONN] [--together]

Without --connect, the bundled emulator runs in-process at speed-up 1 (real time); with it, a
running vehicle (e.g. ``habc-sitl --speedup 1`` in its own process). The two clients take turns:
each round connects one client, uploads once to warm up, times ``--per-round`` uploads, closes, then
the same for the other, so a machine whose load changes slows both alike. With --together both stay
connected and take turns upload by upload (who goes first alternating), closer still in time.
Prints the median, best and worst wall time of an upload (MISSION_COUNT to the final MISSION_ACK,
no read-back) per client, the CPU time of this process per upload (all its threads: MAVSDK 4 runs
its C++ core in-process, no mavsdk_server), the ratio of the medians, and the load average before
and after; with --together also the median of each round's ratio.
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from contextlib import contextmanager

from habc_mission.link import connection, mission_protocol
from habc_mission.link.items import MissionItem
from habc_mission.link.mavsdk_client import MavsdkClient
from sitl.server import Emulator, SitlConfig

M = connection.mavlink2
HOME = (-35.363262, 149.165237, 584.0, 0.0)
BACKENDS = ("pymavlink", "mavsdk")


def mission(n_items: int, variant: int) -> list[MissionItem]:
    lat7, lon7 = round(HOME[0] * 1e7), round(HOME[1] * 1e7)
    rel = M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    items = [MissionItem(0, M.MAV_FRAME_GLOBAL_INT, M.MAV_CMD_NAV_WAYPOINT, current=1, x=lat7, y=lon7, z=HOME[2]),
             MissionItem(1, rel, M.MAV_CMD_NAV_TAKEOFF, x=lat7, y=lon7, z=10.0)]
    items += [MissionItem(seq, rel, M.MAV_CMD_NAV_WAYPOINT, x=lat7 + 11 * seq + variant, y=lon7 + 7 * seq, z=10.0)
              for seq in range(2, n_items)]
    return items


@contextmanager
def uploader(conn_str: str, backend: str):
    """upload(items) of one client, connected for the duration."""
    if backend == "pymavlink":
        with connection.connect(conn_str, timeout_s=10.0) as client:
            yield lambda items: mission_protocol.upload(client, items)
        return
    with MavsdkClient.connect(conn_str, timeout_s=10.0) as client:
        yield client.upload


def round_of(conn_str: str, backend: str, n_items: int, uploads: int, variant: int) -> list[tuple[float, float]]:
    """(wall s, process CPU s) of each timed upload of one connection."""
    times = []
    with uploader(conn_str, backend) as upload:
        upload(mission(n_items, variant))  # warm-up: the first transfer of a connection is not timed
        for k in range(uploads):
            items = mission(n_items, variant + k + 1)
            wall, cpu = time.perf_counter(), time.process_time()
            upload(items)
            times.append((time.perf_counter() - wall, time.process_time() - cpu))
    return times


def together(conn_str: str, n_items: int, rounds: int) -> dict[str, list[tuple[float, float]]]:
    """Both clients connected at once, one warm-up each, then each round one upload by each in
    turn, which goes first alternating: neighbouring uploads share the machine's load of the moment."""
    results: dict[str, list] = {backend: [] for backend in BACKENDS}
    with uploader(conn_str, BACKENDS[0]) as first, uploader(conn_str, BACKENDS[1]) as second:
        uploads = dict(zip(BACKENDS, (first, second)))
        for backend, upload in uploads.items():
            upload(mission(n_items, 0))
        for r in range(rounds):
            for backend in BACKENDS if r % 2 == 0 else BACKENDS[::-1]:
                items = mission(n_items, r + 1)
                wall, cpu = time.perf_counter(), time.process_time()
                uploads[backend](items)
                results[backend].append((time.perf_counter() - wall, time.process_time() - cpu))
    return results


def summary(name: str, times: list[tuple[float, float]]) -> str:
    wall = [t for t, _ in times]
    return (f"{name:9s} median {statistics.median(wall):.3f} s  best {min(wall):.3f} s  worst {max(wall):.3f} s  "
            f"CPU median {statistics.median(c for _, c in times):.3f} s  ({len(times)} uploads)")


@contextmanager
def vehicle(args):
    if args.connect:
        yield args.connect
        return
    config = SitlConfig(autopilot=args.autopilot, home=HOME, speedup=1.0, listen="tcp:127.0.0.1:0")
    with Emulator(config) as emulator:
        yield f"tcp:127.0.0.1:{emulator.tcp_port}"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--items", type=int, default=500)
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--per-round", type=int, default=2, help="timed uploads per connection")
    parser.add_argument("--autopilot", choices=("ardupilot", "px4"), default="ardupilot")
    parser.add_argument("--connect", metavar="CONN", help="a running vehicle instead of the in-process emulator")
    parser.add_argument("--together", action="store_true",
                        help="both clients connected at once, uploads alternating one by one (--rounds uploads each)")
    args = parser.parse_args(argv)
    results: dict[str, list] = {backend: [] for backend in BACKENDS}
    load_before = os.getloadavg()[0]
    with vehicle(args) as conn_str:
        if args.together:
            results = together(conn_str, args.items, args.rounds)
        for r in range(0 if args.together else args.rounds):
            for backend in BACKENDS:
                results[backend] += round_of(conn_str, backend, args.items, args.per_round, 10 * r)
    print(f"{args.items} items, {args.autopilot}{' at ' + args.connect if args.connect else ''}"
          f"{', together' if args.together else ''}")
    for backend, times in results.items():
        print(summary(backend, times))
    ratio = statistics.median(t for t, _ in results["pymavlink"]) / statistics.median(t for t, _ in results["mavsdk"])
    print(f"ours / MAVSDK: {ratio:.2f}x  (load average {load_before:.2f} before, {os.getloadavg()[0]:.2f} after)")
    if args.together:  # the uploads of a round ran back to back: their ratio is least touched by drift
        pairs = [ours / theirs for (ours, _), (theirs, _) in zip(results["pymavlink"], results["mavsdk"])]
        print(f"median of the {len(pairs)} rounds' ratios: {statistics.median(pairs):.2f}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
