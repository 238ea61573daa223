"""The protocol every optimiser implements, the one run loop, and the parameter checks.

An optimiser is an object with ``init(problem, rng) -> state`` and ``step(state) -> state`` (one
cycle). A state exposes ``best`` (decision vector), ``best_cost`` and ``evaluations``; everything
else in it is the optimiser's own. :func:`run` owns termination (a fixed number of cycles, as in the
paper) and the convergence history (best cost after every cycle); an optimiser may also offer
``steps``, several cycles in one call (ABC and HABC: one compiled call until a cycle needs Python). Randomness comes only from the
``numpy.random.Generator`` passed in, so a seed fixes the result.

Parameters live in one frozen dataclass per algorithm (abc.ABCParameters, lahc.LAHCParameters,
habc.HABCParameters), checked on construction with :func:`check_int` / :func:`check_float`, which
raise InputError naming the field and its range. ``registry.optimise(name, ...)`` picks an
optimiser by name.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from ..errors import InputError
from .problem import PathProblem

@dataclass(frozen=True)
class OptimizationResult:
    best: np.ndarray  # decision vector (x1, y1, ..., xn, yn)
    best_cost: float
    convergence: tuple[float, ...]  # best cost after each cycle
    evaluations: int  # candidate solutions scored


class Optimiser(Protocol):
    def init(self, problem: PathProblem, rng: np.random.Generator) -> Any: ...

    def step(self, state: Any) -> Any: ...

    # Optional, for speed: ``steps(state, history) -> (state, cycles run)`` runs 1 to len(history)
    # cycles at once, the same as as many step() calls, writing the best cost after each into
    # ``history`` (a view of run's); run() passes the cycles left, so it still owns termination.


def run(optimiser: Optimiser, problem: PathProblem, *, cycles: int,
        rng: np.random.Generator) -> OptimizationResult:
    """Initialise, then ``cycles`` steps; record the best cost after each."""
    check_int("cycles", cycles, 1, 10_000_000)
    if not isinstance(rng, np.random.Generator):
        raise InputError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
    state = optimiser.init(problem, rng)
    history = np.empty(cycles)
    steps = getattr(optimiser, "steps", None)
    cycle = 0
    while cycle < cycles:
        if steps is None:
            state = optimiser.step(state)
            history[cycle] = state.best_cost
            cycle += 1
        else:
            state, ran = steps(state, history[cycle:])
            cycle += ran
    return OptimizationResult(best=np.array(state.best, dtype=float), best_cost=float(state.best_cost),
                              convergence=tuple(history.tolist()), evaluations=int(state.evaluations))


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
