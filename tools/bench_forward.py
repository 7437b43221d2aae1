"""Forward simulations per second of the one-candidate path (impact + Pymunk motion to rest).

    python tools/bench_forward.py [--scenario scenarios/oblique_lateral.toml] [--runs 50]

Candidates are the scenario's pre-impact state with the speeds jittered by up to +-10 %,
so the run lengths vary as in a search.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from pymrecon.forward import simulate
from pymrecon.io.scenario_file import load_scenario

ROOT = Path(__file__).resolve().parent.parent


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default=str(ROOT / "scenarios" / "oblique_lateral.toml"))
    parser.add_argument("--runs", type=int, default=50)
    parser.add_argument("--dt", type=float, default=0.002)
    args = parser.parse_args()
    base = load_scenario(args.scenario)
    base = replace(base, simulation=replace(base.simulation, dt_s=args.dt))
    rng = np.random.default_rng(0)
    pre = base.pre_impact
    steps = 0
    start = time.perf_counter()
    for _ in range(args.runs):
        a = replace(pre.a, speed_kmh=pre.a.speed_kmh * rng.uniform(0.9, 1.1))
        b = replace(pre.b, speed_kmh=pre.b.speed_kmh * rng.uniform(0.9, 1.1))
        result = simulate(base, replace(pre, a=a, b=b))
        steps += result.motion.steps if result.motion else 0
    wall = time.perf_counter() - start
    print(
        f"{args.runs} simulations in {wall:.2f} s: {args.runs / wall:.1f} simulations/s, "
        f"{1e6 * wall / max(steps, 1):.1f} us per step, dt = {args.dt * 1000:g} ms"
    )


if __name__ == "__main__":
    main()
