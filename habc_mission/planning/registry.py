"""The optimiser registry: ``optimise(name, ...)`` builds the named optimiser and runs it with the
shared loop of optimizer.py; ``warm_up()`` loads their compiled kernels.

It lives apart from optimizer.py because it imports every algorithm module, and each of those
imports optimizer.py (the protocol, the run loop and the parameter checks): with the registry in
optimizer.py the optimisers formed an import cycle.
"""
from __future__ import annotations

from functools import cache

import numpy as np

from ..errors import InputError
from . import abc, habc, lahc
from .optimizer import OptimizationResult, check_int, run
from .problem import PathProblem, prepare_obstacles

ALGORITHMS = ("abc", "lahc", "habc")


def optimise(name: str, problem: PathProblem, *, bees: int = 20, cycles: int = 500, lp: float = 0.03,
             rng: np.random.Generator, parameters=None) -> OptimizationResult:
    """Run optimiser ``name`` (abc, lahc, habc) with the paper's settings by default.

    ``parameters`` optionally gives the algorithm's full parameter dataclass; ``bees`` and ``lp``
    then are ignored in favour of its fields.
    """
    if name == "abc":
        optimiser = abc.ABC(parameters or abc.ABCParameters(bees=bees))
    elif name == "lahc":
        per_cycle = 2 * check_int("bees", bees, 2, 100_000)  # the ABC's evaluations per cycle
        optimiser = lahc.LAHC(parameters or lahc.LAHCParameters(), evaluations_per_cycle=per_cycle)
    elif name == "habc":
        optimiser = habc.HABC(parameters or habc.HABCParameters(abc=abc.ABCParameters(bees=bees), lp=lp))
    else:
        raise InputError(f"unknown algorithm {name!r} (valid: {', '.join(ALGORITHMS)})")
    return run(optimiser, problem, cycles=cycles, rng=rng)


@cache
def warm_up() -> None:
    """Load the optimisers' compiled kernels now (numba: ~6 s to compile on the first use after an
    install or an edit, then ~0.5 s to load from the on-disk cache): plan() calls it before its
    timer starts, so Plan.runtime_s is the plan's own. Runs once per process (a process forked
    after it inherits the loaded kernels); both ways of scoring and of drawing LAHC's moves."""
    arrays = prepare_obstacles((), 0.0, (0.0, 0.0), (1.0, 1.0))
    for numpy_scores, draws in ((True, "upfront"), (False, "per_move")):
        problem = PathProblem((0.1, 0.1), (0.9, 0.9), (0.0, 0.0), (1.0, 1.0), 1, arrays, numpy_scores=numpy_scores)
        parameters = habc.HABCParameters(abc=abc.ABCParameters(bees=2),
                                         lahc=lahc.LAHCParameters(refine_iterations=1, draws=draws), lp=1.0)
        run(habc.HABC(parameters), problem, cycles=1, rng=np.random.default_rng(0))
