"""How a batch of candidates is cut into chunks, one Pymunk space each: the unit of work a
runner hands to a worker.

The cut depends on the batch's size and the settings (``evaluation_spaces``) alone, never
on the runner or its workers, so every runner gives the same evaluations (a candidate's
motion is, to rounding, the same in any space; the cut keeps even the rounding fixed).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # the annotations only: cutting a batch needs none of the search stack
    from pymrecon.inference.evaluation import Evaluation
    from pymrecon.inference.problem import ReconstructionProblem

#: Candidates simulated in one Pymunk space at most: a larger batch is split into more
#: spaces (by its size alone, so the split never depends on the worker count). Bounds a
#: worker's memory and lets a long generation report its progress.
MAX_SPACE_CANDIDATES = 500


def spaces_for(candidates: int, evaluation_spaces: int) -> int:
    """How many Pymunk spaces a batch of ``candidates`` is split into: ``evaluation_spaces``
    (more for a large batch), never more than the candidates."""
    if candidates <= 0:
        return 1
    needed = math.ceil(candidates / MAX_SPACE_CANDIDATES)
    return max(1, min(max(evaluation_spaces, needed), candidates))


def split(items: Sequence[Any], parts: int) -> list[Sequence[Any]]:
    """``items`` in ``parts`` consecutive slices of (nearly) equal length."""
    n = max(1, min(parts, len(items)))
    edges = [round(i * len(items) / n) for i in range(n + 1)]
    return [items[edges[i] : edges[i + 1]] for i in range(n)]


def evaluate_chunk(
    problem: ReconstructionProblem, placed: bool, chunk: Sequence[Sequence[float]]
) -> list[Evaluation]:
    """One chunk's evaluations (what a worker runs; module level, so it pickles)."""
    return problem.evaluate_many(chunk, placed=placed)


def derived_chunk(problem: ReconstructionProblem, vectors: Any) -> Any:
    """:func:`pymrecon.inference.uncertainty.derived_quantities` of some vectors (what a
    worker runs)."""
    from pymrecon.inference.uncertainty import derived_quantities

    return derived_quantities(problem, vectors)


def whitened_chunk(problem: ReconstructionProblem, chunk: Sequence[Sequence[float]]) -> Any:
    """One chunk's whitened residuals (ReconstructionProblem.whitened_many, one space)."""
    return problem.whitened_many(chunk)


def ensemble_round(problem: ReconstructionProblem, task: dict[str, Any]) -> dict[str, Any]:
    """One posterior ensemble's round (pymrecon.algorithms.sampler.run_member), each of
    its batches simulated in one Pymunk space: the same wherever it runs."""
    from pymrecon.algorithms.sampler import run_member

    return run_member(task, lambda vectors: problem.evaluate_many(vectors, placed=False))
