"""``reconstruct(scenario)``: the search from rest positions back to the pre-impact state."""

from __future__ import annotations

import logging
import signal
import time
from collections.abc import Callable
from concurrent.futures import Executor, ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from contextlib import ExitStack
from dataclasses import replace
from typing import Any

from pymrecon.errors import InputError
from pymrecon.scenario import Scenario
from pymrecon.search.ga import SearchSettings, rows_of, run_ga
from pymrecon.search.problem import PENALTY_MM, ReconstructionProblem
from pymrecon.search.refine import refine_cmaes
from pymrecon.search.result import ReconstructionResult, Solution

log = logging.getLogger("pymrecon")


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
    problem: ReconstructionProblem,
    executor: Executor | WorkerPool | None,
    chunks: int,
    placed: bool = False,
) -> Any:
    """Score candidates in ``chunks`` consecutive chunks, each simulated in a Pymunk space
    of its own, on the executor's workers (or here, when there is none). The chunks depend
    on ``chunks`` only, so the results do not depend on the executor or its workers.
    Returns an :data:`EvaluateMany`, or with ``placed`` an :data:`EvaluateMoved` (the
    candidates moved to their best placement)."""
    method = problem.evaluate_placed_many if placed else problem.evaluate_many

    def evaluate_many(vectors: list[list[float]]) -> list[Any]:
        n = max(1, min(chunks, len(vectors)))
        bounds = [round(i * len(vectors) / n) for i in range(n + 1)]
        parts = [vectors[bounds[i] : bounds[i + 1]] for i in range(n)]
        mapper = executor.map if executor is not None else map
        return [f for part in mapper(method, parts) for f in part]

    return evaluate_many


def reconstruct(
    scenario: Scenario,
    settings: SearchSettings | None = None,
    *,
    workers: int = 1,
    executor: Executor | None = None,
    progress: Callable[[dict[str, Any]], None] | None = None,
    on_checkpoint: Callable[[dict[str, Any]], None] | None = None,
    resume: dict[str, Any] | None = None,
    should_stop: Callable[[], bool] | None = None,
) -> ReconstructionResult:
    """Search the pre-impact state whose simulated rest positions match the evidence:
    the GA, then (``settings.refine_evaluations`` > 0) a CMA-ES refinement of its best.

    ``workers`` > 1 evaluates candidates in that many processes; or pass any
    ``concurrent.futures`` executor. The result does not depend on either.
    ``on_checkpoint`` receives a JSON-ready snapshot after every generation or refinement
    iteration; ``resume`` continues from one, to the same result as an uninterrupted run.
    ``should_stop`` (for Ctrl-C) ends the run after the current generation.
    """
    problem = ReconstructionProblem.from_scenario(scenario)
    settings = settings or settings_from_scenario(scenario)
    start = time.perf_counter()
    with ExitStack() as stack:
        if executor is None and workers > 1:
            executor = stack.enter_context(WorkerPool(workers))
        evaluate_many = chunked_evaluator(problem, executor, settings.evaluation_spaces)

        if resume is not None and resume["phase"] == "refine":
            ga = resume["ga"]
        else:
            outcome = run_ga(
                problem.space,
                settings,
                chunked_evaluator(
                    problem, executor, settings.evaluation_spaces, settings.placement
                ),
                penalty_mm=PENALTY_MM,
                feasible=problem.feasible_many,
                progress=progress,
                should_stop=should_stop,
                resume=resume["ga"] if resume else None,
                on_generation=(lambda snap: on_checkpoint({"phase": "ga", "ga": snap}))
                if on_checkpoint
                else None,
            )
            ga = {
                "hall_of_fame": rows_of(outcome.hall_of_fame),
                "logbook": [dict(entry) for entry in outcome.logbook],
                "evaluations": outcome.evaluations,
                "feasibility_checks": outcome.feasibility_checks,
                "generations": outcome.generations,
                "stop_reason": outcome.stop_reason,
                "elapsed_s": time.perf_counter() - outcome.clock_start,
            }
        logbook = [
            dict(e)
            for e in (
                resume["logbook"] if resume and resume["phase"] == "refine" else ga["logbook"]
            )
        ]
        vectors = [row[:-1] for row in ga["hall_of_fame"]]
        best_fitness = ga["hall_of_fame"][0][-1]
        evaluations, stop_reason = ga["evaluations"], ga["stop_reason"]
        if (
            settings.refine_evaluations > 0
            and best_fitness >= settings.refine_target_mm
            and stop_reason != "interrupted"
        ):
            clock_start = time.perf_counter() - (
                resume["elapsed_s"] if resume and resume["phase"] == "refine" else ga["elapsed_s"]
            )

            def record(entry: dict[str, Any]) -> None:
                logbook.append(entry)
                if progress is not None:
                    progress(entry)

            def checkpoint(snap: dict[str, Any]) -> None:
                if on_checkpoint is not None:
                    on_checkpoint(
                        {
                            "phase": "refine",
                            "ga": ga,
                            "logbook": logbook,
                            "refine": snap,
                            "elapsed_s": time.perf_counter() - clock_start,
                        }
                    )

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
                first_generation=ga["generations"] + 1,
                penalty_mm=PENALTY_MM,
                record=record,
                clock_start=clock_start,
                on_iteration=checkpoint,
                should_stop=should_stop,
                resume=resume["refine"] if resume and resume["phase"] == "refine" else None,
                elites=vectors,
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
        generations=ga["generations"],
        stop_reason=stop_reason,
        feasibility_checks=ga.get("feasibility_checks", 0),
        wall_time_s=time.perf_counter() - start,
        workers=workers if executor is not None else 1,
    )


class WorkerError(RuntimeError):
    """Worker processes kept dying: the run stops (its last checkpoint is kept)."""


class WorkerPool:
    """A process pool that is rebuilt when a worker dies, the lost candidates evaluated again
    (evaluation is deterministic, so the result is the same)."""

    ATTEMPTS = 3

    def __init__(self, workers: int) -> None:
        self.workers = workers
        self.executor = self._new()

    def _new(self) -> ProcessPoolExecutor:
        return ProcessPoolExecutor(max_workers=self.workers, initializer=ignore_sigint)

    def map(self, fn: Callable[[Any], Any], parts: list[Any]) -> list[Any]:
        for _ in range(self.ATTEMPTS):
            try:
                return list(self.executor.map(fn, parts))
            except BrokenProcessPool:
                log.warning("a worker process died; evaluating its candidates again")
                self.executor.shutdown(wait=False, cancel_futures=True)
                self.executor = self._new()
        raise WorkerError(f"worker processes died {self.ATTEMPTS} times in one generation")

    def __enter__(self) -> WorkerPool:
        return self

    def __exit__(self, *exc: object) -> None:
        self.executor.shutdown(wait=True, cancel_futures=True)


def ignore_sigint() -> None:
    """Worker initialiser: Ctrl-C is the main process's to handle (it ends the generation)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _solution(problem: ReconstructionProblem, vector: list[float]) -> Solution:
    forward = problem.forward(vector)
    _, impact = problem.space.decode(vector)
    return Solution(
        vector=tuple(vector),
        values=problem.space.values(vector),
        impact=impact,
        forward=forward,
        fitness_mm=problem.score(forward, vector),
    )


def scenario_with_solution(scenario: Scenario, solution: Solution) -> Scenario:
    """The scenario with a solution's impact coefficients (for reporting it)."""
    return replace(scenario, impact=solution.impact)
