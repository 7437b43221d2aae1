"""Local refinement after the GA (the paper's "GA with classical optimisation"): DEAP's
CMA-ES started at the best GA solution, in coordinates scaled to the bounds, as an
ask/tell object.

Samples outside the bounds are reflected back in before they are evaluated (and the
strategy is updated with the reflected points). Samples are ranked by their evaluation's
rank (tier, violation, objective; see pymrecon.inference.evaluation), as the GA ranks. The
strategy draws from numpy's generator: a generator of the refinement's own, seeded from
the run's seed and swapped in for numpy's global one only while DEAP samples, so a
refinement is reproducible and nothing else moves it.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from typing import Any

import numpy as np
from deap import cma

from pymrecon.algorithms.algorithm import AskTellError, Stopwatch
from pymrecon.algorithms.ga import Individual
from pymrecon.algorithms.logbook import new_logbook, rank_stats, row
from pymrecon.algorithms.operators import reflect
from pymrecon.inference.evaluation import AT_REST, Evaluation, Rank, rank_of_row, rank_row
from pymrecon.inference.genes import GeneSpace
from pymrecon.model.settings import SearchSettings

#: The step size below which the strategy has converged, and above which (in ranges of
#: the bounds) it has diverged.
SIGMA_CONVERGED, SIGMA_DIVERGED = 1e-9, 1e3


def samples_per_iteration(population: int, genes: int) -> int:
    """CMA-ES samples per iteration: ``population``, or 0 for twice CMA-ES's default
    4 + 3 ln n."""
    return population or 2 * (4 + int(3 * math.log(genes)))


def numpy_seed(seed: int) -> int:
    """The seed of the refinement's numpy generator for a run's seed."""
    return (seed * 7919 + 17) % 2**32


@contextmanager
def _numpy_global(state: list[Any]) -> Iterator[None]:
    """numpy's global generator in ``state`` (a list, updated in place) while inside."""
    saved = np.random.get_state()
    np.random.set_state(_np_tuple(state))
    try:
        yield
    finally:
        state[:] = _np_list(np.random.get_state())
        np.random.set_state(saved)


class CMAESRefinement:
    """CMA-ES from ``start`` (with rank ``start_rank``) until the best came to rest with an
    objective below ``settings.refine_target_mm``, the evaluation budget
    (``settings.refine_evaluations``), a collapsed step size or a diverged one.

    ``settings.refine_population`` samples per iteration (0: automatic). With ``elites``
    (the GA's best distinct solutions) the search starts with their covariance about
    ``start``, plus ``settings.refine_sigma`` in every direction: the shape of the valley
    the GA found, instead of a sphere. Its logbook rows are numbered from
    ``first_generation``; ``elapsed_s`` is where the run's clock stands at its start.
    """

    phase = "refine"

    def __init__(
        self,
        space: GeneSpace,
        start: Sequence[float],
        start_rank: Rank,
        settings: SearchSettings,
        *,
        first_generation: int,
        elites: Sequence[Sequence[float]] = (),
        elapsed_s: float = 0.0,
    ) -> None:
        self.space = space
        self.max_evaluations = settings.refine_evaluations
        self.target_mm = settings.refine_target_mm
        low, high = space.low, space.high
        self.width = np.where(high > low, high - low, 1.0)
        n = len(space)
        self.lam = samples_per_iteration(settings.refine_population, n)
        sigma = settings.refine_sigma
        centre = (np.asarray(start) - low) / self.width
        options: dict[str, Any] = {}
        if len(elites) >= 2:
            spread = (np.asarray(elites) - low) / self.width - centre
            covariance = spread.T @ spread / len(elites) + sigma**2 * np.eye(n)
            options["cmatrix"] = covariance / sigma**2
        self.strategy = cma.Strategy(
            centroid=list(centre), sigma=sigma, lambda_=self.lam, **options
        )
        self.np_random = _np_list(np.random.RandomState(numpy_seed(settings.seed)).get_state())
        self.best_vector = [float(x) for x in start]
        self.best_rank: Rank = tuple(start_rank)  # type: ignore[assignment]
        self.evaluations = 0
        self.gen = first_generation  #: the logbook's number of the next iteration
        self.logbook = new_logbook()
        self.clock = Stopwatch(elapsed_s)
        self._pending: tuple[list[Any], list[list[float]]] | None = None

    # -- the protocol ------------------------------------------------------------------

    @property
    def stop_reason(self) -> str:
        """Why it stops before its next iteration ("" while it goes on)."""
        best = self.best_rank
        if best[0] == AT_REST and best[2] < self.target_mm:
            return "target"
        if self.evaluations + self.lam > self.max_evaluations:
            return "evaluation budget"
        sigma = self.strategy.sigma
        if sigma < SIGMA_CONVERGED:
            return "converged"
        if not math.isfinite(sigma) or sigma > SIGMA_DIVERGED:  # steps of 1000 ranges
            return "diverged"
        return ""

    @property
    def done(self) -> bool:
        return bool(self.stop_reason)

    @property
    def best(self) -> tuple[list[float], Rank]:
        return list(self.best_vector), self.best_rank

    def ask(self) -> list[list[float]]:
        if self._pending is not None:
            raise AskTellError("ask() again before tell()")
        with _numpy_global(self.np_random):
            samples = self.strategy.generate(Individual)
        low, width, vectors = self.space.low, self.width, []
        for ind in samples:
            for i in range(len(ind)):
                ind[i] = reflect(ind[i], 0.0, 1.0)
            vectors.append([float(low[i] + ind[i] * width[i]) for i in range(len(ind))])
        self._pending = (samples, vectors)
        return [list(v) for v in vectors]

    def tell(self, evaluations: Sequence[Evaluation]) -> dict[str, Any]:
        if self._pending is None:
            raise AskTellError("tell() without ask()")
        samples, vectors = self._pending
        if len(evaluations) != len(samples):
            raise ValueError(f"{len(evaluations)} evaluations for {len(samples)} asked")
        ranks = [e.rank for e in evaluations]
        for ind, rank in zip(samples, ranks, strict=True):
            ind.fitness.values = rank
        self.strategy.update(samples)
        self.evaluations += len(vectors)
        i_best = min(range(len(ranks)), key=ranks.__getitem__)  # the first of the best
        if ranks[i_best] < self.best_rank:
            self.best_rank, self.best_vector = ranks[i_best], vectors[i_best]
        stats = rank_stats(ranks)
        stats["best"] = self.best_rank[2] if self.best_rank[0] == AT_REST else None  # so far
        entry = row(self.gen, len(vectors), stats, self.clock(), self.phase)
        self.logbook.record(**entry)
        self.gen += 1
        self._pending = None
        return entry

    def state_dict(self) -> dict[str, Any]:
        """The whole state, JSON-ready: the strategy's attributes, the generator's state,
        the best so far (vector and rank as ``rank_row``), counts, logbook, clock."""
        if self._pending is not None:
            raise AskTellError("the refinement's state is saved after a tell() only")
        return {
            "strategy": {k: _plain(v) for k, v in vars(self.strategy).items()},
            "np_random": list(self.np_random),
            "best_vector": list(self.best_vector),
            "best": rank_row(self.best_rank),
            "evaluations": self.evaluations,
            "gen": self.gen,
            "logbook": [dict(e) for e in self.logbook],
            "elapsed_s": self.clock(),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Continue from a :meth:`state_dict` (checked: see pymrecon.io.checkpoint)."""
        for name, value in state["strategy"].items():
            if isinstance(value, list):  # in the memory layout the strategy's own code makes
                current = getattr(self.strategy, name, None)
                fortran = isinstance(current, np.ndarray) and not current.flags.c_contiguous
                value = np.array(value, order="F" if fortran else "C")
            setattr(self.strategy, name, value)
        self.np_random = list(state["np_random"])
        self.best_vector = [float(x) for x in state["best_vector"]]
        self.best_rank = rank_of_row(state["best"])
        self.evaluations = int(state["evaluations"])
        self.gen = int(state["gen"])
        self.logbook = new_logbook()
        for entry in state["logbook"]:
            self.logbook.record(**entry)
        self.clock = Stopwatch(float(state["elapsed_s"]))
        self._pending = None


def _plain(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    return value


def _np_list(state: tuple[Any, ...]) -> list[Any]:
    kind, keys, pos, has_gauss, cached = state
    return [kind, np.asarray(keys).tolist(), int(pos), int(has_gauss), float(cached)]


def _np_tuple(state: Sequence[Any]) -> tuple[Any, ...]:
    kind, keys, pos, has_gauss, cached = state
    return (kind, np.array(keys, dtype=np.uint32), pos, has_gauss, cached)
