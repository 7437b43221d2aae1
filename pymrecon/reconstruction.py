"""``reconstruct(scenario)``: the search from rest positions back to the pre-impact state."""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from concurrent.futures import Executor
from contextlib import ExitStack
from dataclasses import replace
from pathlib import Path
from typing import Any

from pymrecon.algorithms.cmaes import refine_cmaes
from pymrecon.algorithms.ga import NoPhysicalCandidate, SearchSettings, rows_of, run_ga
from pymrecon.errors import InputError
from pymrecon.inference.diagnose import explain_no_physical_impact
from pymrecon.inference.problem import PENALTY_MM, ReconstructionProblem
from pymrecon.inference.result import ReconstructionResult, Solution
from pymrecon.io.results import result_to_dict, truth_error, write_results
from pymrecon.model.scenario import Scenario
from pymrecon.parallel.workers import (
    WorkerError,
    WorkerPool,
    spaces_for,
    split,
    usable_workers,
)
from pymrecon.plot.figures import convergence_figure, rest_overlay_figure
from pymrecon.plot.report import render_motion, write_reconstruction_figures

__all__ = [
    "BatchProgress",
    "WorkerError",
    "WorkerPool",
    "chunked_evaluator",
    "reconstruct",
    "settings_from_scenario",
]

log = logging.getLogger("pymrecon")


#: Settings checked against each other: a problem of the first names the others too.
RELATED_SETTINGS = {
    "elite": ("population",),
    "refine_evaluations": ("refine_population",),
}
#: Called as a batch is worked through: (candidates done, candidates in the batch), and
#: optionally what is done to them ("evaluating" by default, "checking" in the repair).
BatchProgress = Callable[..., None]


def settings_from_scenario(
    scenario: Scenario, *, origin: str = "command line", **overrides: Any
) -> SearchSettings:
    """The scenario's [search] settings over the paper's defaults, then ``overrides``
    (given on the ``origin``). A setting refused, alone or against another one, is named
    with where it came from."""
    given = dict(scenario.search.settings) if scenario.search else {}
    chosen = {k: v for k, v in overrides.items() if v is not None}
    try:
        return SearchSettings(**{**given, **chosen})
    except InputError as exc:
        field = exc.field
        defaults = SearchSettings.__dataclass_fields__

        def described(name: str) -> str:
            if name in chosen:
                return f"{name} = {chosen[name]!r} (--{name.replace('_', '-')}, {origin})"
            if name in given:
                return f"{name} = {given[name]!r} (search.{name} in {scenario.source})"
            return f"{name} = {defaults[name].default!r} (the default)"

        related = [r for r in RELATED_SETTINGS.get(field, ()) if r in chosen or r in given]
        problem = exc.problem
        if related or field in chosen:
            problem = f"{described(field)} {exc.problem.split(', got ')[0]}"
            if related:
                problem += ", with " + ", ".join(described(r) for r in related)
        if any(name in chosen for name in (field, *related)):
            name = field if field in chosen else next(r for r in related if r in chosen)
            raise InputError(f"--{name.replace('_', '-')}", problem) from None
        raise InputError(f"search.{field}", problem, scenario.source) from None


def chunked_evaluator(
    problem: ReconstructionProblem,
    executor: Executor | WorkerPool | None,
    chunks: int,
    placed: bool = False,
    progress: BatchProgress | None = None,
) -> Any:
    """Score candidates in consecutive chunks, each simulated in a Pymunk space of its
    own, on the executor's workers (or here, when there is none): ``chunks`` of them, more
    for batches above :data:`pymrecon.parallel.workers.MAX_SPACE_CANDIDATES` per space. The
    chunks depend on the batch and ``chunks`` only, so the results do not depend on the
    executor or its workers. ``progress`` hears of each chunk done. Returns an
    :data:`EvaluateMany`, or with ``placed`` an :data:`EvaluateMoved` (the candidates moved
    to their best placement)."""
    method = problem.evaluate_placed_many if placed else problem.evaluate_many

    def evaluate_many(vectors: list[list[float]]) -> list[Any]:
        parts = split(vectors, spaces_for(len(vectors), chunks))
        done = [0]

        def tick(out: list[Any]) -> None:
            done[0] += len(out)
            if progress is not None:
                progress(done[0], len(vectors))

        if progress is not None:
            progress(0, len(vectors))
        if isinstance(executor, WorkerPool):
            results = executor.map(method, parts, on_result=tick)
        else:
            results = []
            for out in (executor.map if executor is not None else map)(method, parts):
                results.append(out)
                tick(out)
        return [f for part in results for f in part]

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
    batch_progress: BatchProgress | None = None,
) -> Reconstruction:
    """Search the pre-impact state whose simulated rest positions match the evidence:
    the GA, then (``settings.refine_evaluations`` > 0) a CMA-ES refinement of its best.

    ``workers`` > 1 evaluates candidates in that many processes; or pass any
    ``concurrent.futures`` executor. The result does not depend on either.
    ``on_checkpoint`` receives a JSON-ready snapshot after every generation or refinement
    iteration; ``resume`` continues from one, to the same result as an uninterrupted run.
    ``should_stop`` (for Ctrl-C) ends the run after the current generation;
    ``batch_progress`` hears how far the evaluation of each batch has got.
    ``workers`` is capped at the cores and at the Pymunk spaces a generation is split into
    (a warning says so). A search whose initial population holds no physical impact stops
    with an InputError naming the bounds that exclude them.
    """
    problem = ReconstructionProblem.from_scenario(scenario)
    settings = settings or settings_from_scenario(scenario)
    if executor is None and workers > 1:
        largest = max(settings.population, settings.refine_population or 0)
        workers, why = usable_workers(workers, largest, settings.evaluation_spaces)
        if why:
            log.warning(why)
    start = time.perf_counter()
    with ExitStack() as stack:
        if executor is None and workers > 1:
            executor = stack.enter_context(WorkerPool(workers))
        spaces = settings.evaluation_spaces
        evaluate_many = chunked_evaluator(problem, executor, spaces, progress=batch_progress)

        if resume is not None and resume["phase"] == "refine":
            ga = resume["ga"]
        else:
            try:
                outcome = run_ga(
                    problem.space,
                    settings,
                    chunked_evaluator(
                        problem, executor, spaces, settings.placement, progress=batch_progress
                    ),
                    penalty_mm=PENALTY_MM,
                    feasible=problem.feasible_many,
                    progress=progress,
                    should_stop=should_stop,
                    resume=resume["ga"] if resume else None,
                    on_generation=(lambda snap: on_checkpoint({"phase": "ga", "ga": snap}))
                    if on_checkpoint
                    else None,
                    batch_progress=batch_progress,
                )
            except NoPhysicalCandidate as exc:
                why = explain_no_physical_impact(scenario, problem.space, seed=settings.seed)
                raise InputError("search.bounds", f"{exc}: {why}", scenario.source) from None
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
    return Reconstruction(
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


class Reconstruction(ReconstructionResult):
    """A :class:`ReconstructionResult` (plain data) with its export and figures as methods:
    pymrecon.io.results writes it, pymrecon.plot draws it."""

    def to_dict(self) -> dict[str, Any]:
        return result_to_dict(self)

    def truth_error(self) -> dict[str, Any] | None:
        return truth_error(self)

    def write(self, directory: str | Path, figures: bool = True) -> list[Path]:
        """result.json, logbook.csv, logbook.json, hall_of_fame.json, a copy of the scenario
        file and (``figures``) convergence.png and rest_overlay.png in ``directory``."""
        paths = write_results(self, directory)
        if figures:
            paths += self.save_figures(directory)
        return paths

    # Figures: drawn by pymrecon.plot (matplotlib is imported only when asked for).
    def plot_convergence(self) -> Any:
        """Best and mean fitness per generation (a matplotlib Figure)."""
        return convergence_figure(self.logbook, self.settings.threshold_mm)

    def plot_rest_overlay(self) -> Any:
        """Impact configuration, paths and measured vs simulated rest outlines (a Figure)."""
        return rest_overlay_figure(
            replace(self.scenario, impact=self.best.impact),
            self.best.forward,
            stiffness=self.best.values,
        )

    def save_figures(self, directory: str | Path) -> list[Path]:
        return write_reconstruction_figures(self, directory)

    def render_video(self, path: str | Path, **options: Any) -> int:
        """MP4 (or GIF, ``gif=True``) of the best solution's motion; see plot.report."""
        return render_motion(
            self.scenario, self.best.forward.pre_impact, self.best.impact, path, **options
        )
