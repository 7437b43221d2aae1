"""Worker processes that evaluate candidates: how many can work, and a pool that never
outlives its run.

Workers die with the process that started them, whatever kills it (``SIGKILL``
included): on Linux the kernel sends them ``SIGKILL`` when their parent dies
(``PR_SET_PDEATHSIG``), elsewhere a watchdog thread ends them. They ignore Ctrl-C and
``SIGTERM``, which are the main process's to handle (it ends the generation, writes the
checkpoint, then stops them). A run that is aborted kills its workers at once instead of
waiting for the batch they are busy with.
"""

from __future__ import annotations

import contextlib
import ctypes
import logging
import math
import os
import signal
import threading
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from typing import Any

log = logging.getLogger("pymrecon")

#: Candidates simulated in one Pymunk space at most: a larger batch is split into more
#: spaces (by its size alone, so the split never depends on the worker count). Bounds a
#: worker's memory and lets a long generation report its progress.
MAX_SPACE_CANDIDATES = 500
_PR_SET_PDEATHSIG = 1


def available_cores() -> int:
    """The cores this process may run on (its CPU affinity), at least 1."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def spaces_for(candidates: int, evaluation_spaces: int) -> int:
    """How many Pymunk spaces a batch of ``candidates`` is split into."""
    if candidates <= 0:
        return 1
    needed = math.ceil(candidates / MAX_SPACE_CANDIDATES)
    return max(1, min(max(evaluation_spaces, needed), candidates))


def split(items: Sequence[Any], parts: int) -> list[Sequence[Any]]:
    """``items`` in ``parts`` consecutive slices of (nearly) equal length."""
    n = max(1, min(parts, len(items)))
    edges = [round(i * len(items) / n) for i in range(n + 1)]
    return [items[edges[i] : edges[i + 1]] for i in range(n)]


def usable_workers(requested: int, largest_batch: int, evaluation_spaces: int) -> tuple[int, str]:
    """The workers that can be busy at once: no more than the cores, nor than the spaces
    of the largest batch. Returns the count and, when it is below ``requested``, why."""
    cores = available_cores()
    spaces = spaces_for(largest_batch, evaluation_spaces)
    usable = max(1, min(requested, cores, spaces))
    if usable >= requested:
        return usable, ""
    why = []
    if cores < requested:
        why.append(f"{cores} core{'s' if cores != 1 else ''}")
    if spaces < requested:
        why.append(
            f"each generation is split into {spaces} Pymunk space{'s' if spaces != 1 else ''} "
            "(search.evaluation_spaces, more for populations above "
            f"{MAX_SPACE_CANDIDATES} per space)"
        )
    return usable, f"using {usable} worker{'s' if usable != 1 else ''}, not {requested}: " + (
        ", and ".join(why)
    )


def die_with_parent() -> None:
    """End this process when its parent dies (called in each worker as it starts)."""
    parent = os.getppid()
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        if libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0) == 0:
            if os.getppid() != parent:  # the parent died before the call took effect
                os._exit(1)
            return
    except (OSError, AttributeError):  # no prctl here: watch instead
        pass

    def watch() -> None:
        while True:
            time.sleep(0.5)
            if os.getppid() != parent:
                os._exit(1)

    threading.Thread(target=watch, name="pymrecon-parent-watch", daemon=True).start()


def worker_init() -> None:
    """Worker initialiser: signals are the main process's; die with it."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    die_with_parent()


class WorkerError(RuntimeError):
    """Worker processes kept dying: the run stops (its last checkpoint is kept)."""


class WorkerPool:
    """A process pool that is rebuilt when a worker dies, the lost work done again
    (evaluation is deterministic, so the result is the same). Leaving its ``with`` block
    through an exception (Ctrl-C twice, an error) kills the workers at once."""

    ATTEMPTS = 3

    def __init__(self, workers: int) -> None:
        self.workers = workers
        self.executor = self._new()

    def _new(self) -> ProcessPoolExecutor:
        return ProcessPoolExecutor(max_workers=self.workers, initializer=worker_init)

    def map(
        self,
        fn: Callable[[Any], Any],
        parts: Sequence[Any],
        on_result: Callable[[Any], None] | None = None,
    ) -> list[Any]:
        """``fn`` of every part, in order; ``on_result`` sees each result as it arrives."""
        done: list[Any] = []
        for _ in range(self.ATTEMPTS):
            try:
                for out in self.executor.map(fn, parts[len(done) :]):
                    done.append(out)
                    if on_result is not None:
                        on_result(out)
                return done
            except BrokenProcessPool:
                log.warning("a worker process died; evaluating its candidates again")
                self.kill()
                self.executor = self._new()
        raise WorkerError(f"worker processes died {self.ATTEMPTS} times in one generation")

    def kill(self) -> None:
        """Stop every worker now, busy or not."""
        processes = list((getattr(self.executor, "_processes", None) or {}).values())
        for process in processes:
            with contextlib.suppress(OSError, ValueError, AttributeError):
                process.kill()
        self.executor.shutdown(wait=False, cancel_futures=True)
        for process in processes:
            with contextlib.suppress(OSError, ValueError, AttributeError, AssertionError):
                process.join(timeout=2.0)

    def __enter__(self) -> WorkerPool:
        return self

    def __exit__(self, kind: type[BaseException] | None, *exc: object) -> None:
        if kind is None:
            self.executor.shutdown(wait=True, cancel_futures=True)
        else:
            self.kill()
