"""Artificial bee colony (ABC): D. Karaboga, "An idea based on honey bee swarm for numerical
optimization", Technical Report TR06, Erciyes University, 2005; as written in the HABC paper's
section 3.2 (Eq. 3-8).

One cycle, each phase vectorised over the whole colony (all candidates built at once, one scoring
call, greedy selection by mask):

- employed bees: for every source i, one random dimension j, a partner k != i and
  phi ~ U(-1, 1): v_ij = x_ij + phi (x_ij - x_kj) (Eq. 5), clipped to the bounds; v replaces x_i
  if it costs less (greedy);
- onlookers: SN onlookers pick sources by roulette on Eq. (7) probabilities of Eq. (6) fitness and
  search them with Eq. (8) (= Eq. 5). All onlookers of a cycle draw from the colony as it stood
  after the employed phase; a source picked by several keeps the best improving candidate;
- scouts: the source with most trials without improvement, if above ``limit``, is replaced by a
  new random source (Eq. 4, or the spread initialisation, see ``initialisation``).

``trials`` counts failed attempts per source (reset on improvement). The best source ever seen is
kept apart, so a scout never loses it.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .optimizer import check_choice, check_int
from .problem import PathProblem, Scored, fitness, onlooker_probabilities

INITIALISATIONS = ("spread", "uniform")


@dataclass(frozen=True)
class ABCParameters:
    bees: int = 20  # food sources SN (= employed bees = onlookers)
    limit: int = 60  # trials without improvement before a source is abandoned
    initialisation: str = "spread"  # "uniform" = Eq. (4); "spread" = problem.spread_colony

    def __post_init__(self):
        check_int("bees", self.bees, 2, 100_000)
        check_int("limit", self.limit, 1, 10_000_000)
        check_choice("initialisation", self.initialisation, INITIALISATIONS)


@dataclass
class ABCState:
    problem: PathProblem
    rng: np.random.Generator
    colony: Scored
    trials: np.ndarray
    best: np.ndarray
    best_cost: float
    evaluations: int


def new_sources(problem: PathProblem, count: int, initialisation: str, rng: np.random.Generator) -> np.ndarray:
    if initialisation == "uniform":
        return problem.uniform_colony(count, rng)
    return problem.spread_colony(count, rng)


class ABC:
    """The ABC optimiser (protocol of optimizer.py)."""

    def __init__(self, parameters: ABCParameters = ABCParameters()):
        self.parameters = parameters

    def init(self, problem: PathProblem, rng: np.random.Generator) -> ABCState:
        sn = self.parameters.bees
        colony = problem.score(new_sources(problem, sn, self.parameters.initialisation, rng))
        b = int(np.argmin(colony.cost))
        return ABCState(problem, rng, colony, np.zeros(sn, dtype=np.int64), colony.x[b].copy(),
                        float(colony.cost[b]), sn)

    def step(self, state: ABCState) -> ABCState:
        self.employed_phase(state)
        self.onlooker_phase(state)
        remember_best(state)
        self.scout_phase(state)
        return state

    def employed_phase(self, state: ABCState) -> None:
        sn = self.parameters.bees
        rows = np.arange(sn)
        proposal, better = search(state, rows)
        chosen = np.flatnonzero(better)
        state.problem.accept(state.colony, proposal, chosen)
        state.trials += 1
        state.trials[chosen] = 0

    def onlooker_phase(self, state: ABCState) -> None:
        sn = self.parameters.bees
        cumulative = np.cumsum(onlooker_probabilities(fitness(state.colony.cost)))
        rows = np.minimum(np.searchsorted(cumulative, state.rng.random(sn) * cumulative[-1]), sn - 1)
        proposal, better = search(state, rows)
        improving = np.flatnonzero(better)
        if improving.size:
            order = improving[np.argsort(proposal.cost[improving], kind="stable")]
            _, first = np.unique(rows[order], return_index=True)
            chosen = order[first]
            state.problem.accept(state.colony, proposal, chosen)
        else:
            chosen = improving
        state.trials += np.bincount(rows[~better], minlength=sn)
        state.trials[rows[chosen]] = 0

    def scout_phase(self, state: ABCState) -> None:
        s = int(np.argmax(state.trials))
        if state.trials[s] > self.parameters.limit:
            fresh = state.problem.score(new_sources(state.problem, 1, self.parameters.initialisation, state.rng))
            state.colony.put([s], fresh)
            state.trials[s] = 0
            state.evaluations += 1
            remember_best(state)


def search(state: ABCState, rows: np.ndarray):
    """Eq. (5)/(8) for sources ``rows``: one random dimension, a random partner k != i."""
    problem, colony = state.problem, state.colony
    sn = colony.cost.shape[0]
    m = rows.shape[0]
    u = state.rng.random((3, m))
    j = (u[0] * problem.dimension).astype(np.intp)
    k = (u[1] * (sn - 1)).astype(np.intp)
    k += rows + 1
    k %= sn
    stride = 2 * (problem.waypoints + 2)  # floats per row of colony.z
    flat = colony.z.view(np.float64).reshape(-1)
    j2 = j + 2
    xij = flat.take(rows * stride + j2)
    v = xij + (2.0 * u[2] - 1.0) * (xij - flat.take(k * stride + j2))
    axis = j & 1
    v = np.minimum(np.maximum(v, problem.lower.take(axis)), problem.upper.take(axis))
    w = j >> 1
    point = colony.z.reshape(-1).take(rows * (problem.waypoints + 2) + w + 1) + (v - xij) * _UNIT.take(axis)
    bound = colony.cost.take(rows)
    proposal = problem.propose(colony, rows, w, point, bound)
    state.evaluations += m
    return proposal, proposal.cost < bound


_UNIT = np.array([1.0, 1.0j])


def remember_best(state) -> None:
    colony = state.colony
    b = int(np.argmin(colony.cost))
    if colony.cost[b] < state.best_cost:
        state.best_cost = float(colony.cost[b])
        state.best = colony.x[b].copy()
