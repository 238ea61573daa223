"""PX4's corner model (mission.px4_track) and its use by the mission's corner checks: PX4 swings
outside a bend (corner speed, switch at the acceptance radius), where ArduPilot's model cuts inside."""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from habc_mission import pipeline
from habc_mission.errors import InputError
from habc_mission.mission.corner_cut import TrackModel, check_corners, predicted_clearance_m, predicted_track
from habc_mission.mission.items import plan_to_mission
from habc_mission.mission.px4_track import px4_corner_speed_m_s, px4_track
from habc_mission.scenario import scenario_from_dict
from sitl.server import Emulator, SitlConfig
from sitl.testing import M, mission_items

from .cases import CMAC, make_plan

PX4 = TrackModel(autopilot="px4", acceptance_radius_m=0.2)


def bend(turn_deg: float, before_m: float, after_m: float, then_m: float = 0.0) -> np.ndarray:
    """(0, 0) east to (before_m, 0), then ``after_m`` turned left by ``turn_deg`` (and ``then_m``
    on straight)."""
    h = math.radians(turn_deg)
    corner, u = np.array([before_m, 0.0]), np.array([math.cos(h), math.sin(h)])
    points = [np.zeros(2), corner, corner + after_m * u]
    if then_m:
        points.append(points[-1] + then_m * u)
    return np.array(points)


def outside_and_cut_m(track: np.ndarray, path: np.ndarray) -> tuple[float, float]:
    """How far ``track`` swings outside the leg after the corner path[1] (on its line, up to 0.2 m
    before its end), and its closest approach to that corner."""
    corner, after = path[1], path[2]
    u = (after - corner) / np.hypot(*(after - corner))
    inside = np.array([-u[1], u[0]])  # left of the leg: the turns here are to the left
    rel = track - corner
    along, off = rel @ u, rel @ inside
    end = float(np.hypot(*(path[-1] - corner))) - 0.2
    window = (along > -0.3) & (along < end)
    return max(0.0, -float(off[window].min())), float(np.hypot(*rel.T).min())


def emulator_track(path: np.ndarray, radius_m: float = 0.2) -> np.ndarray:
    """The emulator's PX4 flying ``path`` (x east, y north) at 1 m/s, the items' param2 ``radius_m``:
    its true track (x, y)."""
    with Emulator(SitlConfig(autopilot="px4", listen=None, speedup=0, prearm_delay_s=0.5)) as emu:
        emu.step(1.0)
        legs = [(float(y), float(x)) for x, y in path]  # north, east
        items = [replace(it, param2=radius_m) if it.command == M.MAV_CMD_NAV_WAYPOINT else it
                 for it in mission_items(emu, legs, alt_m=2.0, speed_m_s=1.0)]
        v = emu.vehicle
        with emu.lock:
            v.store.replace(M.MAV_MISSION_TYPE_MISSION, items, current_seq=0)
            v.set_mode("AUTO.MISSION")
            v.arm()
        assert emu.run_until(lambda v: not v.armed and v.now() > 5.0, 300)
        return np.array([(r[5], r[4]) for r in v.truth_track])


def test_px4s_corner_speed_is_its_turn_formula():
    # sqrt(MPC_XY_TRAJ_P MPC_ACC_HOR R tan(alpha / 2)) (TrajMath.hpp), as the emulator's PX4 has it
    square = bend(90.0, 5.0, 5.0)
    assert px4_corner_speed_m_s(*square, cruise_m_s=1.0, radius_m=0.2) == pytest.approx(math.sqrt(0.5 * 3 * 0.2))
    assert px4_corner_speed_m_s(*bend(0.0, 5.0, 5.0), cruise_m_s=1.0, radius_m=0.2) == 1.0
    assert px4_corner_speed_m_s(*bend(90.0, 5.0, 0.1), cruise_m_s=1.0, radius_m=0.2) == 0.0  # next leg < R


@pytest.mark.parametrize("turn_deg, after_m, then_m", [(45.0, 1.0, 3.0), (90.0, 1.0, 3.0), (90.0, 5.0, 0.0),
                                                       (120.0, 1.5, 3.0), (60.0, 2.0, 0.0)])
def test_the_model_swings_outside_a_bend_as_the_emulators_px4_does_and_not_less(turn_deg, after_m, then_m):
    path = bend(turn_deg, 5.0, after_m, then_m)
    model_out, model_cut = outside_and_cut_m(px4_track(path, 1.0, radius_m=0.2).points, path)
    emu_out, emu_cut = outside_and_cut_m(emulator_track(path), path)
    # measured on the emulator: 0.06-0.18 m outside; the model at PX4's own gains (MPC_XY_P 0.95,
    # MPC_XY_VEL_P_ACC 1.8, the emulator's 1 and 2) swings up to ~0.04 m wider
    assert emu_out <= model_out <= emu_out + 0.05, (emu_out, model_out)
    assert model_cut == pytest.approx(emu_cut, abs=0.01)  # and cuts inside only a few centimetres


def test_ardupilots_model_cuts_inside_where_px4_swings_outside():
    path = bend(90.0, 5.0, 1.0, 3.0)
    ardupilot_out, ardupilot_cut = outside_and_cut_m(predicted_track(path, 1.0)[1], path)
    px4_out, px4_cut = outside_and_cut_m(predicted_track(path, 1.0, model=PX4)[1], path)
    assert ardupilot_out < 0.01 and px4_out > 0.12
    assert px4_cut < 0.06 < 2 * px4_cut < ardupilot_cut


def test_a_hold_stops_px4s_swing():
    path = bend(90.0, 5.0, 1.0, 3.0)
    held, _ = outside_and_cut_m(predicted_track(path, 1.0, stops={1}, model=PX4)[1], path)
    assert held < 0.03


def walled_bend_scenario():
    """East along y = 0 to (4, 0), north 1.2 m, then north-west away; a wall 0.22 m east of the
    north leg (the planning margin 0.2 m): PX4's swing out of the bend reaches into its margin."""
    return scenario_from_dict({
        "name": "walled", "origin": {"lat": CMAC.lat_deg, "lon": CMAC.lon_deg, "alt": CMAC.alt_m},
        "bounds": {"min": [-2.0, -3.0], "max": [8.0, 6.0]},
        "flight": {"altitude": 2.0, "speed": 1.0, "margin": 0.2, "acceptance_radius": 0.2},
        "obstacles": [{"name": "wall", "polygon": [[4.22, 0.3], [6.0, 0.3], [6.0, 1.0], [4.22, 1.0]]}],
        "cases": [{"id": "a", "start": [0.0, 0.0], "goal": [2.0, 3.0]}],
    })


WALLED_PATH = [(0.0, 0.0), (4.0, 0.0), (4.0, 1.2), (2.0, 3.0)]


def test_px4s_corner_check_holds_the_bend_before_the_wall_and_ardupilots_does_not():
    world = walled_bend_scenario()
    p = np.array(WALLED_PATH)
    ardupilot = check_corners(world, p, speed_m_s=1.0, required_clearance_m=0.19)
    px4 = check_corners(world, p, speed_m_s=1.0, required_clearance_m=0.19, model=PX4)
    assert not any(c.mitigate for c in ardupilot)
    assert [c.index for c in px4 if c.mitigate] == [1]  # the bend the swing comes out of
    assert predicted_clearance_m(world, p, speed_m_s=1.0, model=PX4) < 0.15
    assert predicted_clearance_m(world, p, speed_m_s=1.0, stops={1}, model=PX4) >= 0.19


def test_the_mission_for_px4_uses_px4s_corner_model():
    world = walled_bend_scenario()
    plan = make_plan(WALLED_PATH, scenario="walled")
    px4 = plan_to_mission(plan, world, autopilot="px4")
    ardupilot = plan_to_mission(plan, world, autopilot="ardupilot")
    assert px4.predicted_clearance_m >= 0.19 and ardupilot.predicted_clearance_m >= 0.19
    assert px4.holds and not ardupilot.holds
    # the hold is on the item (param1) of the bend PX4 swings out of
    held = [it for it in px4.items if it.command == M.MAV_CMD_NAV_WAYPOINT and it.param1 > 0]
    assert len(held) == len(px4.holds)


@pytest.mark.parametrize("kwargs", [{"autopilot": "inav"}, {"autopilot": "px4", "acceptance_radius_m": 0.0},
                                    {"autopilot": "px4", "acceptance_radius_m": float("nan")}])
def test_a_track_model_is_checked_on_construction(kwargs):
    with pytest.raises(InputError):
        TrackModel(**kwargs)


def test_px4s_hold_goes_to_the_bend_whose_leg_comes_too_close_however_far_along_it():
    # Paper case8 (seed 18) as the mission placed it: PX4 flies the 2.3 m leg after waypoint 2 on
    # the line from where it switched there, a centimetre inside the planned one at its far end, by
    # the pentagon. A hold at the waypoint nearest that point (3, the leg's end) leaves it there
    # and the mission was refused; the hold at the bend the leg starts at takes it back onto the line.
    world = pipeline.load("paper")
    path = np.array([[2.0, -3.5], [3.229, -3.062], [3.698, -0.602], [5.374, 1.036], [5.975, 3.215],
                     [7.785, 3.291], [8.0, 1.5]])
    checks = check_corners(world, path, speed_m_s=1.0, required_clearance_m=0.19, model=PX4)
    holds = {c.index for c in checks if c.mitigate}
    assert holds == {2}
    assert predicted_clearance_m(world, path, speed_m_s=1.0, stops={3}, model=PX4) < 0.19
    assert predicted_clearance_m(world, path, speed_m_s=1.0, stops=holds, model=PX4) >= 0.19
