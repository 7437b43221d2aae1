"""One task of a study: a whole reconstruction of one scenario at one draw with one seed,
run where Dask puts it (in this process, on the worker's single thread, no pool of its own).

:func:`run_task` takes plain data (:meth:`pymrecon.study.plan.Plan.payload`) and returns
plain data: the record the study saves as DIR/tasks/KEY.json, with the whole result.json
of the reconstruction under ``result``. A reconstruction refused for its input (bounds
under which no impact is physical, say) is a failed task with that reason; any other
error is raised, for Dask to retry (``retries``) and, at the last, for the study to mark
the task failed with it.
"""

from __future__ import annotations

import os
import socket
import time
from typing import Any

import numpy as np

from pymrecon.errors import InputError
from pymrecon.io.results import result_to_dict
from pymrecon.io.scenario_file import scenario_from_dict
from pymrecon.model.settings import SearchSettings
from pymrecon.reconstruction import reconstruct


def worker_address() -> str:
    """The Dask worker this runs on (its address), else this host and process."""
    try:
        from distributed import get_worker

        return str(get_worker().address)
    except (ImportError, ValueError):
        return f"{socket.gethostname()}:{os.getpid()}"


def _thinned(values: np.ndarray, count: int) -> list[float]:
    """``count`` evenly spaced values (all if fewer), rounded to 1e-6."""
    if len(values) == 0:
        return []
    rows = np.unique(np.rint(np.linspace(0, len(values) - 1, min(count, len(values)))))
    return [round(float(values[int(i)]), 6) for i in rows]


def run_task(payload: dict[str, Any]) -> dict[str, Any]:
    """Reconstruct the payload's scenario with its settings and seed; the task's record."""
    start = time.perf_counter()
    where = {"worker": worker_address(), "host": socket.gethostname(), "pid": os.getpid()}
    try:
        scenario = scenario_from_dict(payload["scenario"], payload["source"])
        given = dict(scenario.search.settings) if scenario.search else {}
        settings = SearchSettings(**{**given, **payload["settings"], "seed": payload["seed"]})
        result = reconstruct(scenario, settings, workers=1)
    except InputError as exc:
        return {
            "status": "failed",
            "reason": str(exc),
            "lost": False,
            "time_s": round(time.perf_counter() - start, 3),
            **where,
        }
    speeds = [n for n in result.space.names if n.endswith(".speed_kmh")]
    u = result.uncertainty
    intervals: dict[str, dict[str, float]] = {}
    samples: dict[str, list[float]] = {}
    if u is not None and u.converged:
        for name in speeds:
            iv = u.intervals.get(name)
            if iv is not None:
                intervals[name] = {q: round(float(iv[q]), 6) for q in ("p05", "p50", "p95")}
            samples[name] = _thinned(u.column(name), int(payload.get("samples", 0)))
    data = result_to_dict(result)
    return {
        "status": "done",
        "reason": "",
        "lost": False,
        "speeds": {name: round(result.best.values[name], 6) for name in speeds},
        "intervals": intervals,
        "samples": samples,
        "posterior": None if not settings.posterior else bool(u is not None and u.converged),
        "fitness_mm": data["fitness_mm"],
        "converged": bool(result.converged),
        "generations": result.generations,
        "evaluations": result.evaluations,
        "stop_reason": result.stop_reason,
        "warnings": list(data["warnings"]),
        "time_s": round(time.perf_counter() - start, 3),
        **where,
        "result": data,
    }
