"""Peer planners from OMPL (the Open Motion Planning Library, Sucan, Moll and Kavraki, IEEE Robotics
& Automation Magazine 19(4), 2012; PyPI package ``ompl``, extra ``peers``): RRT* (Karaman and
Frazzoli, IJRR 2011), Informed RRT* (Gammell et al., IROS 2014) and BIT* (Gammell et al., ICRA 2015).

Each gets a wall-time budget per plan (the bench gives HABC's median), plans in the 2-D bounds
with the obstacles inflated by the margin as the invalid region, and minimises path length.
Motions are checked exactly, one shapely segment test each (the same test as
``geometry.path_is_clear``, touching counts), instead of OMPL's sampling at a resolution through a
Python callback per sample, which at these budgets left most runs without a solution. The path
is judged again by ``geometry.path_is_clear``. Runs end on wall time, so unlike ours they do not
repeat exactly for a seed.
"""
from __future__ import annotations

import atexit
import os
import time

import numpy as np

from ..errors import InputError
from ..scenario import Scenario

PLANNERS = {"rrtstar": "RRTstar", "informed_rrtstar": "InformedRRTstar", "bitstar": "BITstar"}
_seeded = False


def require_ompl():
    """The ``ompl`` module, or InputError naming the extra to install."""
    try:
        import ompl  # noqa: F401
        from ompl import base, geometric, util
    except ImportError as error:
        raise InputError("OMPL is not installed (pip install -e '.[peers]'); "
                         f"the peer planners need it ({error})") from error
    return base, geometric, util


def plan_peer(scenario: Scenario, case_id: str, algorithm: str, *, margin_m: float,
              time_limit_s: float, seed: int):
    """One OMPL plan as a ``Plan`` (no shortcut pass; the bench applies ours when asked)."""
    from ..geometry import min_clearance_m, obstacle_field, path_is_clear, path_length_m
    from ..planning.plan import Plan

    ob, og, ou = require_ompl()
    _quiet(ou, seed)
    case = scenario.case(case_id)
    blocked = obstacle_field(scenario, margin_m).blocked
    import shapely

    space = ob.RealVectorStateSpace(2)
    bounds = ob.RealVectorBounds(2)
    for axis in (0, 1):
        bounds.setLow(axis, float(scenario.bounds_min[axis]))
        bounds.setHigh(axis, float(scenario.bounds_max[axis]))
    space.setBounds(bounds)
    setup = og.SimpleSetup(space)
    setup.setStateValidityChecker(lambda s: not shapely.intersects_xy(blocked, s[0], s[1]))
    info = setup.getSpaceInformation()
    validator = _segment_validator(ob, info, blocked)
    info.setMotionValidator(validator)
    start, goal = space.allocState(), space.allocState()
    start[0], start[1] = case.start
    goal[0], goal[1] = case.goal
    setup.setStartAndGoalStates(start, goal)
    setup.setOptimizationObjective(ob.PathLengthOptimizationObjective(info))
    setup.setPlanner(getattr(og, PLANNERS[algorithm])(info))
    began = time.perf_counter()
    solved = setup.solve(float(time_limit_s))
    runtime = time.perf_counter() - began
    if solved and setup.haveExactSolutionPath():
        path = setup.getSolutionPath()
        points = np.array([[path.getState(i)[0], path.getState(i)[1]]
                           for i in range(path.getStateCount())], dtype=float)
        reason = "" if path_is_clear(scenario, points, margin_m) else \
            "the OMPL path is not clear under exact geometry"
    else:
        points = np.array([case.start, case.goal], dtype=float)
        reason = f"{algorithm} found no exact solution in {time_limit_s:.3f} s"
    length = path_length_m(points)
    return Plan(scenario=scenario.name, case=case.id, algorithm=algorithm, seed=seed,
                waypoints=tuple((float(x), float(y)) for x, y in points), length_m=length,
                min_clearance_m=float(min_clearance_m(scenario, points)), feasible=not reason,
                runtime_s=runtime, convergence=(), margin_m=margin_m, shortcut=False,
                unshortened_length_m=length, reason=reason)


def _segment_validator(ob, info, blocked):
    """An OMPL MotionValidator that tests the straight segment exactly against ``blocked``."""
    import shapely

    class SegmentValidator(ob.MotionValidator):
        def checkMotion(self, a, b, *last_valid):
            segment = shapely.LineString([(a[0], a[1]), (b[0], b[1])])
            return not shapely.intersects(blocked, segment)

    return SegmentValidator(info)


def _quiet(ou, seed: int) -> None:
    """Once per process: seed OMPL, silence its log, and its bindings' false leak report at exit."""
    global _seeded
    if _seeded:
        return
    _seeded = True
    ou.setLogLevel(ou.LogLevel.LOG_NONE)
    ou.RNG.setSeed(int(seed % (2 ** 31 - 1)) or 1)
    atexit.register(_silence_stderr)


def _silence_stderr() -> None:
    """nanobind prints a reference-leak report for OMPL's bindings when the interpreter ends;
    atexit handlers run before it, so point stderr at /dev/null then."""
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, 2)
