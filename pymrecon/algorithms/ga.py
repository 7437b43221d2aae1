"""The genetic algorithm (paper sections 3 and 4) on DEAP, with our own loop.

Each generation keeps the ``elite`` best individuals unchanged; of the rest, a
``crossover_fraction`` are children of bounded blend crossover and the others bounded
Gaussian mutants whose spread shrinks linearly over the generations, all of
tournament-selected parents (the scheme of the paper's MATLAB toolbox). The search stops
when the best fitness falls below ``threshold_mm`` or after ``generations`` generations.
One seeded ``random.Random`` drives every random choice, and candidates are evaluated
through a map that preserves order, so the same seed gives the same run whatever
evaluates the candidates.
"""

from __future__ import annotations

import math
import random
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import partial
from typing import Any

import numpy as np
from deap import base, creator, tools

from pymrecon.algorithms.operators import (
    crossover_blend_bounded,
    initial_value,
    mutate_gaussian_bounded,
)
from pymrecon.inference.genes import GeneSpace
from pymrecon.model.settings import SearchSettings

# DEAP classes at module level, so worker processes can unpickle individuals.
if not hasattr(creator, "PymreconFitness"):
    creator.create("PymreconFitness", base.Fitness, weights=(-1.0,))
if not hasattr(creator, "PymreconIndividual"):
    creator.create("PymreconIndividual", list, fitness=creator.PymreconFitness)

Individual = creator.PymreconIndividual
#: The columns of every logbook row (GA generations and refinement iterations).
LOGBOOK_COLUMNS = (
    "gen",
    "nevals",
    "best",
    "mean",
    "std",
    "worst",
    "infeasible",
    "elapsed_s",
    "phase",
)
#: Maps a list of gene vectors to their fitness values (mm), in order.
EvaluateMany = Callable[[list[list[float]]], list[float]]
#: Maps a list of gene vectors to (fitness mm, moved gene vector) pairs, in order: each
#: candidate is scored where the evaluation moved it (placement), and moves there.
EvaluateMoved = Callable[[list[list[float]]], list[tuple[float, list[float]]]]
#: Whether each gene vector's impact is physical (cheap: no simulation), in order.
Feasible = Callable[[list[list[float]]], list[bool]]


class NoPhysicalCandidate(Exception):
    """Not one candidate of the initial population (after the repair's redraws) is a
    physical impact: the bounds, not the search, are at fault."""


@dataclass(frozen=True)
class GAOutcome:
    """What the loop produced: the logbook, the final population and the hall of fame."""

    logbook: tools.Logbook
    clock_start: float  #: perf_counter at the start, for elapsed times of later phases
    population: list[Any]
    hall_of_fame: tools.HallOfFame
    evaluations: int
    generations: int
    stop_reason: str
    feasibility_checks: int = 0  #: analytic impact checks made by the repair


def population_stats(fitness: Sequence[float], penalty_mm: float) -> dict[str, float | int]:
    """best/mean/std/worst over the physical candidates, and how many were not physical."""
    values = np.asarray(fitness, dtype=float)
    ok = values[values < penalty_mm]
    if ok.size == 0:
        ok = values
    return {
        "best": float(values.min()),
        "mean": float(ok.mean()),
        "std": float(ok.std()),
        "worst": float(ok.max()),
        "infeasible": int(np.sum(values >= penalty_mm)),
    }


def select_tournament(
    population: Sequence[Any], k: int, size: int, rng: random.Random
) -> list[Any]:
    """k winners of tournaments of ``size`` drawn with replacement (ties: first drawn)."""
    chosen = []
    for _ in range(k):
        aspirants = [population[rng.randrange(len(population))] for _ in range(size)]
        chosen.append(min(aspirants, key=lambda ind: ind.fitness.values[0]))
    return chosen


def rows_of(individuals: Any) -> list[list[float]]:
    """Individuals as JSON-ready rows: genes, then fitness."""
    return [[*map(float, ind), float(ind.fitness.values[0])] for ind in individuals]


def _individuals(rows: Sequence[Sequence[float]]) -> list[Any]:
    out = []
    for row in rows:
        ind = Individual(float(v) for v in row[:-1])
        ind.fitness.values = (float(row[-1]),)
        out.append(ind)
    return out


def _rng_state(rng: random.Random) -> list[Any]:
    version, internal, gauss = rng.getstate()
    return [version, list(internal), gauss]


def select_rank_sus(population: Sequence[Any], k: int, rng: random.Random) -> list[Any]:
    """Stochastic universal sampling on rank-scaled fitness (MATLAB's default GA selection):
    the individual of rank r (1 = best) expects a share proportional to 1 / sqrt(r)."""
    ranked = sorted(population, key=lambda ind: ind.fitness.values[0])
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


def run_ga(
    space: GeneSpace,
    settings: SearchSettings,
    evaluate_many: EvaluateMany | EvaluateMoved,
    *,
    penalty_mm: float,
    feasible: Feasible | None = None,
    progress: Callable[[dict[str, Any]], None] | None = None,
    on_generation: Callable[[dict[str, Any]], None] | None = None,
    should_stop: Callable[[], bool] | None = None,
    resume: dict[str, Any] | None = None,
    batch_progress: Callable[..., None] | None = None,
) -> GAOutcome:
    """Evolve a population over ``space``; ``evaluate_many`` scores gene vectors (and, if
    it returns (fitness, genes) pairs, moves each candidate to its returned genes).

    After every generation ``on_generation`` receives a JSON-ready snapshot of the whole
    state (population, hall of fame, logbook, cache and the generator's state); ``resume``
    takes such a snapshot and continues exactly as the uninterrupted run would.
    ``should_stop`` is asked after every generation (Ctrl-C): the run then ends there with
    stop reason "interrupted". ``batch_progress(done, total, "checking")`` hears how far
    the repair of a generation has got.
    With ``feasible`` and ``settings.repair_tries`` > 0, a candidate whose impact is not
    physical is drawn again (initial draw, or the same parents' crossover or mutation) up
    to that many times before it is evaluated, so the evaluations go to physical ones.
    """
    rng = random.Random(settings.seed)
    low, high = space.low.tolist(), space.high.tolist()

    toolbox = base.Toolbox()
    toolbox.register(
        "mate", crossover_blend_bounded, low=low, high=high, alpha=settings.blend_alpha, rng=rng
    )
    toolbox.register(
        "mutate",
        mutate_gaussian_bounded,
        low=low,
        high=high,
        sigma_fraction=settings.mutation_sigma,
        probability=settings.mutation_probability,
        rng=rng,
    )
    if settings.tournament_size > 0:
        toolbox.register("select", select_tournament, size=settings.tournament_size, rng=rng)
    else:
        toolbox.register("select", select_rank_sus, rng=rng)

    widths = space.high - space.low
    hof = tools.HallOfFame(
        settings.hall_of_fame_size,
        similar=lambda a, b: bool(np.all(np.abs(np.subtract(a, b)) <= 1e-6 * widths)),
    )
    logbook = tools.Logbook()
    logbook.header = list(LOGBOOK_COLUMNS)
    #: genes -> (fitness, the genes the evaluation moved them to)
    cache: dict[tuple[float, ...], tuple[float, tuple[float, ...]]] = {}
    evaluations = 0
    checks = 0
    start = time.perf_counter()

    def repaired(individuals: list[Any], redraws: Sequence[Callable[[], Any]]) -> list[Any]:
        """Each individual, or else the first physical of up to ``repair_tries`` redraws
        (else the last redraw: the graded penalty still ranks it). The first checks are
        made together; redraws, which use the generator, follow in order."""
        nonlocal checks
        if feasible is None:
            return individuals
        physical = feasible([list(ind) for ind in individuals])
        checks += len(individuals)
        out = []
        if batch_progress is not None:
            batch_progress(0, len(individuals), "checking")
        for i, (ind, ok, redraw) in enumerate(zip(individuals, physical, redraws, strict=True)):
            if batch_progress is not None and i % 256 == 255:
                batch_progress(i, len(individuals), "checking")
            for _ in range(settings.repair_tries):
                if ok:
                    break
                ind = redraw()
                checks += 1
                ok = feasible([list(ind)])[0]
            out.append(ind)
        return out

    def drawn() -> Any:
        return Individual(
            initial_value(g.low, g.high, g.likely, g.spread, rng) for g in space.genes
        )

    def crossed(a: Any, b: Any, which: int, sigma: float) -> Any:
        pair = (toolbox.clone(a), toolbox.clone(b))
        toolbox.mate(*pair)
        child = pair[which]
        del child.fitness.values
        if settings.child_mutation and rng.random() < settings.child_mutation:
            toolbox.mutate(child, sigma_fraction=sigma)
        return child

    def mutated(parent: Any, sigma: float) -> Any:
        mutant = toolbox.clone(parent)
        toolbox.mutate(mutant, sigma_fraction=sigma)
        del mutant.fitness.values
        return mutant

    def evaluate(individuals: list[Any]) -> int:
        nonlocal evaluations
        todo = [ind for ind in individuals if not ind.fitness.valid]
        fresh = list(dict.fromkeys(tuple(ind) for ind in todo if tuple(ind) not in cache))
        if fresh:
            for key, value in zip(fresh, evaluate_many([list(k) for k in fresh]), strict=True):
                fitness, moved = value if isinstance(value, tuple) else (value, key)
                cache[key] = (float(fitness), tuple(map(float, moved)))
        for ind in todo:
            fitness, moved = cache[tuple(ind)]
            ind[:] = moved
            ind.fitness.values = (fitness,)
        evaluations += len(fresh)
        return len(fresh)

    def record(entry_gen: int, entry_nevals: int) -> dict[str, Any]:
        hof.update(population)
        entry = {"gen": entry_gen, "nevals": entry_nevals}
        entry.update(population_stats([ind.fitness.values[0] for ind in population], penalty_mm))
        entry["elapsed_s"] = time.perf_counter() - start
        entry["phase"] = "ga"
        logbook.record(**entry)
        if progress is not None:
            progress(entry)
        return entry

    def snapshot() -> dict[str, Any]:
        return {
            "gen": gen,
            "population": rows_of(population),
            "hall_of_fame": rows_of(hof),
            "logbook": [dict(e) for e in logbook],
            "rng": _rng_state(rng),
            # genes, fitness, then the moved genes when the evaluation moved them
            "cache": [
                [*key, fitness, *(moved if moved != key else ())]
                for key, (fitness, moved) in cache.items()
            ],
            "evaluations": evaluations,
            "feasibility_checks": checks,
            "elapsed_s": time.perf_counter() - start,
        }

    if resume is None:
        population = [drawn() for _ in range(settings.population)]
        if settings.repair_tries:
            population = repaired(population, [drawn] * len(population))
        if feasible is not None and not any(feasible([list(ind) for ind in population])):
            raise NoPhysicalCandidate(
                f"none of the {len(population)} initial candidates (each drawn up to "
                f"{settings.repair_tries + 1} times) is a physical impact"
            )
        gen = 0
        entry = record(gen, evaluate(population))
    else:
        gen = int(resume["gen"])
        population = _individuals(resume["population"])
        hof.items = _individuals(resume["hall_of_fame"])  # as saved: ties keep their order
        hof.keys = [ind.fitness for ind in reversed(hof.items)]
        for row in resume["logbook"]:
            logbook.record(**row)
        rng.setstate((resume["rng"][0], tuple(resume["rng"][1]), resume["rng"][2]))
        n = len(space)
        cache.update(
            {
                tuple(row[:n]): (float(row[n]), tuple(row[n + 1 :] or row[:n]))
                for row in resume["cache"]
            }
        )
        evaluations = int(resume["evaluations"])
        checks = int(resume.get("feasibility_checks", 0))
        start = time.perf_counter() - float(resume["elapsed_s"])
        entry = dict(resume["logbook"][-1])
    if on_generation is not None and resume is None:
        on_generation(snapshot())
    stop_reason = "generation limit"
    while True:
        if entry["best"] < settings.threshold_mm:
            stop_reason = "threshold"
            break
        if gen >= settings.generations:
            break
        if should_stop is not None and should_stop():
            stop_reason = "interrupted"
            break
        gen += 1
        elites = [toolbox.clone(ind) for ind in tools.selBest(population, settings.elite)]
        n_rest = settings.population - settings.elite
        n_cx = round(settings.crossover_fraction * n_rest)
        n_mut = n_rest - n_cx
        parents = toolbox.select(population, n_cx + n_cx % 2 + n_mut)
        shrink = 1.0 - settings.mutation_shrink * gen / max(settings.generations, 1)
        sigma = settings.mutation_sigma * shrink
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
            recipes += [partial(crossed, parents[i], mate, k, sigma) for k in (0, 1)]
        children, recipes = children[:n_cx], recipes[:n_cx]
        for child in children:
            if settings.child_mutation and rng.random() < settings.child_mutation:
                toolbox.mutate(child, sigma_fraction=sigma)
        for parent in parents[n_cx + n_cx % 2 :]:
            children.append(mutated(parent, sigma))
            recipes.append(partial(mutated, parent, sigma))
        if settings.repair_tries:
            children = repaired(children, recipes)
        population = elites + children
        entry = record(gen, evaluate(population))
        if on_generation is not None:
            on_generation(snapshot())

    return GAOutcome(logbook, start, population, hof, evaluations, gen, stop_reason, checks)
