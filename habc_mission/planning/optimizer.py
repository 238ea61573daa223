"""The protocol every optimiser implements, the one run loop, and ``optimise(name, ...)``.

An optimiser is an object with ``init(problem, rng) -> state`` and ``step(state) -> state`` (one
cycle). A state exposes ``best`` (decision vector), ``best_cost`` and ``evaluations``; everything
else in it is the optimiser's own. :func:`run` owns termination (a fixed number of cycles, as in the
paper) and the convergence history (best cost after every cycle). Randomness comes only from the
``numpy.random.Generator`` passed in, so a seed fixes the result.

Parameters live in one frozen dataclass per algorithm (abc.ABCParameters, lahc.LAHCParameters,
habc.HABCParameters), checked on construction with :func:`check_int` / :func:`check_float`, which
raise InputError naming the field and its range.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from ..errors import InputError
from .problem import PathProblem

ALGORITHMS = ("abc", "lahc", "habc")


@dataclass(frozen=True)
class OptimizationResult:
    best: np.ndarray  # decision vector (x1, y1, ..., xn, yn)
    best_cost: float
    convergence: tuple[float, ...]  # best cost after each cycle
    evaluations: int  # candidate solutions scored


class Optimiser(Protocol):
    def init(self, problem: PathProblem, rng: np.random.Generator) -> Any: ...

    def step(self, state: Any) -> Any: ...


def run(optimiser: Optimiser, problem: PathProblem, *, cycles: int,
        rng: np.random.Generator) -> OptimizationResult:
    """Initialise, then ``cycles`` steps; record the best cost after each."""
    check_int("cycles", cycles, 1, 10_000_000)
    if not isinstance(rng, np.random.Generator):
        raise InputError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
    state = optimiser.init(problem, rng)
    history = [0.0] * cycles
    for cycle in range(cycles):
        state = optimiser.step(state)
        history[cycle] = float(state.best_cost)
    return OptimizationResult(best=np.array(state.best, dtype=float), best_cost=float(state.best_cost),
                              convergence=tuple(history), evaluations=int(state.evaluations))


def optimise(name: str, problem: PathProblem, *, bees: int = 20, cycles: int = 500, lp: float = 0.03,
             rng: np.random.Generator, parameters=None) -> OptimizationResult:
    """Run optimiser ``name`` (abc, lahc, habc) with the paper's settings by default.

    ``parameters`` optionally gives the algorithm's full parameter dataclass; ``bees`` and ``lp``
    then are ignored in favour of its fields.
    """
    from . import abc, habc, lahc  # the algorithm modules import this one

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


def check_int(field: str, value, low: int, high: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not low <= value <= high:
        raise InputError(f"{field} must be an integer in {low}..{high}, got {value!r}")
    return int(value)


def check_float(field: str, value, low: float, high: float, *, low_open: bool = False) -> float:
    ok = (not isinstance(value, bool) and isinstance(value, (int, float, np.floating))
          and math.isfinite(value) and (low < value if low_open else low <= value) and value <= high)
    if not ok:
        bracket = "(" if low_open else "["
        raise InputError(f"{field} must be a number in {bracket}{low}, {high}], got {value!r}")
    return float(value)


def check_choice(field: str, value, choices: tuple[str, ...]) -> str:
    if value not in choices:
        raise InputError(f"{field} must be one of {', '.join(choices)}, got {value!r}")
    return value


def warm_up() -> None:
    """Load the optimisers' compiled kernels now (numba: ~6 s to compile on the first use after an
    install or an edit, then ~0.5 s to load from the on-disk cache): plan() calls it before its
    timer starts, so Plan.runtime_s is the plan's own. Idempotent and ~1 ms once done."""
    from . import abc, habc, lahc
    from .problem import PathProblem, prepare_obstacles

    arrays = prepare_obstacles((), 0.0, (0.0, 0.0), (1.0, 1.0))
    problem = PathProblem((0.1, 0.1), (0.9, 0.9), (0.0, 0.0), (1.0, 1.0), 1, arrays)
    rng = np.random.default_rng(0)
    parameters = habc.HABCParameters(abc=abc.ABCParameters(bees=2), lahc=lahc.LAHCParameters(refine_iterations=1),
                                     lp=1.0)
    run(habc.HABC(parameters), problem, cycles=1, rng=rng)
