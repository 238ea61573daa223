"""Late acceptance hill climbing (LAHC): E. K. Burke and Y. Bykov, "The late acceptance
hill-climbing heuristic", European Journal of Operational Research 258(1), 2017; Algorithm 1 of the
HABC paper.

A history of the last ``history`` costs f_0..f_{L_h-1}, all set to the initial cost. Iteration i
draws a neighbour X' = NS(X), v = i mod L_h (Eq. 9), and accepts X' if f(X') <= f_v or
f(X') <= f(X); then f_v = f(X). The best solution seen, X*, is returned.

Neighbourhood NS: ``neighbours`` random one-waypoint moves of X are scored and the cheapest is the
neighbour (a sampled best-of-B neighbourhood). A move picks a waypoint w uniformly and either (with
probability ``pull``) moves it a log-uniform fraction in [0.001, 1] of the way to the midpoint of its
two neighbours (half of these moves: string tightening, it shortens a path) or to one of them (a
slide along the path, which lets spare waypoints drift to where the path bends), or adds a
Gaussian step whose scale is log-uniform in [step_min_m, step_max_m] (fine and coarse moves in the
same run). The moves are drawn from the Generator at once for a call (or in blocks of
``draw_block`` iterations, see :func:`iterate`) and the loop runs compiled
(:meth:`PathProblem.late_acceptance`); with ``draws="per_move"`` (not the paper's set-up: the same
moves, other numbers) the compiled loop draws each move itself when it makes it, and only the
numbers that move uses (:meth:`PathProblem.late_acceptance_drawn`): about 4.4 draws per move
instead of 7, none for iterations a stop by ``patience`` leaves out, and no Python per block.

Usable standalone (algorithm "lahc": a spread random start, ``evaluations_per_cycle`` neighbours
per cycle of the shared loop) and as a refiner (:func:`refine`, used by HABC).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .optimizer import check_choice, check_float, check_int
from .problem import LOG_MIN_FRACTION, PathProblem, Scored

DRAWS = ("upfront", "per_move")


@dataclass(frozen=True)
class LAHCParameters:
    history: int = 10  # L_h
    neighbours: int = 12  # moves scored per iteration (best-of-B neighbourhood)
    pull: float = 0.3  # probability of a pull or slide move (else a Gaussian step)
    step_min_m: float = 0.001
    step_max_m: float = 1.0
    refine_iterations: int = 300  # iterations per refinement when HABC calls refine()
    patience: int = 1_000_000_000  # stop a call after this many iterations without a new best X*
    draw_block: int | None = None  # iterations whose moves are drawn at once; None = all of a call's
    # (the paper's set-up: seeded runs repeat only with the same draws in the same order)
    draws: str = "upfront"  # "upfront": drawn in Python as draw_block says; "per_move": in the kernel

    def __post_init__(self):
        check_int("history", self.history, 1, 1_000_000)
        check_int("neighbours", self.neighbours, 1, 100_000)
        check_float("pull", self.pull, 0.0, 1.0)
        check_float("step_min_m", self.step_min_m, 0.0, 1e6, low_open=True)
        check_float("step_max_m", self.step_max_m, self.step_min_m, 1e6)
        check_int("refine_iterations", self.refine_iterations, 1, 10_000_000)
        check_int("patience", self.patience, 1, 1_000_000_000)
        if self.draw_block is not None:
            check_int("draw_block", self.draw_block, 1, 10_000_000)
        check_choice("draws", self.draws, DRAWS)


@dataclass
class LAHCState:
    problem: PathProblem
    rng: np.random.Generator
    parameters: LAHCParameters
    current: Scored  # one row, X
    best_scored: Scored  # one row, X* with its terms as the moves computed them
    best_cost: float
    costs: np.ndarray  # the history f_0..f_{L_h - 1}
    iteration: int
    evaluations: int

    @property
    def best(self) -> np.ndarray:
        return self.best_scored.x[0].copy()


def start(problem: PathProblem, solution: Scored, parameters: LAHCParameters,
          rng: np.random.Generator) -> LAHCState:
    """An LAHC state at ``solution`` (a one-row Scored, copied)."""
    current = solution.take([0])
    cost = float(current.cost[0])
    return LAHCState(problem, rng, parameters, current, current.take([0]), cost,
                     np.full(parameters.history, cost), 0, 0)


def iterate(state: LAHCState, iterations: int) -> LAHCState:
    """Algorithm 1 for ``iterations`` more iterations, or until ``patience`` iterations in a row
    bring no new X*: the moves are drawn here, all at once or in blocks of ``draw_block``
    iterations, and the loop itself runs compiled (PathProblem.late_acceptance). Why blocks: a
    refinement that stops after ``patience`` iterations (in plan()'s guided runs most do, after 60
    of 300) would otherwise draw the moves of every iteration it never runs, which costs about as
    much as running them."""
    p = state.parameters
    if p.draws == "per_move":
        state.best_cost, state.iteration, done, _ = state.problem.late_acceptance_drawn(
            state.current, state.costs, state.iteration, state.rng, iterations, p.neighbours, p.pull,
            p.step_min_m, p.step_max_m, state.best_scored, p.patience)
        state.evaluations += done * p.neighbours
        return state
    left, since = iterations, 0
    while left > 0 and since < p.patience:
        block = min(left, p.draw_block or left)
        done, since = _iterate_block(state, block, since)
        left -= block
        if done < block:  # stopped by the patience
            break
    return state


def _iterate_block(state: LAHCState, iterations: int, since: int) -> tuple[int, int]:
    """One block of moves drawn and run; (iterations run, iterations since X* last improved)."""
    problem, rng, p = state.problem, state.rng, state.parameters
    b = p.neighbours
    # Per move: the waypoint (u[0]); a pull move (u[1] < pull) goes towards the neighbours'
    # midpoint for half of them (u[2] < 0.5), else slides towards the previous / next point (a
    # quarter each); the kernel reads them, so only the draws happen here.
    u = rng.random((3, iterations, b))
    fraction = np.exp(rng.uniform(LOG_MIN_FRACTION, 0.0, (iterations, b)))
    scale = np.exp(rng.uniform(math.log(p.step_min_m), math.log(p.step_max_m), (iterations, b)))
    normal = rng.standard_normal((2, iterations, b))
    state.best_cost, state.iteration, done, since = problem.late_acceptance(
        state.current, state.costs, state.iteration, u, p.pull, fraction, scale, normal,
        state.best_scored, p.patience, since)
    state.evaluations += done * b
    return done, since


def refine(problem: PathProblem, solution: Scored, parameters: LAHCParameters, rng: np.random.Generator,
           iterations: int | None = None) -> tuple[Scored, int]:
    """LAHC from ``solution`` (one row) for ``iterations`` (default parameters.refine_iterations);
    returns (X* as a one-row Scored, evaluations used): scored again from scratch where the
    problem keeps numpy's scores (PathProblem.numpy_scores), else with the terms the moves gave it."""
    state = iterate(start(problem, solution, parameters, rng),
                    parameters.refine_iterations if iterations is None else iterations)
    if problem.numpy_scores:
        return problem.score(state.best[None, :]), state.evaluations
    return state.best_scored, state.evaluations


class LAHC:
    """Standalone LAHC (protocol of optimizer.py): one cycle = enough iterations for
    ``evaluations_per_cycle`` neighbours (the ABC's 2 x bees per cycle, for a fair budget)."""

    def __init__(self, parameters: LAHCParameters = LAHCParameters(), *, evaluations_per_cycle: int = 40):
        self.parameters = parameters
        per_cycle = check_int("evaluations_per_cycle", evaluations_per_cycle, 1, 10_000_000)
        self.iterations_per_cycle = max(1, -(-per_cycle // parameters.neighbours))

    def init(self, problem: PathProblem, rng: np.random.Generator) -> LAHCState:
        state = start(problem, problem.score(problem.spread_colony(1, rng)), self.parameters, rng)
        state.evaluations = 1
        return state

    def step(self, state: LAHCState) -> LAHCState:
        return iterate(state, self.iterations_per_cycle)
