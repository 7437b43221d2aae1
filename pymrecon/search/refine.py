"""Local refinement after the GA (the paper's "GA with classical optimisation"): DEAP's
CMA-ES started at the best GA solution, in coordinates scaled to the bounds.

Samples outside the bounds are reflected back in before they are evaluated (and the
strategy is updated with the reflected points). The strategy draws from numpy's global
generator, which is seeded here from the run's seed, so a refinement is reproducible.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from deap import cma

from pymrecon.search.ga import EvaluateMany, Individual
from pymrecon.search.genes import GeneSpace
from pymrecon.search.operators import reflect


@dataclass(frozen=True)
class RefineOutcome:
    best_vector: list[float]
    best_fitness: float
    evaluations: int
    generations: int
    stop_reason: str


def refine_cmaes(
    space: GeneSpace,
    start: Sequence[float],
    start_fitness: float,
    evaluate_many: EvaluateMany,
    *,
    max_evaluations: int,
    target_mm: float,
    sigma: float,
    population: int,
    seed: int,
    first_generation: int,
    penalty_mm: float,
    record: Callable[[dict[str, Any]], None],
    clock_start: float,
) -> RefineOutcome:
    """Run CMA-ES from ``start`` until ``target_mm``, the budget, or a collapsed step size.

    ``population`` samples per iteration (0: twice CMA-ES's default 4 + 3 ln n).
    """
    low, high = space.low, space.high
    width = np.where(high > low, high - low, 1.0)
    n = len(space)
    np.random.seed((seed * 7919 + 17) % 2**32)
    lam = population or 2 * (4 + int(3 * math.log(n)))
    strategy = cma.Strategy(
        centroid=list((np.asarray(start) - low) / width), sigma=sigma, lambda_=lam
    )
    best_vector, best_fitness = list(start), float(start_fitness)
    evaluations, gen = 0, first_generation
    stop_reason = "evaluation budget"
    while evaluations + lam <= max_evaluations:
        if best_fitness < target_mm:
            stop_reason = "target"
            break
        if strategy.sigma < 1e-9:
            stop_reason = "converged"
            break
        population = strategy.generate(Individual)
        vectors = []
        for ind in population:
            for i in range(n):
                ind[i] = reflect(ind[i], 0.0, 1.0)
            vectors.append([float(low[i] + ind[i] * width[i]) for i in range(n)])
        fitness = evaluate_many(vectors)
        evaluations += len(vectors)
        for ind, f in zip(population, fitness, strict=True):
            ind.fitness.values = (f,)
        strategy.update(population)
        i_best = int(np.argmin(fitness))
        if fitness[i_best] < best_fitness:
            best_fitness, best_vector = float(fitness[i_best]), vectors[i_best]
        values = np.asarray(fitness)
        ok = values[values < penalty_mm]
        ok = ok if ok.size else values
        record(
            {
                "gen": gen,
                "nevals": len(vectors),
                "best": best_fitness,
                "mean": float(ok.mean()),
                "std": float(ok.std()),
                "worst": float(ok.max()),
                "infeasible": int(np.sum(values >= penalty_mm)),
                "elapsed_s": time.perf_counter() - clock_start,
                "phase": "refine",
            }
        )
        gen += 1
    else:
        if best_fitness < target_mm:
            stop_reason = "target"
    return RefineOutcome(
        best_vector, best_fitness, evaluations, gen - first_generation, stop_reason
    )
