"""Hybrid ABC (HABC): the HABC paper's Algorithm 2, ABC (abc.py) with LAHC (lahc.py) local search.

Each cycle runs one ABC cycle (employed, onlookers, scouts; :meth:`abc.ABC.step`); then, with
probability ``lp`` (the paper's 3 %), LAHC (:func:`lahc.refine`) refines the colony's best food
source for ``lahc.refine_iterations`` iterations and the refined solution X* rejoins the colony in
that source's own slot (Algorithm 2: x_best = LAHC(x_best)), its trial counter reset. LAHC returns
the best solution it saw, so the refined source is never worse than before. The sources the
employed bees and onlookers later pair with it (Eq. 5) then spread the improvement.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from . import abc, lahc
from .optimizer import check_float
from .problem import PathProblem


@dataclass(frozen=True)
class HABCParameters:
    abc: abc.ABCParameters = field(default_factory=abc.ABCParameters)
    lahc: lahc.LAHCParameters = field(default_factory=lahc.LAHCParameters)
    lp: float = 0.03  # probability per cycle of refining the best food source

    def __post_init__(self):
        if not isinstance(self.abc, abc.ABCParameters):
            raise TypeError("abc must be an ABCParameters")
        if not isinstance(self.lahc, lahc.LAHCParameters):
            raise TypeError("lahc must be a LAHCParameters")
        check_float("lp", self.lp, 0.0, 1.0)


@dataclass
class HABCState:
    abc: abc.ABCState
    refinements: int = 0

    @property
    def best(self) -> np.ndarray:
        return self.abc.best

    @property
    def best_cost(self) -> float:
        return self.abc.best_cost

    @property
    def evaluations(self) -> int:
        return self.abc.evaluations


class HABC:
    """The HABC optimiser (protocol of optimizer.py)."""

    def __init__(self, parameters: HABCParameters = HABCParameters()):
        self.parameters = parameters
        self.bees = abc.ABC(parameters.abc)

    def init(self, problem: PathProblem, rng: np.random.Generator) -> HABCState:
        return HABCState(self.bees.init(problem, rng))

    def step(self, state: HABCState) -> HABCState:
        s = state.abc
        self.bees.step(s)
        if s.rng.random() < self.parameters.lp:
            self.refine(state)
        return state

    def steps(self, state: HABCState, history: np.ndarray) -> tuple[HABCState, int]:
        """As many step() calls as ``history`` has room for: the ABC cycles run compiled up to the
        first with a scout or a refinement (abc.ABC.cycles), which this call then does; where the
        scouts run compiled too and LAHC draws its moves per move (plan()'s default mode), every
        cycle and refinement in one compiled call instead (PathProblem.habc_cycles)."""
        s = state.abc
        vias = self.bees.compiled_scout_vias(s.problem)
        refiner = self.parameters.lahc
        if vias and refiner.draws == "per_move":
            p = self.bees.parameters
            s.best_cost, used, refinements = s.problem.habc_cycles(
                s.colony, s.trials, s.rng, p.selection == "feasibility", p.keep_best, p.limit, vias,
                self.parameters.lp, refiner.history, refiner.refine_iterations, refiner.neighbours, refiner.pull,
                refiner.step_min_m, refiner.step_max_m, refiner.patience, s.best, s.best_cost, history)
            s.evaluations += used
            state.refinements += refinements
            return state, len(history)
        ran, refine = self.bees.cycles(s, history, self.parameters.lp)
        if refine is None:  # the last cycle had a scout; its refinement draw comes after it
            refine = s.rng.random() < self.parameters.lp
        if refine:
            self.refine(state)
        history[ran - 1] = s.best_cost
        return state, ran

    def refine(self, state: HABCState) -> None:
        """LAHC on the colony's cheapest source, in its slot (Algorithm 2: x_best = LAHC(x_best))."""
        s = state.abc
        b = int(np.argmin(s.colony.cost))
        refined, used = lahc.refine(s.problem, s.colony.row(b), self.parameters.lahc, s.rng)  # refine copies it
        s.colony.put([b], refined)
        s.trials[b] = 0
        s.evaluations += used
        abc.remember_best(s)
        state.refinements += 1
