"""Artificial bee colony (ABC): D. Karaboga, "An idea based on honey bee swarm for numerical
optimization", Technical Report TR06, Erciyes University, 2005; as written in the HABC paper's
section 3.2 (Eq. 3-8).

One cycle:

- employed bees: for every source i, one random dimension j, a partner k != i and
  phi ~ U(-1, 1): v_ij = x_ij + phi (x_ij - x_kj) (Eq. 5), clipped to the bounds; v replaces x_i
  if it costs less (greedy selection), else source i counts one more trial;
- onlookers: SN onlookers pick sources by roulette (Eq. 8) on the Eq. (7) probabilities of the
  Eq. (6) fitness, computed once after the employed phase, and search them the same way;
- scouts: the source with most trials, if above ``limit``, is replaced by a new random source
  (Eq. 4, or the spread initialisation, see ``initialisation``); with ``keep_best`` (not the
  paper's) the cheapest source is never the one abandoned, so a guided start is refined, not lost.

The initial sources are random (Eq. 4 or spread), except that up to ``guided_share`` of them may
come from ``problem.guides`` (roadmap.py: paths along the distinct ways around the obstacles).

The employed and onlooker phases run as one compiled call per cycle
(:meth:`PathProblem.abc_cycle`): each phase draws its random numbers as one block from the
Generator, then scores every candidate incrementally and applies the greedy selection bee after
bee, in the order of Karaboga's reference code (a bee sees the sources as the bees before it left
them). The best source ever seen is kept apart, so a scout never loses it. Under
optimizer.run the cycles go further in one compiled call (:meth:`ABC.steps`,
:meth:`PathProblem.abc_cycles`): the kernel draws each cycle's block from the Generator itself
(numba uses numpy's bit generator, so the same numbers) and runs cycle after cycle until one has
a scout due (or, under HABC, a refinement), which Python then does; the results are those of
step() after step(), and a plan skips ~15 us of Python per cycle. Where the problem scores as the
compiled moves do (``PathProblem.numpy_scores`` False, plan()'s default mode) and new sources are
spread ones, the scouts run in that compiled call too (the same draws and the same scores as
:meth:`ABC.scout_phase`), so HABC returns to Python only for its refinements and ABC not at all.

``selection="feasibility"`` (not the paper's; default "cost") replaces the greedy test on f by Deb's
rules as in Karaboga and Akay's constrained ABC (2011): lower penalty E first, then shorter. It
finds clear paths more often on maze-like maps, at the price of longer ones; so does ``vias=3``
(initial paths through up to 3 random via points). On the bundled slalom "zigzag" (HABC, 10
seeds) the defaults find a clear path for 3 seeds, ``selection="feasibility"`` for 6, both options
together for 9 (12 % above the optimum). On the bundled warehouse (5 cases, 6 seeds)
``selection="feasibility"`` alone cuts the worst mean excess over the optimum from 4.0 % to 0.6 %.
On the paper's cases it does a little worse (worst case 2.0 % instead of 1.1 % over 10 seeds) and
``vias=3`` clearly worse (3.4 %), so the defaults stay the paper's selection and one via point;
plan() uses both options for its restart runs (planning/plan.py, step 2), which only run when the
first run's path is not clear.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from .optimizer import check_choice, check_float, check_int
from .problem import PathProblem, Scored

INITIALISATIONS = ("spread", "uniform")
SELECTIONS = ("cost", "feasibility")


@dataclass(frozen=True)
class ABCParameters:
    bees: int = 20  # food sources SN (= employed bees = onlookers)
    limit: int = 60  # trials without improvement before a source is abandoned
    initialisation: str = "spread"  # "uniform" = Eq. (4); "spread" = problem.spread_colony
    vias: int = 1  # "spread": up to this many random via points per initial path
    selection: str = "cost"  # greedy selection on f (paper); "feasibility": Deb's rules on (E, L)
    guided_share: float = 0.5  # at most this share of the initial sources from problem.guides
    keep_best: bool = False  # True: the scouts never abandon the colony's cheapest source (elitism)

    def __post_init__(self):
        check_int("bees", self.bees, 2, 100_000)
        check_int("limit", self.limit, 1, 10_000_000)
        check_choice("initialisation", self.initialisation, INITIALISATIONS)
        check_choice("selection", self.selection, SELECTIONS)
        check_int("vias", self.vias, 1, 100)
        check_float("guided_share", self.guided_share, 0.0, 1.0)
        if not isinstance(self.keep_best, bool):
            raise InputError(f"keep_best must be True or False, got {self.keep_best!r}")


@dataclass
class ABCState:
    problem: PathProblem
    rng: np.random.Generator
    colony: Scored
    trials: np.ndarray
    best: np.ndarray
    best_cost: float
    evaluations: int


def new_sources(problem: PathProblem, count: int, parameters: ABCParameters,
                rng: np.random.Generator) -> np.ndarray:
    if parameters.initialisation == "uniform":
        return problem.uniform_colony(count, rng)
    return problem.spread_colony(count, rng, parameters.vias)


class ABC:
    """The ABC optimiser (protocol of optimizer.py)."""

    def __init__(self, parameters: ABCParameters = ABCParameters()):
        self.parameters = parameters

    def init(self, problem: PathProblem, rng: np.random.Generator) -> ABCState:
        sn = self.parameters.bees
        guided = problem.guides[:int(self.parameters.guided_share * sn)]
        sources = new_sources(problem, sn - len(guided), self.parameters, rng)
        colony = problem.score(np.vstack([guided, sources]) if len(guided) else sources)
        b = int(np.argmin(colony.cost))
        return ABCState(problem, rng, colony, np.zeros(sn, dtype=np.int64), colony.x[b].copy(),
                        float(colony.cost[b]), sn)

    def step(self, state: ABCState) -> ABCState:
        cheapest, most_trials = state.problem.abc_cycle(state.colony, state.trials, state.rng,
                                                        self.parameters.selection == "feasibility",
                                                        self.parameters.keep_best)
        state.evaluations += 2 * self.parameters.bees  # employed bees and onlookers
        remember_best(state, cheapest)
        self.scout_phase(state, most_trials)
        return state

    def steps(self, state: ABCState, history: np.ndarray) -> tuple[ABCState, int]:
        """As many step() calls as ``history`` has room for, in one compiled call up to the first
        cycle whose scout is due (optimizer.run's optional ``steps``)."""
        ran, _ = self.cycles(state, history, -1.0)
        history[ran - 1] = state.best_cost
        return state, ran

    def cycles(self, state: ABCState, history: np.ndarray, refine_share: float) -> tuple[int, bool | None]:
        """Cycles (employed, onlookers, scouts) in one compiled call until the scout is due or, with
        ``refine_share`` >= 0 (HABC), the refinement draw rng.random() < refine_share (drawn after
        every cycle without a scout, as HABC does) says refine; at most len(history) cycles, the
        best cost after each but the last written into ``history``. Returns (cycles run, whether
        the last one's refinement is due: None when it had a scout, whose draws come first)."""
        p = self.parameters
        ran, state.best_cost, most, scout, refine, scouts = state.problem.abc_cycles(
            state.colony, state.trials, state.rng, p.selection == "feasibility", p.keep_best, p.limit,
            refine_share, state.best, state.best_cost, history, self.compiled_scout_vias(state.problem))
        state.evaluations += 2 * p.bees * ran + scouts
        if scout:
            self.scout_phase(state, most)
            return ran, None
        return ran, refine

    def compiled_scout_vias(self, problem: PathProblem) -> int:
        """The scouts run in the compiled cycles where a new source is a spread one and the problem
        scores as the compiled moves do (not numpy_scores): what scout_phase would give, without
        stopping. Their via points (vias) then, else 0 (the scouts in Python)."""
        p = self.parameters
        return p.vias if p.initialisation == "spread" and not problem.numpy_scores else 0

    def scout_phase(self, state: ABCState, s: int) -> None:
        """Source ``s`` (the one with most trials) is abandoned if it exceeds ``limit``."""
        if state.trials[s] > self.parameters.limit:
            fresh = state.problem.score(new_sources(state.problem, 1, self.parameters, state.rng))
            state.colony.put([s], fresh)
            state.trials[s] = 0
            state.evaluations += 1
            remember_best(state)


def remember_best(state, b: int | None = None) -> None:
    """Keep source ``b`` (default: the cheapest) as the best ever seen if it beats it."""
    colony = state.colony
    b = int(np.argmin(colony.cost)) if b is None else b
    if colony.cost[b] < state.best_cost:
        state.best_cost = float(colony.cost[b])
        state.best = colony.x[b].copy()
