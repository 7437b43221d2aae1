"""Memory over many generations, and cost per body-step against the candidates per space.

    python tools/bench_memory.py [--generations 200] [--population 500] [--repeats 5]
        [--no-memory] [--no-timing] [--no-estimate]

Memory: the resident set size (RSS, /proc/self/statm) of this process after 10 and after
``--generations`` generations of ``--population`` candidates, each generation drawn anew
uniformly within oblique_lateral's search bounds and evaluated in one Pymunk space
(``evaluate_many``: about 60 % are physical and simulated). Target: the two within 20 MB.
200 generations of 500 take about 35 s (the timing below about as long); ``--generations
30`` gives a first look in a few seconds.

Timing: nanoseconds per body-step (each of a candidate's two bodies, each step until the
candidate rests) with 50, 100, 500 and 2000 candidates per space. Every size simulates the
same 2000 physical candidates (uniform within the bounds), split into spaces of that size,
so every size does the same steps and only the overhead per space differs. The sizes are
timed in turn (this process's CPU time), ``--repeats`` rounds, and each keeps its best
round (the machine is shared: the ratios, measured side by side, are the figures to read).
Target: 2000 within 10 % of 100. A search never puts more than
``pymrecon.parallel.workers.MAX_SPACE_CANDIDATES`` candidates in one space.

Estimate: the peak RSS of a real reconstruction (population 20000, 3 generations, one
process) against the memory the CLI estimates before it starts (it must not be less).
"""

from __future__ import annotations

import argparse
import math
import os
import time
from pathlib import Path

import numpy as np

from pymrecon.forward import body_starts
from pymrecon.inference.problem import ReconstructionProblem
from pymrecon.io.scenario_file import load_scenario
from pymrecon.motion.pymunk.batched import simulate_many
from pymrecon.parallel.workers import MAX_SPACE_CANDIDATES
from pymrecon.physics.crash import collide

ROOT = Path(__file__).resolve().parent.parent
SIZES = (50, 100, 500, 2000)


def rss_mb() -> float:
    """Resident set size of this process, MB."""
    with open("/proc/self/statm") as f:
        resident_pages = int(f.read().split()[1])
    return resident_pages * os.sysconf("SC_PAGE_SIZE") / 2**20


def uniform(problem, n, rng) -> list[list[float]]:
    low, high = problem.space.low, problem.space.high
    return [(low + rng.random(len(low)) * (high - low)).tolist() for _ in range(n)]


def memory(problem, population: int, generations: int) -> None:
    rng = np.random.default_rng(0)
    marks = {10: math.nan, generations: math.nan}
    start = time.perf_counter()
    for g in range(1, generations + 1):
        problem.evaluate_many(uniform(problem, population, rng))
        if g in marks:
            marks[g] = rss_mb()
            print(f"  after {g:4d} generations: RSS {marks[g]:7.1f} MB", flush=True)
    growth = marks[generations] - marks[10]
    print(
        f"memory: {population} candidates per generation, one space: RSS grew "
        f"{growth:+.1f} MB from generation 10 to {generations} (target: within 20 MB), "
        f"{time.perf_counter() - start:.0f} s"
    )


def physical_candidates(scenario, problem, n: int, rng):
    """n physical candidates (uniform within the bounds): their body starts and contacts."""
    starts, restitution, friction = [], [], []
    while len(starts) < n:
        pre, impact = problem.space.decode(uniform(problem, 1, rng)[0])
        crash = collide(scenario.vehicles, pre, impact)
        if crash.feasible:
            starts.append(tuple(body_starts(scenario.vehicles, crash)))
            restitution.append(impact.restitution)
            friction.append(impact.secondary_friction)
    return starts, restitution, friction


def timing(scenario, problem, repeats: int) -> None:
    total = max(SIZES)
    starts, restitution, friction = physical_candidates(
        scenario, problem, total, np.random.default_rng(1)
    )
    dt = scenario.simulation.dt_s

    def run(size: int) -> tuple[float, int]:
        t0 = time.process_time()  # this process's CPU time: what others run counts less
        body_steps = 0
        for i in range(0, total, size):
            rests = simulate_many(
                starts[i : i + size],
                scenario.scene,
                scenario.simulation,
                contact_restitution=restitution[i : i + size],
                contact_friction=friction[i : i + size],
            )
            body_steps += sum(2 * round(r.end_time_s / dt) for r in rests)
        return time.process_time() - t0, body_steps

    run(SIZES[0])  # compile and warm up
    best = dict.fromkeys(SIZES, math.inf)
    steps = {}
    for _ in range(repeats):
        for size in SIZES:
            seconds, steps[size] = run(size)
            best[size] = min(best[size], seconds)
    ns = {size: best[size] / steps[size] * 1e9 for size in SIZES}
    print(f"timing: the same {total} physical candidates in spaces of each size, best of {repeats}")
    for size in SIZES:
        print(
            f"  {size:5d} candidates per space: {ns[size]:6.1f} ns per body-step "
            f"({ns[size] / ns[100]:.3f} x that at 100; {steps[size]} body-steps)"
        )
    print(f"  2000 against 100: {100 * (ns[2000] / ns[100] - 1):+.1f} % (target: within 10 %)")
    if MAX_SPACE_CANDIDATES in ns:
        print(
            f"  a search splits a batch into spaces of at most {MAX_SPACE_CANDIDATES}: "
            f"{100 * (ns[MAX_SPACE_CANDIDATES] / ns[100] - 1):+.1f} % against 100, "
            "whatever the population"
        )


def estimate(scenario_path: str, population: int) -> None:
    """Peak RSS of a real reconstruction (one process) against the estimate the CLI makes."""
    import resource
    import subprocess
    import sys
    import tempfile

    from pymrecon.parallel.resources import estimate_memory_bytes

    generations = 3
    with tempfile.TemporaryDirectory() as tmp:
        options = ["--out", f"{tmp}/run", "--population", str(population), "--quiet"]
        options += ["--generations", str(generations), "--no-refine", "--workers", "1"]
        options += ["--threshold-mm", "0", "--no-figures"]
        subprocess.run(
            [sys.executable, "-m", "pymrecon.cli", "reconstruct", scenario_path, *options],
            check=True,
            stdout=subprocess.DEVNULL,
        )
    peak = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
    scenario = load_scenario(scenario_path)
    genes = len(ReconstructionProblem.from_scenario(scenario).space)
    guess = estimate_memory_bytes(genes, population, generations, 0, 2, 1) / 2**20
    print(
        f"estimate: population {population}, {generations} generations, one process: peak RSS "
        f"{peak:.0f} MB, estimated {guess:.0f} MB ({guess / peak:.2f} x; must be >= 1)"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default=str(ROOT / "scenarios" / "oblique_lateral.toml"))
    parser.add_argument("--generations", type=int, default=200)
    parser.add_argument("--population", type=int, default=500)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--no-memory", action="store_true")
    parser.add_argument("--no-timing", action="store_true")
    parser.add_argument("--no-estimate", action="store_true")
    args = parser.parse_args()
    if args.generations < 10:
        parser.error("--generations must be at least 10")
    scenario = load_scenario(args.scenario)
    problem = ReconstructionProblem.from_scenario(scenario)
    if not args.no_memory:
        memory(problem, args.population, args.generations)
    if not args.no_timing:
        timing(scenario, problem, args.repeats)
    if not args.no_estimate:
        estimate(args.scenario, 20_000)


if __name__ == "__main__":
    main()
