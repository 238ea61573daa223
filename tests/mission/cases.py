"""Shared map and plan builders for the mission tests."""
from __future__ import annotations

import numpy as np

from habc_mission.planning.plan import Plan
from habc_mission.scenario import Origin, scenario_from_dict

CMAC = Origin(-35.363261, 149.165230, 584.0)
PATH = [(-1.0, -1.0), (5.0, -1.0), (5.0, 5.0)]  # far enough from the block: no holds


def square_scenario(*, speed=1.0, margin=0.2, acceptance=0.2):
    """One 2 m square obstacle at x, y in [0, 2]; bounds -5..10."""
    return scenario_from_dict({
        "name": "square", "origin": {"lat": CMAC.lat_deg, "lon": CMAC.lon_deg, "alt": CMAC.alt_m},
        "bounds": {"min": [-5.0, -5.0], "max": [10.0, 10.0]},
        "flight": {"altitude": 3.0, "speed": speed, "margin": margin, "acceptance_radius": acceptance},
        "obstacles": [{"name": "block", "polygon": [[0, 0], [2, 0], [2, 2], [0, 2]]}],
        "cases": [{"id": "a", "start": [-1.0, -1.0], "goal": [5.0, 5.0]}],
    })


def make_plan(waypoints, *, scenario="square", case="a", margin=0.2, feasible=True) -> Plan:
    p = np.asarray(waypoints, float)
    length = float(np.sum(np.hypot(*np.diff(p, axis=0).T)))
    return Plan(scenario=scenario, case=case, algorithm="test", seed=0,
                waypoints=tuple(map(tuple, p)), length_m=length, min_clearance_m=margin,
                feasible=feasible, runtime_s=0.0, convergence=(), margin_m=margin, shortcut=False,
                unshortened_length_m=length)


def sharp_bend(turn_towards_block: bool):
    """East along y = -0.21 (0.21 m south of the block) to the corner (2.21, -0.21), then north
    past the block's east side (towards it) or south (away)."""
    after = (2.21, 4.0) if turn_towards_block else (2.21, -4.0)
    return [(-2.0, -0.21), (2.21, -0.21), after]


def hemmed_scenario():
    """The square block and a post just outside the corner of ``sharp_bend(True)`` (0.212 m
    diagonally from it): the corner cannot move outward without the path touching the post's
    inflated margin."""
    return scenario_from_dict({
        "name": "hemmed", "origin": {"lat": CMAC.lat_deg, "lon": CMAC.lon_deg, "alt": CMAC.alt_m},
        "bounds": {"min": [-5.0, -5.0], "max": [10.0, 10.0]},
        "flight": {"altitude": 3.0, "speed": 1.0, "margin": 0.2, "acceptance_radius": 0.2},
        "obstacles": [{"name": "block", "polygon": [[0, 0], [2, 0], [2, 2], [0, 2]]},
                      {"name": "post", "polygon": [[2.36, -0.6], [2.6, -0.6], [2.6, -0.36], [2.36, -0.36]]}],
        "cases": [{"id": "a", "start": [-2.0, -0.21], "goal": [2.21, 4.0]}],
    })
