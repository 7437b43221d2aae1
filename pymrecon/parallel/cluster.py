"""Dask clusters: a local one (one worker process per core, one thread each) or a client of a
running scheduler, as a context manager that closes what it opened whatever ends the block.

dask.distributed is imported here, inside the functions, and only when a cluster is asked
for, so ``pymrecon simulate`` and a reconstruction on the process pool never pay for it.
The candidates of a reconstruction reach the cluster through the executor interface the
process pool uses (:class:`pymrecon.parallel.runner.ExecutorRunner` on
``client.get_executor()``); a study submits whole reconstructions (pymrecon.study).

Worker processes of a local cluster exit when this process dies, ``kill -9`` included
(dask.distributed's own parent watch), and ignore Ctrl-C, which is this process's to
handle (:mod:`pymrecon.parallel.dask_plugins`).
"""

from __future__ import annotations

import contextlib
import logging
import re
import warnings
from collections.abc import Iterator
from typing import Any

from pymrecon.errors import InputError
from pymrecon.parallel.runner import ExecutorRunner
from pymrecon.parallel.workers import WorkerError

#: Seconds a client waits for the scheduler at ADDRESS before the address is refused.
CONNECT_TIMEOUT_S = 10.0
#: The local cluster's dashboard (a free port is taken when this one is busy; None: no
#: dashboard, though Dask's HTTP server still takes a port, 8787 when free).
DASHBOARD_ADDRESS = ":8787"
#: tcp://host:port, tls://host:port, or host:port.
_ADDRESS = re.compile(r"^(?:(?:tcp|tls|ucx|inproc|ws|wss)://)?[^\s/:]+(?::\d{1,5})?$")


def _distributed() -> Any:
    try:
        import distributed
    except ImportError:  # pragma: no cover - a dependency; only a broken install lacks it
        raise InputError(
            "--scheduler",
            "needs dask.distributed, which is not installed: pip install 'dask[distributed]'",
        ) from None
    return distributed


def check_address(address: str, option: str = "--scheduler") -> str:
    """A scheduler address as Dask takes it (tcp://host:port), or a one-line refusal."""
    text = address.strip()
    if not text or not _ADDRESS.match(text):
        raise InputError(option, f"{address!r} is not a scheduler address (tcp://HOST:PORT)")
    return text


@contextlib.contextmanager
def dask_client(
    scheduler: str | None = None,
    workers: int = 1,
    *,
    allowed_failures: int | None = None,
    dashboard_address: str | None = DASHBOARD_ADDRESS,
    option: str = "--scheduler",
) -> Iterator[Any]:
    """A ``distributed.Client``: of the scheduler at ``scheduler`` (refused in one line,
    ``option``, when it cannot be reached within :data:`CONNECT_TIMEOUT_S`), else of a
    local cluster of ``workers`` processes with one thread each (its scheduler lets a task
    whose worker died be tried ``allowed_failures`` times more before it is given up; an
    external scheduler keeps its own setting). The client, and the cluster it started,
    are closed on leaving, Ctrl-C included."""
    distributed = _distributed()
    import dask

    # Dask's notes at INFO (workers starting, comms closing) are not the user's business;
    # its warnings and errors still come through.
    for name in ("distributed", "tornado"):
        if logging.getLogger(name).getEffectiveLevel() < logging.WARNING:
            logging.getLogger(name).setLevel(logging.WARNING)

    with contextlib.ExitStack() as stack:
        if scheduler is not None:
            address = check_address(scheduler, option)
            try:
                client = distributed.Client(
                    address, timeout=f"{CONNECT_TIMEOUT_S}s", set_as_default=False
                )
            except (OSError, TimeoutError, ValueError) as exc:
                why = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
                raise InputError(
                    option, f"cannot reach the scheduler at {address}: {why}"
                ) from None
            stack.callback(client.close)
        else:
            config = {"distributed.scheduler.allowed-failures": allowed_failures}
            with (
                dask.config.set({k: v for k, v in config.items() if v is not None}),
                warnings.catch_warnings(),
            ):
                # a dashboard port in use: Dask takes another, and the link says which
                warnings.filterwarnings("ignore", message="Port .* is already in use")
                cluster = distributed.LocalCluster(
                    n_workers=workers,
                    threads_per_worker=1,
                    processes=True,
                    dashboard_address=dashboard_address,
                    silence_logs=logging.ERROR,
                )
            stack.callback(cluster.close)
            client = distributed.Client(cluster, set_as_default=False)
            stack.callback(client.close)
            from pymrecon.parallel.dask_plugins import IgnoreInterrupts

            client.register_plugin(IgnoreInterrupts(), name="pymrecon-ignore-interrupts")
        yield client


def cluster_threads(client: Any) -> int:
    """The threads of every worker of the cluster now (0 while it has none)."""
    return int(sum(client.nthreads().values()))


def cluster_workers(client: Any) -> int:
    """The workers of the cluster now."""
    return len(client.nthreads())


def dashboard_link(client: Any) -> str | None:
    """The dashboard's address, or None when the cluster serves none."""
    try:
        link = client.dashboard_link
    except (AttributeError, KeyError):
        return None
    return str(link) if link else None


def check_workers(client: Any, option: str = "--scheduler") -> None:
    """Every worker has this version of pymrecon installed (the same code gives the same
    results), or a one-line refusal naming a worker that has not."""
    from pymrecon import __version__

    def installed() -> str:  # a local function: sent by value, so it needs no pymrecon
        from importlib.metadata import version

        return version("pymrecon")

    try:
        found = client.run(installed)
    except Exception as exc:
        raise InputError(
            option,
            f"a worker has no pymrecon ({type(exc).__name__}: {exc}): install this version "
            f"({__version__}) there",
        ) from None
    for worker, theirs in sorted(found.items()):
        if theirs != __version__:
            raise InputError(
                option,
                f"worker {worker} has pymrecon {theirs}, this is {__version__}: install the "
                "same version on every worker",
            )


def wait_for_workers(client: Any, least: int = 1, timeout_s: float = 60.0) -> None:
    """Wait until the cluster has ``least`` workers; a one-line refusal after
    ``timeout_s``."""
    try:
        client.wait_for_workers(least, timeout=timeout_s)
    except TimeoutError:
        raise InputError(
            "--scheduler",
            f"the scheduler has no worker after {timeout_s:g} s: start one "
            "(dask worker ADDRESS) or use a local cluster",
        ) from None


class ClusterRunner(ExecutorRunner):
    """The chunks of each batch as tasks of a Dask cluster (``client.get_executor()``, the
    executor interface the process pool's runner uses). A chunk whose worker died is run
    again by the scheduler (its ``allowed-failures``); when it gives the chunk up, the run
    stops as it does when a local pool keeps dying (:class:`WorkerError`: the last
    checkpoint is kept, ``--resume`` continues)."""

    def __init__(self, client: Any, workers: int) -> None:
        super().__init__(client.get_executor(pure=False), workers)

    def map(self, fn: Any, items: Any, on_result: Any = None) -> list[Any]:
        from distributed import KilledWorker

        try:
            return super().map(fn, items, on_result)
        except KilledWorker as exc:
            raise WorkerError(
                f"the cluster gave a chunk up: its workers kept dying ({exc})"
            ) from None
