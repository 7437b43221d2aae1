"""Reconstructions of the paper cases over several seeds: fitness, speed errors, cost.

    python tools/bench_search.py [--seeds 1,2,3,4,5] [--workers 2] [--no-refine]

With --no-refine the GA runs alone with the paper's settings (population 100, 5 elite,
crossover fraction 0.95, stop below 100 mm or after 20 generations); otherwise the CMA-ES
refinement follows. Prints one line per case and seed.
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

from pymrecon.io.scenario_file import load_scenario
from pymrecon.search.reconstruct import reconstruct, settings_from_scenario

ROOT = Path(__file__).resolve().parent.parent


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", default="1,2,3,4,5")
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    parser.add_argument("--no-refine", action="store_true")
    parser.add_argument("--cases", default="oblique_lateral,oblique_rear")
    args = parser.parse_args()
    print(
        f"{'case':<16} {'seed':>4} {'fitness mm':>11} {'gens':>4} {'evals':>6} {'wall s':>7} "
        f"{'A speed err km/h':>17} {'B speed err km/h':>17}"
    )
    for name in args.cases.split(","):
        scenario = load_scenario(ROOT / "scenarios" / f"{name}.toml")
        for seed in (int(s) for s in args.seeds.split(",")):
            overrides = {"seed": seed}
            if args.no_refine:
                overrides["refine_evaluations"] = 0
            start = time.perf_counter()
            result = reconstruct(
                scenario, settings_from_scenario(scenario, **overrides), workers=args.workers
            )
            wall = time.perf_counter() - start
            err = result.truth_error()
            print(
                f"{name:<16} {seed:>4} {result.best.fitness_mm:>11.2f} {result.generations:>4} "
                f"{result.evaluations:>6} {wall:>7.1f} {err['A']['speed_kmh']:>+17.2f} "
                f"{err['B']['speed_kmh']:>+17.2f}",
                flush=True,
            )


if __name__ == "__main__":
    main()
