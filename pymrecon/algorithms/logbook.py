"""The logbook: one row per GA generation or refinement iteration.

Columns (:data:`LOGBOOK_COLUMNS`):

- ``gen``: the generation (GA, from 0), then the refinement iterations numbered on;
- ``nevals``: candidates evaluated in it (new ones: a candidate seen before is not
  simulated again);
- ``feasible``, ``time_limit``, ``infeasible``: of the candidates it ranked (the GA's
  population, or the refinement's samples), how many are physical and came to rest, are
  physical but were still moving at the time limit, and are not physical impacts;
- ``best``, ``mean``, ``std``, ``worst``: the objective (the paper's fitness, mm) over the
  physical candidates that came to rest, None when there are none; in refinement rows
  ``best`` is the best so far, the GA's included;
- ``elapsed_s``: seconds of the run so far; ``phase``: "ga" or "refine".
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from deap import tools

from pymrecon.inference.evaluation import AT_REST, NOT_PHYSICAL, STILL_MOVING, Rank

#: The columns of every logbook row (GA generations and refinement iterations).
LOGBOOK_COLUMNS = (
    "gen",
    "nevals",
    "feasible",
    "time_limit",
    "infeasible",
    "best",
    "mean",
    "std",
    "worst",
    "elapsed_s",
    "phase",
)
#: The columns that count candidates, and those of objective values (None: no candidate).
COUNT_COLUMNS = ("feasible", "time_limit", "infeasible")
OBJECTIVE_COLUMNS = ("best", "mean", "std", "worst")


def new_logbook() -> tools.Logbook:
    logbook = tools.Logbook()
    logbook.header = list(LOGBOOK_COLUMNS)
    return logbook


def rank_stats(ranks: Sequence[Rank]) -> dict[str, Any]:
    """The counts and objective statistics of ranked candidates (see the module)."""
    tiers = [r[0] for r in ranks]
    objectives = np.array([r[2] for r in ranks if r[0] == AT_REST], dtype=float)
    out: dict[str, Any] = {
        "feasible": tiers.count(AT_REST),
        "time_limit": tiers.count(STILL_MOVING),
        "infeasible": tiers.count(NOT_PHYSICAL),
    }
    if objectives.size == 0:
        return out | dict.fromkeys(OBJECTIVE_COLUMNS)
    return out | {
        "best": float(objectives.min()),
        "mean": float(objectives.mean()),
        "std": float(objectives.std()),
        "worst": float(objectives.max()),
    }


def row(gen: int, nevals: int, stats: dict[str, Any], elapsed_s: float, phase: str) -> dict:
    """A logbook row, its columns in order."""
    values = {"gen": gen, "nevals": nevals, **stats, "elapsed_s": elapsed_s, "phase": phase}
    return {column: values[column] for column in LOGBOOK_COLUMNS}
