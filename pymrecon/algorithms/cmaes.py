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

from pymrecon.algorithms.ga import EvaluateMany, Individual, population_stats
from pymrecon.algorithms.operators import reflect
from pymrecon.inference.genes import GeneSpace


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
    on_iteration: Callable[[dict[str, Any]], None] | None = None,
    should_stop: Callable[[], bool] | None = None,
    resume: dict[str, Any] | None = None,
    elites: Sequence[Sequence[float]] = (),
) -> RefineOutcome:
    """Run CMA-ES from ``start`` until ``target_mm``, the budget, or a collapsed step size.

    ``population`` samples per iteration (0: twice CMA-ES's default 4 + 3 ln n). With
    ``elites`` (the GA's best distinct solutions) the search starts with their covariance
    about ``start``, plus ``sigma`` in every direction: the shape of the valley the GA
    found, instead of a sphere. After every iteration ``on_iteration`` receives a
    JSON-ready snapshot; ``resume`` continues from one exactly.
    """
    low, high = space.low, space.high
    width = np.where(high > low, high - low, 1.0)
    n = len(space)
    lam = population or 2 * (4 + int(3 * math.log(n)))
    centre = (np.asarray(start) - low) / width
    options: dict[str, Any] = {}
    if len(elites) >= 2:
        spread = (np.asarray(elites) - low) / width - centre
        covariance = spread.T @ spread / len(elites) + sigma**2 * np.eye(n)
        options["cmatrix"] = covariance / sigma**2
    strategy = cma.Strategy(centroid=list(centre), sigma=sigma, lambda_=lam, **options)
    if resume is None:
        np.random.seed((seed * 7919 + 17) % 2**32)
        best_vector, best_fitness = list(start), float(start_fitness)
        evaluations, gen = 0, first_generation
    else:
        for name, value in resume["strategy"].items():
            if isinstance(value, list):  # in the memory layout the strategy's own code makes
                current = getattr(strategy, name, None)
                fortran = isinstance(current, np.ndarray) and not current.flags.c_contiguous
                value = np.array(value, order="F" if fortran else "C")
            setattr(strategy, name, value)
        kind, keys, pos, has_gauss, cached = resume["np_random"]
        np.random.set_state((kind, np.array(keys, dtype=np.uint32), pos, has_gauss, cached))
        best_vector, best_fitness = list(resume["best_vector"]), float(resume["best_fitness"])
        evaluations, gen = int(resume["evaluations"]), int(resume["gen"])
    stop_reason = "evaluation budget"
    while True:
        if best_fitness < target_mm:
            stop_reason = "target"
            break
        if evaluations + lam > max_evaluations:
            break
        if strategy.sigma < 1e-9:
            stop_reason = "converged"
            break
        if not math.isfinite(strategy.sigma) or strategy.sigma > 1e3:  # steps of 1000 ranges
            stop_reason = "diverged"
            break
        if should_stop is not None and should_stop():
            stop_reason = "interrupted"
            break
        samples = strategy.generate(Individual)
        vectors = []
        for ind in samples:
            for i in range(n):
                ind[i] = reflect(ind[i], 0.0, 1.0)
            vectors.append([float(low[i] + ind[i] * width[i]) for i in range(n)])
        fitness = evaluate_many(vectors)
        evaluations += len(vectors)
        for ind, f in zip(samples, fitness, strict=True):
            ind.fitness.values = (f,)
        strategy.update(samples)
        i_best = int(np.argmin(fitness))
        if fitness[i_best] < best_fitness:
            best_fitness, best_vector = float(fitness[i_best]), vectors[i_best]
        entry: dict[str, Any] = {"gen": gen, "nevals": len(vectors)}
        entry.update(population_stats(fitness, penalty_mm))
        entry["best"] = best_fitness  # best so far, as in the GA's rows
        entry["elapsed_s"] = time.perf_counter() - clock_start
        entry["phase"] = "refine"
        record(entry)
        gen += 1
        if on_iteration is not None:
            on_iteration(
                {
                    "strategy": {k: _plain(v) for k, v in vars(strategy).items()},
                    "np_random": _np_state(),
                    "best_vector": best_vector,
                    "best_fitness": best_fitness,
                    "evaluations": evaluations,
                    "gen": gen,
                }
            )
    return RefineOutcome(
        best_vector, best_fitness, evaluations, gen - first_generation, stop_reason
    )


def _plain(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    return value


def _np_state() -> list[Any]:
    kind, keys, pos, has_gauss, cached = np.random.get_state()
    return [kind, keys.tolist(), int(pos), int(has_gauss), float(cached)]
