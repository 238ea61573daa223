"""The emulator's PX4 mission items (sitl/modes.py AutoMode with PX4's trajectory, Px4Fly): what
ends an item and when, and where the trajectory starts again after a pause."""
from __future__ import annotations

import math
from dataclasses import replace

import pytest

from sitl.server import Emulator, SitlConfig
from sitl.testing import M, mission_items


@pytest.fixture
def emu():
    emulator = Emulator(SitlConfig(autopilot="px4", listen=None, speedup=0, prearm_delay_s=0.5, seed=3))
    with emulator:
        emulator.step(1.0)
        yield emulator


def start(emu, items) -> None:
    v = emu.vehicle
    items = [it.with_seq(i) for i, it in enumerate(items)]
    with emu.lock:
        v.store.replace(M.MAV_MISSION_TYPE_MISSION, items, current_seq=0)
        v.arm()
        v.mission_start()


def test_resume_after_a_pause_starts_the_trajectory_where_the_vehicle_is(emu):
    # PX4's trajectory runs on through the hold (one PositionSmoothing): on DO_PAUSE_CONTINUE 1 it
    # starts from the held vehicle, not from where it was when the pause began
    v = emu.vehicle
    start(emu, mission_items(emu, [(60, 0)], alt_m=10.0, speed_m_s=5.0))
    assert emu.run_until(lambda v: v.state.n_m > 20.0, 60)
    mode = v.mode
    with emu.lock:
        assert mode.pause()
    emu.step(11.0)
    with emu.lock:
        assert mode.resume()
    s = mode.piece.smoother
    assert math.dist(s.pos, v.state.pos) < 0.5
    assert math.hypot(s.vel[0], s.vel[1]) < 0.5  # at rest, as the vehicle is
