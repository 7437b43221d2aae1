"""Simulations per second: the one-candidate path and the batched path (population 100 in
one Pymunk space), peak memory, and the speed-up of the evaluation with 2 workers.

    python tools/bench_batch.py [--scenario scenarios/oblique_lateral.toml] [--population 100]

Candidates are drawn uniformly within the scenario's search bounds (seed 0), as in a
first generation; only physical ones are simulated and counted. dt is the scenario's.
"""

from __future__ import annotations

import argparse
import resource
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from pymrecon.io.scenario_file import load_scenario
from pymrecon.search.problem import PENALTY_MM, ReconstructionProblem
from pymrecon.search.reconstruct import chunked_evaluator

ROOT = Path(__file__).resolve().parent.parent


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default=str(ROOT / "scenarios" / "oblique_lateral.toml"))
    parser.add_argument("--population", type=int, default=100)
    parser.add_argument("--generations", type=int, default=5, help="batches timed")
    args = parser.parse_args()
    scenario = load_scenario(args.scenario)
    problem = ReconstructionProblem.from_scenario(scenario)
    rng = np.random.default_rng(0)
    low, high = problem.space.low, problem.space.high
    batches = [
        [(low + rng.random(len(low)) * (high - low)).tolist() for _ in range(args.population)]
        for _ in range(args.generations)
    ]
    physical = sum(sum(f < PENALTY_MM for f in problem.evaluate_many(b)) for b in batches)

    n_first = sum(f < PENALTY_MM for f in problem.evaluate_many(batches[0]))
    start = time.perf_counter()
    problem.evaluate_each(batches[0])
    single = n_first / (time.perf_counter() - start)

    start = time.perf_counter()
    for b in batches:
        problem.evaluate_many(b)
    one_space_wall = time.perf_counter() - start
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024

    serial = chunked_evaluator(problem, None, 2)
    start = time.perf_counter()
    for b in batches:
        serial(b)
    chunked_wall = time.perf_counter() - start
    with ProcessPoolExecutor(max_workers=2) as pool:
        evaluate = chunked_evaluator(problem, pool, 2)
        evaluate(batches[0])  # start the workers
        start = time.perf_counter()
        for b in batches:
            evaluate(b)
        parallel_wall = time.perf_counter() - start

    print(
        f"scenario {Path(args.scenario).name}, population {args.population}, "
        f"dt {scenario.simulation.dt_s * 1000:g} ms, {physical} physical candidates in "
        f"{args.generations} batches"
    )
    print(f"one-candidate path:                    {single:6.0f} simulations/s")
    print(
        f"batched, all {args.population} in one space:          "
        f"{physical / one_space_wall:6.0f} simulations/s (one core)"
    )
    print(f"batched in two halves, one process:    {physical / chunked_wall:6.0f} simulations/s")
    print(
        f"the same chunks on 2 worker processes: {physical / parallel_wall:6.0f} simulations/s, "
        f"speed-up {chunked_wall / parallel_wall:.2f}x over the halves in one process, "
        f"{one_space_wall / parallel_wall:.2f}x over one space in one process"
    )
    print(f"peak memory (this process): {peak_mb:.0f} MB")


if __name__ == "__main__":
    main()
