"""``reconstruct(scenario)``: the search from rest positions back to the pre-impact state.

The search is a short loop over ask/tell algorithms (pymrecon.algorithms): the GA, then
the CMA-ES refinement of its best. Each asks for gene vectors, a runner evaluates them
(pymrecon.parallel: here, in worker processes, or on any executor), the algorithm is told
their :class:`~pymrecon.inference.evaluation.Evaluation` records, and the whole state goes
to the checkpoint. The checkpoint's state is, by phase::

    {"phase": "ga", "ga": GeneticAlgorithm.state_dict()}
    {"phase": "refine", "ga": GeneticAlgorithm.outcome(), "logbook": every row so far,
     "refine": CMAESRefinement.state_dict() but its logbook rows (they follow the GA's
     in "logbook")}
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Sequence
from concurrent.futures import Executor
from contextlib import ExitStack
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from pymrecon.algorithms.algorithm import Algorithm
from pymrecon.algorithms.cmaes import CMAESRefinement
from pymrecon.algorithms.ga import GeneticAlgorithm, NoPhysicalCandidate, SearchSettings
from pymrecon.algorithms.sampler import TAU_MULTIPLE, Ensembles
from pymrecon.errors import InputError
from pymrecon.inference.diagnose import explain_no_physical_impact
from pymrecon.inference.evaluation import AT_REST, Evaluation, rank_of_row
from pymrecon.inference.genes import period_of
from pymrecon.inference.identifiability import identifiability
from pymrecon.inference.posterior import LogPosterior, Prior, jacobian, laplace_starts
from pymrecon.inference.problem import ReconstructionProblem
from pymrecon.inference.result import ReconstructionResult, Solution, scenario_with_solution
from pymrecon.inference.uncertainty import NEGLIGIBLE_MODE, Chain, Uncertainty, summarise
from pymrecon.model.quantities import SPEED_MAX_KMH
from pymrecon.model.scenario import Scenario
from pymrecon.parallel.chunks import (
    derived_chunk,
    ensemble_round,
    evaluate_chunk,
    split,
    whitened_chunk,
)
from pymrecon.parallel.runner import (
    BatchEvaluator,
    BatchProgress,
    ExecutorRunner,
    Runner,
    SerialRunner,
    held,
)
from pymrecon.parallel.workers import ProcessRunner, WorkerError, usable_workers

__all__ = [
    "BatchProgress",
    "Reconstruction",
    "WorkerError",
    "drive",
    "reconstruct",
    "settings_from_scenario",
]

log = logging.getLogger("pymrecon")

#: Settings checked against each other: a problem of the first names the others too.
RELATED_SETTINGS = {
    "elite": ("population",),
    "refine_evaluations": ("refine_population",),
}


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


#: Receives each logbook row as it is recorded (and each row of the sampler's trace, whose
#: ``phase`` is "posterior").
Progress = Callable[[dict[str, Any]], None]


def drive(
    algorithm: Algorithm,
    evaluate: Callable[[list[list[float]]], list[Evaluation]],
    *,
    progress: Progress | None = None,
    checkpoint: Callable[[], None] | None = None,
    should_stop: Callable[[], bool] | None = None,
    checkpoint_interval_s: float = 0.0,
) -> bool:
    """Ask, evaluate, tell and checkpoint until ``algorithm`` is done; True when
    ``should_stop`` ended it first (asked before each step, once the algorithm has a best
    to report: a GA's initial population is always evaluated). The checkpoint follows
    every step, or with ``checkpoint_interval_s`` the steps at least that long after the
    last checkpoint (or the start), the last step and the one before a stop: a resume
    continues any of them to the same result, and an interruption loses at most that long
    of work."""
    last, pending = time.monotonic(), False
    while not algorithm.done:
        if should_stop is not None and algorithm.best is not None and should_stop():
            if checkpoint is not None and pending:
                checkpoint()
            return True
        entry = algorithm.tell(evaluate(algorithm.ask()))
        if progress is not None:
            progress(entry)
        if checkpoint is not None:
            now = time.monotonic()
            if algorithm.done or now - last >= checkpoint_interval_s:
                checkpoint()
                last, pending = now, False
            else:
                pending = True
    return False


def _runner(
    stack: ExitStack,
    runner: Runner | None,
    executor: Executor | None,
    workers: int,
    settings: SearchSettings,
    problem: ReconstructionProblem,
) -> Runner:
    """The runner asked for, or one on ``executor``, or ``workers`` processes (capped at
    what can work, with a warning; each holds ``problem`` from its start), or this
    process."""
    if runner is not None:
        return runner
    if executor is not None:
        return ExecutorRunner(executor, workers)
    if workers > 1:
        largest = max(settings.population, settings.refine_population or 0)
        workers, why = usable_workers(workers, largest, settings.evaluation_spaces)
        if why:
            log.warning(why)
    if workers > 1:
        return stack.enter_context(ProcessRunner(workers, resident={"problem": problem}))
    return SerialRunner()


def reconstruct(
    scenario: Scenario,
    settings: SearchSettings | None = None,
    *,
    workers: int = 1,
    executor: Executor | None = None,
    runner: Runner | None = None,
    progress: Progress | None = None,
    on_checkpoint: Callable[[dict[str, Any]], None] | None = None,
    resume: dict[str, Any] | None = None,
    should_stop: Callable[[], bool] | None = None,
    batch_progress: BatchProgress | None = None,
    speed_limits: dict[str, float] | None = None,
    checkpoint_interval_s: float = 0.0,
) -> Reconstruction:
    """Search the pre-impact state whose simulated rest positions match the evidence:
    the GA, then (``settings.refine_evaluations`` > 0) a CMA-ES refinement of its best.

    ``workers`` > 1 evaluates candidates in that many processes; or pass any
    ``concurrent.futures``-like executor (``executor``: a process pool, Dask's
    ``client.get_executor()``) or a :class:`pymrecon.parallel.runner.Runner`. The result
    does not depend on any of them. ``on_checkpoint`` receives a JSON-ready snapshot after
    every generation or refinement iteration (with ``checkpoint_interval_s``, at most one
    in that time, but always the last before a stop and the last of each phase; see
    :func:`drive`); ``resume`` continues from one, to the same result as an uninterrupted
    run. ``should_stop`` (for Ctrl-C) ends the run after the
    current generation; ``batch_progress`` hears how far the evaluation of each batch has
    got. ``workers`` is capped at the cores and at the Pymunk spaces a generation is split
    into (a warning says so). A search whose initial population holds no physical impact
    stops with an InputError naming the bounds that exclude them.

    Then (``settings.posterior``) the posterior of the genes is sampled from every distinct
    basin the search found (pymrecon.algorithms.sampler), and the result's ``uncertainty``
    holds the intervals, the probabilities that each vehicle in ``speed_limits`` (km/h by
    name) was faster, the diagnostics and the warnings (pymrecon.inference.uncertainty);
    None when it was skipped, or interrupted (resume to finish it).
    """
    problem = ReconstructionProblem.from_scenario(scenario)
    settings = settings or settings_from_scenario(scenario)
    limits = check_speed_limits(scenario, speed_limits, genes=problem.space.names)
    start = time.perf_counter()
    phase = resume["phase"] if resume is not None else "ga"
    with ExitStack() as stack:
        run = _runner(stack, runner, executor, workers, settings, problem)
        search = _Search(
            problem,
            settings,
            BatchEvaluator(problem, run, settings.evaluation_spaces, batch_progress),
            progress,
            on_checkpoint,
            should_stop,
            batch_progress,
            checkpoint_interval_s,
        )
        if phase == "posterior":
            ga = resume["ga"]  # type: ignore[index]
            found = resume["search"]  # type: ignore[index]
            logbook, vectors = list(found["logbook"]), [list(v) for v in found["vectors"]]
            evaluations, stop_reason = int(found["evaluations"]), str(found["stop_reason"])
        else:
            ga = (
                resume["ga"]
                if phase == "refine"
                else search.genetic(  # type: ignore[index]
                    resume["ga"] if resume is not None else None
                )
            )
            logbook, vectors, evaluations, stop_reason = search.refined(
                ga, resume if phase == "refine" else None
            )
        # each simulated again on its own, the one-candidate path, shared out among workers
        solutions = tuple(run.map(partial(_solution, held(run, problem)), vectors))
        uncertainty = None
        if settings.posterior and "interrupted" not in stop_reason and solutions[0].at_rest:
            found = {
                "logbook": logbook,
                "vectors": vectors,
                "evaluations": evaluations,
                "stop_reason": stop_reason,
            }
            uncertainty = search.posterior(
                ga, found, solutions, resume if phase == "posterior" else None, limits
            )
            if uncertainty is None:
                stop_reason += ", then posterior: interrupted"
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
        workers=run.workers,
        uncertainty=uncertainty,
        speed_limits=limits,
    )


def check_speed_limits(
    scenario: Scenario,
    limits: dict[str, float] | None,
    field: str = "--speed-limit",
    genes: Sequence[str] | None = None,
) -> dict[str, float]:
    """Speed limits (km/h) by vehicle name, checked: a vehicle of the scenario whose speed
    is searched (one of ``genes``, where given), a speed within [0, SPEED_MAX_KMH]."""
    out = {}
    for name, value in (limits or {}).items():
        if name not in scenario.names:
            raise InputError(
                field,
                f"{name!r} is not a vehicle of the scenario ({', '.join(scenario.names)})",
                scenario.source,
            )
        if genes is not None and f"{name}.speed_kmh" not in genes:
            raise InputError(
                field,
                f"{name}'s speed is not searched (it is fixed in the scenario): there is no "
                "posterior of it to compare with a limit",
                scenario.source,
            )
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise InputError(field, f"{name}: the limit must be a number of km/h, got {value!r}")
        if not 0.0 <= float(value) <= SPEED_MAX_KMH:
            raise InputError(
                field,
                f"{name}: the limit must be within [0, {SPEED_MAX_KMH:g}] km/h, got {value:g}",
            )
        out[name] = float(value)
    return out


@dataclass(frozen=True)
class _Search:
    """The two phases of a reconstruction, each ``drive`` over an algorithm, evaluated by
    ``evaluate`` and checkpointed in the layout of the module's docstring."""

    problem: ReconstructionProblem
    settings: SearchSettings
    evaluate: BatchEvaluator
    progress: Progress | None
    on_checkpoint: Callable[[dict[str, Any]], None] | None
    should_stop: Callable[[], bool] | None
    batch_progress: BatchProgress | None
    checkpoint_interval_s: float = 0.0

    def genetic(self, resume: dict[str, Any] | None) -> dict[str, Any]:
        """Run (or, from a GA ``state_dict``, continue) the GA; its outcome."""
        problem, settings = self.problem, self.settings
        ga = GeneticAlgorithm(
            problem.space, settings, problem.feasible_many, batch_progress=self.batch_progress
        )
        if resume is not None:
            ga.load_state_dict(resume)
        on_checkpoint = self.on_checkpoint
        try:
            interrupted = drive(
                ga,
                lambda vectors: self.evaluate(vectors, placed=settings.placement),
                progress=self.progress,
                checkpoint=(lambda: on_checkpoint({"phase": "ga", "ga": ga.state_dict()}))
                if on_checkpoint is not None
                else None,
                should_stop=self.should_stop,
                checkpoint_interval_s=self.checkpoint_interval_s,
            )
        except NoPhysicalCandidate as exc:
            scenario = problem.scenario
            why = explain_no_physical_impact(scenario, problem.space, seed=settings.seed)
            raise InputError("search.bounds", f"{exc}: {why}", scenario.source) from None
        return ga.outcome("interrupted" if interrupted else None)

    def refined(
        self, ga: dict[str, Any], resume: dict[str, Any] | None
    ) -> tuple[list[dict[str, Any]], list[list[float]], int, str]:
        """The CMA-ES refinement of the GA's best (from ``resume``, a refinement-phase
        state), unless it is off, the GA's best is at the target already or the GA was
        interrupted. Returns every logbook row, the best distinct gene vectors (the best
        first), the evaluations and the stop reason of the whole search."""
        settings, n = self.settings, len(self.problem.space)
        logbook = [dict(e) for e in ga["logbook"]]
        vectors = [list(row[:n]) for row in ga["hall_of_fame"]]
        best_rank = rank_of_row(ga["hall_of_fame"][0][n:])
        evaluations, stop_reason = ga["evaluations"], ga["stop_reason"]
        at_target = best_rank[0] == AT_REST and best_rank[2] < settings.refine_target_mm
        if settings.refine_evaluations == 0 or at_target or stop_reason == "interrupted":
            return logbook, vectors, evaluations, stop_reason
        cma = CMAESRefinement(
            self.problem.space,
            vectors[0],
            best_rank,
            settings,
            first_generation=ga["generations"] + 1,
            elites=vectors,
            elapsed_s=ga["elapsed_s"],
        )
        if resume is not None:
            cma.load_state_dict({**resume["refine"], "logbook": resume["logbook"][len(logbook) :]})
        on_checkpoint = self.on_checkpoint

        def checkpoint() -> None:
            assert on_checkpoint is not None
            state = cma.state_dict()
            rows = state.pop("logbook")
            on_checkpoint({"phase": "refine", "ga": ga, "logbook": logbook + rows, "refine": state})

        interrupted = drive(
            cma,
            lambda vectors: self.evaluate(vectors, placed=False),
            progress=self.progress,
            checkpoint=checkpoint if on_checkpoint is not None else None,
            should_stop=self.should_stop,
            checkpoint_interval_s=self.checkpoint_interval_s,
        )
        why = "interrupted" if interrupted else cma.stop_reason
        if cma.best_rank < best_rank:
            vectors = [cma.best_vector, *vectors[: settings.hall_of_fame_size - 1]]
        return (
            logbook + [dict(e) for e in cma.logbook],
            vectors,
            evaluations + cma.evaluations,
            f"{stop_reason}, then refinement: {why}",
        )

    def posterior(
        self,
        ga: dict[str, Any],
        found: dict[str, Any],
        solutions: Sequence[Solution],
        resume: dict[str, Any] | None,
        speed_limits: dict[str, float],
    ) -> Uncertainty | None:
        """Sample the posterior from the basins of ``solutions`` (a posterior-phase state:
        ``resume``); its summary, or None when ``should_stop`` interrupted it (the state is
        checkpointed first)."""
        problem, settings = self.problem, self.settings
        space = problem.space
        prior = Prior.of(space)
        log_posterior = LogPosterior(prior)
        fame = [
            (np.array(s.vector), log_posterior.of_one(s.vector, s.evaluation), s.evaluation.chi2)
            for s in solutions
            if s.at_rest
        ]
        fame.sort(key=lambda f: -f[1])
        # the few candidates below, each batch one space (as in this process) on a worker,
        # whose kernels are loaded: the results are the same wherever they run
        run, sent = self.evaluate.runner, held(self.evaluate.runner, problem)

        def evaluate_one_space(vectors: list[list[float]]) -> list[Evaluation]:
            return run.map(partial(evaluate_chunk, sent, False), [vectors])[0]

        def whitened_one_space(vectors: list[list[float]]) -> NDArray[np.float64]:
            return run.map(partial(whitened_chunk, sent), [vectors])[0]

        basins = distinct_basins(
            problem,
            log_posterior,
            [f[0] for f in fame],
            [f[1] for f in fame],
            settings.posterior_modes,
            evaluate=evaluate_one_space,
        )
        d = len(space)
        walkers = settings.walkers_for(d)
        rng = np.random.default_rng(settings.seed)
        jacobians = [jacobian(whitened_one_space, fame[b][0], prior.support) for b in basins]
        # each basin's ensembles, independent: each starts from its own draws
        members = [b for b in basins for _ in range(settings.ensembles_for(d))]
        jacobian_of = dict(zip(basins, jacobians, strict=True))
        starts = np.stack(
            [laplace_starts(fame[b][0], jacobian_of[b], prior, walkers, rng) for b in members]
        )
        speeds = [i for i, n in enumerate(space.names) if n.endswith(".speed_kmh")]
        sampler = Ensembles(
            starts,
            np.stack([fame[b][0] for b in members]),
            prior.support,
            log_posterior,
            seed=settings.seed,
            max_evaluations=settings.posterior_evaluations,
            ess_target=settings.posterior_ess,
            watched=speeds or range(d),
        )
        if resume is not None:
            sampler.load_state_dict(resume["posterior"])
        on_checkpoint = self.on_checkpoint

        def checkpoint() -> None:
            if on_checkpoint is not None:
                state = sampler.state_dict()
                on_checkpoint({"phase": "posterior", "ga": ga, "search": found, "posterior": state})

        last = time.monotonic()  # checkpoints as drive() makes them
        while not sampler.done:
            if self.should_stop is not None and self.should_stop():
                checkpoint()
                return None
            # a round: each ensemble's steps as one task (on a worker of its own, where
            # there are as many), its batches one space each: the same wherever they run
            row = sampler.absorb(run.map(partial(ensemble_round, sent), sampler.tasks()))
            if row is not None:
                if self.progress is not None:
                    self.progress({"phase": "posterior", **row, "ess_target": sampler.ess_target})
                if time.monotonic() - last >= self.checkpoint_interval_s:
                    checkpoint()
                    last = time.monotonic()
        names = space.names
        widths = space.high - space.low
        chain = Chain(
            kept=sampler.kept(),
            log_probs=np.array(sampler.log_probs)[sampler.steps - len(sampler.kept()) :],
            tau=sampler.autocorrelation(),
            acceptance=sampler.acceptance(),
            converged=sampler.converged,
            stop_reason=sampler.stop_reason,
            steps=sampler.steps,
            evaluations=sampler.evaluations,
            tau_multiple=TAU_MULTIPLE,
            ess_target=sampler.ess_target,
            wall_time_s=sampler.elapsed_s(),
            budget=sampler.max_evaluations,
        )
        ident = identifiability(jacobians[0], names, widths)
        unsigned = [t.name for t in problem.extra.terms if not t.signed] if problem.extra else []
        if unsigned:
            ident["text"].append(
                f"Not in this linear diagnosis: {', '.join(unsigned)} (distances, flat to first "
                "order at a close fit), so the evidence may determine more than it says; the "
                "intervals include them."
            )
        return summarise(
            problem, chain, fame, ident, speed_limits, derive=partial(_derive, self.evaluate.runner)
        )


def _derive(
    runner: Runner, problem: ReconstructionProblem, vectors: NDArray[np.float64]
) -> tuple[list[str], list[str], NDArray[np.float64]]:
    """:func:`~pymrecon.inference.uncertainty.derived_quantities` of the posterior's
    samples, shared out among the runner's workers (each vector's values are its own, so
    the split changes nothing)."""
    parts = split(vectors, max(1, runner.workers))
    results = runner.map(partial(derived_chunk, held(runner, problem)), parts)
    names, units, _ = results[0]
    return names, units, np.concatenate([values for _, _, values in results])


def distinct_basins(
    problem: ReconstructionProblem,
    log_posterior: LogPosterior,
    vectors: Sequence[Any],
    log_posteriors: Sequence[float],
    most: int,
    evaluate: Callable[[list[list[float]]], list[Evaluation]] | None = None,
) -> list[int]:
    """The candidates (indices; ``vectors`` best first) that each start a basin of the
    posterior: one whose posterior density is within e^NEGLIGIBLE_MODE of the best's and
    that no better chosen one reaches along a straight line without the density falling
    more than e^BASIN_DIP below the lower of the two (checked at BASIN_CHECKS points; two
    candidates within BASIN_DISTANCE of every gene's range are one basin without a check);
    at most ``most``. The candidates' own evaluations are not redone: the checks are
    simulated by ``evaluate`` (default: ``problem.evaluate_many``, here), each line in one
    space."""
    evaluate = problem.evaluate_many if evaluate is None else evaluate
    space = problem.space
    widths = space.high - space.low
    periods = np.array([period_of(space, n) for n in space.names])
    wraps = np.isfinite(periods)
    chosen: list[int] = []
    for i, (x, lp) in enumerate(zip(vectors, log_posteriors, strict=True)):
        if not np.isfinite(lp) or lp < log_posteriors[0] - NEGLIGIBLE_MODE:
            continue
        joined = False
        for j in chosen:
            delta = np.asarray(x, dtype=float) - np.asarray(vectors[j], dtype=float)
            delta[wraps] = (delta[wraps] + 0.5 * periods[wraps]) % periods[wraps] - 0.5 * periods[
                wraps
            ]
            if np.all(np.abs(delta) <= BASIN_DISTANCE * np.where(widths > 0, widths, 1.0)):
                joined = True
                break
            t = np.linspace(0.0, 1.0, BASIN_CHECKS + 2)[1:-1, None]
            line = np.asarray(vectors[j], dtype=float) + t * delta
            line = log_posterior.prior.support.wrap(line)
            values = log_posterior(line, evaluate(line.tolist()))
            if np.all(values >= min(lp, log_posteriors[j]) - BASIN_DIP):
                joined = True
                break
        if not joined:
            chosen.append(i)
        if len(chosen) == most:
            break
    return chosen


#: Two candidates within this fraction of every gene's range are in one basin.
BASIN_DISTANCE = 0.02
#: Points on the line between two candidates where the posterior density is checked, and
#: how far (log) below the lower of the two it may fall for them to share a basin.
BASIN_CHECKS = 3
BASIN_DIP = 2.0


def _solution(problem: ReconstructionProblem, vector: Sequence[float]) -> Solution:
    """A candidate simulated again on its own (the one-candidate path), in physical terms
    (a worker may run this)."""
    forward = problem.forward(vector)
    _, impact = problem.space.decode(vector)
    return Solution(
        vector=tuple(vector),
        values=problem.space.values(vector),
        impact=impact,
        forward=forward,
        evaluation=problem.evaluation_of(forward, vector),
        inputs=problem.space.inputs(vector),
    )


class Reconstruction(ReconstructionResult):
    """A :class:`ReconstructionResult` (plain data) with its export and figures as methods:
    pymrecon.io.results writes it, pymrecon.plot draws it."""

    # pymrecon.io and pymrecon.plot (a layer below) are imported when asked for: a search
    # needs neither, and matplotlib takes a while to import.
    def to_dict(self) -> dict[str, Any]:
        from pymrecon.io.results import result_to_dict

        return result_to_dict(self)

    def truth_error(self) -> dict[str, Any] | None:
        from pymrecon.io.results import truth_error

        return truth_error(self)

    def write(self, directory: str | Path, figures: bool = True) -> list[Path]:
        """result.json, logbook.csv, logbook.json, hall_of_fame.json, posterior.csv (with a
        posterior), a copy of the scenario file and (``figures``) convergence.png,
        rest_overlay.png and posterior.png in ``directory``."""
        from pymrecon.io.results import write_results

        paths = write_results(self, directory)
        if figures:
            paths += self.save_figures(directory)
        return paths

    # Figures: drawn by pymrecon.plot (matplotlib is imported only when asked for).
    def plot_convergence(self) -> Any:
        """Best and mean fitness per generation (a matplotlib Figure)."""
        from pymrecon.plot.figures import convergence_figure

        return convergence_figure(self.logbook, self.settings.threshold_mm)

    def plot_rest_overlay(self) -> Any:
        """Impact configuration, paths and measured vs simulated rest outlines (a Figure)."""
        from pymrecon.plot.figures import rest_overlay_figure

        return rest_overlay_figure(
            scenario_with_solution(self.scenario, self.best),
            self.best.forward,
            stiffness=self.best.values,
        )

    def save_figures(self, directory: str | Path) -> list[Path]:
        from pymrecon.plot.report import write_reconstruction_figures

        return write_reconstruction_figures(self, directory)

    def render_video(self, path: str | Path, **options: Any) -> int:
        """MP4 (or GIF, ``gif=True``) of the best solution's motion; see plot.report."""
        from pymrecon.plot.report import render_motion

        return render_motion(
            scenario_with_solution(self.scenario, self.best),
            self.best.forward.pre_impact,
            self.best.impact,
            path,
            **options,
        )
