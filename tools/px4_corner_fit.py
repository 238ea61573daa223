"""PX4's corner model (habc_mission.mission.px4_track) against the bundled emulator's PX4 on one bend.

    python tools/px4_corner_fit.py [--radius 0.2] [--workers 2]

Flies the emulator's PX4 (no link, as fast as it computes) through a grid of bends at 1 m/s: 5 m
east, then a turn of 15-150 degrees onto a leg of 0.5-5 m, landing at its end or flying on 3 m
straight; the items' acceptance radius ``--radius``. Prints per bend how far the true track swings
outside the leg after the bend (on its line, to 0.2 m before the end) and how close it comes to
the corner waypoint, on the emulator and in the model, and the model's differences over the grid.
"""
from __future__ import annotations

import argparse
import math
import sys
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from habc_mission.mission.px4_track import px4_track  # noqa: E402
from sitl.server import Emulator, SitlConfig  # noqa: E402
from sitl.testing import M, mission_items  # noqa: E402

TURNS_DEG = (15, 30, 45, 60, 90, 120, 150)
AFTER_M = (0.5, 1.0, 2.0, 5.0)
THEN_M = (0.0, 3.0)


def bend(turn_deg: float, after_m: float, then_m: float) -> np.ndarray:
    """(x east, y north): 5 m east, then ``after_m`` turned left by ``turn_deg``, ``then_m`` on."""
    h = math.radians(turn_deg)
    corner, u = np.array([5.0, 0.0]), np.array([math.cos(h), math.sin(h)])
    points = [np.zeros(2), corner, corner + after_m * u]
    if then_m:
        points.append(points[-1] + then_m * u)
    return np.array(points)


def swing_and_distance_m(track: np.ndarray, path: np.ndarray) -> tuple[float, float]:
    corner, after = path[1], path[2]
    u = (after - corner) / np.hypot(*(after - corner))
    rel = track - corner
    along, off = rel @ u, rel @ np.array([-u[1], u[0]])
    window = (along > -0.3) & (along < float(np.hypot(*(path[-1] - corner))) - 0.2)
    return max(0.0, -float(off[window].min())), float(np.hypot(*rel.T).min())


def emulator_track(job) -> np.ndarray:
    path, radius_m = job
    with Emulator(SitlConfig(autopilot="px4", listen=None, speedup=0, prearm_delay_s=0.5)) as emu:
        emu.step(1.0)
        items = [replace(it, param2=radius_m) if it.command == M.MAV_CMD_NAV_WAYPOINT else it
                 for it in mission_items(emu, [(float(y), float(x)) for x, y in path], alt_m=2.0, speed_m_s=1.0)]
        v = emu.vehicle
        with emu.lock:
            v.store.replace(M.MAV_MISSION_TYPE_MISSION, items, current_seq=0)
            v.set_mode("AUTO.MISSION")
            v.arm()
        emu.run_until(lambda v: not v.armed and v.now() > 5.0, 300)
        return np.array([(r[5], r[4]) for r in v.truth_track])


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--radius", type=float, default=0.2, help="the items' acceptance radius (param2), m")
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args(argv)
    grid = [(t, a, n) for t in TURNS_DEG for a in AFTER_M for n in THEN_M]
    paths = [bend(*g) for g in grid]
    with ProcessPoolExecutor(args.workers) as pool:
        flown = list(pool.map(emulator_track, [(p, args.radius) for p in paths]))
    swing, distance = [], []
    print(f"radius {args.radius:g} m, 1 m/s: turn, next leg, on after it: swing outside / distance from the "
          "corner, emulator -> model (m)")
    for (turn, after, then), path, track in zip(grid, paths, flown):
        emu = swing_and_distance_m(track, path)
        model = swing_and_distance_m(px4_track(path, 1.0, radius_m=args.radius).points, path)
        swing.append(model[0] - emu[0])
        distance.append(model[1] - emu[1])
        print(f"  {turn:3d} deg  {after:3.1f} m  {then:3.1f} m:  swing {emu[0]:.3f} -> {model[0]:.3f}  "
              f"distance {emu[1]:.3f} -> {model[1]:.3f}")
    swing, distance = np.array(swing), np.array(distance)
    print(f"{len(grid)} bends: model swing - emulator's: min {swing.min():+.3f} median {np.median(swing):+.3f} "
          f"max {swing.max():+.3f} m; distance from the corner: min {distance.min():+.3f} max {distance.max():+.3f} m")
    return 0


if __name__ == "__main__":
    sys.exit(main())
