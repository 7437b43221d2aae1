"""Dask worker plugins (this module imports dask.distributed: only cluster.py imports it,
when a cluster is started; a worker imports it to unpickle the plugin)."""

from __future__ import annotations

import signal
import threading
from typing import Any

from distributed import WorkerPlugin


class IgnoreInterrupts(WorkerPlugin):
    """Ctrl-C in a terminal reaches every process of its group: a worker ignores it, so
    that the study, not the worker, decides what an interruption ends (the cluster is
    closed with the study; SIGTERM, with which the nanny stops a worker, is left alone)."""

    def setup(self, worker: Any) -> None:
        if threading.current_thread() is threading.main_thread():
            signal.signal(signal.SIGINT, signal.SIG_IGN)
