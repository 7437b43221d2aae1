"""Time, effective sample size and memory of the posterior of a bundled case.

    .venv/bin/python tools/bench_posterior.py [--case oblique_lateral] [--workers 2]

Runs the reconstruction (search, then the posterior) of a bundled scenario and reports:
the posterior's wall time, its evaluations, the effective sample size and autocorrelation
time of every gene, and the peak memory (this process and its workers). The machine is
shared and noisy, so the time is also given as a ratio, measured in the same run: the
posterior's time over the time one process takes to simulate as many candidates in large
batches (the simulator's own cost): what the sampler, its small batches and the workers
add. Targets (issue 14): under 60 s on 2 cores, an effective sample size of at least 1000
for every speed, under 500 MB.
"""

from __future__ import annotations

import argparse
import resource
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pymrecon.inference.problem import ReconstructionProblem  # noqa: E402
from pymrecon.io.scenario_file import load_scenario  # noqa: E402
from pymrecon.reconstruction import reconstruct, settings_from_scenario  # noqa: E402


def peak_mb() -> tuple[float, float]:
    """Peak resident memory of this process and of its largest finished child, MB."""
    own = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    children = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024.0
    return own, children


def simulator_seconds(scenario, vectors: np.ndarray, batch: int = 100) -> float:
    """One process simulating ``vectors`` in batches of ``batch``: the simulator's cost."""
    problem = ReconstructionProblem.from_scenario(scenario)
    problem.evaluate_many(vectors[:8].tolist())  # compiled and warm
    start = time.perf_counter()
    for i in range(0, len(vectors), batch):
        problem.evaluate_many(vectors[i : i + batch].tolist())
    return time.perf_counter() - start


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--case", default="oblique_lateral", help="a scenario of scenarios/")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args()
    scenario = load_scenario(ROOT / "scenarios" / f"{args.case}.toml")
    settings = settings_from_scenario(scenario, seed=args.seed)
    start = time.perf_counter()
    result = reconstruct(scenario, settings, workers=args.workers)
    total = time.perf_counter() - start
    u = result.uncertainty
    if u is None:
        print("no posterior was sampled")
        return 1
    d = u.diagnostics
    evaluations = d["evaluations"]
    rows = np.linspace(0, len(u.gene_samples) - 1, min(evaluations, 20_000)).astype(int)
    sim = simulator_seconds(scenario, u.gene_samples[rows]) * evaluations / len(rows)
    own, child = peak_mb()
    print(f"case {args.case}, seed {args.seed}, {args.workers} worker(s)")
    print(
        f"search + posterior {total:.1f} s; posterior {u.wall_time_s:.1f} s for {evaluations} "
        f"evaluations ({d['steps']} steps of {d['ensembles']} x {d['walkers']} walkers, "
        f"acceptance {d['acceptance']:.2f}), converged: {u.converged}"
    )
    print(
        f"one process simulating as many candidates in batches of 100: {sim:.1f} s; "
        f"posterior / simulator = {u.wall_time_s / sim:.2f}"
    )
    print(f"{'gene':<18} {'tau (steps)':>12} {'ESS':>8}")
    for name in u.gene_names:
        tau, ess = d["autocorrelation"][name], d["ess"][name]
        print(f"{name:<18} {tau or float('nan'):>12.1f} {ess or 0:>8.0f}")
    speeds = [d["ess"][n] or 0 for n in u.gene_names if n.endswith(".speed_kmh")]
    print(f"peak memory: this process {own:.0f} MB, largest worker {child:.0f} MB")
    ok = u.converged and min(speeds) >= 1000 and max(own, child) < 500
    print(
        f"targets: posterior < 60 s: {u.wall_time_s < 60}, ESS of every speed >= 1000: "
        f"{min(speeds) >= 1000}, memory < 500 MB: {max(own, child) < 500}"
    )
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
