"""Runners: how the chunks of a batch are evaluated (here, in worker processes, or on any
``concurrent.futures``-like executor such as Dask's), and the evaluator that cuts every
batch into chunks and hands them to a runner.

A :class:`Runner` maps a picklable function over items and returns the results in the
order of the items; that is all the search asks of it. The chunks are cut by the batch
and the settings alone (:mod:`pymrecon.parallel.chunks`), so the same seed gives the same
result whatever the runner and however many workers it has.

- :class:`SerialRunner`: in this process.
- :class:`pymrecon.parallel.workers.ProcessRunner`: a pool of worker processes that die
  with the run, rebuilt when a worker dies (its chunk is evaluated again).
- :class:`ExecutorRunner`: any executor with ``submit`` returning futures with
  ``result()``: ``concurrent.futures`` executors, or dask.distributed's
  ``client.get_executor()`` (one task per chunk; Dask retries lost tasks itself).
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Sequence
from functools import partial
from typing import Any, Protocol, TypeVar

from pymrecon.inference.evaluation import Evaluation
from pymrecon.inference.problem import ReconstructionProblem
from pymrecon.parallel.chunks import evaluate_chunk, spaces_for, split

T = TypeVar("T")
R = TypeVar("R")
#: Called as a batch is worked through: (candidates done, candidates in the batch), and
#: optionally what is done to them ("evaluating" by default, "checking" in the repair).
BatchProgress = Callable[..., None]


class Runner(Protocol):
    """Evaluates ``fn`` of every item, anywhere, and returns the results in order."""

    #: How many items it works on at once (1: one after the other).
    workers: int

    def map(
        self,
        fn: Callable[[T], R],
        items: Sequence[T],
        on_result: Callable[[R], None] | None = None,
    ) -> list[R]:
        """``fn(item)`` for every item, in order; ``on_result`` hears each result as it
        is collected (for progress), in order."""
        ...

    def close(self) -> None:
        """Release its workers (a runner is also a context manager that closes)."""
        ...


class _Closing:
    """A context manager that closes the runner on leaving its block."""

    def close(self) -> None:  # pragma: no cover - nothing to release by default
        pass

    def __enter__(self) -> Any:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class SerialRunner(_Closing):
    """Every item here, one after the other."""

    workers = 1

    def map(
        self,
        fn: Callable[[T], R],
        items: Sequence[T],
        on_result: Callable[[R], None] | None = None,
    ) -> list[R]:
        out = []
        for item in items:
            result = fn(item)
            if on_result is not None:
                on_result(result)
            out.append(result)
        return out


class ExecutorRunner(_Closing):
    """Items as tasks of an executor the caller made and owns (it is not shut down here):
    anything with ``submit(fn, item) -> future`` whose ``result()`` waits, such as a
    ``concurrent.futures`` executor or ``dask.distributed.Client(...).get_executor()``.
    A task that fails fails the batch (after the others are cancelled); retries are the
    executor's business."""

    def __init__(self, executor: Any, workers: int = 1) -> None:
        self.executor = executor
        self.workers = workers

    def map(
        self,
        fn: Callable[[T], R],
        items: Sequence[T],
        on_result: Callable[[R], None] | None = None,
    ) -> list[R]:
        futures = [self.executor.submit(fn, item) for item in items]
        out = []
        try:
            for future in futures:
                result = future.result()
                if on_result is not None:
                    on_result(result)
                out.append(result)
        except BaseException:
            for future in futures:
                with contextlib.suppress(Exception):
                    future.cancel()
            raise
        return out


def held(runner: Runner, problem: ReconstructionProblem) -> Any:
    """What to send the runner's workers for ``problem``: where they hold it from their
    start (:class:`pymrecon.parallel.workers.Resident`), its key alone, which a worker
    unpickles as the problem itself; else the problem."""
    resident = getattr(runner, "resident", None)
    return problem if resident is None else resident(problem)


class BatchEvaluator:
    """Evaluates batches of candidates of ``problem`` through ``runner``: each batch cut
    into ``evaluation_spaces`` consecutive chunks (more above
    :data:`pymrecon.parallel.chunks.MAX_SPACE_CANDIDATES` per chunk), each simulated in a
    Pymunk space of its own. ``progress`` hears of each chunk done."""

    def __init__(
        self,
        problem: ReconstructionProblem,
        runner: Runner,
        evaluation_spaces: int,
        progress: BatchProgress | None = None,
    ) -> None:
        self.problem = problem
        self.runner = runner
        self.evaluation_spaces = evaluation_spaces
        self.progress = progress

    def __call__(
        self, vectors: Sequence[Sequence[float]], placed: bool = False
    ) -> list[Evaluation]:
        """The evaluations of ``vectors``, in order; with ``placed`` each physical
        candidate moved to its best placement (see ReconstructionProblem.evaluate_many)."""
        if not vectors:
            return []
        parts = split(vectors, spaces_for(len(vectors), self.evaluation_spaces))
        done = 0

        def tick(out: list[Evaluation]) -> None:
            nonlocal done
            done += len(out)
            if self.progress is not None:
                self.progress(done, len(vectors))

        if self.progress is not None:
            self.progress(0, len(vectors))
        task = partial(evaluate_chunk, held(self.runner, self.problem), placed)
        results = self.runner.map(task, parts, on_result=tick)
        return [e for part in results for e in part]
