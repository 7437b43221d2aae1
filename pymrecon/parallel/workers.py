"""Worker processes that evaluate candidates: how many can work, and a runner on a pool of
them that never outlives its run.

Workers die with the process that started them, whatever kills it (``SIGKILL``
included): on Linux the kernel sends them ``SIGKILL`` when their parent dies
(``PR_SET_PDEATHSIG``), elsewhere a watchdog thread ends them. They ignore Ctrl-C and
``SIGTERM``, which are the main process's to handle (it ends the generation, writes the
checkpoint, then stops them). A run that is aborted kills its workers at once instead of
waiting for the batch they are busy with. A worker that dies (killed, out of memory) is
replaced by a new pool and the chunks it and the others had not finished are evaluated
again, at most :attr:`ProcessRunner.RETRIES` times in one batch; then
:class:`WorkerError` says what happened.
"""

from __future__ import annotations

import contextlib
import ctypes
import logging
import os
import signal
import threading
import time
from collections.abc import Callable, Sequence
from concurrent.futures import Future, ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from typing import Any, TypeVar

from pymrecon.errors import WorkerError
from pymrecon.parallel.chunks import MAX_SPACE_CANDIDATES, spaces_for

__all__ = [
    "MAX_SPACE_CANDIDATES",
    "ProcessRunner",
    "Resident",
    "WorkerError",
    "available_cores",
    "spaces_for",
    "usable_workers",
]

log = logging.getLogger("pymrecon")
T = TypeVar("T")
R = TypeVar("R")
_PR_SET_PDEATHSIG = 1


def available_cores() -> int:
    """The cores this process may run on (its CPU affinity), at least 1."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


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


def worker_init(resident: dict[str, Any] | None = None) -> None:
    """Worker initialiser: signals are the main process's; die with it; hold the
    ``resident`` objects (see :class:`Resident`)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    die_with_parent()
    _RESIDENT.update(resident or {})


#: The objects this worker process was given at its start, by key.
_RESIDENT: dict[str, Any] = {}


def _resident(key: str) -> Any:
    return _RESIDENT[key]


class Resident:
    """Stands for an object every worker of a :class:`ProcessRunner` holds from its start
    (``resident``): sent to a worker it pickles as its key alone, and unpickles there as
    the object the worker holds, its caches warm. A task that names the scenario's
    problem then costs neither its pickling nor its rebuilt caches (about 1 ms of a 10 ms
    posterior batch). Only tasks sent to the workers carry one."""

    def __init__(self, key: str) -> None:
        self.key = key

    def __reduce__(self) -> tuple[Any, tuple[str]]:
        return _resident, (self.key,)


def _how_it_died(exit_codes: Sequence[int]) -> str:
    """The exit of dead workers in words ("killed by SIGKILL", "exit code 1")."""
    words = []
    for code in exit_codes:
        if code < 0:
            try:
                words.append(f"killed by {signal.Signals(-code).name}")
            except ValueError:
                words.append(f"killed by signal {-code}")
        else:
            words.append(f"exit code {code}")
    return ", ".join(dict.fromkeys(words)) or "no exit status known"


def _dead_exit_codes(processes: Sequence[Any], wait_s: float = 1.0) -> list[int]:
    """Exit codes of the workers of a broken pool, without those of the ones the pool's
    own clean-up ended (0, or SIGTERM) after another one died. The clean-up ends them all
    and may be reaping them as we look, so each is given up to ``wait_s`` to show its code."""
    deadline = time.monotonic() + wait_s
    while time.monotonic() < deadline and any(_exit_code(p) is None for p in processes):
        time.sleep(0.01)
    codes = [c for c in map(_exit_code, processes) if c is not None]
    return [c for c in codes if c not in (0, -signal.SIGTERM)] or codes


def _exit_code(process: Any) -> int | None:
    try:
        return process.exitcode
    except (OSError, ValueError, AttributeError, AssertionError):
        return None


class ProcessRunner:
    """A runner on ``workers`` worker processes (a :class:`ProcessPoolExecutor`), rebuilt
    when a worker dies, the unfinished chunks evaluated again (evaluation is
    deterministic, so the result is the same). Leaving its ``with`` block through an
    exception (Ctrl-C twice, an error) kills the workers at once."""

    #: New pools a batch may need before the run gives up (each after a worker died).
    RETRIES = 2

    def __init__(self, workers: int, resident: dict[str, Any] | None = None) -> None:
        self.workers = workers
        #: objects every worker holds from its start, by key (:meth:`resident`)
        self._resident = dict(resident or {})
        self.executor = self._new()

    def _new(self) -> ProcessPoolExecutor:
        return ProcessPoolExecutor(
            max_workers=self.workers, initializer=worker_init, initargs=(self._resident,)
        )

    def resident(self, value: Any) -> Any:
        """What to send the workers for ``value``: a :class:`Resident` where they hold it
        (given at the start: ``resident``), else ``value`` itself."""
        for key, held in self._resident.items():
            if held is value:
                return Resident(key)
        return value

    def map(
        self,
        fn: Callable[[T], R],
        items: Sequence[T],
        on_result: Callable[[R], None] | None = None,
    ) -> list[R]:
        """``fn`` of every item, in order; ``on_result`` sees each result as it is
        collected. A dead worker costs a new pool and the unfinished items again."""
        results: dict[int, R] = {}
        for attempt in range(self.RETRIES + 1):
            todo = [i for i in range(len(items)) if i not in results]
            futures: dict[int, Future[R]] = {i: self.executor.submit(fn, items[i]) for i in todo}
            workers = self._processes()  # held here: a broken pool forgets its own
            try:
                for i in todo:
                    results[i] = futures[i].result()
                    if on_result is not None:
                        on_result(results[i])
                return [results[i] for i in range(len(items))]
            except BrokenProcessPool:
                died = _how_it_died(_dead_exit_codes(workers))
                for i in todo:  # what finished before the pool broke is kept
                    f = futures[i]
                    if i not in results and f.done() and not f.cancelled() and not f.exception():
                        results[i] = f.result()
                        if on_result is not None:
                            on_result(results[i])
                self.kill()
                self.executor = self._new()
                left = len(items) - len(results)
                if attempt < self.RETRIES:
                    log.warning(
                        f"a worker process died ({died}); evaluating the {left} unfinished "
                        f"chunk{'s' if left != 1 else ''} of the batch again in a new pool"
                    )
        raise WorkerError(
            f"worker processes died {self.RETRIES + 1} times while evaluating one batch "
            f"(the last time: {died}); out of memory, or killed from outside?"
        )

    def _processes(self) -> list[Any]:
        """The pool's worker processes (started with its first task)."""
        return list((getattr(self.executor, "_processes", None) or {}).values())

    def kill(self) -> None:
        """Stop every worker now, busy or not."""
        processes = self._processes()
        for process in processes:
            with contextlib.suppress(OSError, ValueError, AttributeError):
                process.kill()
        self.executor.shutdown(wait=False, cancel_futures=True)
        for process in processes:
            with contextlib.suppress(OSError, ValueError, AttributeError, AssertionError):
                process.join(timeout=2.0)

    def close(self) -> None:
        """Shut the pool down, waiting for its workers to finish."""
        self.executor.shutdown(wait=True, cancel_futures=True)

    def __enter__(self) -> ProcessRunner:
        return self

    def __exit__(self, kind: type[BaseException] | None, *exc: object) -> None:
        if kind is None:
            self.close()
        else:
            self.kill()
