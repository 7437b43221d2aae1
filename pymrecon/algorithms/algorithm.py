"""What a search algorithm is to the reconstruction: an ask/tell object.

The reconstruction drives every algorithm the same way::

    while not algorithm.done:
        vectors = algorithm.ask()                 # gene vectors to evaluate
        row = algorithm.tell(runner(vectors))     # their Evaluation records, in order
        checkpoint(algorithm.state_dict())

:meth:`Algorithm.state_dict` is JSON-ready and complete (population, generators, counts):
an algorithm built anew with the same arguments and given it by
:meth:`Algorithm.load_state_dict` continues exactly as the one that wrote it. It may be
called between a ``tell`` and the next ``ask`` only. Candidates are compared by
:attr:`pymrecon.inference.evaluation.Evaluation.rank`.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any, Protocol

from deap import tools

from pymrecon.inference.evaluation import Evaluation, Rank


class Algorithm(Protocol):
    """An ask/tell search over a gene space (see the module's docstring)."""

    #: "ga" or "refine": the logbook's ``phase`` column of the rows it records.
    phase: str
    #: Its rows, one per ``tell`` (see :mod:`pymrecon.algorithms.logbook`).
    logbook: tools.Logbook

    @property
    def done(self) -> bool:
        """Whether it has stopped of itself (then :attr:`stop_reason` says why)."""
        ...

    @property
    def stop_reason(self) -> str: ...

    @property
    def best(self) -> tuple[list[float], Rank] | None:
        """The best candidate so far (gene vector and rank), None before the first tell."""
        ...

    def ask(self) -> list[list[float]]:
        """The gene vectors to evaluate next (perhaps none: all known already)."""
        ...

    def tell(self, evaluations: Sequence[Evaluation]) -> dict[str, Any]:
        """Their evaluations, in the order asked; returns the logbook row it recorded."""
        ...

    def state_dict(self) -> dict[str, Any]: ...

    def load_state_dict(self, state: dict[str, Any]) -> None: ...


class Stopwatch:
    """Seconds since a run started, across resumes: it starts at ``elapsed_s``."""

    def __init__(self, elapsed_s: float = 0.0) -> None:
        self._origin = time.perf_counter() - float(elapsed_s)

    def __call__(self) -> float:
        return time.perf_counter() - self._origin


class AskTellError(RuntimeError):
    """ask and tell out of turn: tell without ask, ask twice, a state saved mid-step."""
