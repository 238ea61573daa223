"""Fly one pop-up case on the bundled emulator: a zone appears, the mission is swapped in flight.

    python tools/fly_popup.py [--scenario paper] [--case case1] [--autopilot ardupilot|px4]
                              [--at 0.3] [--zone-at 0.5] [--radius 0.35] [--speedup 5] [--seed 1]

A stand-in for the flight pipeline's swap (issue 14) until the rewritten pipeline takes it: plans
the case, uploads and starts the mission, and feeds every GLOBAL_POSITION_INT to
habc_mission.swap.SwapMonitor with a zone event at ``--at`` of the path flown (the zone centred on
the planned path at ``--zone-at`` of it). An Upload action becomes the mission of the new path
(mission/items.py, on the map with the zone), uploaded while in AUTO with MISSION_SET_CURRENT to
its first waypoint, read back and verified (and AUTO again if it had braked); Brake becomes
BRAKE/LOITER. Prints the replan, upload and swap times (vehicle seconds) and the clearance the
track kept from the zone once it could have avoided it; exit 4 if that is below the verify
margin. Keep ``--speedup`` low on a loaded machine: the replan's wall time passes ``--speedup``
times faster for the vehicle, and the replan assumes a 1 s swap latency.
"""
from __future__ import annotations

import argparse
import json
import sys
import threading
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from habc_mission import api  # noqa: E402
from habc_mission.errors import HabcError  # noqa: E402
from habc_mission.events import events_from_dict  # noqa: E402
from habc_mission.frames import geodetic_to_local  # noqa: E402
from habc_mission.link import commands, mission_protocol  # noqa: E402
from habc_mission.link.connection import connect  # noqa: E402
from habc_mission.link import steps  # noqa: E402
from habc_mission.link.client import PymavlinkClient  # noqa: E402
from habc_mission.mission.items import plan_to_mission  # noqa: E402
from habc_mission.planning.plan import PlannerSettings, plan  # noqa: E402
from habc_mission.scenario import bundled_scenarios, load_scenario  # noqa: E402
from habc_mission.swap import Brake, Hold, ReturnHome, SwapMonitor, Upload  # noqa: E402
from habc_mission.verify import default_verify_margin_m  # noqa: E402
from sitl.server import Emulator, SitlConfig  # noqa: E402


class Samples:
    """GLOBAL_POSITION_INT as (vehicle s, x, y, vx, vy) in the map's frame, in arrival order."""

    def __init__(self, client, scenario):
        self.scenario, self.rows, self.seq, self.lock = scenario, [], -1, threading.Lock()
        client.subscribe(["GLOBAL_POSITION_INT", "MISSION_CURRENT"], self._on)

    def _on(self, msg) -> None:
        if msg.get_type() == "MISSION_CURRENT":
            self.seq = msg.seq
        elif msg.lat or msg.lon:
            x, y = geodetic_to_local(msg.lat / 1e7, msg.lon / 1e7, self.scenario.origin)
            with self.lock:  # vx north, vy east in cm/s: local x is east
                self.rows.append((msg.time_boot_ms / 1e3, float(x), float(y), msg.vy / 100.0, msg.vx / 100.0))

    def latest_s(self) -> float:
        with self.lock:
            return self.rows[-1][0]

    def since(self, k: int) -> list:
        with self.lock:
            return self.rows[k:]


def new_mission(base, path, first: int, world, autopilot: str):
    """The mission that flies ``path[first - 1:]`` (from where the new mission takes effect)."""
    waypoints = tuple(tuple(p) for p in path[first - 1:])
    flown = replace(base, waypoints=waypoints, length_m=float(np.sum(np.hypot(*np.diff(waypoints, axis=0).T))),
                    unshortened_length_m=0.0, case=base.case + "-swap")
    return plan_to_mission(flown, world, autopilot=autopilot)


def fly(args) -> int:
    scenario = load_scenario(bundled_scenarios().get(args.scenario, args.scenario))
    base = plan(scenario, args.case, PlannerSettings(), seed=args.seed)
    path = np.asarray(base.waypoints)
    along = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(path, axis=0).T))])
    s = args.zone_at * along[-1]
    centre = [float(np.interp(s, along, path[:, 0])), float(np.interp(s, along, path[:, 1]))]
    events = events_from_dict({"events": [{"at_fraction": args.at, "action": "add", "zone": {
        "name": "popup", "circle": {"center": centre, "radius": args.radius}}}]}, scenario)
    config = SitlConfig(autopilot=args.autopilot, home=api.home_at(scenario, path[0]), speedup=args.speedup,
                        listen="tcp:127.0.0.1:0")
    with Emulator(config) as emulator, connect(f"tcp:127.0.0.1:{emulator.tcp_port}", timeout_s=60) as client:
        mission = plan_to_mission(base, scenario, autopilot=args.autopilot)
        mission_protocol.upload_verified(client, mission.items)
        flight = PymavlinkClient(client)
        flight.request_telemetry()
        samples = Samples(client, scenario)
        monitor = SwapMonitor(scenario, path, events, seed=args.seed)
        steps.start_flight(flight, altitude_m=scenario.flight.altitude_m)
        seen, deadline, braked = 0, time.monotonic() + args.timeout, False
        while time.monotonic() < deadline:
            rows = samples.since(seen)
            seen += len(rows)
            for t, x, y, vx, vy in rows:
                for action in monitor.on_sample(t, (x, y), (vx, vy)):
                    print(f"t={t:6.1f}s {type(action).__name__}: {action.reason}", flush=True)
                    if isinstance(action, Upload):
                        world = replace(scenario, obstacles=scenario.obstacles + tuple(monitor.zones.values()))
                        swapped = new_mission(base, action.path, action.first, world, args.autopilot)
                        # The new first waypoint flagged current, no other: PX4 makes the flagged item
                        # current on upload (mavlink_mission.cpp), and the builder flags seq 0 (takeoff).
                        first_seq = swapped.waypoint_seqs[0]
                        items = [replace(it, current=int(it.seq == first_seq)) for it in swapped.items]
                        try:
                            mission_protocol.upload_verified(client, items)
                            mission_protocol.set_current(client, first_seq)
                            if braked:  # stopped in BRAKE / LOITER: fly the new mission
                                commands.set_mode(client, flight.mission_mode)
                                braked = False
                            monitor.on_upload(True, samples.latest_s())
                        except HabcError as error:
                            print(f"  upload failed: {error}", flush=True)
                            monitor.on_upload(False, samples.latest_s())
                            flight.brake()
                            braked = True
                    elif isinstance(action, (Brake, Hold)):
                        flight.brake()
                        braked = True
                    elif isinstance(action, ReturnHome):
                        flight.return_to_launch()
            if rows and np.hypot(rows[-1][1] - path[-1][0], rows[-1][2] - path[-1][1]) < 0.3 and \
                    np.hypot(rows[-1][3], rows[-1][4]) < 0.1:
                break
            time.sleep(0.02)
        track = samples.since(0)
    t = np.array([r[0] for r in track])
    xy = np.array([r[1:3] for r in track])
    end = xy[-1] if len(xy) else path[0]
    print(f"flown {t[-1] - t[0]:.1f} vehicle s, ended {np.hypot(*(end - path[-1])):.2f} m from the goal; "
          f"{len(monitor.records)} zone event(s)")
    passed = True
    for entry in monitor.report(t, xy, default_verify_margin_m(scenario.margin_m)):
        print({k: (round(v, 3) if isinstance(v, float) else v) for k, v in entry.items()})
        passed = passed and entry.get("passed", True)
    if args.dump:
        Path(args.dump).write_text(json.dumps({
            "planned": path.tolist(), "track": [list(r) for r in track], "flown_path": monitor.path.tolist(),
            "zones": [list(map(list, r.zone.geometry.exterior.coords)) for r in monitor.records]}))
    return 0 if passed else 4


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="paper")
    parser.add_argument("--case", default="case1")
    parser.add_argument("--autopilot", choices=("ardupilot", "px4"), default="ardupilot")
    parser.add_argument("--at", type=float, default=0.1, help="fraction of the path flown when the zone appears")
    parser.add_argument("--zone-at", type=float, default=0.4, help="where on the planned path the zone is")
    parser.add_argument("--radius", type=float, default=0.35)
    parser.add_argument("--speedup", type=float, default=1.0,
                        help="vehicle seconds per wall second; the replan's wall time counts that many times")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--timeout", type=float, default=120.0, help="wall seconds")
    parser.add_argument("--dump", help="write the planned path, the track and the new path here (JSON)")
    return fly(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
