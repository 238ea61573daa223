"""Upload a mission many times over a lossy link to the emulator and report completion and time.

    python tools/lossy_upload_bench.py --uploads 100 --items 100 --loss 0.25 --duplicate 0.05 --reorder 0.05
    python tools/lossy_upload_bench.py --backend mavsdk --uploads 30 --items 8 --loss 0.2

The emulator (in-process, real-time at --speedup) injects the faults on both directions of its
link (sitl.faults); the client is habc_mission's pymavlink link (upload, download back, compare),
or with --backend mavsdk the MAVSDK one (then it also counts the MissionRaw transfers per upload:
MAVSDK ends one at each INVALID_SEQUENCE ArduPilot answers a doubled item with; --timeout,
--retries and --transfer-timeout are the pymavlink client's and do nothing there).
Uploads alternate between two different missions, so each verified upload proves the new list
replaced the old; after every upload the vehicle's stored list is also checked in-process: it must be
the new mission or, if the upload failed, exactly the one it had before (never a partial one). Prints one line per upload and a summary
(completed, verified, partial, median and worst wall time).
"""
from __future__ import annotations

import argparse
import statistics
import sys
import time

from habc_mission.errors import HabcError
from habc_mission.link import connection, mission_protocol
from habc_mission.link.client import open_client
from habc_mission.link.items import MissionItem
from sitl.faults import FaultConfig, LinkFaultConfig
from sitl.server import Emulator, SitlConfig

M = connection.mavlink2


def make_mission(n_items: int, home: tuple[float, ...], *, variant: int = 0) -> list[MissionItem]:
    """Home (seq 0), takeoff, then waypoints on a small spiral; ``variant`` shifts every position."""
    lat7, lon7 = int(home[0] * 1e7), int(home[1] * 1e7)
    rel = M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    items = [MissionItem(0, M.MAV_FRAME_GLOBAL_INT, M.MAV_CMD_NAV_WAYPOINT, current=1, x=lat7, y=lon7,
                         z=home[2]),
             MissionItem(1, rel, M.MAV_CMD_NAV_TAKEOFF, z=10.0)]
    for seq in range(2, n_items):
        items.append(MissionItem(seq, rel, M.MAV_CMD_NAV_WAYPOINT, param2=1.0,
                                 x=lat7 + 13 * seq + variant * 3, y=lon7 + 7 * seq - variant * 5,
                                 z=10.0 + 0.1 * (seq % 20)))
    return items


def stored(emu) -> list[tuple[int, int, int]]:
    """The vehicle's mission (command, lat, lon per item, home skipped), read in-process."""
    with emu.lock:
        return [(it.command, int(it.x), int(it.y)) for it in emu.vehicle.store.items(0)][1:]


def as_stored(items: list[MissionItem]) -> list[tuple[int, int, int]]:
    return [(it.command, it.x, it.y) for it in items][1:]


def _client(url: str, backend: str):
    if backend == "pymavlink":
        return connection.connect(url, timeout_s=30)
    client = open_client(url, backend="mavsdk", timeout_s=30)
    upload_mission = client.mission_raw.upload_mission
    client.transfers = 0

    def counted(raw):
        client.transfers += 1
        return upload_mission(raw)

    client.mission_raw.upload_mission = counted
    return client


def _upload(client, items, args) -> str:
    if args.backend == "pymavlink":
        return mission_protocol.upload_verified(client, items, timeout_s=args.timeout, retries=args.retries,
                                                transfer_timeout_s=args.transfer_timeout)
    client.transfers = 0
    text = client.upload_verified(items)
    return f"{text} ({client.transfers} MissionRaw transfers)"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--uploads", type=int, default=100)
    p.add_argument("--items", type=int, default=100)
    p.add_argument("--loss", type=float, default=0.25, help="each way")
    p.add_argument("--duplicate", type=float, default=0.05)
    p.add_argument("--reorder", type=float, default=0.05)
    p.add_argument("--latency-ms", type=float, default=0.0, help="simulated ms")
    p.add_argument("--jitter-ms", type=float, default=0.0)
    p.add_argument("--corrupt", type=float, default=0.0)
    p.add_argument("--speedup", type=float, default=20.0)
    p.add_argument("--timeout", type=float, default=0.05, help="client wall seconds per step")
    p.add_argument("--retries", type=int, default=15, help="client retries per step")
    p.add_argument("--transfer-timeout", type=float, default=None, metavar="S",
                   help="client limit on a whole upload (default none)")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--autopilot", choices=["ardupilot", "px4"], default="ardupilot")
    p.add_argument("--backend", choices=["pymavlink", "mavsdk"], default="pymavlink")
    p.add_argument("--preload", action="store_true",
                   help="first put a mission on the vehicle over a clean link (to show a failed upload keeps it)")
    args = p.parse_args(argv)
    faults = FaultConfig(loss=args.loss, duplicate=args.duplicate, reorder=args.reorder,
                         latency_ms=args.latency_ms, jitter_ms=args.jitter_ms, corrupt=args.corrupt)
    config = SitlConfig(listen="tcp:127.0.0.1:0", speedup=args.speedup, prearm_delay_s=1.0,
                        seed=args.seed, faults=faults, autopilot=args.autopilot)
    missions = [make_mission(args.items, config.home, variant=v) for v in (0, 1)]
    times, verified, partial, failures = [], 0, 0, []
    with Emulator(config) as emu:
        with _client(f"tcp:127.0.0.1:{emu.tcp_port}", args.backend) as client:
            if args.preload:  # a mission on the vehicle before the lossy uploads, sent over a clean link
                with emu.lock:
                    emu.faults.set(LinkFaultConfig())
                print(f"preload: {_upload(client, missions[1], args)}", flush=True)
                with emu.lock:
                    emu.faults.set(LinkFaultConfig(faults, faults, args.seed))
            for k in range(args.uploads):
                items = missions[k % 2]
                before = stored(emu)
                start = time.monotonic()
                try:
                    text = _upload(client, items, args)
                    ok = True
                except HabcError as error:
                    text, ok = f"FAILED: {error}", False
                    failures.append(text)
                elapsed = time.monotonic() - start
                times.append(elapsed)
                after = stored(emu)
                on_vehicle = after == as_stored(items)
                if not on_vehicle and after != before:  # neither the new list nor the one it had
                    partial += 1
                verified += ok and on_vehicle
                print(f"upload {k + 1:3d}: {elapsed:6.2f} s  {text}"
                      f"{'' if on_vehicle else '  (vehicle does not hold it)'}", flush=True)
        stats = emu.faults.stats()
    print(f"\n{args.uploads} uploads of {args.items} items, faults each way: {faults}")
    print(f"link frames: {stats}")
    print(f"completed and verified: {verified}/{args.uploads}; partial missions on the vehicle: {partial}; "
          f"failed: {len(failures)}")
    print(f"wall time per upload+verify: median {statistics.median(times):.2f} s, worst {max(times):.2f} s, "
          f"best {min(times):.2f} s (client timeout {args.timeout:g} s x {args.retries} retries, "
          f"emulator speedup {args.speedup:g})")
    return 0 if verified == args.uploads and partial == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
