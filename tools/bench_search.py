"""Reconstructions of the paper cases over several seeds: fitness, speed errors, cost.

    python tools/bench_search.py [--seeds 1,2,3,4,5 | --seeds 1-20] [--workers 2]
        [--no-refine] [--set repair_tries=0 --set blend_line=true ...]

With --no-refine the GA runs alone with the paper's settings (population 100, 5 elite,
crossover fraction 0.95, stop below 100 mm or after 20 generations); otherwise the CMA-ES
refinement follows. ``--set`` overrides any other search setting. Prints one line per case
and seed (evals: candidates scored; physical: the GA's candidates that were simulated;
checks: the repair's analytic feasibility checks), then per case the median fitness and
mean cost.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from pathlib import Path
from typing import Any

from pymrecon.algorithms.ga import SearchSettings
from pymrecon.io.scenario_file import load_scenario
from pymrecon.reconstruction import reconstruct, settings_from_scenario

ROOT = Path(__file__).resolve().parent.parent


def seeds_of(text: str) -> list[int]:
    if "-" in text:
        first, last = map(int, text.split("-"))
        return list(range(first, last + 1))
    return [int(s) for s in text.split(",")]


def override(text: str) -> tuple[str, Any]:
    name, _, value = text.partition("=")
    kind = type(getattr(SearchSettings(), name))
    if kind is bool:
        return name, value.lower() in ("1", "true", "yes")
    return name, kind(value)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", default="1,2,3,4,5")
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    parser.add_argument("--no-refine", action="store_true")
    parser.add_argument("--cases", default="oblique_lateral,oblique_rear")
    parser.add_argument("--set", action="append", default=[], type=override, metavar="NAME=V")
    args = parser.parse_args()
    print(
        f"{'case':<16} {'seed':>4} {'fitness mm':>11} {'gens':>4} {'evals':>6} {'physical':>8} "
        f"{'checks':>6} {'wall s':>7} {'A speed err km/h':>17} {'B speed err km/h':>17}"
    )
    for name in args.cases.split(","):
        scenario = load_scenario(ROOT / "scenarios" / f"{name}.toml")
        rows = []
        for seed in seeds_of(args.seeds):
            # the search alone (tools/bench_posterior.py measures the posterior)
            overrides: dict[str, Any] = {"seed": seed, "posterior": False, **dict(args.set)}
            if args.no_refine:  # the paper's GA: it alone stops below 100 mm
                overrides["refine_evaluations"] = 0
                overrides.setdefault("threshold_mm", 100.0)
            last: dict[str, Any] = {}
            start = time.perf_counter()
            result = reconstruct(
                scenario,
                settings_from_scenario(scenario, **overrides),
                workers=args.workers,
                on_checkpoint=lambda snap, last=last: (
                    last.update(snap["ga"]) if snap["phase"] == "ga" else None
                ),
            )
            wall = time.perf_counter() - start
            n = len(result.space)  # a cache row: the genes, then the evaluation
            physical = sum(row[n]["violation"] == 0 for row in last["cache"])
            err = result.truth_error()
            rows.append((result.best.fitness_mm, result.evaluations, physical))
            print(
                f"{name:<16} {seed:>4} {result.best.fitness_mm:>11.2f} {result.generations:>4} "
                f"{result.evaluations:>6} {physical:>8} {result.feasibility_checks:>6} "
                f"{wall:>7.1f} {err['A']['speed_kmh']:>+17.2f} {err['B']['speed_kmh']:>+17.2f}",
                flush=True,
            )
        fitness, evals, physical = zip(*rows, strict=True)
        print(
            f"{name:<16} median {statistics.median(fitness):.2f} mm, mean evals "
            f"{statistics.mean(evals):.0f}, mean physical {statistics.mean(physical):.0f}",
            flush=True,
        )


if __name__ == "__main__":
    main()
