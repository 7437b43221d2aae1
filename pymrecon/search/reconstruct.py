"""``reconstruct(scenario)``: the search from rest positions back to the pre-impact state."""

from __future__ import annotations

import time
from collections.abc import Callable
from concurrent.futures import Executor, ProcessPoolExecutor
from contextlib import ExitStack
from dataclasses import replace
from typing import Any

from pymrecon.errors import InputError
from pymrecon.scenario import Scenario
from pymrecon.search.ga import EvaluateMany, SearchSettings, run_ga
from pymrecon.search.problem import PENALTY_MM, ReconstructionProblem
from pymrecon.search.refine import refine_cmaes
from pymrecon.search.result import ReconstructionResult, Solution


def settings_from_scenario(scenario: Scenario, **overrides: Any) -> SearchSettings:
    """The scenario's [search] settings over the paper's defaults, then ``overrides``."""
    given = dict(scenario.search.settings) if scenario.search else {}
    try:
        return SearchSettings(**given).updated(**overrides)
    except InputError as exc:
        field = exc.field if exc.field in overrides and overrides[exc.field] is not None else None
        if field:
            raise InputError(f"--{field.replace('_', '-')}", exc.problem) from None
        raise exc.within("search", scenario.source) from None


def chunked_evaluator(
    problem: ReconstructionProblem, executor: Executor, chunks: int
) -> EvaluateMany:
    """Score candidates in ``chunks`` ordered chunks on any concurrent.futures executor."""

    def evaluate_many(vectors: list[list[float]]) -> list[float]:
        n = max(1, min(chunks, len(vectors)))
        bounds = [round(i * len(vectors) / n) for i in range(n + 1)]
        parts = [vectors[bounds[i] : bounds[i + 1]] for i in range(n)]
        return [f for part in executor.map(problem.evaluate_many, parts) for f in part]

    return evaluate_many


def reconstruct(
    scenario: Scenario,
    settings: SearchSettings | None = None,
    *,
    workers: int = 1,
    executor: Executor | None = None,
    progress: Callable[[dict[str, Any]], None] | None = None,
) -> ReconstructionResult:
    """Search the pre-impact state whose simulated rest positions match the evidence:
    the GA, then (``settings.refine_evaluations`` > 0) a CMA-ES refinement of its best.

    ``workers`` > 1 evaluates candidates in that many processes; or pass any
    ``concurrent.futures`` executor. The result does not depend on either.
    """
    problem = ReconstructionProblem.from_scenario(scenario)
    settings = settings or settings_from_scenario(scenario)
    start = time.perf_counter()
    with ExitStack() as stack:
        if executor is None and workers > 1:
            executor = stack.enter_context(ProcessPoolExecutor(max_workers=workers))
        if executor is not None:
            evaluate_many = chunked_evaluator(problem, executor, 4 * max(workers, 1))
        else:
            evaluate_many = problem.evaluate_many
        outcome = run_ga(
            problem.space, settings, evaluate_many, penalty_mm=PENALTY_MM, progress=progress
        )
        logbook = [dict(entry) for entry in outcome.logbook]
        vectors = [list(ind) for ind in outcome.hall_of_fame]
        evaluations, stop_reason = outcome.evaluations, outcome.stop_reason
        best_fitness = outcome.hall_of_fame[0].fitness.values[0]
        if settings.refine_evaluations > 0 and best_fitness >= settings.refine_target_mm:

            def record(entry: dict[str, Any]) -> None:
                logbook.append(entry)
                if progress is not None:
                    progress(entry)

            refined = refine_cmaes(
                problem.space,
                vectors[0],
                best_fitness,
                evaluate_many,
                max_evaluations=settings.refine_evaluations,
                target_mm=settings.refine_target_mm,
                sigma=settings.refine_sigma,
                population=settings.refine_population,
                seed=settings.seed,
                first_generation=outcome.generations + 1,
                penalty_mm=PENALTY_MM,
                record=record,
                clock_start=outcome.clock_start,
            )
            evaluations += refined.evaluations
            stop_reason = f"{stop_reason}, then refinement: {refined.stop_reason}"
            if refined.best_fitness < best_fitness:
                vectors = [refined.best_vector, *vectors[: settings.hall_of_fame_size - 1]]
    solutions = tuple(_solution(problem, v) for v in vectors)
    return ReconstructionResult(
        scenario=scenario,
        space=problem.space,
        settings=settings,
        logbook=tuple(logbook),
        best=solutions[0],
        hall_of_fame=solutions,
        evaluations=evaluations,
        generations=outcome.generations,
        stop_reason=stop_reason,
        wall_time_s=time.perf_counter() - start,
        workers=workers if executor is not None else 1,
    )


def _solution(problem: ReconstructionProblem, vector: list[float]) -> Solution:
    forward = problem.forward(vector)
    _, impact = problem.space.decode(vector)
    return Solution(
        vector=tuple(vector),
        values=problem.space.values(vector),
        impact=impact,
        forward=forward,
        fitness_mm=problem.score(forward),
    )


def scenario_with_solution(scenario: Scenario, solution: Solution) -> Scenario:
    """The scenario with a solution's impact coefficients (for reporting it)."""
    return replace(scenario, impact=solution.impact)
