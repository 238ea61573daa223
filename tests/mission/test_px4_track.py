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
from habc_mission.mission.px4_track import px4_corner_speed_m_s, px4_integrator_estimate, px4_track
from habc_mission.replan import first_leg_track, px4_stop_m
from habc_mission.scenario import scenario_from_dict
from sitl.personality import PX4_GAINS
from sitl.physics import Setpoint, State, transition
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


def emulator_track(path: np.ndarray, radius_m: float = 0.2, holds=frozenset(), radii=None) -> np.ndarray:
    """The emulator's PX4 flying ``path`` (x east, y north) at 1 m/s from a takeoff to 2 m, the
    items' param2 ``radius_m`` (``radii``: {path index: param2} where another), a hold of 1 s at
    the path indices ``holds``: its true track (x, y)."""
    radii = radii or {}
    with Emulator(SitlConfig(autopilot="px4", listen=None, speedup=0, prearm_delay_s=0.5)) as emu:
        emu.step(1.0)
        legs = [(float(y), float(x)) for x, y in path]  # north, east
        items = mission_items(emu, legs, alt_m=2.0, speed_m_s=1.0)
        first = next(it.seq for it in items if it.command == M.MAV_CMD_NAV_WAYPOINT)  # the path's start
        items = [replace(it, param2=radii.get(it.seq - first, radius_m), param1=1.0 if it.seq - first in holds else 0.0)
                 if it.command == M.MAV_CMD_NAV_WAYPOINT else it for it in items]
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
    # measured on the emulator's PX4 (Px4Smoother, SIH's drag): 0.17-0.21 m outside; the model (PX4's
    # PositionSmoothing, PX4's gains, SIH's drag) swings 0.001 m narrower to 0.065 m wider
    assert emu_out - 0.005 <= model_out <= emu_out + 0.07, (emu_out, model_out)
    assert model_cut == pytest.approx(emu_cut, abs=0.01)  # and cuts inside only a few centimetres


def test_ardupilots_model_cuts_inside_where_px4_swings_outside():
    path = bend(90.0, 5.0, 1.0, 3.0)
    ardupilot_out, ardupilot_cut = outside_and_cut_m(predicted_track(path, 1.0)[1], path)
    px4_out, px4_cut = outside_and_cut_m(predicted_track(path, 1.0, model=PX4)[1], path)
    assert ardupilot_out < 0.01 and px4_out > 0.12
    assert px4_cut < 0.06 and 4 * px4_cut < ardupilot_cut


def test_a_hold_takes_px4_through_the_corner_but_leaves_its_swing_as_the_emulators():
    # PX4 counts a hold from entering the radius and its velocity integrator, wound up against the
    # drag on the way in, carries the vehicle on past the corner: the emulator's PX4 swings 0.20 m
    # outside a held 90-degree bend (0.21 m without the hold)
    path = bend(90.0, 5.0, 1.0, 3.0)
    held, held_cut = outside_and_cut_m(predicted_track(path, 1.0, stops={1}, model=PX4)[1], path)
    emu_out, emu_cut = outside_and_cut_m(emulator_track(path, holds={1}), path)
    assert held_cut < 0.01 and emu_cut < 0.01
    assert emu_out - 0.005 <= held <= emu_out + 0.07, (emu_out, held)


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


@pytest.mark.xfail(strict=True, reason="since the emulator's PX4 flies PositionSmoothing against SIH's drag, a hold no "
                   "longer stops PX4's swing (its velocity integrator carries it 0.20 m past a held 90-degree bend): "
                   "this bend, 0.02 m from the margin, gets no clear placement and the mission is refused")
def test_px4s_corner_check_holds_the_bend_before_the_wall_and_ardupilots_does_not():
    world = walled_bend_scenario()
    p = np.array(WALLED_PATH)
    ardupilot = check_corners(world, p, speed_m_s=1.0, required_clearance_m=0.19)
    px4 = check_corners(world, p, speed_m_s=1.0, required_clearance_m=0.19, model=PX4)
    assert not any(c.mitigate for c in ardupilot)
    assert [c.index for c in px4 if c.mitigate] == [1]  # the bend the swing comes out of
    assert predicted_clearance_m(world, p, speed_m_s=1.0, model=PX4) < 0.15
    assert predicted_clearance_m(world, p, speed_m_s=1.0, stops={1}, model=PX4) >= 0.19


@pytest.mark.xfail(strict=True, reason="since the emulator's PX4 flies PositionSmoothing against SIH's drag, a hold no "
                   "longer stops PX4's swing (its velocity integrator carries it 0.20 m past a held 90-degree bend): "
                   "this bend, 0.02 m from the margin, gets no clear placement and the mission is refused")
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


def test_px4s_track_keeps_the_verify_margin_and_an_allowance_not_the_whole_margin():
    # PX4's model flies the swing PX4 flies, so what is left for tracking error is the model's fit
    # (corner_cut.PX4_TRACK_ALLOWANCE_M), not half the margin; ArduPilot's keeps the whole margin
    assert TrackModel().required_clearance_m(0.2) == 0.2
    assert TrackModel(autopilot="px4").required_clearance_m(0.2) == pytest.approx(0.15)
    assert TrackModel(autopilot="px4").required_clearance_m(2.0) == pytest.approx(1.05)
    assert TrackModel(autopilot="px4").required_clearance_m(0.05) == pytest.approx(0.05)  # never more than it


def test_a_px4_mission_whose_swing_keeps_the_verify_margin_and_the_allowance_is_flown():
    # paper case2 seed 12: PX4's predicted track comes within 0.14-0.15 m of 'circle' whatever the
    # placement and the holds; keeping the whole margin refused the plan (exit 3), which the
    # faithful PX4 flies clear of the 0.1 m verify margin
    world = pipeline.load("paper")
    plan = pipeline.plan_case(world, "case2", seed=12)
    mission = plan_to_mission(plan, world, autopilot="px4")
    assert 0.14 <= mission.predicted_clearance_m < 0.2


def test_a_px4_hold_takes_the_held_radius_and_stops_at_its_waypoint():
    # PX4 counts a hold from entering the item's radius (mission_block.cpp): at the 0.5 m of PX4
    # missions the emulator's PX4 left a held bend 1 s later still short of it; the held waypoint's
    # param2 is PX4_HELD_RADIUS_M (0.2 m), and the model takes each item's own radius
    path = bend(90.0, 5.0, 3.0)
    model = TrackModel(autopilot="px4", acceptance_radius_m=0.5)
    assert model.held_radius_m == 0.2
    _, wide_cut = outside_and_cut_m(px4_track(path, 1.0, radius_m=0.5, stops={1}).points, path)
    _, held_cut = outside_and_cut_m(predicted_track(path, 1.0, stops={1}, model=model)[1], path)
    _, emu_cut = outside_and_cut_m(emulator_track(path, radius_m=0.5, holds={1}, radii={1: 0.2}), path)
    assert held_cut < wide_cut - 0.05 and abs(held_cut - emu_cut) < 0.03, (wide_cut, held_cut, emu_cut)
    world = pipeline.load("paper")
    mission = plan_to_mission(pipeline.plan_case(world, "case4", settings=pipeline.PlannerSettings(algorithm="exact")),
                              world, autopilot="px4")  # an arc of short legs by 'pentagon': held
    waypoints = [it for it in mission.items if it.command == M.MAV_CMD_NAV_WAYPOINT]
    assert {it.param2 for it in waypoints if it.param1 > 0} == {0.2}
    assert 0.5 in {it.param2 for it in waypoints if it.param1 == 0}


def test_px4_waypoints_between_short_legs_take_the_held_radius():
    # real PX4 1.15.4 SIH without its noise flew this mission (paper case6 seed 1, radius 0.5 m) to
    # 0.032 m from 'ellipse': it took waypoints 5 and 6, 0.69 and 0.64 m apart, each early within
    # the 0.5 m and cut inside both (the emulator and the model: 0.20 m); such waypoints take 0.2 m
    path = np.array([[9.998, 0.0], [9.653, -1.576], [6.426, -1.221], [5.572, -0.466], [5.154, 0.078],
                     [4.545, -0.133], [-2.0, 0.0]])
    model = TrackModel(autopilot="px4", acceptance_radius_m=0.5)
    assert model.item_radii(path) == {3: 0.2, 4: 0.2, 5: 0.2}
    assert model.item_radii(path, stops={1}) == {1: 0.2, 3: 0.2, 4: 0.2, 5: 0.2}
    assert TrackModel().item_radii(path, stops={1}) == {}  # ArduCopter ignores param2
    world = pipeline.load("paper")
    plan = make_plan(path, scenario="paper", case="case6")
    mission = plan_to_mission(plan, world, autopilot="px4", for_time=False)
    radii = [it.param2 for it in mission.items if it.command == M.MAV_CMD_NAV_WAYPOINT]
    assert 0.2 in radii and 0.5 in radii


def test_after_the_takeoff_px4_turns_inside_a_first_bend_close_by_as_the_emulator_does():
    # the end of the takeoff's climb holds PX4's horizontal speed back (PositionSmoothing's velocity
    # target clamped to the slow vertical speed): at a bend 1.2 m after the start it is slow when it
    # switches within the 0.5 m radius and turns inside (paper case6: into the u-block's margin,
    # 0.025 m, where the model from rest at altitude had 0.212 m)
    path = bend(70.0, 1.2, 3.0)
    _, emu_cut = outside_and_cut_m(emulator_track(path, radius_m=0.5), path)
    _, climbing = outside_and_cut_m(px4_track(path, 1.0, radius_m=0.5, climb_m=2.0).points, path)
    _, at_altitude = outside_and_cut_m(px4_track(path, 1.0, radius_m=0.5).points, path)
    assert abs(climbing - emu_cut) < 0.03 and abs(at_altitude - emu_cut) > 0.1, (emu_cut, climbing, at_altitude)
    ground = TrackModel(autopilot="px4", acceptance_radius_m=0.5, takeoff_m=2.0)
    assert np.allclose(predicted_track(path, 1.0, model=ground)[1], px4_track(path, 1.0, radius_m=0.5, climb_m=2.0).points)


def _flown_south_then_east(gains=PX4_GAINS, dt=0.02):
    """The emulator's PX4 vehicle (sitl.physics at PX4's gains, SIH's drag) after 5 s south at
    0.9 m/s and a 1.5 s turn east, its setpoint a point moving at that velocity: (state, the velocity
    integrator estimated from its velocities as the planner sees them in telemetry)."""
    state, sp_n, sp_e, estimate = State(d_m=-2.0, filter_reset=False), 0.0, 0.0, (0.0, 0.0)
    rate = math.radians(90.0) / 1.5
    for k in range(325):
        heading = -math.pi / 2 + rate * min(max(k * dt - 5.0, 0.0), 1.5)  # from east, anticlockwise
        vn, ve = 0.9 * math.sin(heading), 0.9 * math.cos(heading)
        turning = 5.0 <= k * dt < 6.5
        an, ae = (0.9 * rate * math.cos(heading), -0.9 * rate * math.sin(heading)) if turning else (0.0, 0.0)
        sp_n, sp_e = sp_n + vn * dt, sp_e + ve * dt
        state = transition(state, Setpoint(pos=(sp_n, sp_e, -2.0), vel=(vn, ve, 0.0), acc=(an, ae, 0.0)), gains, dt)
        # planner frame: x east, y north
        estimate = px4_integrator_estimate(estimate, (state.ve_m_s, state.vn_m_s), dt)
    return state, estimate


def test_the_integrator_estimate_follows_the_emulators_px4_through_a_turn():
    state, (ix, iy) = _flown_south_then_east()
    assert state.int_n_m_s2 < -0.3  # still pushing south a second after the turn east
    # the estimate ignores how far the vehicle lags its setpoint: within 0.1 m/s^2 here, 0.04 at the
    # swaps of test_inflight's lifted zone
    assert abs(ix - state.int_e_m_s2) < 0.1 and abs(iy - state.int_n_m_s2) < 0.1, (ix, iy, state)


def test_px4s_rejoin_is_flown_with_the_vehicles_integrator_not_from_zero():
    """PX4 keeps its velocity integrator through a mission swap (MulticopterPositionControl.cpp:465-473
    resets it only before takeoff): the rejoin of a vehicle turned east from a southward leg is
    pushed south of the new line, as the emulator flew it (test_inflight's lifted zone on PX4: 0.25-0.27 m
    off the leg, the model from zero 0.14-0.15 m)."""
    path = np.array([[0.0, 0.0], [4.0, 0.0], [6.0, 0.0]])
    velocity = np.array([0.85, 0.0])
    south = (0.3, -0.5)
    kwargs = dict(latency_s=0.0, line_stop_m=px4_stop_m(0.85), model=PX4, cruise_m_s=0.9)
    from_zero = first_leg_track(path, velocity, **kwargs)
    wound_up = first_leg_track(path, velocity, integrator_m_s2=south, **kwargs)
    assert -from_zero[:, 1].min() < 0.05  # no push: on the line
    assert -wound_up[:, 1].min() > 0.15, wound_up[:, 1].min()  # pushed south off it
