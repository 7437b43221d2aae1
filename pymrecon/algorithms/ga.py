"""The genetic algorithm (paper sections 3 and 4) on DEAP, as an ask/tell object.

Each generation keeps the ``elite`` best individuals unchanged; of the rest, a
``crossover_fraction`` are children of bounded blend crossover and the others bounded
Gaussian mutants whose spread shrinks linearly over the generations, all of
tournament-selected parents (the scheme of the paper's MATLAB toolbox). With a feasibility
check and ``repair_tries`` > 0, a candidate whose impact is not physical is drawn again
(the initial draw, or the same parents' crossover or mutation) before it is evaluated, so
the simulations go to physical ones. The search stops when the best candidate came to
rest with an objective below ``threshold_mm``, or after ``generations`` generations.

Individuals are DEAP's (``creator`` classes at module level, so they pickle), their
fitness the evaluation's rank (tier, violation, objective) under weights (-1, -1, -1):
DEAP compares fitnesses lexicographically, so a physical candidate at rest beats one still
moving at the time limit, which beats any non-physical one, each by its objective (or its
violation). One seeded ``random.Random`` drives every random choice, and evaluation uses
none, so the same seed gives the same run whatever evaluates the candidates.
"""

from __future__ import annotations

import math
import random
from collections.abc import Callable, Sequence
from functools import partial
from typing import Any

import numpy as np
from deap import base, creator, tools

from pymrecon.algorithms.algorithm import AskTellError, Stopwatch
from pymrecon.algorithms.logbook import LOGBOOK_COLUMNS, new_logbook, rank_stats, row
from pymrecon.algorithms.operators import (
    crossover_blend_bounded,
    initial_value,
    mutate_gaussian_bounded,
)
from pymrecon.inference.evaluation import (
    AT_REST,
    Evaluation,
    Rank,
    rank_of_row,
    rank_row,
)
from pymrecon.inference.genes import GeneSpace
from pymrecon.model.settings import SearchSettings

__all__ = [
    "LOGBOOK_COLUMNS",
    "GeneticAlgorithm",
    "Individual",
    "NoPhysicalCandidate",
    "SearchSettings",
    "select_rank_sus",
    "select_tournament",
]

# DEAP classes at module level, so worker processes can unpickle individuals. The fitness
# is an Evaluation's rank: (tier, violation, objective), each the smaller the better.
if not hasattr(creator, "PymreconRank"):
    creator.create("PymreconRank", base.Fitness, weights=(-1.0, -1.0, -1.0))
if not hasattr(creator, "PymreconIndividual"):
    creator.create("PymreconIndividual", list, fitness=creator.PymreconRank)

Individual = creator.PymreconIndividual
#: Whether each gene vector's impact is physical (cheap: no simulation), in order.
Feasible = Callable[[list[list[float]]], list[bool]]


class NoPhysicalCandidate(Exception):
    """Not one candidate of the initial population (after the repair's redraws) is a
    physical impact: the bounds, not the search, are at fault."""


def select_tournament(
    population: Sequence[Any], k: int, size: int, rng: random.Random
) -> list[Any]:
    """k winners of tournaments of ``size`` drawn with replacement (ties: first drawn)."""
    chosen = []
    for _ in range(k):
        aspirants = [population[rng.randrange(len(population))] for _ in range(size)]
        chosen.append(min(aspirants, key=lambda ind: ind.fitness.values))
    return chosen


def select_rank_sus(population: Sequence[Any], k: int, rng: random.Random) -> list[Any]:
    """Stochastic universal sampling on rank-scaled fitness (MATLAB's default GA selection):
    the individual of rank r (1 = best) expects a share proportional to 1 / sqrt(r)."""
    ranked = sorted(population, key=lambda ind: ind.fitness.values)
    weights = [1.0 / math.sqrt(r + 1) for r in range(len(ranked))]
    total = sum(weights)
    step = total / k
    pointer = rng.uniform(0.0, step)
    chosen, cumulative, i = [], weights[0], 0
    for _ in range(k):
        while cumulative < pointer:
            i += 1
            cumulative += weights[i]
        chosen.append(ranked[i])
        pointer += step
    rng.shuffle(chosen)
    return chosen


def _similar(a: Sequence[float], b: Sequence[float], widths: np.ndarray) -> bool:
    """The hall of fame's test of one solution: every gene within 1e-6 of its range."""
    return bool(np.all(np.abs(np.subtract(a, b)) <= 1e-6 * widths))


def rows_of(individuals: Any) -> list[list[Any]]:
    """Individuals as JSON-ready rows: genes, then their rank as
    [objective or None, violation, time limit reached] (see ``rank_row``)."""
    return [[*map(float, ind), *rank_row(ind.fitness.values)] for ind in individuals]


def individuals_of(rows: Sequence[Sequence[Any]], n: int) -> list[Any]:
    """The individuals :func:`rows_of` wrote (``n`` genes each)."""
    out = []
    for r in rows:
        ind = Individual(float(v) for v in r[:n])
        ind.fitness.values = rank_of_row(r[n:])
        out.append(ind)
    return out


def _rng_state(rng: random.Random) -> list[Any]:
    version, internal, gauss = rng.getstate()
    return [version, list(internal), gauss]


class GeneticAlgorithm:
    """The paper's GA over ``space`` with ``settings`` (see the module's docstring).

    ``feasible`` checks impacts analytically for the repair (and for the start: an
    initial population without one physical impact raises :class:`NoPhysicalCandidate`
    from :meth:`ask`); ``batch_progress(done, total, "checking")`` hears how far the
    repair of a generation has got. Evaluated candidates are kept by their genes (the
    cache): a candidate drawn again is not evaluated again. An evaluation that moved a
    candidate (placement) moves the individual too.
    """

    phase = "ga"

    def __init__(
        self,
        space: GeneSpace,
        settings: SearchSettings,
        feasible: Feasible | None = None,
        *,
        batch_progress: Callable[..., None] | None = None,
    ) -> None:
        self.space = space
        self.settings = settings
        self.feasible = feasible
        self.batch_progress = batch_progress
        self.rng = random.Random(settings.seed)
        low, high = space.low.tolist(), space.high.tolist()
        toolbox = base.Toolbox()
        toolbox.register(
            "mate",
            crossover_blend_bounded,
            low=low,
            high=high,
            alpha=settings.blend_alpha,
            rng=self.rng,
        )
        toolbox.register(
            "mutate",
            mutate_gaussian_bounded,
            low=low,
            high=high,
            sigma_fraction=settings.mutation_sigma,
            probability=settings.mutation_probability,
            rng=self.rng,
        )
        if settings.tournament_size > 0:
            toolbox.register(
                "select", select_tournament, size=settings.tournament_size, rng=self.rng
            )
        else:
            toolbox.register("select", select_rank_sus, rng=self.rng)
        self.toolbox = toolbox
        self.hall_of_fame = tools.HallOfFame(
            settings.hall_of_fame_size, similar=partial(_similar, widths=space.high - space.low)
        )
        self.logbook = new_logbook()
        #: genes -> their evaluation (which may have moved them elsewhere)
        self.cache: dict[tuple[float, ...], Evaluation] = {}
        self.population: list[Any] | None = None
        self.gen = 0  #: the generation of ``population`` (0: the initial one)
        self.evaluations = 0  #: candidates evaluated (each distinct one once)
        self.feasibility_checks = 0  #: analytic impact checks made by the repair
        self.clock = Stopwatch()
        self._stop_reason = ""
        self._pending: list[Any] | None = None  #: the next population, asked, not told
        self._fresh: list[tuple[float, ...]] = []  #: the genes asked for

    # -- the protocol ------------------------------------------------------------------

    @property
    def done(self) -> bool:
        return bool(self._stop_reason)

    @property
    def stop_reason(self) -> str:
        return self._stop_reason

    @property
    def best(self) -> tuple[list[float], Rank] | None:
        if not self.hall_of_fame.items:
            return None
        top = self.hall_of_fame[0]
        return list(top), top.fitness.values

    def ask(self) -> list[list[float]]:
        if self._pending is not None:
            raise AskTellError("ask() again before tell()")
        if self.done:
            raise AskTellError(f"the GA has stopped ({self._stop_reason})")
        pending = self._initial() if self.population is None else self._offspring()
        todo = (tuple(ind) for ind in pending if not ind.fitness.valid)
        self._fresh = list(dict.fromkeys(key for key in todo if key not in self.cache))
        self._pending = pending
        return [list(key) for key in self._fresh]

    def tell(self, evaluations: Sequence[Evaluation]) -> dict[str, Any]:
        if self._pending is None:
            raise AskTellError("tell() without ask()")
        if len(evaluations) != len(self._fresh):
            raise ValueError(f"{len(evaluations)} evaluations for {len(self._fresh)} asked")
        for key, evaluation in zip(self._fresh, evaluations, strict=True):
            self.cache[key] = evaluation
        for ind in self._pending:
            if not ind.fitness.valid:
                evaluation = self.cache[tuple(ind)]
                if evaluation.moved is not None:
                    ind[:] = evaluation.moved
                ind.fitness.values = evaluation.rank
        self.gen = 0 if self.population is None else self.gen + 1
        self.population, self._pending = self._pending, None
        self.evaluations += len(self._fresh)
        self.hall_of_fame.update(self.population)
        stats = rank_stats([ind.fitness.values for ind in self.population])
        entry = row(self.gen, len(self._fresh), stats, self.clock(), self.phase)
        self.logbook.record(**entry)
        self._stop_reason = self._why_stop()
        return entry

    def state_dict(self) -> dict[str, Any]:
        """The whole state, JSON-ready: population and hall of fame as rows (genes then
        rank, :func:`rows_of`), logbook, the generator's state, and the cache as rows of
        genes then the evaluation (:meth:`Evaluation.to_json`; the residual names once,
        beside)."""
        if self._pending is not None or self.population is None:
            raise AskTellError("the GA's state is saved after a tell() only")
        names = next((e.residual_names for e in self.cache.values() if e.physical), ())
        return {
            "gen": self.gen,
            "population": rows_of(self.population),
            "hall_of_fame": rows_of(self.hall_of_fame),
            "logbook": [dict(e) for e in self.logbook],
            "rng": _rng_state(self.rng),
            "residual_names": list(names),
            "cache": [[*key, e.to_json()] for key, e in self.cache.items()],
            "evaluations": self.evaluations,
            "feasibility_checks": self.feasibility_checks,
            "elapsed_s": self.clock(),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Continue from a :meth:`state_dict` (checked: see pymrecon.io.checkpoint)."""
        n = len(self.space)
        self.gen = int(state["gen"])
        self.population = individuals_of(state["population"], n)
        self.hall_of_fame.clear()
        self.hall_of_fame.items = individuals_of(state["hall_of_fame"], n)  # ties as saved
        self.hall_of_fame.keys = [ind.fitness for ind in reversed(self.hall_of_fame.items)]
        self.logbook = new_logbook()
        for entry in state["logbook"]:
            self.logbook.record(**entry)
        version, words, gauss = state["rng"]
        self.rng.setstate((version, tuple(words), gauss))
        names = tuple(state["residual_names"])
        self.cache = {
            tuple(float(x) for x in r[:n]): Evaluation.from_json(r[n], names)
            for r in state["cache"]
        }
        self.evaluations = int(state["evaluations"])
        self.feasibility_checks = int(state.get("feasibility_checks", 0))
        self.clock = Stopwatch(float(state["elapsed_s"]))
        self._pending, self._fresh = None, []
        self._stop_reason = self._why_stop()

    def outcome(self, stop_reason: str | None = None) -> dict[str, Any]:
        """What the refinement and the result need of a finished GA, JSON-ready: the hall
        of fame (rows), logbook, counts, stop reason (or ``stop_reason``) and elapsed time."""
        return {
            "hall_of_fame": rows_of(self.hall_of_fame),
            "logbook": [dict(e) for e in self.logbook],
            "evaluations": self.evaluations,
            "feasibility_checks": self.feasibility_checks,
            "generations": self.gen,
            "stop_reason": stop_reason or self._stop_reason,
            "elapsed_s": self.clock(),
        }

    # -- the generations ---------------------------------------------------------------

    def _why_stop(self) -> str:
        s = self.settings
        assert self.population is not None
        top = tools.selBest(self.population, 1)[0].fitness.values
        if top[0] == AT_REST and top[2] < s.threshold_mm:
            return "threshold"
        if self.gen >= s.generations:
            return "generation limit"
        return ""

    def _drawn(self) -> Any:
        return Individual(
            initial_value(g.low, g.high, g.likely, g.spread, self.rng) for g in self.space.genes
        )

    def _crossed(self, a: Any, b: Any, which: int, sigma: float) -> Any:
        pair = (self.toolbox.clone(a), self.toolbox.clone(b))
        self.toolbox.mate(*pair)
        child = pair[which]
        del child.fitness.values
        rate = self.settings.child_mutation
        if rate and self.rng.random() < rate:
            self.toolbox.mutate(child, sigma_fraction=sigma)
        return child

    def _mutated(self, parent: Any, sigma: float) -> Any:
        mutant = self.toolbox.clone(parent)
        self.toolbox.mutate(mutant, sigma_fraction=sigma)
        del mutant.fitness.values
        return mutant

    def _repaired(self, individuals: list[Any], redraws: Sequence[Callable[[], Any]]) -> list[Any]:
        """Each individual, or else the first physical of up to ``repair_tries`` redraws
        (else the last redraw: its rank still places it). The first checks are made
        together; redraws, which use the generator, follow in order."""
        if self.feasible is None:
            return individuals
        physical = self.feasible([list(ind) for ind in individuals])
        self.feasibility_checks += len(individuals)
        out = []
        report = self.batch_progress
        if report is not None:
            report(0, len(individuals), "checking")
        for i, (ind, ok, redraw) in enumerate(zip(individuals, physical, redraws, strict=True)):
            if report is not None and i % 256 == 255:
                report(i, len(individuals), "checking")
            for _ in range(self.settings.repair_tries):
                if ok:
                    break
                ind = redraw()
                self.feasibility_checks += 1
                ok = self.feasible([list(ind)])[0]
            out.append(ind)
        return out

    def _initial(self) -> list[Any]:
        s = self.settings
        population = [self._drawn() for _ in range(s.population)]
        if s.repair_tries:
            population = self._repaired(population, [self._drawn] * len(population))
        if self.feasible is not None and not any(self.feasible([list(i) for i in population])):
            raise NoPhysicalCandidate(
                f"none of the {len(population)} initial candidates (each drawn up to "
                f"{s.repair_tries + 1} times) is a physical impact"
            )
        return population

    def _offspring(self) -> list[Any]:
        """The next generation: the elite, then crossover children and mutants."""
        s, toolbox, rng = self.settings, self.toolbox, self.rng
        assert self.population is not None
        population, gen = self.population, self.gen + 1
        elites = [toolbox.clone(ind) for ind in tools.selBest(population, s.elite)]
        n_rest = s.population - s.elite
        n_cx = round(s.crossover_fraction * n_rest)
        n_mut = n_rest - n_cx
        parents = toolbox.select(population, n_cx + n_cx % 2 + n_mut)
        shrink = 1.0 - s.mutation_shrink * gen / max(s.generations, 1)
        sigma = s.mutation_sigma * shrink
        children: list[Any] = []
        recipes: list[Callable[[], Any]] = []  # how each child was bred, to breed it again
        for i in range(0, n_cx, 2):
            mate = parents[i + 1]
            for _ in range(5):  # a crossover of two equal parents only makes a clone
                if list(mate) != list(parents[i]):
                    break
                mate = toolbox.select(population, 1)[0]
            c1, c2 = toolbox.clone(parents[i]), toolbox.clone(mate)
            toolbox.mate(c1, c2)
            del c1.fitness.values, c2.fitness.values
            children += [c1, c2]
            recipes += [partial(self._crossed, parents[i], mate, k, sigma) for k in (0, 1)]
        children, recipes = children[:n_cx], recipes[:n_cx]
        for child in children:
            if s.child_mutation and rng.random() < s.child_mutation:
                toolbox.mutate(child, sigma_fraction=sigma)
        for parent in parents[n_cx + n_cx % 2 :]:
            children.append(self._mutated(parent, sigma))
            recipes.append(partial(self._mutated, parent, sigma))
        if s.repair_tries:
            children = self._repaired(children, recipes)
        return elites + children
