"""Two workers against one on whole reconstructions of the paper cases (issue 18, goal 2:
at least 1.6x), beside this machine's own ceiling for two processes.

    python tools/bench_workers.py [--scenario scenarios/oblique_lateral.toml ...]
        [--repeats 2] [--no-posterior] [--seed 1]

For each scenario, the reconstruction the README's main job runs (its own [search], the
posterior where it has one) with 1 worker and with 2, interleaved, best of ``--repeats``,
each in a fresh process (as ``pymrecon reconstruct`` is: the pool's start and the
workers' imports are in the time). The search and the posterior are timed apart
(Reconstruction.wall_time_s of a run without the posterior, then the whole run). The
results must be the same with 1 and 2 workers (checked). The ceiling, measured between
the runs: two independent one-worker searches at once against one alone, in two warm
processes (no shared work, so anything below 2 is the machine: shared caches, memory
bandwidth, clock, and whatever else runs on it).
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PAPER = ("oblique_lateral.toml", "oblique_rear.toml")

ONE_RUN = """
import json, sys, time
from dataclasses import replace
from pymrecon.io.scenario_file import load_scenario
from pymrecon.reconstruction import reconstruct, settings_from_scenario
path, workers, posterior, seed = sys.argv[1], int(sys.argv[2]), sys.argv[3] == "1", int(sys.argv[4])
scenario = load_scenario(path)
settings = replace(settings_from_scenario(scenario, seed=seed), posterior=posterior)
start = time.perf_counter()
result = reconstruct(scenario, settings, workers=workers)
wall = time.perf_counter() - start
u = result.uncertainty
print(json.dumps({
    "wall_s": wall,
    "best": list(result.best.vector),
    "evaluations": result.evaluations,
    "posterior": None if u is None else repr(u.intervals),
}))
"""


def run(path: str, workers: int, posterior: bool, seed: int) -> dict:
    out = subprocess.run(
        [sys.executable, "-c", ONE_RUN, path, str(workers), "1" if posterior else "0", str(seed)],
        capture_output=True,
        text=True,
        check=True,
        cwd=ROOT,
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


def search_seconds(path: str, seed: int) -> float:
    """One one-worker search (no posterior), in this process: its wall time."""
    from pymrecon.io.scenario_file import load_scenario
    from pymrecon.reconstruction import reconstruct, settings_from_scenario

    scenario = load_scenario(path)
    settings = settings_from_scenario(scenario, seed=seed, posterior=False)
    start = time.perf_counter()
    reconstruct(scenario, settings)
    return time.perf_counter() - start


def ceiling(pool: ProcessPoolExecutor, path: str, seed: int) -> tuple[float, float]:
    """The seconds of one search alone and of two independent ones at once, each in a
    warm worker process of ``pool`` (no shared work: anything below 2x is the machine)."""
    alone = pool.submit(search_seconds, path, seed).result()
    pair = [pool.submit(search_seconds, path, seed) for _ in range(2)]
    return alone, max(f.result() for f in pair)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--scenario", nargs="+", default=[str(ROOT / "scenarios" / p) for p in PAPER]
    )
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--no-posterior", action="store_true")
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args()
    phases = (False,) if args.no_posterior else (False, True)
    pool = ProcessPoolExecutor(max_workers=2)
    for path in args.scenario:
        for f in [pool.submit(search_seconds, path, args.seed) for _ in range(2)]:
            f.result()  # both workers compiled and warm
        best: dict[tuple[bool, int], float] = {}
        answers: dict[tuple[bool, int], dict] = {}
        alone, pair = math.inf, math.inf
        for _ in range(args.repeats):
            for posterior in phases:
                for workers in (1, 2):
                    r = run(path, workers, posterior, args.seed)
                    key = (posterior, workers)
                    best[key] = min(best.get(key, math.inf), r["wall_s"])
                    answers[key] = r
            one, two = ceiling(pool, path, args.seed)
            alone, pair = min(alone, one), min(pair, two)
        same = all(
            {k: v for k, v in answers[(p, 1)].items() if k != "wall_s"}
            == {k: v for k, v in answers[(p, 2)].items() if k != "wall_s"}
            for p in phases
        )
        print(f"{Path(path).name}: best of {args.repeats}, seed {args.seed}")
        for posterior in phases:
            one, two = best[(posterior, 1)], best[(posterior, 2)]
            label = "search and posterior" if posterior else "search alone"
            print(f"  {label:21s} 1 worker {one:6.2f} s, 2 workers {two:6.2f} s: {one / two:.2f}x")
        print(
            f"  this machine's ceiling for 2 processes: {2 * alone / pair:.2f}x (two "
            f"independent one-worker searches at once, {pair:.2f} s, against one alone, "
            f"{alone:.2f} s, in warm processes)"
        )
        print(f"  results with 1 and 2 workers identical: {same}")


if __name__ == "__main__":
    main()
