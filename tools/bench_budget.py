"""Evaluations each paper case needs to fit below 1 mm, over search seeds (issue 18's
goal: both below 1 mm within 2,000 evaluations for seeds 1-10).

    python tools/bench_budget.py [--seeds 1-10] [--set refine_population=20 ...]
        [--scenario scenarios/oblique_lateral.toml ...]

Each run is the scenario's search (GA, then CMA-ES refinement; no posterior) with the
settings given; its logbook says after how many evaluations (GA and refinement together,
every candidate evaluated counted) the best fit first fell below 1 mm. Printed per case:
that count for each seed, its median and largest, how many seeds stayed above 1 mm, and
the final fitness and the run's total evaluations.
"""

from __future__ import annotations

import argparse
import statistics
from pathlib import Path
from typing import Any

from bench_search import override, seeds_of  # this folder's: the same --seeds and --set

from pymrecon.io.scenario_file import load_scenario
from pymrecon.reconstruction import reconstruct, settings_from_scenario

ROOT = Path(__file__).resolve().parent.parent
CASES = ("scenarios/oblique_lateral.toml", "scenarios/oblique_rear.toml")


def evaluations_below(logbook: tuple[dict[str, Any], ...], mm: float) -> int | None:
    """Evaluations (counted in the logbook's order) until the best fit first fell below mm."""
    done = 0
    for row in logbook:
        if row.get("phase") not in ("ga", "refine"):
            continue
        done += int(row["nevals"])
        if row["best"] < mm:
            return done
    return None


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="1-10")
    ap.add_argument("--set", action="append", default=[], type=override, metavar="NAME=VALUE")
    ap.add_argument("--scenario", action="append", default=None)
    ap.add_argument("--below-mm", type=float, default=1.0)
    args = ap.parse_args()
    overrides = dict(args.set)
    overrides["posterior"] = False
    print(f"settings: {overrides}")
    for case in args.scenario or CASES:
        scenario = load_scenario(ROOT / case if not Path(case).is_absolute() else case)
        counts: list[int | None] = []
        finals, totals = [], []
        for seed in seeds_of(args.seeds):
            settings = settings_from_scenario(scenario, seed=seed, **overrides)
            result = reconstruct(scenario, settings)
            counts.append(evaluations_below(result.logbook, args.below_mm))
            finals.append(result.best.fitness_mm)
            totals.append(result.evaluations)
        reached = [c for c in counts if c is not None]
        print(
            f"{Path(case).name}: evaluations to < {args.below_mm:g} mm by seed "
            f"{['-' if c is None else c for c in counts]}; median "
            f"{statistics.median(reached) if reached else '-'}, largest "
            f"{max(reached) if reached else '-'}, {len(counts) - len(reached)} of {len(counts)} "
            f"never; final fitness median {statistics.median(finals):.3f} mm, largest "
            f"{max(finals):.3f} mm; evaluations per run median {statistics.median(totals):.0f}"
        )


if __name__ == "__main__":
    main()
