"""PX4's run-on after a mission swap, against real PX4 1.15.4 SIH swaps.

The fixtures are two runs of `tools/measure_swap.py --autopilot px4 --speedup 1 --leg-m 10 --side-m 5
--speed-m-s 1 --radius-m 0.2 --every-s 0.25 --watch-s 10|4 --tlog RAW` (session 11, load 1.9-2.9),
trimmed with `--trim RAW --fixture tests/data/traces/px4-swap-N.tlog`: A 10 m north at 1 m/s, half-way
the mission with B (N5, E-5) uploaded as the same item. Real PX4 goes on along its old velocity into a
jerk-limited stop (mission_base.cpp:137-141 resets the triplets, FlightTaskAuto.cpp:60-71 keeps the
one PositionSmoothing): 0.48 m from 0.82 m/s and 0.72 m from 0.99 m/s along that velocity, counted from
the vehicle's MISSION_ACK. The run-on varies from run to run with the setpoint's state at the swap (its speed 1.05
and 1.19 m/s there, still accelerating, against the estimate's 0.82 and 0.99), so the test compares
the run-on per unit speed (seconds of the old velocity) with the recorded range.
"""
from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import pytest
from pymavlink import mavutil

from sitl.server import Emulator, SitlConfig
from sitl.testing import LockstepGcs, M, mission_items

pytestmark = pytest.mark.timeout(120)
TRACES = Path(__file__).resolve().parent.parent / "data" / "traces"
REAL_SWAPS = ("px4-swap-1.tlog", "px4-swap-2.tlog")
GCS_SYSID = 255
A, B = (10.0, 0.0), (5.0, -5.0)
RADIUS_M = 0.2
WATCH_S = 2.0  # both real runs stopped within 1.0 s of the ack


def _run_on_m(track, start, velocity) -> float:
    """The farthest ``track`` point (north, east) got from ``start`` along ``velocity``'s direction."""
    speed = math.hypot(*velocity)
    return max(((n - start[0]) * velocity[0] + (e - start[1]) * velocity[1]) / speed for n, e in track)


def real_run_on(path: Path) -> tuple[float, float]:
    """(speed m/s at the vehicle's MISSION_ACK of the swap's upload, metres on along that velocity
    within WATCH_S), from LOCAL_POSITION_NED placed by its arrival."""
    log = mavutil.mavlink_connection(str(path))
    counts, rows, ack_wall = 0, [], None
    while (msg := log.recv_match(type=["MISSION_COUNT", "MISSION_ACK", "LOCAL_POSITION_NED"])) is not None:
        kind = msg.get_type()
        if kind == "MISSION_COUNT" and msg.get_srcSystem() == GCS_SYSID:
            counts += 1
        elif kind == "MISSION_ACK" and msg.get_srcSystem() != GCS_SYSID and counts and ack_wall is None:
            ack_wall = msg._timestamp  # the fixture holds one upload of ours: the swap's
        elif kind == "LOCAL_POSITION_NED":
            rows.append((msg._timestamp, msg.x, msg.y, msg.vx, msg.vy))
    assert ack_wall is not None, f"{path.name}: no acknowledged swap"
    at = min(rows, key=lambda row: abs(row[0] - ack_wall))
    after = [(n, e) for t, n, e, _, _ in rows if ack_wall <= t <= ack_wall + WATCH_S]
    return math.hypot(at[3], at[4]), _run_on_m(after, at[1:3], at[3:5])


def _with_radius(items):
    return [replace(it, param2=RADIUS_M) if it.command == M.MAV_CMD_NAV_WAYPOINT else it for it in items]


def emulator_run_on() -> tuple[float, float]:
    """The same swap on the emulator's PX4 in lockstep: (speed at the accepted upload, metres on)."""
    emu = Emulator(SitlConfig(autopilot="px4", listen="tcp:127.0.0.1:0", speedup=0, prearm_delay_s=1.0,
                              seed=3)).start()
    gcs = LockstepGcs(emu)
    try:
        gcs.step(1.5)
        assert gcs.upload(_with_radius(mission_items(emu, [A, (0.0, 0.0)], speed_m_s=1.0))) == M.MAV_MISSION_ACCEPTED
        assert gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED
        gcs.command(M.MAV_CMD_MISSION_START)
        gcs.fly_until(lambda v: v.store.current_seq == 2 and v.state.n_m > A[0] / 2, 90)
        swapped = [replace(it, current=0) for it in _with_radius(mission_items(emu, [B, (0.0, 0.0)], speed_m_s=1.0))]
        assert gcs.upload(swapped) == M.MAV_MISSION_ACCEPTED
        s = emu.vehicle.state
        start, velocity = (s.n_m, s.e_m), (s.vn_m_s, s.ve_m_s)
        track = []
        for _ in range(round(WATCH_S / 0.1)):
            gcs.step(0.1, 0.1)
            track.append((emu.vehicle.state.n_m, emu.vehicle.state.e_m))
        return math.hypot(*velocity), _run_on_m(track, start, velocity)
    finally:
        gcs.close()
        emu.stop()


def test_the_fixtures_hold_the_recorded_run_ons():
    # What the docstring cites, read from the fixtures (the tool's own read-out said the same).
    runs = sorted(real_run_on(TRACES / name) for name in REAL_SWAPS)
    assert [round(speed, 2) for speed, _ in runs] == [0.82, 0.99]
    assert [round(on_m, 2) for _, on_m in runs] == [0.48, 0.72]


def test_px4_runs_on_after_a_swap_as_long_per_unit_speed_as_real_px4():
    # Seconds of the old velocity flown on after the swap: real 0.58 and 0.72 s; the emulator's lies
    # between them (0.62 m from 0.97 m/s, 0.64 s, in session 11). A stop that began at once, without
    # PX4's carried-on smoothing, or one that ran on longer first, falls outside.
    real_s = [on_m / speed for speed, on_m in (real_run_on(TRACES / name) for name in REAL_SWAPS)]
    speed, on_m = emulator_run_on()
    assert 0.8 <= speed <= 1.05, speed  # the same swap: flying its 1 m/s leg
    assert min(real_s) <= on_m / speed <= max(real_s), (on_m / speed, real_s, on_m, speed)
